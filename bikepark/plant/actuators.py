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
is :func:`hold_corner`, and the engines stop there. Between two such instants the input
is ``base + slope s + gap exp(-s / tau)`` (:func:`hold_piece`), whose first and second
integrals are closed forms too (:func:`hold_integrals`: the speed and the distance
driven). Absent limits are ``inf``.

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


def hold_piece(u0, target, lag, rate, s, h):
    """The applied input over ``[s, s + h]`` of a hold segment, a piece with no corner
    inside (:func:`hold_corner`), as ``u(s + sigma) = base + slope sigma + gap
    exp(-sigma / tau)``.

    Parameters
    ----------
    u0, target, lag, rate : float
        As :func:`hold_corner`.
    s : float
        Start of the piece, time since the segment started [s], >= 0.
    h : float
        Length of the piece [s], > 0: which side of the corner the piece lies on is
        decided at its middle, so a start a rounding error before the corner is safe.

    Returns
    -------
    base : float
        The input at the piece's start [unit] (the lag's target when ``gap`` is not 0).
    slope : float
        ``+-rate`` on a ramp at the rate limit, else 0 [unit/s].
    gap : float
        ``u(s) - target`` where the lag's exponential holds, else 0 [unit].
    """
    d = target - u0
    sign = 1.0 if d > 0.0 else -1.0
    mid = s + 0.5 * h
    if lag == 0.0:
        if rate == math.inf or mid * rate >= abs(d):
            return target, 0.0, 0.0
        return u0 + sign * rate * s, sign * rate, 0.0
    if abs(d) > rate * lag:
        s_corner = (abs(d) - rate * lag) / rate
        if mid <= s_corner:
            return u0 + sign * rate * s, sign * rate, 0.0
        return target, 0.0, -sign * rate * lag * math.exp(-(s - s_corner) / lag)
    return target, 0.0, -d * math.exp(-s / lag)


#: Below this ``x`` [-], :func:`exp_remainder` sums its Taylor series (terms up to
#: ``x^18 / 18!``: 1e-22 relative at 0.5), where ``x + expm1(-x)`` would cancel.
EXP_SERIES_BELOW = 0.5


def exp_remainder(x):
    """``exp(-x) - 1 + x`` [-], without cancellation for small ``x >= 0``."""
    if x >= EXP_SERIES_BELOW:
        return x + math.expm1(-x)
    acc = 1.0
    for k in range(18, 2, -1):  # Horner on x^2/2 (1 - x/3 (1 - x/4 (1 - ...)))
        acc = 1.0 - x / k * acc
    return 0.5 * x * x * acc


def hold_value(base, slope, gap, lag, sigma):
    """The input of :func:`hold_piece` ``sigma`` [s] into the piece:
    ``base + slope sigma + gap e^(-sigma/tau)`` [unit] (``lag`` = tau [s] is used only
    where ``gap`` is not 0)."""
    u = base + slope * sigma
    if gap != 0.0:
        u += gap * math.exp(-sigma / lag)
    return u


def hold_integral(base, slope, gap, lag, sigma):
    """``int_0^sigma`` of the input of :func:`hold_piece` [unit s] (an acceleration's: the
    change of speed): ``base sigma + slope sigma^2 / 2 + gap tau (1 - e^(-sigma/tau))``."""
    first = sigma * (base + 0.5 * slope * sigma)
    if gap != 0.0:
        first -= gap * lag * math.expm1(-sigma / lag)
    return first


def hold_integrals(base, slope, gap, lag, sigma):
    """The input of :func:`hold_piece` ``sigma`` into the piece, and its first and second
    integrals from the piece's start (with an acceleration: the change of speed and the
    distance driven beyond ``v0 sigma``).

    Parameters
    ----------
    base, slope, gap : float
        From :func:`hold_piece` [unit], [unit/s], [unit].
    lag : float
        Time constant tau [s] (used only where ``gap`` is not 0).
    sigma : float
        Time since the piece's start [s], >= 0.

    Returns
    -------
    u : float
        :func:`hold_value` [unit].
    first : float
        :func:`hold_integral` [unit s].
    second : float
        ``int_0^sigma int_0^r u = base sigma^2 / 2 + slope sigma^3 / 6
        + gap tau^2 (sigma/tau - 1 + e^(-sigma/tau))`` [unit s^2] (:func:`exp_remainder`).
    """
    second = sigma * sigma * (0.5 * base + slope * sigma / 6.0)
    if gap != 0.0:
        second += gap * lag * lag * exp_remainder(sigma / lag)
    return (hold_value(base, slope, gap, lag, sigma), hold_integral(base, slope, gap, lag, sigma),
            second)
