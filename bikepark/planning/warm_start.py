"""Warm starts of the time-optimal planner (:mod:`.optimal`), in the target frame: a
straight line (eq. ocp_guess_line) and the shortest Reeds-Shepp path driven at rest at
every cusp (eq. ocp_guess_rs), as ``(T, X, U)`` on a uniform grid of ``n`` intervals
(``docs/optimal.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import Limits

#: States ``(x, y, theta, v, phi)`` and inputs ``(a, omega)`` of the planner's model
#: (eq. ocp_dynamics).
N_STATES, N_INPUTS = 5, 2
#: Peak speed of the Reeds-Shepp warm start on each gear run [m/s] (eq. ocp_guess_rs).
GUESS_SPEED = 1.5
#: Chord speed of the straight-line warm start [m/s], and its shortest duration [s].
GUESS_CHORD_SPEED = 1.0
GUESS_MIN_DURATION = 2.0


def straight_guess(z0, n):
    """Straight-line warm start (eq. ocp_guess_line), in the target frame."""
    d = math.hypot(z0[0], z0[1])
    T = max(d / GUESS_CHORD_SPEED, GUESS_MIN_DURATION)
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    goal = np.zeros(N_STATES)
    X = (1 - s) * np.asarray(z0, float) + s * goal
    ahead = -z0[0] * math.cos(z0[2]) - z0[1] * math.sin(z0[2])  # goal ahead of the heading?
    X[:, 3] = math.copysign(d / T, ahead if ahead != 0 else 1.0)
    X[0, 3] = z0[3]
    X[-1, 3] = 0.0
    X[:, 4] = 0.0
    X[0, 4] = z0[4]
    return T, X, np.zeros((n, N_INPUTS))


def _arc(pose, signed_length, kappa):
    """Pose after ``signed_length`` [m] (negative: reversing) at curvature ``kappa`` [1/m]
    (eq. rs_geometry of :mod:`.reeds_shepp`, its one owner)."""
    from .reeds_shepp import pose_after

    return pose_after(pose, kappa, signed_length)


@dataclass(frozen=True)
class Segment:
    """One segment of a warm start's path (Reeds-Shepp, or the multi-move path into a
    slot): curvature ``kappa`` (``+-1/R`` or 0) [1/m], ``direction`` (+1 forward, -1
    reverse) and ``length`` > 0 [m]."""

    kappa: float
    direction: int
    length: float


def reeds_shepp_segments(start, limits: Limits):
    """The shortest Reeds-Shepp path from ``start`` to the origin (target frame), from
    :func:`bikepark.planning.reeds_shepp.shortest_path` (the one owner of the ``rsplan``
    call, with ``length_tolerance=0.0``: rsplan's default returns a path up to 2 m longer
    than the shortest, ``docs/optimal.md``).

    Parameters
    ----------
    start : tuple of float
        ``(x [m], y [m], theta [rad])`` in the target frame.
    limits : Limits
        Sets the turning radius ``L / tan(steer_limit)`` [m].

    Returns
    -------
    list of Segment
        Empty when the start is the target.
    """
    from .reeds_shepp import shortest_path

    _, segments = shortest_path(tuple(float(c) for c in start), (0.0, 0.0, 0.0),
                                limits.turning_radius)
    return [Segment(kappa, direction, length) for kappa, direction, length in segments]


def reeds_shepp_guess(z0, n, limits: Limits):
    """Reeds-Shepp warm start (eq. ocp_guess_rs), in the target frame; None at the target
    (:func:`path_guess` along :func:`reeds_shepp_segments`)."""
    return path_guess(z0, n, limits, lambda stop: reeds_shepp_segments(stop, limits))


def path_guess(z0, n, limits: Limits, path):
    """A warm start along a path of arcs and lines (eq. ocp_guess_rs), in the target
    frame; None at the target, or where ``path`` finds none.

    A moving start first brakes at ``accel_limit`` with its steering held (for
    ``|v0| / accel_limit`` [s]); ``path(stop)`` gives the segments (:class:`Segment`) from
    where it stops to the target. Each gear run of length ``l`` [m] is driven with
    ``s(tau) = l (tau - sin(2 pi tau) / (2 pi))``, so the guess is at rest at every cusp
    and at the target; its duration is
    ``max(2 l / v_g, sqrt(2 pi l / a_max), 1 s)`` with ``v_g`` = :data:`GUESS_SPEED`
    (capped by ``speed_limit``), which keeps its speed and acceleration within the limits.
    The controls are finite differences, clipped.
    """
    accel = limits.accel_limit
    v0, phi0 = float(z0[3]), float(z0[4])
    brake_T = abs(v0) / accel
    kappa0 = math.tan(phi0) / limits.wheelbase
    start = tuple(float(c) for c in z0[:3])
    stop = _arc(start, v0 * abs(v0) / (2 * accel), kappa0)
    segments = path(stop)
    if segments is None or (not segments and brake_T == 0.0):
        return None
    runs = []
    for seg in segments:
        if runs and seg.direction == runs[-1][-1].direction:
            runs[-1].append(seg)
        else:
            runs.append([seg])
    v_guess = min(GUESS_SPEED, math.inf if limits.speed_limit is None else limits.speed_limit)
    run_len = [sum(seg.length for seg in run) for run in runs]
    run_T = [max(2 * ln / v_guess, math.sqrt(2 * math.pi * ln / accel), 1.0)
             for ln in run_len]
    edges = brake_T + np.concatenate(([0.0], np.cumsum(run_T)))
    T = float(edges[-1])
    run_start = [stop]
    for run in runs:
        pose = run_start[-1]
        for seg in run:
            pose = _arc(pose, seg.direction * seg.length, seg.kappa)
        run_start.append(pose)

    X = np.zeros((n + 1, N_STATES))
    for k, tk in enumerate(np.linspace(0.0, T, n + 1)):
        if tk < brake_T or not runs:
            tb = min(tk, brake_T)
            sign = math.copysign(1.0, v0)
            X[k] = (*_arc(start, v0 * tb - sign * accel * tb * tb / 2, kappa0),
                    v0 - sign * accel * tb, phi0)
            continue
        i = min(int(np.searchsorted(edges, tk, side="right")) - 1, len(runs) - 1)
        tau = min(max((tk - edges[i]) / run_T[i], 0.0), 1.0)
        s = run_len[i] * (tau - math.sin(2 * math.pi * tau) / (2 * math.pi))
        speed = run_len[i] * (1 - math.cos(2 * math.pi * tau)) / run_T[i]
        pose, kappa = run_start[i], 0.0
        for j, seg in enumerate(runs[i]):
            length = seg.length
            kappa = seg.kappa
            if s <= length or j == len(runs[i]) - 1:
                pose = _arc(pose, seg.direction * min(s, length), kappa)
                break
            pose = _arc(pose, seg.direction * length, kappa)
            s -= length
        X[k] = (*pose, runs[i][0].direction * speed, math.atan(limits.wheelbase * kappa))
    X[0, 3:] = z0[3:]
    dt = T / n
    U = np.zeros((n, N_INPUTS))
    U[:, 0] = np.clip(np.diff(X[:, 3]) / dt, -accel, accel)
    rate = math.inf if limits.steer_rate_limit is None else limits.steer_rate_limit
    U[:, 1] = np.clip(np.diff(X[:, 4]) / dt, -rate, rate)
    return T, X, U


def resample_solution(solution, n):
    """Interpolate ``(T, X, U)`` onto ``n`` intervals in normalized time ``t / T``."""
    T, X, U = solution
    tc, tf = np.linspace(0.0, 1.0, len(X)), np.linspace(0.0, 1.0, n + 1)
    Xf = np.stack([np.interp(tf, tc, X[:, i]) for i in range(N_STATES)], axis=1)
    Uf = np.stack([np.interp(tf[:-1], tc[:-1], U[:, i]) for i in range(N_INPUTS)], axis=1)
    return T, Xf, Uf


__all__ = ["GUESS_CHORD_SPEED", "GUESS_MIN_DURATION", "GUESS_SPEED", "N_INPUTS", "N_STATES",
           "Segment", "reeds_shepp_guess", "reeds_shepp_segments", "resample_solution",
           "straight_guess"]
