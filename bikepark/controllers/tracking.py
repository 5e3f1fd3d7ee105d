"""Rear-wheel feedback tracking of a time-parameterized plan (``docs/controllers.md``,
"tracking"): the controller functions of every planning controller.

A planning controller (``reeds_shepp``; any planner returning a
:class:`bikepark.planning.Plan`) plans in Python before the simulation, in its
``case_parameters`` hook, and hands the plan to these functions as per-case data in
``p`` (:func:`tracker_array`, layout below). They are scalar, allocation-free code
that numba compiles like any controller.

The law (De Luca, Oriolo and Samson, "Feedback control of a nonholonomic car-like
robot", in *Robot Motion Planning and Control*, Springer 1998, sec. 4; the "rear-wheel
feedback" of path tracking), in the frame of the plan's point nearest to the car's
rear axle (searched among the samples of the current gear run within
:data:`WINDOW` seconds of the time-indexed reference, then refined on the polyline):

- eq. track_errors: lateral error ``e = -sin(theta_p)(x - x_p) + cos(theta_p)(y - y_p)``
  (left positive) and heading error ``e_theta = wrap(theta - theta_p)``;
- eq. track_curvature: ``kappa_c = kappa_p cos(e_theta) / (1 - kappa_p e)
  - k_theta s e_theta - k_e sinc(e_theta) e``, with ``s`` the plan's gear (+1/-1).
  This is the turn rate ``omega = v kappa_c`` of the rear-wheel law divided by ``v``:
  with ``V = k_e e^2 / 2 + e_theta^2 / 2``, ``dV/dt = -k_theta |v| e_theta^2`` in
  either gear, and the curvature command stays bounded as ``v -> 0`` (at cusps), which
  is why this law and not pure pursuit (lookahead cuts corners and is undefined at a
  cusp) or Stanley (a front-axle law whose reverse form is another law);
- eq. track_steering: ``phi = arctan(L kappa_c)``;
- eq. track_speed: ``a = a_ref + k_v (v_ref - v) + k_s (sigma_ref - sigma_p)``: the
  plan's acceleration, speed and signed arc length at time ``t`` (feed-forward and
  feedback along the path), ``sigma_p`` the arc length of the nearest point;
- eq. track_gear: where the car is stopped or moving against the plan's gear
  (``s v <= 0``), ``s a >= -k_v s v``: the speed loop brakes a backward creep to rest
  but never drives through zero speed against the gear, so the car stops at a cusp or
  at the goal instead of reversing by the millimetres it arrived early;
- eq. track_stop: the braking feed-forward is at most what stops the car within one
  plan step ``dt``: ``s a_ref >= -max(s v, 0) / dt``. It binds only in the last
  centimetres per second before a stop, where it keeps a braking command held for a
  control sample (``Ts <= dt``) from carrying the car through zero speed;
- eq. track_dwell: where the plan waits at rest (``|v_ref| <`` :data:`AT_REST` at both time samples
  around ``t``: a dwell for the steering), ``kappa_p`` is the time-indexed sample's,
  so the car steers to the curvature of the stretch ahead before it moves.

After the plan's last sample the reference stays at the goal, at rest.

Layout of ``p``: :data:`TRACKER_PARAMETERS` (``k_e, k_theta, k_v, k_s, wheelbase``),
then the number of samples ``n``, the sample step ``dt`` [s] and ``n`` rows of
:data:`COLUMNS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..plant.bicycle import wrap_angle
from .base import WHEELBASE, ControllerParams, Parameter, indices

#: The tracker's parameters, first in every planning controller's parameter list.
TRACKER_PARAMETERS = (
    Parameter("k_e", "1/m^2", "gain of the lateral error (eq. track_curvature)",
              default=0.5, greater_than=0.0),
    Parameter("k_theta", "1/m", "gain of the heading error (eq. track_curvature)",
              default=1.5, greater_than=0.0),
    Parameter("k_v", "1/s", "gain of the speed error (eq. track_speed)", default=2.0,
              greater_than=0.0),
    Parameter("k_s", "1/s^2", "gain of the arc-length error (eq. track_speed)", default=1.0,
              at_least=0.0),
)
N_TRACKER = len(TRACKER_PARAMETERS) + 1  # and the wheelbase
#: Positions of the tracker's gains and the wheelbase in ``p`` (compiled in as integers).
I_K_E, I_K_THETA, I_K_V, I_K_S, I_WHEELBASE = indices(
    (*TRACKER_PARAMETERS, WHEELBASE), "k_e", "k_theta", "k_v", "k_s", "wheelbase")

#: The planning envelope every planning controller shares (after the tracker's
#: parameters and the wheelbase), so that two planners compare under one car; each
#: controller cites its own equation in the ``doc`` (``dataclasses.replace``).
V_MAX = Parameter("v_max", "m/s", "speed limit of the plan", default=1.5, greater_than=0.0)
ACCEL = Parameter("accel", "m/s^2", "acceleration limit of the plan, at most the plant's "
                  "accel_limit", default=1.0, greater_than=0.0)
DEFAULT_STEER = Parameter("default_steer", "rad", "steering limit the planner assumes where "
                          "the plant has none", default=math.radians(35.0), greater_than=0.0,
                          less_than=math.pi / 2, angle=True)
PLAN_DT = Parameter("plan_dt", "s", "sample step of the plan handed to the tracker",
                    default=0.02, greater_than=0.0)


@dataclass(frozen=True)
class PlannerParams(ControllerParams):
    """The fields every planning controller's parameters start with: the tracker's
    gains, the wheelbase and the planning envelope (a subclass states all its records in
    ``PARAMETERS``, these first; its own fields are written from the others)."""

    PARAMETERS = (*TRACKER_PARAMETERS, WHEELBASE, V_MAX, ACCEL, DEFAULT_STEER)


def plan_samples(duration: float, plan_dt: float) -> float:
    """Most samples of a plan at most ``duration`` [s] long handed to the tracker every
    ``plan_dt`` [s] (:func:`tracker_array`: ``ceil(duration / plan_dt) + 1``, at most
    ``duration / plan_dt + 2``); a float, so an absurd bound stays a number."""
    return duration / plan_dt + 2.0


def plan_parameters(params: PlannerParams, plan) -> tuple[np.ndarray, float]:
    """``(p, planning time [s])`` of a planning controller's case (its
    ``case_parameters``): the tracker's gains and ``plan`` sampled every ``plan_dt``."""
    gains = (params.k_e, params.k_theta, params.k_v, params.k_s, params.wheelbase)
    return tracker_array(gains, plan, params.plan_dt), plan.solve_time
#: Columns of a plan sample in ``p``.
COLUMNS = ("x", "y", "theta", "sigma", "v", "accel", "kappa", "run", "gear")
N_COLUMNS = len(COLUMNS)
C_X, C_Y, C_THETA, C_SIGMA, C_V, C_ACCEL, C_KAPPA, C_RUN, C_GEAR = range(N_COLUMNS)
I_N, I_DT, I_DATA = N_TRACKER, N_TRACKER + 1, N_TRACKER + 2
#: Half-width of the nearest-point search around the time-indexed reference [s].
WINDOW = 1.0
#: Floor of ``1 - kappa_p e`` in eq. track_curvature (the car beyond the centre of
#: curvature) [-].
MIN_CONTRACTION = 0.1

#: A plan sample slower than this is at rest (eq. track_dwell) [m/s]: rounding of a
#: profile's stop.
AT_REST = 1e-9

N_STATES = 0
STATE_NAMES = ()


def tracker_array(gains, plan, dt: float) -> np.ndarray:
    """``p`` of the tracker: ``gains`` (``k_e, k_theta, k_v, k_s, L``), then ``plan``
    resampled on the uniform step ``dt`` (the last step ends at the plan's end).

    Parameters
    ----------
    gains : sequence of float
        The tracker's parameters, in :data:`TRACKER_PARAMETERS` order, and L [m].
    plan : bikepark.planning.Plan
    dt : float
        Sample step [s] > 0.

    Returns
    -------
    ndarray, shape (N_TRACKER + 2 + n * N_COLUMNS,)
    """
    from ..planning.base import gear_runs, gears

    n = max(2, int(math.ceil(plan.duration / dt)) + 1)
    step = plan.duration / (n - 1)
    t = np.arange(n) * step
    t[-1] = plan.duration
    sigma = plan.sigma()
    cols = np.empty((n, N_COLUMNS))
    for c, arr in ((C_X, plan.x), (C_Y, plan.y), (C_THETA, plan.theta), (C_SIGMA, sigma),
                   (C_V, plan.v), (C_ACCEL, plan.accel), (C_KAPPA, plan.kappa)):
        cols[:, c] = np.interp(t, plan.t, arr)
    starts = np.asarray(gear_runs(cols[:, C_V]))
    cols[:, C_RUN] = np.searchsorted(starts, np.arange(n), side="right") - 1
    cols[:, C_GEAR] = gears(cols[:, C_V])
    head = np.array([*gains, n, step], dtype=float)
    return np.concatenate([head, cols.reshape(-1)])


def _at(p, j, c):
    return p[I_DATA + N_COLUMNS * j + c]


def initial_state(meas, target, p):
    """No controller state: ``(0, 0, 0, 0)``."""
    return (0.0, 0.0, 0.0, 0.0)


def update(t, xc, meas, target, p):
    """No controller state: ``(0, 0, 0, 0)``."""
    return (0.0, 0.0, 0.0, 0.0)


def derivative(t, xc, meas, target, p):
    """No controller state: ``(0, 0, 0, 0)``."""
    return (0.0, 0.0, 0.0, 0.0)


def _project(x, y, p, j):
    """Parameter ``u`` in [0, 1] of the point of segment ``j -> j + 1`` nearest to
    ``(x, y)`` and its squared distance."""
    x0 = _at(p, j, C_X)
    y0 = _at(p, j, C_Y)
    dx = _at(p, j + 1, C_X) - x0
    dy = _at(p, j + 1, C_Y) - y0
    d2 = dx * dx + dy * dy
    u = 0.0
    if d2 > 0.0:
        u = min(1.0, max(0.0, ((x - x0) * dx + (y - y0) * dy) / d2))
    ex = x0 + u * dx - x
    ey = y0 + u * dy - y
    return u, ex * ex + ey * ey


def _lerp(p, j, u, c):
    return (1.0 - u) * _at(p, j, c) + u * _at(p, j + 1, c)


def output(t, xc, meas, target, p):
    """``(a, phi)``: eqs. track_errors to track_speed at time ``t`` [m/s^2, rad]."""
    n = int(p[I_N])
    dt = p[I_DT]
    x = meas[0]
    y = meas[1]
    # the time-indexed reference
    k = n - 1
    frac = 0.0
    if t < (n - 1) * dt:
        k = int(t / dt)
        frac = t / dt - k
    kn = min(k + 1, n - 1)
    sigma_ref = (1.0 - frac) * _at(p, k, C_SIGMA) + frac * _at(p, kn, C_SIGMA)
    v_ref = (1.0 - frac) * _at(p, k, C_V) + frac * _at(p, kn, C_V)
    a_ref = _at(p, k, C_ACCEL)
    if k == n - 1:
        v_ref = 0.0
        a_ref = 0.0
    run = _at(p, k, C_RUN)
    gear = _at(p, k, C_GEAR)
    # eq. track_stop: braking feed-forward at most what stops the car in one plan step
    brake_max = max(gear * meas[3], 0.0) / dt
    if gear * a_ref < -brake_max:
        a_ref = -gear * brake_max
    # the nearest point of the current gear run near the reference
    w = int(math.ceil(WINDOW / dt))
    lo = max(0, k - w)
    hi = min(n - 1, k + w)
    best_j = k
    best_u = 0.0
    best_d = math.inf
    for j in range(lo, hi):
        if _at(p, j, C_RUN) != run or _at(p, j + 1, C_RUN) != run:
            continue
        u, d2 = _project(x, y, p, j)
        if d2 < best_d:
            best_d = d2
            best_j = j
            best_u = u
    j = best_j
    u = best_u
    if j >= n - 1:
        j = n - 2
        u = 1.0
    xp = _lerp(p, j, u, C_X)
    yp = _lerp(p, j, u, C_Y)
    thp = _lerp(p, j, u, C_THETA)
    sigma_p = _lerp(p, j, u, C_SIGMA)
    kappa_p = _at(p, j, C_KAPPA) if u < 0.5 else _at(p, j + 1, C_KAPPA)
    if abs(_at(p, k, C_V)) < AT_REST and abs(_at(p, kn, C_V)) < AT_REST:
        # the plan waits at rest (a dwell): steer to its curvature (eq. track_dwell)
        kappa_p = _at(p, k, C_KAPPA)
    # eq. track_errors
    e = -math.sin(thp) * (x - xp) + math.cos(thp) * (y - yp)
    e_th = wrap_angle(meas[2] - thp)
    # eq. track_curvature
    sinc = 1.0 if e_th == 0.0 else math.sin(e_th) / e_th
    contraction = max(MIN_CONTRACTION, 1.0 - kappa_p * e)
    kappa_c = (kappa_p * math.cos(e_th) / contraction - p[I_K_THETA] * gear * e_th
               - p[I_K_E] * sinc * e)
    # eqs. track_steering, track_speed
    phi = math.atan(p[I_WHEELBASE] * kappa_c)
    a = a_ref + p[I_K_V] * (v_ref - meas[3]) + p[I_K_S] * (sigma_ref - sigma_p)
    # eq. track_gear: stopped or moving against the gear, never push further against it
    w = gear * meas[3]
    if w <= 0.0 and gear * a < -p[I_K_V] * w:
        a = -p[I_K_V] * meas[3]
    return a, phi


def lyapunov(rho, delta, gamma, v, p):
    """NaN: the tracker's V lives in the plan's frame, not in the polar state."""
    return math.nan
