# The paper's law against three baselines in the same harness (docs/controllers.md):
# aicardi (Aicardi et al. 1995, lifted to the bicycle), reeds_shepp (shortest
# Reeds-Shepp path + rear-wheel feedback tracking) and optimal (time-optimal plan under
# the plant's limits, CasADi + IPOPT, same tracker; needs pip install 'bikepark[optimal]'). Two settings, each on the ideal plant
# and on the realistic plant of docs/realism.md (L = 2.7 m, |phi| <= 35 deg,
# |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2, sampled at Ts = 0.02 s): the paper's benchmark
# starts (x0 = 0, y0 = +-1 m, theta0 = 0, at rest) and a grid of starts.
name: compare
description: "Paper's law vs aicardi vs reeds_shepp vs optimal: benchmark and start grid, ideal and realistic plant"
wheelbase: 2.7                      # L [m], the controllers' and the plants'
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 30.0                       # T [s]
dt: 0.02                            # output step [s]
park_tolerance: {rho: 0.05, theta: {degrees: 2}, v: 0.05}
options: {chunk_size: 16}
cases:
  # the paper's benchmark starts, ideal plant
  paper.bench.ideal:
    controller: {type: polar_bicycle, k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: &bench {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  aicardi.bench.ideal:
    controller: {type: aicardi}
    initial: *bench
  reeds_shepp.bench.ideal:
    controller: {type: reeds_shepp}
    initial: *bench
  optimal.bench.ideal:
    controller: {type: optimal}
    initial: *bench
  # the paper's benchmark starts, realistic plant
  paper.bench.real:
    controller: {type: polar_bicycle, k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: *bench
    plant: &real {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: &sampled {sample_time: 0.02}
  aicardi.bench.real:
    controller: {type: aicardi}
    initial: *bench
    plant: *real
    sensing: *sampled
  reeds_shepp.bench.real:
    controller: {type: reeds_shepp}
    initial: *bench
    plant: *real
    sensing: *sampled
  optimal.bench.real:
    controller: {type: optimal}
    initial: *bench
    plant: *real
    sensing: *sampled
  # a grid of starts: 3 x 3 positions x 3 headings
  paper.grid.ideal:
    controller: {type: polar_bicycle, k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: &grid {x: [-6.0, -3.0, 4.0], y: [-2.0, 0.5, 3.0], theta: {degrees: [-45, 0, 90]}, v: 0.0}
  aicardi.grid.ideal:
    controller: {type: aicardi}
    initial: *grid
  reeds_shepp.grid.ideal:
    controller: {type: reeds_shepp}
    initial: *grid
  optimal.grid.ideal:
    controller: {type: optimal}
    initial: *grid
  paper.grid.real:
    controller: {type: polar_bicycle, k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: *grid
    plant: *real
    sensing: *sampled
  aicardi.grid.real:
    controller: {type: aicardi}
    initial: *grid
    plant: *real
    sensing: *sampled
  reeds_shepp.grid.real:
    controller: {type: reeds_shepp}
    initial: *grid
    plant: *real
    sensing: *sampled
  optimal.grid.real:
    controller: {type: optimal}
    initial: *grid
    plant: *real
    sensing: *sampled
