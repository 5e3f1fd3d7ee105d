# The paper's parallel-parking benchmark (Sec. V): forward and reverse gain sets,
# each from y0 = +1 m and -1 m, theta0 = 0, wheelbase 4.5 m, 20 s at 10 ms output step.
name: paper
description: "Parallel-parking benchmark of Sec. V (four cases)"
wheelbase: 4.5                      # L [m]
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 20.0                       # T [s]
dt: 0.01                            # output step [s]
cases:
  forward:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  reverse:
    gains: {k1: 1.2, k2: 1.5, k3: 0.4, k4: 0.8}
    initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: -1.6}
