# A tune of k1 over two starts of the paper's loop (15 candidates, numba engine): the
# cluster's tables must equal one worker's (tests/test_dask.py).
name: dasktune
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 10.0
dt: 0.1
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.1}
tune:
  parameters: {k1: {range: [0.2, 3.0], log: true}, k2: 1.4, k3: 1.0, k4: 2.0}
  starts: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  budget: {generations: 2, population: 3}
  seed: 5
