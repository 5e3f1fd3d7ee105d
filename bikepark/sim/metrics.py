"""Per-case summary metrics: each defined once, here, with its unit and its meaning.

:data:`METRICS` is the one list of the summary columns of ``cases.parquet``: name,
unit, the line ``docs/data.md`` shows (``make docs`` writes that table from here) and
the column type. :func:`summarize_case` computes all of them for one trajectory, in
scalar loops that numba compiles from the same bytecode
(:mod:`bikepark.sim.engines.numba`); the scipy engine runs the same function in
Python. To add a metric: append it to :data:`METRICS`, compute it in
:func:`summarize_case`, run ``make docs``.

Conventions: a trajectory may stop early (a ``diverged`` case); every metric is taken
over its ``n`` valid samples. Rates are finite differences of the stored columns on the
output grid: where an input jumps (a held command without rate limit or lag) they
measure ``jump / dt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..planning.base import GEAR_HYSTERESIS
from ..plant.bicycle import wrap_angle


@dataclass(frozen=True)
class Metric:
    """One summary column: ``kind`` is ``"float"``, ``"int"`` or ``"outcome"``;
    ``theorem1`` marks columns that exist only where Theorem 1 applies (null elsewhere);
    ``measured`` marks wall-clock columns, which the engine measures rather than
    :func:`summarize_case` computes: they depend on the machine and its load, and are
    the only columns that differ between two runs of one spec."""

    name: str
    unit: str
    doc: str
    kind: str = "float"
    theorem1: bool = False
    measured: bool = False


def _peaks(u, unit, meaning, rate, rate_unit):
    """The peak metrics of the input ``u`` [unit], applied and commanded (``u_cmd``): of
    its value (``peak_abs_u``, ``peak_abs_u_cmd``) and of its rate of change
    (``peak_abs_<rate>``, ``peak_abs_<rate>_cmd`` [rate_unit])."""
    grid = "finite differences on the output grid"
    return (Metric(f"peak_abs_{u}", unit, f"max `abs({u})` (applied {meaning})"),
            Metric(f"peak_abs_{u}_cmd", unit, f"max `abs({u}_cmd)` (commanded {meaning})"),
            Metric(f"peak_abs_{rate}", rate_unit, f"max `abs(d {u} / dt)`, {grid}"),
            Metric(f"peak_abs_{rate}_cmd", rate_unit, f"max `abs(d {u}_cmd / dt)`, {grid}"))


#: Outcome codes of :func:`summarize_case` and their names in ``cases.parquet``
#: (``collided``: set from the engines' contact checks, :func:`apply_contact`).
OUTCOME_PARKED, OUTCOME_NOT_PARKED, OUTCOME_DIVERGED, OUTCOME_COLLIDED = 0, 1, 2, 3
OUTCOMES = ("parked", "not_parked", "diverged", "collided")

METRICS = (
    Metric("outcome", "-", "`parked` (within `park_tolerance` at the end and from `t_park` "
           "on), `not_parked`, `diverged` (stopped past a divergence bound, "
           "docs/realism.md) or `collided` (the body touched the scene: `min_clearance < 0`; "
           "stopped at the first sample from the contact on)", kind="outcome"),
    Metric("t_end", "s", "time the case stopped: the horizon, the first sample past a "
           "divergence bound, or the first sample at or after `t_contact`"),
    Metric("x_final", "m", "x at `t_end`"),
    Metric("y_final", "m", "y at `t_end`"),
    Metric("theta_final", "rad", "theta at `t_end` (continuous, not wrapped)"),
    Metric("v_final", "m/s", "v at `t_end`"),
    Metric("rho_final", "m", "distance to the target at `t_end` (final position error)"),
    Metric("heading_error_final", "rad", "`abs(wrap(theta - theta*))` at `t_end` (final "
           "heading error)"),
    Metric("t_park", "s", "first sample time after which `rho`, the heading error and "
           "`abs(v)` stay within `park_tolerance` to the end; null if not parked"),
    Metric("t_rho", "s", "first sample time after which `rho < park_tolerance.rho` holds to "
           "the end; null if never"),
    *_peaks("steer", "rad", "steering angle", "steer_rate", "rad/s"),
    *_peaks("accel", "m/s^2", "acceleration", "jerk", "m/s^3"),
    *(Metric(f"{u}_saturated", "-", f"fraction of samples with `abs({u}_cmd)` above "
             f"`{u}_limit` (0 without a limit)") for u in ("steer", "accel")),
    Metric("path_length", "m", "trapezoidal integral of `abs(v)` up to `t_end`"),
    Metric("cusps", "-", "direction reversals: sign changes of v with hysteresis "
           "`GEAR_HYSTERESIS` (from above +1 mm/s to below -1 mm/s or back)", kind="int"),
    Metric("min_clearance", "m", "least signed distance of the car's body to the scene's "
           "obstacles and curb up to `t_end` (the gap, or minus the overlap depth), over "
           "the engines' contact checks: every output sample and between them at most "
           "`CONTACT_TRAVEL` of travel of any body point apart (docs/controllers.md, \"the "
           "car's body and the scene\"); null without a scene"),
    Metric("t_contact", "s", "first time the clearance goes below 0 (interpolated between "
           "the two checks around it); null without contact"),
    Metric("plan_time", "s", "wall time the controller spent planning the case in Python "
           "before the simulation (0 for a controller that does not plan)", measured=True),
    Metric("compute_time", "s", "wall time of the case: its planning plus an equal share of "
           "the simulation of the cases it ran with (the engine's group of one controller "
           "and loop in its chunk, compile-cache loading included)", measured=True),
    Metric("V0", "-", "`V(0)` (eq. CLF_singular)", theorem1=True),
    Metric("bound_ratio", "-", "`max V(t) / (V(0) exp(-2 lam t))` over the samples `t <= "
           "certified_until`; Theorem 1 says at most 1; null for a parked start",
           theorem1=True),
    Metric("certified_until", "s", "end of the interval over which `bound_ratio` is "
           "evaluated: the first sample with `V <= CERTIFIED_V_RATIO V(0)` or `exp(-2 lam t) "
           "< CERTIFIED_V_RATIO` (only if V stays above the bound), else `t_end`; the engines "
           "resolve V relative to the bound down to that level (`docs/numerics.md`, "
           "\"Theorem 1's certificate\"); null for a parked start", theorem1=True),
)

#: Names of :data:`METRICS`, in order: the summary columns of ``cases.parquet``.
SUMMARY_COLUMNS = tuple(m.name for m in METRICS)
#: Row of each metric in the ``out`` array of :func:`summarize_case`.
INDEX = {m.name: k for k, m in enumerate(METRICS)}

# Row indices as module constants (numba compiles them in).
I_OUTCOME, I_T_END = INDEX["outcome"], INDEX["t_end"]
I_X, I_Y, I_THETA, I_V = INDEX["x_final"], INDEX["y_final"], INDEX["theta_final"], INDEX["v_final"]
I_RHO, I_HEADING = INDEX["rho_final"], INDEX["heading_error_final"]
I_T_PARK, I_T_RHO = INDEX["t_park"], INDEX["t_rho"]
I_STEER, I_STEER_CMD = INDEX["peak_abs_steer"], INDEX["peak_abs_steer_cmd"]
I_STEER_RATE, I_STEER_RATE_CMD = INDEX["peak_abs_steer_rate"], INDEX["peak_abs_steer_rate_cmd"]
I_ACCEL, I_ACCEL_CMD = INDEX["peak_abs_accel"], INDEX["peak_abs_accel_cmd"]
I_JERK, I_JERK_CMD = INDEX["peak_abs_jerk"], INDEX["peak_abs_jerk_cmd"]
I_STEER_SAT, I_ACCEL_SAT = INDEX["steer_saturated"], INDEX["accel_saturated"]
I_PATH, I_CUSPS = INDEX["path_length"], INDEX["cusps"]
I_CLEARANCE, I_T_CONTACT = INDEX["min_clearance"], INDEX["t_contact"]
I_V0, I_BOUND, I_CERTIFIED = INDEX["V0"], INDEX["bound_ratio"], INDEX["certified_until"]
N_METRICS = len(METRICS)

#: Tolerance above 1 before a case's ``bound_ratio`` counts as exceeding Theorem 1's bound.
BOUND_TOLERANCE = 1e-6
#: Theorem 1's certificate is evaluated down to ``V = CERTIFIED_V_RATIO V(0)`` [-]. Below it
#: V is at the level of the integration error, where a ratio says nothing; the engines
#: control the error of the normalized states relative to the bound down to
#: ``sqrt(CERTIFIED_V_RATIO)`` of it (:data:`CERTIFIED_STATE_RATIO`), so V is resolved on
#: the whole certified interval (``docs/numerics.md``, "Theorem 1's certificate").
CERTIFIED_V_RATIO = 1e-12
#: ``sqrt(CERTIFIED_V_RATIO)``: the floor of the engines' error control of the normalized
#: states relative to Theorem 1's bound ``exp(-lam t)`` [-].
CERTIFIED_STATE_RATIO = 1e-6


def _peak_abs(u, n):
    peak = 0.0
    for j in range(n):
        a = abs(u[j])
        if a > peak:
            peak = a
    return peak


def _peak_abs_rate(t, u, n):
    peak = 0.0
    for j in range(1, n):
        r = abs((u[j] - u[j - 1]) / (t[j] - t[j - 1]))
        if r > peak:
            peak = r
    return peak


def _fraction_above(u, limit, n):
    if not limit < math.inf:
        return 0.0
    count = 0
    for j in range(n):
        if abs(u[j]) > limit:
            count += 1
    return count / n


def summarize_case(t, n, x, y, theta, v, accel, steer, accel_cmd, steer_cmd, rho, delta,
                   gamma, V, growth, target_theta, tol_rho, tol_theta, tol_v, steer_limit,
                   accel_limit, diverged, out):
    """Every metric of :data:`METRICS` for one trajectory; False if a value is not finite.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Sample times [s].
    n : int
        Valid samples (``m``, or fewer for a case that stopped early).
    x, y, theta, v, accel, steer, accel_cmd, steer_cmd, rho, delta, gamma, V : ndarray
        The trajectory columns (``docs/data.md``), at least ``n`` samples each.
    growth : ndarray, shape (m,) or (0,)
        ``exp(2 lam t)`` where Theorem 1 applies, else empty (its columns are NaN).
    target_theta : float
        theta* [rad].
    tol_rho, tol_theta, tol_v : float
        The park tolerance [m, rad, m/s].
    steer_limit, accel_limit : float
        The plant's saturation limits (``inf`` for none) [rad, m/s^2].
    diverged : bool
        The case stopped past a divergence bound.
    out : ndarray, shape (N_METRICS,)
        Filled in :data:`METRICS` order (``outcome`` as its code, ``cusps`` as a float).

    Returns
    -------
    bool
        Every value of the ``n`` samples is finite (else ``out`` is left NaN).
    """
    for k in range(N_METRICS):
        out[k] = np.nan
    for j in range(n):
        if not (math.isfinite(x[j]) and math.isfinite(y[j]) and math.isfinite(theta[j])
                and math.isfinite(v[j]) and math.isfinite(accel[j])
                and math.isfinite(steer[j]) and math.isfinite(accel_cmd[j])
                and math.isfinite(steer_cmd[j]) and math.isfinite(rho[j])
                and math.isfinite(delta[j]) and math.isfinite(gamma[j])):
            return False
    last_bad_park = -1
    last_bad_rho = -1
    path = 0.0
    cusps = 0
    last_sign = 0
    for j in range(n):
        r = rho[j]
        vj = v[j]
        if not (r < tol_rho and abs(vj) < tol_v
                and abs(wrap_angle(theta[j] - target_theta)) < tol_theta):
            last_bad_park = j
        if not r < tol_rho:
            last_bad_rho = j
        if j > 0:
            path += 0.5 * (abs(vj) + abs(v[j - 1])) * (t[j] - t[j - 1])
        sign = 1 if vj > GEAR_HYSTERESIS else (-1 if vj < -GEAR_HYSTERESIS else 0)
        if sign != 0:
            if last_sign != 0 and sign != last_sign:
                cusps += 1
            last_sign = sign
    last = n - 1
    out[I_T_END] = t[last]
    out[I_X] = x[last]
    out[I_Y] = y[last]
    out[I_THETA] = theta[last]
    out[I_V] = v[last]
    out[I_RHO] = rho[last]
    out[I_HEADING] = abs(wrap_angle(theta[last] - target_theta))
    parked = last_bad_park + 1 < n and not diverged
    out[I_T_PARK] = t[last_bad_park + 1] if parked else np.nan
    out[I_T_RHO] = t[last_bad_rho + 1] if last_bad_rho + 1 < n else np.nan
    if diverged:
        out[I_OUTCOME] = OUTCOME_DIVERGED
    elif parked:
        out[I_OUTCOME] = OUTCOME_PARKED
    else:
        out[I_OUTCOME] = OUTCOME_NOT_PARKED
    out[I_STEER] = _peak_abs(steer, n)
    out[I_STEER_CMD] = _peak_abs(steer_cmd, n)
    out[I_STEER_RATE] = _peak_abs_rate(t, steer, n)
    out[I_STEER_RATE_CMD] = _peak_abs_rate(t, steer_cmd, n)
    out[I_ACCEL] = _peak_abs(accel, n)
    out[I_ACCEL_CMD] = _peak_abs(accel_cmd, n)
    out[I_JERK] = _peak_abs_rate(t, accel, n)
    out[I_JERK_CMD] = _peak_abs_rate(t, accel_cmd, n)
    out[I_STEER_SAT] = _fraction_above(steer_cmd, steer_limit, n)
    out[I_ACCEL_SAT] = _fraction_above(accel_cmd, accel_limit, n)
    out[I_PATH] = path
    out[I_CUSPS] = cusps
    if growth.shape[0] > 0:
        V0 = V[0]
        out[I_V0] = V0
        if V0 > 0:
            ratio_max = -np.inf
            until = t[n - 1]
            for j in range(n):
                ratio = V[j] * growth[j] / V0
                if math.isfinite(ratio) and ratio > ratio_max:
                    ratio_max = ratio
                if j > 0 and (V[j] <= CERTIFIED_V_RATIO * V0
                              or growth[j] > 1.0 / CERTIFIED_V_RATIO):
                    until = t[j]
                    break
            out[I_BOUND] = ratio_max
            out[I_CERTIFIED] = until
    return True


def summarize_rows(t, n_valid, x, y, theta, v, accel, steer, accel_cmd, steer_cmd, rho, delta,
                   gamma, V, lam, target_theta, tolerance, limits, diverged, rows, out,
                   finite):
    """:func:`summarize_case` over the rows of a chunk.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Sample times [s].
    n_valid : ndarray of int64, shape (n,)
        Valid samples per case.
    x, y, theta, v, accel, steer, accel_cmd, steer_cmd, rho, delta, gamma, V : ndarray
        The output columns (:data:`bikepark.sim.trajectory.OUTPUT_COLUMNS`), shape (n, m).
    lam : ndarray, shape (n,)
        Theorem 1's lambda [1/s] where it applies, NaN elsewhere.
    target_theta : ndarray, shape (n,)
        theta* [rad].
    tolerance : ndarray, shape (n, 3)
        Park tolerance ``rho, theta, v`` [m, rad, m/s].
    limits : ndarray, shape (n, 2)
        ``steer_limit, accel_limit`` (``inf`` for none) [rad, m/s^2].
    diverged : ndarray of bool, shape (n,)
    rows : ndarray of bool, shape (n,)
        Rows to summarize (the others stay NaN, ``finite`` false).
    out : ndarray, shape (N_METRICS, n)
    finite : ndarray of bool, shape (n,)
    """
    m = t.shape[0]
    growth = np.empty(m)
    no_growth = np.empty(0)
    growth_lam = np.nan
    for i in range(x.shape[0]):
        for k in range(N_METRICS):
            out[k, i] = np.nan
        finite[i] = False
        if not rows[i]:
            continue
        g = no_growth
        if math.isfinite(lam[i]):
            if lam[i] != growth_lam:  # exp(2 lambda t), shared by the cases of one gain set
                growth_lam = lam[i]
                for j in range(m):
                    growth[j] = np.exp(2.0 * growth_lam * t[j])
            g = growth
        one = np.empty(N_METRICS)
        finite[i] = summarize_case(
            t, n_valid[i], x[i], y[i], theta[i], v[i], accel[i], steer[i], accel_cmd[i],
            steer_cmd[i], rho[i], delta[i], gamma[i], V[i], g, target_theta[i],
            tolerance[i, 0], tolerance[i, 1], tolerance[i, 2], limits[i, 0], limits[i, 1],
            diverged[i], one)
        for k in range(N_METRICS):
            out[k, i] = one[k]
