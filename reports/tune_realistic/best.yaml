# Written by `bikepark tune` (tune_realistic): the winner (INFEASIBLE, generation 24, member 22) on the 8 holdout scenarios
# Run it with `bikepark run best.yaml`.
name: tune_realistic-best
description: the winner (INFEASIBLE, generation 24, member 22) on the 8 holdout scenarios
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 30.0
dt: 0.1
park_tolerance: {rho: 0.1, theta: 0.03490658503988659, v: 0.05}
options: {engine: numba, chunk_size: 64}
cases:
  s0002:
    controller: &id001 {type: polar_bicycle, wheelbase: 2.7, k1: 0.10375774154242762, k2: 2.0289769554865122,
      k3: 0.1497677425265193, k4: 0.17946560324318922}
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: -6.0, y: -3.0, theta: 3.141592653589793, v: 0.0}
  s0004:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: -6.0, y: 3.0, theta: 0.0, v: 0.0}
  s0007:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: -6.0, y: 3.0, theta: 3.141592653589793, v: -1.6}
  s0014:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: -2.0, y: 3.0, theta: 3.141592653589793, v: 0.0}
  s0017:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: 2.0, y: -3.0, theta: 0.0, v: -1.6}
  s0021:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: 2.0, y: 3.0, theta: 0.0, v: -1.6}
  s0023:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: 2.0, y: 3.0, theta: 3.141592653589793, v: -1.6}
  s0027:
    controller: *id001
    plant: {steer_limit: 0.6108652381980153, steer_rate_limit: 0.4363323129985824, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    initial: {x: 6.0, y: -3.0, theta: 3.141592653589793, v: -1.6}
