# A plugin against the paper's law on the nominal car: does a saturation-aware steering
# help where the car's steering limit breaks Theorem 1?
#
# soft_steering (examples/softsteer, an installed distribution: `make plugin_variant`
# installs it) keeps the law's acceleration and replaces the clip of its steering
# command at the car's limit by the smooth saturation phi_max tanh(arctan(varphi) /
# phi_max) of the same bound, phi_max = 35 deg (after Jiang, Lefeber and Nijmeijer,
# Systems & Control Letters 42(5), 2001). Both run on the nominal car of
# experiments/realism.yaml: |phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2,
# sampled at 50 Hz, no dead time, no noise, L = 2.7 m for car and law; from the paper's
# benchmark starts (forward gains from rest, reverse gains from v0 = -1.6 m/s) and the
# start grid x0, y0 in {-4, -2, 0, 2, 4} m, theta0 every 90 degrees, 20 s.
# "Parked": within 10 cm of the target, 2 degrees of its heading and 5 cm/s.
#
# Outcome (reports/plugin_variant/): no help. Each controller parks the same 3 of its
# 197 simulated starts: the start on the target itself, and the start 2 m straight
# behind it (x0 = -2, y0 = 0, theta0 = 0) with either gain set; 2 diverge and the rest
# are still moving at 20 s (7 grid starts on the target are excluded), and none of the
# four benchmark starts parks. The law's command reaches the 35 degree limit in 97% of
# its cases; the smooth saturation stays just under it (median peak 34.6 degrees)
# without changing a single outcome: bounding the command does not give back what
# Theorem 1 needs, the steering the law asked for.
name: plugin_variant
description: "The paper's law against soft_steering (smooth steering saturation, a plugin) on the nominal car"
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 20.0
dt: 0.05
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
sensing: {sample_time: 0.02}
options:
  chunk_size: 32
cases:
  law-bench-for:
    gains: &forward {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: &bench_forward {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  law-bench-rev:
    gains: &reverse {k1: 1.2, k2: 1.5, k3: 0.4, k4: 0.8}
    initial: &bench_reverse {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: -1.6}
  law-grid-for:
    gains: *forward
    initial: &grid_forward
      x: {linspace: [-4.0, 4.0, 5]}
      y: {linspace: [-4.0, 4.0, 5]}
      theta: {degrees: [0.0, 90.0, 180.0, 270.0]}
      v: 0.0
  law-grid-rev:
    gains: *reverse
    initial: &grid_reverse
      x: {linspace: [-4.0, 4.0, 5]}
      y: {linspace: [-4.0, 4.0, 5]}
      theta: {degrees: [0.0, 90.0, 180.0, 270.0]}
      v: -1.6
  soft-bench-for:
    controller: &soft_forward {type: soft_steering, k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0,
                               phi_max: {degrees: 35}}
    initial: *bench_forward
  soft-bench-rev:
    controller: &soft_reverse {type: soft_steering, k1: 1.2, k2: 1.5, k3: 0.4, k4: 0.8,
                               phi_max: {degrees: 35}}
    initial: *bench_reverse
  soft-grid-for:
    controller: *soft_forward
    initial: *grid_forward
  soft-grid-rev:
    controller: *soft_reverse
    initial: *grid_reverse
