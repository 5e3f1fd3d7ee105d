# Small but mixed: an ok grid, a start on the target that is parked (ok, V0 = 0), starts on
# the excluded set (skipped), and a start at rho0 = 1e-200 off-axis, whose normalized
# coordinates bar_delta ~ delta / rho0 overflow: a real integrator failure (failed).
name: mixed
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 2.0
dt: 0.1
options: {engine: scipy, chunk_size: 3}
cases:
  grid:
    gains: {k1: [0.6, 1.2], k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: [-1.0, 1.0], y: [1.0, -1.0], theta: 0.0, v: 0.0}
  origin:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: 0.0, theta: [0.0, 1.0], v: [0.0, 0.5]}
  tiny:
    horizon: 1.0
    dt: 0.05
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 1.0e-200, y: 0.0, theta: 2.0, v: 0.0}
