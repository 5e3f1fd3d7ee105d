"""The shortest Reeds-Shepp path, time-parameterized (``docs/controllers.md``,
"reeds_shepp").

The path comes from the ``rsplan`` package (Reeds and Shepp, "Optimal paths for a car
that goes both forwards and backwards", Pacific J. Math. 145(2), 1990), always with
``length_tolerance = 0`` (its default returns a path with fewer segments that may be
up to 2 m longer than the shortest). Its segments (left, right or straight, forward
or reverse, length) are turned into poses here in closed form, so the samples lie on
the path exactly (eq. rs_geometry). Consecutive segments with one direction form a
gear run; each run gets a trapezoidal speed profile (eq. rs_profile): accelerate at
``accel`` to at most ``v_max``, cruise, brake at ``accel`` to a stop at the run's end,
so the car stops at every cusp and at the goal. Where the steering is rate-limited
(eq. rs_stops) a path's curvature step cannot be followed while moving (it would
need an infinite steering rate), so the profile also brings the car to rest at every
junction of segments with different curvatures, and the car waits there, at rest,
for ``|arctan(L kappa_next) - arctan(L kappa_prev)| / steer_rate`` (the dwell) before
it drives on; within a segment the curvature is constant, so the steering rate the
path needs is 0. Without a rate limit the car stops only at cusps, with no dwell.

``rsplan`` is imported when a plan is made, so the numerical core stays light.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import BikeparkError
from .base import Plan, check_positive

#: Segments shorter than this are rsplan's zero-length padding [m].
MIN_SEGMENT = 1e-9
#: Most segments of a Reeds-Shepp path (every word of the 48 has at most five), so a
#: plan has at most this many stretches driven without a stop (eq. rs_bound).
MAX_SEGMENTS = 5
INSTALL_HINT = "the reeds_shepp controller needs rsplan: pip install 'rsplan==1.0.10'"


class PlanningError(BikeparkError):
    """A planner could not plan (the case fails with this message, the batch goes on)."""


def shortest_path(start, goal, turning_radius: float):
    """rsplan's shortest Reeds-Shepp path and its segments without the padding.

    Parameters
    ----------
    start, goal : tuple of float
        ``(x, y, theta)`` [m, m, rad].
    turning_radius : float
        Minimum turning radius R [m] > 0.

    Returns
    -------
    length : float
        rsplan's ``total_length`` [m].
    segments : list of (kappa, direction, length)
        Curvature ``+1/R`` (left), ``-1/R`` (right) or 0 [1/m], direction ``+1/-1``,
        length > 0 [m].
    """
    try:
        import rsplan
    except ImportError:
        raise PlanningError(INSTALL_HINT) from None
    R = check_positive("turning_radius", turning_radius)
    path = rsplan.path(tuple(map(float, start)), tuple(map(float, goal)), R, 0.0, 0.05,
                       length_tolerance=0.0)
    segments = []
    for s in path.segments:
        length = abs(float(s.length))
        if length <= MIN_SEGMENT:
            continue
        kappa = {"left": 1.0 / R, "right": -1.0 / R, "straight": 0.0}[s.type]
        segments.append((kappa, int(s.direction), length))
    return float(path.total_length), segments


def _runs(segments, stop_at_junctions: bool = False):
    """Segments grouped into stretches driven without a stop:
    ``[(direction, [(kappa, length), ...]), ...]``: the gear runs, or with
    ``stop_at_junctions`` every stretch of one direction and one curvature (eq. rs_stops).
    """
    runs = []
    for kappa, direction, length in segments:
        if runs and runs[-1][0] == direction and (not stop_at_junctions
                                                  or runs[-1][1][-1][0] == kappa):
            runs[-1][1].append((kappa, length))
        else:
            runs.append((direction, [(kappa, length)]))
    return runs


def profile(s_total: float, v_max: float, accel: float):
    """Trapezoidal speed profile of a run of length ``s_total`` (eq. rs_profile).

    Returns
    -------
    duration : float
        Time of the run [s].
    position : callable
        ``tau -> (s, ds/dt, d2s/dt2)`` for ``tau`` in ``[0, duration]`` (arrays) [m,
        m/s, m/s^2].
    """
    t_acc = v_max / accel
    if accel * t_acc * t_acc >= s_total:  # triangle: never reaches v_max
        t_acc = math.sqrt(s_total / accel)
        t_flat = 0.0
    else:
        t_flat = (s_total - accel * t_acc * t_acc) / v_max
    v_top = accel * t_acc
    duration = 2.0 * t_acc + t_flat

    def position(tau):
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, duration)
        t2 = tau - t_acc
        t3 = tau - t_acc - t_flat
        s = np.where(tau < t_acc, 0.5 * accel * tau ** 2,
                     np.where(t2 < t_flat, 0.5 * accel * t_acc ** 2 + v_top * t2,
                              s_total - 0.5 * accel * (duration - tau) ** 2))
        ds = np.where(tau < t_acc, accel * tau,
                      np.where(t2 < t_flat, v_top, accel * (duration - tau)))
        dds = np.where(tau < t_acc, accel, np.where(t2 < t_flat, 0.0, -accel))
        del t3
        return np.minimum(s, s_total), ds, dds

    return duration, position


def length_bound(distance: float, turning_radius: float) -> float:
    """An upper bound of the shortest Reeds-Shepp path's length between two poses whose
    positions are ``distance`` apart, whatever their headings (eq. rs_bound) [m].

    The forward path left arc, tangent, left arc (the circles of radius ``R`` left of
    each pose, centres at most ``distance + 2 R`` apart; each arc less than a full turn)
    always exists, and the shortest path is no longer: ``distance + (2 + 4 pi) R``.
    """
    return distance + (2.0 + 4.0 * math.pi) * turning_radius


def duration_bound(length: float, v_max: float, accel: float, dwell: float = 0.0) -> float:
    """An upper bound of the duration of a plan of a path at most ``length`` [m] long
    (eq. rs_bound) [s]: :data:`MAX_SEGMENTS` stretches, each with its profile
    (eq. rs_profile) and a dwell of at most ``dwell`` [s] (eq. rs_stops).

    A profile's duration is concave in the stretch's length and 0 at 0, so stretches of
    equal length ``length / MAX_SEGMENTS`` take the longest; it does not grow with
    ``v_max`` or ``accel``, so the smallest of each bounds a sweep's plans.
    """
    n = MAX_SEGMENTS
    return n * (profile(length / n, v_max, accel)[0] + dwell)


def _pose_along(x0, y0, th0, kappa, sigma):
    """Pose after the signed arc ``sigma`` on a circle of curvature ``kappa`` (or a line)
    from ``(x0, y0, th0)`` (eq. rs_geometry)."""
    th = th0 + kappa * sigma
    if kappa == 0.0:
        return x0 + np.cos(th0) * sigma, y0 + np.sin(th0) * sigma, th
    return (x0 + (np.sin(th) - math.sin(th0)) / kappa,
            y0 - (np.cos(th) - math.cos(th0)) / kappa, th)


def pose_after(pose, kappa: float, sigma: float) -> tuple[float, float, float]:
    """The pose ``(x [m], y [m], theta [rad])`` after the signed arc length ``sigma`` [m]
    (negative: reversing) on curvature ``kappa`` [1/m] from ``pose`` (eq. rs_geometry)."""
    x, y, th = _pose_along(*pose, kappa, sigma)
    return float(x), float(y), float(th)


def plan(start, goal, turning_radius: float, v_max: float, accel: float, dt: float,
         wheelbase: float, steer_rate: float | None = None) -> Plan:
    """The shortest Reeds-Shepp path from ``start`` to ``goal`` under the speed profile.

    Parameters
    ----------
    start, goal, turning_radius
        The poses ``(x, y, theta)`` [m, m, rad] and R [m] > 0, as :func:`shortest_path`.
    v_max : float
        Cruise speed [m/s] > 0.
    accel : float
        Acceleration and braking of the profile [m/s^2] > 0.
    dt : float
        Sample step of the plan [s] > 0 (the last step is shortened to end at the goal).
    wheelbase : float
        The planner's wheelbase L [m]: the dwell steering ``arctan(L kappa)``.
    steer_rate : float or None
        The plant's steering rate limit [rad/s]. With a limit the car stops at every
        curvature discontinuity (segment junctions as well as cusps) and waits there
        for the steering change over the rate (eq. rs_stops); None: it stops only at
        cusps, with no wait.

    Returns
    -------
    Plan
        ``solve_time`` is the wall time of the whole call [s].
    """
    t0 = time.perf_counter()
    v_max = check_positive("v_max", v_max)
    accel = check_positive("accel", accel)
    dt = check_positive("dt", dt)
    length, segments = shortest_path(start, goal, turning_radius)
    x, y, th = (float(c) for c in start)
    phi_prev = 0.0
    T = [np.zeros(1)]
    cols = {k: [np.array([v])] for k, v in (("x", x), ("y", y), ("theta", th), ("v", 0.0),
                                             ("accel", 0.0),
                                             ("kappa", segments[0][0] if segments else 0.0))}
    t_now = 0.0
    for direction, parts in _runs(segments, stop_at_junctions=steer_rate is not None):
        phi_next = math.atan(wheelbase * parts[0][0])
        dwell = 0.0 if steer_rate is None else abs(phi_next - phi_prev) / steer_rate
        phi_prev = math.atan(wheelbase * parts[-1][0])
        s_run = sum(length for _, length in parts)
        duration, position = profile(s_run, v_max, accel)
        n = max(2, int(math.ceil((dwell + duration) / dt)) + 1)
        tau = np.linspace(0.0, dwell + duration, n)[1:]
        s, ds, dds = position(tau - dwell)
        dds = np.where(tau < dwell, 0.0, dds)  # at rest while waiting: a = 0
        xs = np.empty_like(s)
        ys = np.empty_like(s)
        ths = np.empty_like(s)
        ks = np.empty_like(s)
        s_lo = 0.0
        x0, y0, th0 = x, y, th
        for k, (kappa, seg) in enumerate(parts):
            last = k == len(parts) - 1
            mask = (s >= s_lo) & ((s <= s_lo + seg) if last else (s < s_lo + seg))
            px, py, pth = _pose_along(x0, y0, th0, kappa, direction * (s[mask] - s_lo))
            xs[mask], ys[mask], ths[mask], ks[mask] = px, py, pth, kappa
            x0, y0, th0 = _pose_along(x0, y0, th0, kappa, direction * seg)
            x0, y0, th0 = float(x0), float(y0), float(th0)
            s_lo += seg
        ks[s <= 0.0] = parts[0][0]  # waiting: the run's first curvature
        x, y, th = x0, y0, th0
        T.append(t_now + tau)
        for name, arr in (("x", xs), ("y", ys), ("theta", ths), ("v", direction * ds),
                          ("accel", direction * dds), ("kappa", ks)):
            cols[name].append(arr)
        t_now += dwell + duration
    if len(T) == 1:  # start == goal: a plan that stays put
        T.append(np.array([dt]))
        for name in cols:
            cols[name].append(cols[name][0])
    arrays = {name: np.concatenate(parts) for name, parts in cols.items()}
    return Plan(np.concatenate(T), length=length, solve_time=time.perf_counter() - t0,
                **arrays)
