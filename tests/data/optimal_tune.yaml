# A tune of the optimal baseline's integer parameter (its shooting intervals) over one
# scenario: tests/test_tune.py tunes it, tests/test_interrupts.py interrupts a longer one.
name: integer
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 10.0
dt: 0.1
tune:
  controller: optimal
  parameters:
    n_intervals: {range: [10, 20]}
  starts: {x: -4.0, y: 1.0, theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  budget: {generations: 1, population: 5}
  seed: 2
