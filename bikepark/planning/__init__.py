"""Open-loop planners for the baseline controllers: a plan is sampled states and inputs of
the kinematic bicycle (eq. bicycle_cartesian) from a start to a parked target, which a
tracker follows. ``optimal``: time-optimal plans with CasADi and IPOPT (``docs/optimal.md``).
"""
