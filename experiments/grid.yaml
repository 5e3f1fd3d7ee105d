# Region-of-attraction sweep: start positions on a 2 m grid over [-12, 12] m x [-12, 12] m
# around the target, eight headings (every 45 degrees), forward (v0 = 0) and reverse
# (v0 = -1.6 m/s) gain sets of the paper: 13 * 13 * 8 * 2 = 2,704 cases.
# The grid holds the target itself: the start aligned and at rest is already parked (ok),
# the other headings lie on the excluded set {rho = 0} and are recorded as skipped.
name: grid
description: "Region-of-attraction sweep around the target, forward and reverse gains"
wheelbase: 4.5                      # L [m]
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 20.0                       # T [s]
dt: 0.05                            # output step [s]
options:
  chunk_size: 64
cases:
  forward:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial:
      x: {linspace: [-12.0, 12.0, 13]}
      y: {linspace: [-12.0, 12.0, 13]}
      theta: {degrees: {linspace: [-135.0, 180.0, 8]}}
      v: 0.0
  reverse:
    gains: {k1: 1.2, k2: 1.5, k3: 0.4, k4: 0.8}
    initial:
      x: {linspace: [-12.0, 12.0, 13]}
      y: {linspace: [-12.0, 12.0, 13]}
      theta: {degrees: {linspace: [-135.0, 180.0, 8]}}
      v: -1.6
