# Gains of the paper's law chosen by differential evolution for a real car: L = 2.7 m,
# |phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2, control sampled at 50 Hz
# (Ts = 0.02 s). Scenarios: 32 starts around the target (x in {-6, -2, 2, 6} m,
# y in {-3, 3} m, heading 0 or 180 deg), from rest (forward) and backing at 1.6 m/s
# (reverse, as the paper's reverse case); a quarter of them held out for validation.
# Budget: 30 generations of 24 members (population 6 x 4 gains) on 24 training
# scenarios, 17,856 simulated cases: under 3 minutes on 2 cores (`make tune`).
name: tune_realistic
description: "Gains for a real car (35 deg, 25 deg/s, 2 m/s^2, 50 Hz), forward and reverse"
wheelbase: 2.7                      # the law's L [m] (= the car's)
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 30.0                       # T [s]
dt: 0.1                             # output step [s] (t_park is resolved to 0.1 s)
plant:
  steer_limit: {degrees: 35}
  steer_rate_limit: {degrees: 25}
  accel_limit: 2.0
sensing: {sample_time: 0.02}
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
tune:
  controller: polar_bicycle
  parameters:
    k1: {range: [0.05, 5], log: true}
    k2: {range: [1.01, 6]}
    k3: {range: [0.05, 5], log: true}
    k4: {range: [0.05, 5], log: true}
  starts:
    x: [-6.0, -2.0, 2.0, 6.0]
    y: [-3.0, 3.0]
    theta: {degrees: [0.0, 180.0]}
    v: [0.0, -1.6]
  objective: {minimize: t_park, statistic: mean, penalty: 60.0}
  constraints: {peak_abs_steer: {degrees: 35}, success_rate: 0.95}
  method: differential_evolution
  budget: {generations: 30, population: 6}
  seed: 1
  holdout: {fraction: 0.25}
