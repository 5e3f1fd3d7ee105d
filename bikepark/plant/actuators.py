"""The actuator chain of one input (steering or acceleration), as pure functions.

Semantics (``docs/realism.md``), per input, with ``u_c`` the commanded value and
``u`` the applied one:

1. saturation first: ``u_s = clip(u_c, -limit, limit)`` (:func:`saturate`);
2. with a lag ``tau > 0``: ``u' = clip((u_s - u) / tau, -rate, rate)``;
3. with ``tau = 0`` and a rate limit: ``u`` moves toward ``u_s`` at exactly the rate
   limit, then stays there;
4. with neither: ``u = u_s``.

Under sampled control the target ``u_s`` is held constant between two command
arrivals, so the applied input has a closed form on each hold segment
(:func:`hold_response`); its one change of form, where a rate-limited ramp ends,
is :func:`hold_corner`, and the integrators stop there. Absent limits are ``inf``.

Every function is scalar, branchy, allocation-free Python that numba compiles
from the same bytecode (:mod:`bikepark.sim.engines.numba`).
"""

from __future__ import annotations

import math


def saturate(u, limit):
    """``clip(u, -limit, limit)`` [unit of u]; ``limit = inf`` for none; NaN stays NaN."""
    if u > limit:
        return limit
    if u < -limit:
        return -limit
    return u


def hold_corner(u0, target, lag, rate):
    """Time after a hold segment starts at which the applied input changes form [s].

    Parameters
    ----------
    u0 : float
        Applied input when the segment starts [unit].
    target : float
        Saturated command held over the segment, ``u_s`` [unit].
    lag : float
        Time constant tau [s], >= 0.
    rate : float
        Rate limit [unit/s], > 0; ``inf`` for none.

    Returns
    -------
    float
        ``|u_s - u0| / rate`` (pure rate limit: the ramp reaches ``u_s``),
        ``(|u_s - u0| - rate tau) / rate`` (lag and rate limit, while the ramp is
        steeper than the lag allows), else ``inf`` (no corner) [s].
    """
    d = abs(target - u0)
    if rate == math.inf:
        return math.inf
    if lag == 0.0:
        return d / rate
    if d > rate * lag:
        return (d - rate * lag) / rate
    return math.inf


def hold_response(u0, target, lag, rate, s):
    """Applied input and its rate ``s`` seconds into a hold segment.

    Parameters
    ----------
    u0, target, lag, rate : float
        As :func:`hold_corner`.
    s : float
        Time since the segment started [s], >= 0.

    Returns
    -------
    u : float
        Applied input [unit].
    du : float
        Its time derivative [unit/s] (0 where the input has reached ``u_s``; a
        jump of an instantaneous actuator is not a rate).
    """
    d = target - u0
    sign = 1.0 if d > 0.0 else -1.0
    if lag == 0.0:
        if rate == math.inf:
            return target, 0.0
        if s * rate >= abs(d):
            return target, 0.0
        return u0 + sign * rate * s, sign * rate
    if abs(d) > rate * lag:
        s_corner = (abs(d) - rate * lag) / rate
        if s <= s_corner:
            return u0 + sign * rate * s, sign * rate
        e = math.exp(-(s - s_corner) / lag)
        return target - sign * rate * lag * e, sign * rate * e
    e = math.exp(-s / lag)
    return target - d * e, d * e / lag


def lag_derivative(u, target, lag, rate):
    """``u' = clip((u_s - u) / tau, -rate, rate)`` of a lagging actuator under continuous
    control [unit/s] (``lag > 0``)."""
    return saturate((target - u) / lag, rate)
