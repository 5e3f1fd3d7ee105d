# Does the paper's law park a real car? The paper's benchmark (x0 = 0, y0 = +-1 m,
# theta0 = 0; forward gains from rest, reverse gains from v0 = -1.6 m/s, as in paper.yaml)
# with the law tuned at L = 2.7 m (a passenger car, not the paper's 4.5 m), 20 s.
#
# One factor at a time, around two centres:
#   alone: the ideal car under sampled control (zero-order hold at Ts = 0.02 s), its
#          wheels stopping at 85 deg, one factor changed. (Unlimited steering under a
#          hold lets phi sit a hair from 90 deg, where theta' = v tan(phi) / L is too
#          stiff to integrate: 200,000 steps within a few seconds. The paper's
#          benchmark needs at most 87 deg here, and the ideal-* groups are the paper's
#          continuous loop itself.)
#   car:   the nominal car, |phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2,
#          Ts = 0.02 s, no dead time, no noise, true wheelbase 2.7 m; one factor changed.
# Factors: steering limit 30-89 deg (phi lives in (-90, 90) deg), steering rate 0.2 rad/s
# to unlimited (null), |a| 1-6 m/s^2 and unlimited, Ts 0.01-0.2 s, dead time 0-0.3 s,
# position noise (std of x and y) 0-0.1 m with ten seeds per level, plant wheelbase
# 2.4-3.0 m for the controller's 2.7 m.
# The same factors (fewer values) over a start grid around the target: x0, y0 in
# {-4, -2, 0, 2, 4} m, theta0 every 90 degrees, for the "alone" centre, and the nominal
# car itself over the grid.
# "Parked": within 10 cm of the target, 2 degrees of its heading and 5 cm/s, at 20 s
# and from t_park on. The report (make realism) presents outcomes; many limited cases
# are chaotic (their paths, not their outcomes, move with the integration tolerance).
name: realism
description: "The paper's benchmark and a start grid at L = 2.7 m under actuator limits, sampling, dead time, noise and a wrong wheelbase, one factor at a time"
wheelbase: 2.7                      # the law's L [m]
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 20.0                       # T [s], as in the paper
dt: 0.05                            # output step [s]
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
options:
  chunk_size: 32
cases:
  # ---- the paper's setting at L = 2.7 m: ideal car, continuous control (Theorem 1) ----
  ideal-for:
    gains: &forward {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: &bench_forward {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  ideal-rev:
    gains: &reverse {k1: 1.2, k2: 1.5, k3: 0.4, k4: 0.8}
    initial: &bench_reverse {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: -1.6}
  grid-ideal-for:
    gains: *forward
    initial: &grid_forward
      x: {linspace: [-4.0, 4.0, 5]}
      y: {linspace: [-4.0, 4.0, 5]}
      theta: {degrees: [0.0, 90.0, 180.0, 270.0]}
      v: 0.0
  grid-ideal-rev:
    gains: *reverse
    initial: &grid_reverse
      x: {linspace: [-4.0, 4.0, 5]}
      y: {linspace: [-4.0, 4.0, 5]}
      theta: {degrees: [0.0, 90.0, 180.0, 270.0]}
      v: -1.6
  # ---- the benchmark starts: the nominal car ----
  bench-car-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  # ---- bench: each factor alone (sampled at 0.02 s unless swept) ----
  bench-alone-steer-for:
    plant: {steer_limit: {degrees: [30, 35, 40, 45, 50, 60, 70, 80, 89]}}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-alone-steer-rev:
    plant: {steer_limit: {degrees: [30, 35, 40, 45, 50, 60, 70, 80, 89]}}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-rate-for:
    plant: {steer_limit: {degrees: 85}, steer_rate_limit: [0.2, 0.3, 0.5, 1.0, 2.0, 5.0, null]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-alone-rate-rev:
    plant: {steer_limit: {degrees: 85}, steer_rate_limit: [0.2, 0.3, 0.5, 1.0, 2.0, 5.0, null]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-accel-for:
    plant: {steer_limit: {degrees: 85}, accel_limit: [1.0, 2.0, 3.0, 4.0, 6.0, null]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-alone-accel-rev:
    plant: {steer_limit: {degrees: 85}, accel_limit: [1.0, 2.0, 3.0, 4.0, 6.0, null]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-ts-for:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *forward
    initial: *bench_forward
  bench-alone-ts-rev:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-delay-for:
    plant: {steer_limit: {degrees: 85}, delay: [0.0, 0.02, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-alone-delay-rev:
    plant: {steer_limit: {degrees: 85}, delay: [0.0, 0.02, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-noise-for:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.01, 0.02, 0.05, 0.1]}, seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
    gains: *forward
    initial: *bench_forward
  bench-alone-noise-rev:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.01, 0.02, 0.05, 0.1]}, seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
    gains: *reverse
    initial: *bench_reverse
  bench-alone-wheelbase-for:
    plant: {steer_limit: {degrees: 85}, wheelbase: [2.4, 2.5, 2.6, 2.7, 2.8, 2.9, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-alone-wheelbase-rev:
    plant: {steer_limit: {degrees: 85}, wheelbase: [2.4, 2.5, 2.6, 2.7, 2.8, 2.9, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  # ---- bench: each factor around the nominal car ----
  bench-car-steer-for:
    plant: {steer_limit: {degrees: [30, 35, 40, 45, 50, 60, 70, 80, 89]}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-steer-rev:
    plant: {steer_limit: {degrees: [30, 35, 40, 45, 50, 60, 70, 80, 89]}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-car-rate-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: [0.2, 0.3, 0.5, 1.0, 2.0, 5.0, null], accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-rate-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: [0.2, 0.3, 0.5, 1.0, 2.0, 5.0, null], accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-car-accel-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: [1.0, 2.0, 3.0, 4.0, 6.0, null]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-accel-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: [1.0, 2.0, 3.0, 4.0, 6.0, null]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-car-ts-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *forward
    initial: *bench_forward
  bench-car-ts-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *reverse
    initial: *bench_reverse
  bench-car-delay-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0, delay: [0.0, 0.02, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-delay-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0, delay: [0.0, 0.02, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  bench-car-noise-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.01, 0.02, 0.05, 0.1]}, seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
    gains: *forward
    initial: *bench_forward
  bench-car-noise-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.01, 0.02, 0.05, 0.1]}, seed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]}
    gains: *reverse
    initial: *bench_reverse
  bench-car-wheelbase-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0, wheelbase: [2.4, 2.5, 2.6, 2.7, 2.8, 2.9, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *bench_forward
  bench-car-wheelbase-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0, wheelbase: [2.4, 2.5, 2.6, 2.7, 2.8, 2.9, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *bench_reverse
  # ---- the start grid: the nominal car ----
  grid-car-for:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-car-rev:
    plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
  # ---- grid: each factor alone (sampled at 0.02 s unless swept) ----
  grid-alone-steer-for:
    plant: {steer_limit: {degrees: [30, 35, 45, 60, 80]}}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-alone-steer-rev:
    plant: {steer_limit: {degrees: [30, 35, 45, 60, 80]}}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-rate-for:
    plant: {steer_limit: {degrees: 85}, steer_rate_limit: [0.2, 0.5, 1.0, 2.0, null]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-alone-rate-rev:
    plant: {steer_limit: {degrees: 85}, steer_rate_limit: [0.2, 0.5, 1.0, 2.0, null]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-accel-for:
    plant: {steer_limit: {degrees: 85}, accel_limit: [1.0, 2.0, 4.0, 6.0]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-alone-accel-rev:
    plant: {steer_limit: {degrees: 85}, accel_limit: [1.0, 2.0, 4.0, 6.0]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-ts-for:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *forward
    initial: *grid_forward
  grid-alone-ts-rev:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: [0.01, 0.02, 0.05, 0.1, 0.2]}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-delay-for:
    plant: {steer_limit: {degrees: 85}, delay: [0.0, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-alone-delay-rev:
    plant: {steer_limit: {degrees: 85}, delay: [0.0, 0.05, 0.1, 0.2, 0.3]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-noise-for:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.02, 0.05, 0.1]}, seed: 1}
    gains: *forward
    initial: *grid_forward
  grid-alone-noise-rev:
    plant: {steer_limit: {degrees: 85}}
    sensing: {sample_time: 0.02, noise: {position: [0.0, 0.02, 0.05, 0.1]}, seed: 1}
    gains: *reverse
    initial: *grid_reverse
  grid-alone-wheelbase-for:
    plant: {steer_limit: {degrees: 85}, wheelbase: [2.4, 2.55, 2.7, 2.85, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *forward
    initial: *grid_forward
  grid-alone-wheelbase-rev:
    plant: {steer_limit: {degrees: 85}, wheelbase: [2.4, 2.55, 2.7, 2.85, 3.0]}
    sensing: {sample_time: 0.02}
    gains: *reverse
    initial: *grid_reverse
