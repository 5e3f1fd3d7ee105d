"""The ``numba`` engine: chunks of cases through the compiled integrator.

A chunk's cases are sorted by closed loop (:attr:`bikepark.sim.case.Case.loop` and,
for the Cartesian loop, controller type and continuous or sampled control); each group
runs through its kernel. Under continuous control (:mod:`.models`, :mod:`.integrator`)
that is one of three adaptive Runge-Kutta pairs: Tsitouras 5(4) (``"Tsit5"``, the
default), Dormand-Prince 5(4) (``"RK45"``) or Dormand-Prince 8(5,3) (``"DOP853"``).
Under sampled control it is the exact propagation of each hold piece (:mod:`.sampled`,
:mod:`.exact`), which has no tolerances: ``method``, ``rtol`` and ``atol`` are checked but
do not apply to it (``docs/realism.md``, "accuracy").

Why Tsit5 (measured, ``benchmarks/RESULTS.md``): at the defaults below, which meet the
1e-6 bar on x, y, theta, v with a margin, it needs fewer right-hand-side evaluations
per case than either Dormand-Prince pair; both lose in the violent start-up transient
of the paper's loop, where their dense output, not the step error estimate, is what
misses.

Statuses follow :func:`bikepark.sim.engines.scipy.simulate_chunk_scipy`: a start on
the excluded set is ``excluded`` with :func:`bikepark.sim.case.excluded_message`; a
parked start gives a constant trajectory; a Cartesian-loop case past a divergence
bound stops there (``ok``, ``diverged``); a non-finite state or right-hand side,
step-size underflow or too many steps is ``failed`` with the reason
(:data:`bikepark.sim.engines.numba.codes.KERNEL_STATUS`); rows of cases that are not
``ok`` are NaN.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ....controllers import controller_type
from ....controllers.polar_bicycle import (
    guaranteed_rate,
)
from ....errors import ParameterError
from ....plant import bicycle
from ....plant.bicycle import KIND_EXCLUDED, KIND_RUN, initial_polar
from ... import metrics
from ...case import (
    LOOP_NORMALIZED,
    MAX_STEPS,
    Case,
    control_samples,
    controller_parameters,
    excluded_message,
    measurement_noise,
    noise_key,
)
from ...contact import clearance_samples
from ...reference import certificate_weight_end, certificate_weighted_rhs
from ...trajectory import OUTPUT_COLUMNS, parked_columns
from ..base import METHODS, STATUS_FAILED, STATUS_OK, ChunkResult, check_chunk, summarize_with
from . import models
from .cache import compile_once
from .codes import (
    CODE_DIVERGED,
    CODE_MAX_STEPS,
    CODE_NONFINITE,
    CODE_OK,
    CODE_SKIP,
    CODE_STIFF,
    KERNEL_STATUS,
    START_STATUS,
)
from .compiler import compiled
from .integrator import build_kernels
from .normalized_io import NORMALIZED_OUTPUTS, outputs, prepare
from .sampled import sampled_kernel
from .tableaus import METHOD_CODES

#: Default tolerances of the paper's loop per method. Each meets the 1e-6 bar on
#: x, y, theta, v against DOP853 at rtol 1e-12, atol 1e-14 with a margin, on the
#: benchmark workload and on seeded samples with winding starts, reverse gains,
#: v0 != 0 and moved targets (tests/test_engine.py, benchmarks/RESULTS.md).
DEFAULT_TOLERANCES = {"Tsit5": (8e-9, 8e-9), "RK45": (4e-9, 4e-9), "DOP853": (3e-11, 3e-11)}
#: Default tolerances of the Cartesian loop under continuous control per method (states
#: in output units); tests/test_realism.py holds them to the same 1e-6 bar. They are tight:
#: saturation and rate limits put kinks into its right-hand side, which the steps cross.
#: (Sampled control has no tolerances: its pieces are propagated exactly.)
CONTINUOUS_TOLERANCES = {"Tsit5": (2e-10, 2e-10), "RK45": (1e-10, 1e-10),
                         "DOP853": (1e-12, 1e-12)}
DEFAULT_METHOD = METHODS["numba"]
#: Default cap on the number of steps (accepted and rejected) per case.
DEFAULT_MAX_STEPS = MAX_STEPS
#: Default cap on the first step [s]. scipy's initial-step heuristic picks a step that
#: the error estimate accepts but whose 4th-order dense output misses the violent
#: start-up transient of the paper's loop (v reaches 26 m/s by t = 0.4 s on the
#: benchmark workload); capping the first step at 1 ms (the controller then grows it by
#: up to 10x per step) lowers that error for the same tolerance
#: (benchmarks/RESULTS.md, "method choice").
DEFAULT_FIRST_STEP = 1e-3

_KERNELS: dict[tuple[str, str, bool], object] = {}


_KERNEL_MODELS: dict[tuple[str, str, bool], models.Model] = {}


def kernel_for(model: models.Model, method: str, parallel: bool):
    """The compiled integrator kernel of ``model`` with ``method`` (serial, or over
    prange threads where ``parallel``), built once per process (and again for a
    reloaded plugin's model)."""
    key = (model.name, method, parallel)
    if key not in _KERNELS or _KERNEL_MODELS[key] is not model:  # (a reloaded plugin)
        kernels = build_kernels(model, method, parallel)
        _KERNELS[(model.name, method, False)] = kernels["serial"]
        _KERNEL_MODELS[(model.name, method, False)] = model
        if parallel:
            _KERNELS[key] = kernels["parallel"]
            _KERNEL_MODELS[key] = model
    return _KERNELS[key]


def loaded_kernels() -> list[tuple[str, str, bool]]:
    """The integrator kernels this process has compiled or loaded from the compile cache,
    as ``(model name, method, parallel)``, sorted (what
    :func:`bikepark.sim.engines.warm_up` is for: a pool worker loads them as it starts)."""
    return sorted(_KERNELS)


def resolve(method: str, rtol, atol, loop: str = LOOP_NORMALIZED):
    """``(rtol, atol)`` of ``method`` for ``loop`` (the Cartesian loop: under continuous
    control) with defaults filled in and checked."""
    if method not in METHOD_CODES:
        raise ParameterError("method", method, f"one of {', '.join(METHOD_CODES)}")
    table = DEFAULT_TOLERANCES if loop == LOOP_NORMALIZED else CONTINUOUS_TOLERANCES
    d_rtol, d_atol = table[method]
    rtol = d_rtol if rtol is None else float(rtol)
    atol = d_atol if atol is None else float(atol)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, value, f"{name} > 0 and finite")
    return rtol, atol


def integrate(model: models.Model, y0, P, t, active=None, data=None, method=DEFAULT_METHOD,
              rtol=None, atol=None, max_steps: int = DEFAULT_MAX_STEPS,
              parallel: bool = False, first_step: float | None = DEFAULT_FIRST_STEP,
              work: int = 0):
    """Integrate a model for many cases (the compiled core).

    Parameters
    ----------
    model : Model
        From :mod:`.models`.
    y0 : ndarray, shape (n, model.n_states)
        Initial states (the model's ``start`` may complete them).
    P : ndarray, shape (n, k), k >= model.n_params
        Parameters per case (the model's layout); a controller with per-case data (a
        planner's plan, :meth:`bikepark.controllers.ControllerType.case_parameters`)
        makes the rows longer, padded with zeros to the longest.
    t : ndarray, shape (m,)
        Sample times ``0 = t_0 < ... < t_{m-1} = T`` [s].
    active : ndarray of bool, shape (n,), optional
        Cases to integrate (others get :data:`CODE_SKIP`).
    data : ndarray, shape (n, k), optional
        Per-case data (measurement noise of the sampled loop).
    method : {"Tsit5", "RK45", "DOP853"}
    rtol, atol : float
        Tolerances (required: the defaults depend on the loop, see :func:`resolve`).
    max_steps : int
        Cap on attempted steps per case.
    parallel : bool
        Loop over cases with ``numba.prange`` (threads: ``numba.set_num_threads``).
    first_step : float or None
        Cap on the first step [s] (None: scipy's initial-step heuristic alone).
    work : int
        Work slots per lane (the model's layout).

    Returns
    -------
    out : ndarray, shape (model.n_out, n, m)
        Samples (NaN past ``n_done`` and for cases that are not ok or diverged).
    code : ndarray of int64, shape (n,)
    t_reached : ndarray, shape (n,)
        Time reached when the integration stopped [s].
    nfev : ndarray of int64, shape (n,)
        Right-hand-side evaluations per case.
    n_done : ndarray of int64, shape (n,)
        Samples written per case.
    """
    if rtol is None or atol is None:
        raise ParameterError("rtol, atol", (rtol, atol), "give both (see resolve())")
    y0 = np.ascontiguousarray(y0, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    t = np.ascontiguousarray(t, dtype=float)
    n = y0.shape[0]
    if active is None:
        active = np.ones(n, dtype=np.bool_)
    active = np.ascontiguousarray(active, dtype=np.bool_)
    data = np.zeros((n, 0)) if data is None else np.ascontiguousarray(data, dtype=float)
    out = np.empty((model.n_out, n, len(t)))
    code = np.full(n, CODE_SKIP, dtype=np.int64)
    t_reached = np.zeros(n)
    nfev = np.zeros(n, dtype=np.int64)
    n_done = np.zeros(n, dtype=np.int64)
    kernel = kernel_for(model, method, parallel)
    first = 0.0 if first_step is None else float(first_step)
    compile_once(kernel, f"{model.name}_{method}{'_parallel' if parallel else ''}",
                 (y0, P, data, active, t), (float(rtol), float(atol), int(max_steps), first,
                                            int(work)), (out, code, t_reached, nfev, n_done))
    _blank(out, code, n_done)
    return out, code, t_reached, nfev, n_done


def _blank(out, code, n_done) -> None:
    """NaN past each case's last sample and for cases not simulated to the end or to a
    divergence bound; a non-finite sample makes a case ``CODE_NONFINITE``. Whole-array
    masks rather than a loop over the cases: the sampled path's cases are short, and a
    Python loop over them shows in their time (``benchmarks/RESULTS.md``)."""
    ran = (code == CODE_OK) | (code == CODE_DIVERGED)
    past = np.arange(out.shape[2]) >= np.where(ran, n_done, 0)[:, None]  # (cases, samples)
    bad = ran & ~(np.isfinite(out[:4]) | past).all(axis=(0, 2))
    code[bad] = CODE_NONFINITE
    past[bad] = True
    out[:, past] = np.nan


def integrate_sampled(ctype, y0, P, t, active=None, data=None, work: int = 0):
    """The Cartesian loop under sampled control for many cases, propagated exactly
    (:mod:`.sampled`).

    Parameters
    ----------
    ctype : bikepark.controllers.ControllerType
        The controller type.
    y0 : ndarray, shape (n, 4)
        Starts ``x, y, theta, v``.
    P : ndarray, shape (n, k)
        Parameters per case (``models.P_*``; as :func:`integrate`).
    t : ndarray, shape (m,)
        Output times [s].
    active : ndarray of bool, shape (n,), optional
    data : ndarray, shape (n, k), optional
        Measurement noise per control sample (``x, y, theta, v``).
    work : int
        Work slots per case (:func:`bikepark.sim.engines.numba.models.work_size`).

    Returns
    -------
    out, code, t_reached, pieces, n_done
        As :func:`integrate`, with the pieces propagated per case in place of ``nfev``.
    """
    y0 = np.ascontiguousarray(y0, dtype=float)
    P = np.ascontiguousarray(P, dtype=float)
    t = np.ascontiguousarray(t, dtype=float)
    n = y0.shape[0]
    active = (np.ones(n, dtype=np.bool_) if active is None
              else np.ascontiguousarray(active, dtype=np.bool_))
    data = np.zeros((n, 0)) if data is None else np.ascontiguousarray(data, dtype=float)
    out = np.empty((12, n, len(t)))
    code = np.full(n, CODE_SKIP, dtype=np.int64)
    t_reached = np.zeros(n)
    pieces = np.zeros(n, dtype=np.int64)
    n_done = np.zeros(n, dtype=np.int64)
    compile_once(sampled_kernel(ctype), f"sampled_{models.controller_tag(ctype)}",
                 (y0, P, data, t),
                 active, int(work), (out, code, t_reached, pieces, n_done))
    _blank(out, code, n_done)
    return out, code, t_reached, pieces, n_done


def integrate_normalized(y0, params, t, active=None, method: str = DEFAULT_METHOD,
                         rtol: float | None = None, atol: float | None = None,
                         max_steps: int = DEFAULT_MAX_STEPS, parallel: bool = False,
                         first_step: float | None = DEFAULT_FIRST_STEP,
                         stiff_fallback: bool = True):
    """Integrate the paper's loop in ``(ln rho, bar_delta, bar_z, bar_v)`` for many cases.

    A case the kernel stops as stiff (:data:`CODE_STIFF`, far starts and starts a few
    millimetres from the target) is integrated again with :func:`integrate_stiff`, unless
    ``stiff_fallback`` is false.

    Parameters
    ----------
    y0 : ndarray, shape (n, 4)
        Initial ``ln rho, bar_delta, bar_z, bar_v``.
    params : ndarray, shape (n, 5)
        ``k1, k2, k3, k4, L`` per case.
    t : ndarray, shape (m,)
        Sample times [s].
    active, method, rtol, atol, max_steps, parallel, first_step
        As :func:`integrate` (tolerances default to :data:`DEFAULT_TOLERANCES`).
    stiff_fallback : bool
        Hand stiff cases to :func:`integrate_stiff`.

    Returns
    -------
    states : ndarray, shape (4, n, m)
    code : ndarray of int64, shape (n,)
    t_reached : ndarray, shape (n,)
    nfev : ndarray of int64, shape (n,)
    """
    rtol, atol = resolve(method, rtol, atol)
    states, code, t_reached, nfev, _ = integrate(
        models.normalized_model(), y0, params, t, active, None, method, rtol, atol,
        max_steps, parallel, first_step)
    if stiff_fallback:
        for i in np.flatnonzero(code == CODE_STIFF):
            states[:, i, :], code[i], t_reached[i], more = integrate_stiff(
                y0[i], params[i], t, max_steps)
            nfev[i] += more
    return states, code, t_reached, nfev


#: The implicit solver that takes over a case the explicit pairs stop as stiff, and its
#: tolerances (on ``ln rho`` and the certificate-weighted states): LSODA switches to BDF
#: where the loop is stiff and back to Adams where it is not.
STIFF_METHOD, STIFF_RTOL, STIFF_ATOL = "LSODA", 1e-12, 1e-12

_weighted_rhs = None


def _weighted_rhs_array_py(t, u, p, lam, t_f, out):
    a, b, c, d = certificate_weighted_rhs(t, u[0], u[1], u[2], u[3], p[0], p[1], p[2], p[3],
                                          p[4], lam, t_f)
    out[0] = a
    out[1] = b
    out[2] = c
    out[3] = d


def integrate_stiff(y0, params, t, max_steps: int = DEFAULT_MAX_STEPS):
    """One case of the paper's loop with scipy's LSODA on the compiled right-hand side.

    The states are the certificate-weighted ones of
    :func:`bikepark.sim.reference.certificate_weighted_rhs`, as in the scipy engine, so
    Theorem 1's certificate keeps its resolution. The Jacobian is LSODA's own finite
    differences.

    Parameters
    ----------
    y0 : ndarray, shape (4,)
        ``ln rho0, bar_delta0, bar_z0, bar_v0``.
    params : ndarray, shape (5,)
        ``k1, k2, k3, k4, L``.
    t : ndarray, shape (m,)
        Sample times [s].
    max_steps : int
        Cap: ``12 max_steps`` right-hand-side evaluations, as the scipy engine.

    Returns
    -------
    states : ndarray, shape (4, m)
        NaN unless ``code`` is :data:`CODE_OK`.
    code : int
    t_reached : float
        [s]
    nfev : int
    """
    from scipy.integrate import solve_ivp

    global _weighted_rhs
    if _weighted_rhs is None:
        _weighted_rhs = compiled(_weighted_rhs_array_py, inline=False)
    p = np.ascontiguousarray(params, dtype=float)
    lam = float(guaranteed_rate(p[0], p[1], p[2], p[3]))
    t_f = certificate_weight_end(lam)
    count = [0, 0.0]
    cap = 12 * int(max_steps)

    class _Cap(Exception):
        pass

    def fun(tt, u):
        count[0] += 1
        count[1] = tt
        if count[0] > cap:
            raise _Cap
        out = np.empty(4)
        _weighted_rhs(tt, u, p, lam, t_f, out)
        return out

    nan = np.full((4, len(t)), np.nan)
    try:
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            sol = solve_ivp(fun, (t[0], t[-1]), np.asarray(y0, dtype=float),
                            method=STIFF_METHOD, t_eval=t, rtol=STIFF_RTOL, atol=STIFF_ATOL)
    except _Cap:
        return nan, CODE_MAX_STEPS, count[1], count[0]
    if sol.status != 0 or sol.y.shape[1] != len(t) or not np.all(np.isfinite(sol.y)):
        return nan, CODE_NONFINITE, float(sol.t[-1]) if len(sol.t) else 0.0, count[0]
    w = np.exp(lam * np.minimum(t, t_f))
    states = np.vstack([sol.y[0], sol.y[1:] / w])
    return states, CODE_OK, float(t[-1]), count[0]


def _start_kinds_py(start, target, kind, shift):
    """:func:`bikepark.plant.bicycle.initial_polar` of each start: its kind and
    ``theta_shift``."""
    for i in range(start.shape[0]):
        k, _, _, _, s = initial_polar(start[i, 0], start[i, 1], start[i, 2], start[i, 3],
                                      (target[i, 0], target[i, 1], target[i, 2]))
        kind[i] = k
        shift[i] = s


_kinds_kernel = None


def _start_kinds(start, target):
    """``kind, theta_shift`` of the starts ``(n, 4)`` for the targets ``(n, 3)``
    (:func:`_start_kinds_py`, compiled: per case in Python its numpy scalar calls showed
    in the time of the sampled path's short cases)."""
    global _kinds_kernel
    if _kinds_kernel is None:
        _kinds_kernel = compiled(_start_kinds_py, inline=False)
    n = start.shape[0]
    kind = np.zeros(n, dtype=np.int64)
    shift = np.zeros(n)
    if n:
        compile_once(_kinds_kernel, "start_kinds", start, target, kind, shift)
    return kind, shift


def _cartesian_rows(cases, run, shift) -> tuple[np.ndarray, list, np.ndarray]:
    """The Cartesian loops' parameters of the cases ``cases[run]``, in the layout of
    ``models.P_*`` (one row each, column by column), their controllers' ``p``
    (:meth:`ControllerType.case_parameters`, run after run) and planning times [s]."""
    sub = [cases[i] for i in run]
    head = np.zeros((len(sub), models.P_CONTROLLER))
    if not sub:
        return head, [], np.zeros(0)
    ts = [c.sensing.sample_time or 0.0 for c in sub]
    head[:, [models.P_STEER_LIMIT, models.P_STEER_RATE, models.P_STEER_LAG,
             models.P_ACCEL_LIMIT, models.P_ACCEL_RATE, models.P_ACCEL_LAG]] = [
        c.plant.actuator_array() for c in sub]
    head[:, models.P_WHEELBASE] = [c.plant.wheelbase for c in sub]
    head[:, models.P_DELAY] = [c.plant.delay for c in sub]
    head[:, models.P_SAMPLE_TIME] = ts
    head[:, [models.P_TARGET_X, models.P_TARGET_Y, models.P_TARGET_THETA]] = [
        c.target for c in sub]
    head[:, models.P_THETA_SHIFT] = shift[run]
    head[:, models.P_RHO0] = [math.hypot(c.x0 - c.target[0], c.y0 - c.target[1])
                              for c in sub]
    head[:, models.P_QUEUE] = [models.queue_slots(c.plant.delay, t) if t else 0
                               for c, t in zip(sub, ts, strict=True)]
    head[:, models.P_N_SAMPLES] = [control_samples(c) for c in sub]
    head[:, models.P_NOISY] = [1.0 if c.sensing.noisy else 0.0 for c in sub]
    tails, seconds = [], np.zeros(len(sub))
    for j, c in enumerate(sub):
        p, seconds[j] = controller_parameters(c)
        tails.append(p)
    return head, tails, seconds


def _run_cartesian(cases, keys, t, method, rtol, atol, max_steps, first_step):
    """The Cartesian-loop cases of one controller type and sensing kind."""
    sampled = cases[0].sensing.sampled
    ctype = controller_type(cases[0].controller)
    n_params = models.cartesian_params(ctype)
    n = len(cases)
    start = np.array([(c.x0, c.y0, c.theta0, c.v0) for c in cases], dtype=float).reshape(n, 4)
    target = np.array([c.target for c in cases], dtype=float).reshape(n, 3)
    kind, shift = _start_kinds(start, target)
    y0 = np.zeros((n, 4 if sampled else models.N_CONTINUOUS))
    y0[:, :4] = start
    # parked or excluded starts are not simulated: nothing to plan, a row of zeros
    run = np.flatnonzero(kind == bicycle.KIND_RUN)
    head, tails, seconds = _cartesian_rows(cases, run, shift)
    plan_time = np.zeros(n)
    plan_time[run] = seconds
    # rows as wide as the widest (per-case data: a plan), padded with zeros
    P = np.zeros((n, max([n_params, *(models.P_CONTROLLER + len(p) for p in tails)])))
    P[run, :models.P_CONTROLLER] = head
    for i, p in zip(run, tails, strict=True):
        P[i, models.P_CONTROLLER:models.P_CONTROLLER + len(p)] = p
    data = None
    work = models.N_WORK_FIXED  # the output's delta unwrapping uses a work slot
    if sampled:
        work = models.work_size(int(P[:, models.P_QUEUE].max()))
        if any(c.sensing.noisy for c in cases):
            width = 4 * max(control_samples(c) for c in cases)
            data = np.zeros((n, width))
            for i, c in enumerate(cases):
                if c.sensing.noisy:
                    noise = measurement_noise(c, keys[i]).reshape(-1)
                    data[i, :noise.size] = noise
    active = kind == bicycle.KIND_RUN
    if sampled:
        out, code, t_reached, _, n_done = integrate_sampled(ctype, y0, P, t, active, data,
                                                            work)
    else:
        out, code, t_reached, _, n_done = integrate(models.continuous_model(ctype), y0,
                                                    P, t, active, data, method, rtol, atol,
                                                    max_steps, False, first_step, work)
    return out, code, t_reached, n_done, kind, plan_time


def simulate_chunk_numba(cases: Sequence[Case], rtol: float | None = None,
                         atol: float | None = None, method: str = DEFAULT_METHOD,
                         max_steps: int = DEFAULT_MAX_STEPS, parallel: bool = False,
                         keys: Sequence[int] | None = None,
                         force_cartesian: bool = False) -> ChunkResult:
    """Simulate a chunk with the compiled engine (see the module docstring).

    Parameters
    ----------
    cases : sequence of Case
        Cases sharing ``horizon`` and ``dt``.
    rtol, atol : float, optional
        Tolerances of ``method``; the loop's defaults when omitted
        (:data:`DEFAULT_TOLERANCES`, :data:`CONTINUOUS_TOLERANCES`). Checked, and not
        used by sampled-control cases (propagated exactly).
    method : {"Tsit5", "RK45", "DOP853"}
        Runge-Kutta pair (of the adaptive loops; likewise).
    max_steps : int
        Cap on attempted steps per case of the adaptive loops; a case that needs more
        fails. The sampled loop has no steps to cap.
    parallel : bool
        Use ``numba.prange`` threads over the paper's-loop cases (the runner uses
        processes instead).
    keys : sequence of int, optional
        Noise stream per case (default :func:`noise_key`).
    force_cartesian : bool
        Run the paper's setting on the Cartesian loop too (a cross-check of the two loops;
        such cases get no Theorem 1 columns from :func:`summarize`).

    Returns
    -------
    ChunkResult
    """
    t = check_chunk(cases)
    n = len(cases)
    resolve(method, rtol, atol)  # validate early, whatever the loops
    if keys is None:
        keys = [noise_key(c) if c.sensing.noisy else 0 for c in cases]
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(cases):
        if c.loop == LOOP_NORMALIZED and not force_cartesian:
            key = (LOOP_NORMALIZED,)
        else:
            key = ("cartesian", type(c.controller), c.sensing.sampled)
        groups.setdefault(key, []).append(i)
    result = None
    plan_time = np.zeros(n)
    compute_time = np.zeros(n)
    for key, idx in groups.items():
        sub = [cases[i] for i in idx]
        started = time.perf_counter()
        planned = np.zeros(len(idx))
        if key[0] == LOOP_NORMALIZED:
            rt, at = resolve(method, rtol, atol, LOOP_NORMALIZED)
            y0, params, target, shift, kind = prepare(sub)
            states, code, t_reached, _ = integrate_normalized(
                y0, params, t, kind == KIND_RUN, method, rt, at, max_steps, parallel)
            cols = outputs(states, params, target, shift, code == CODE_OK)
            n_done = np.where(code == CODE_OK, len(t), 0)
        else:
            rt, at = resolve(method, rtol, atol, "cartesian")
            cols, code, t_reached, n_done, kind, planned = _run_cartesian(
                sub, [keys[i] for i in idx], t, method, rt, at, max_steps, DEFAULT_FIRST_STEP)
        # each case: its own planning, and an equal share of the group's integration
        shared = (time.perf_counter() - started - planned.sum()) / len(idx)
        plan_time[idx] = planned
        compute_time[idx] = planned + shared
        if result is None and len(idx) == n:  # one loop for the whole chunk: no copies
            result = ChunkResult(t, _columns(cols), ["failed"] * n, ["not simulated"] * n,
                                 np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_))
        else:
            if result is None:
                result = ChunkResult.empty(t, n)
            rows = np.asarray(idx)
            for name, values in _columns(cols).items():
                result.columns[name][rows] = values
        how = ("exact sampled-data propagation" if key[0] != LOOP_NORMALIZED and key[2]
               else f"{method}, rtol={rt:g}, atol={at:g}")
        _fill(result, idx, sub, code, t_reached, n_done, kind, how, max_steps)
    result.plan_time = plan_time
    result.compute_time = compute_time
    return result


def _columns(cols) -> dict:
    """The output columns by name from a kernel's stacked array; the paper's loop's ten
    columns get the commanded inputs as the applied ones (the same arrays)."""
    if cols.shape[0] == len(OUTPUT_COLUMNS):
        return dict(zip(OUTPUT_COLUMNS, cols, strict=True))
    out = dict(zip(NORMALIZED_OUTPUTS, cols, strict=True))
    out["accel_cmd"], out["steer_cmd"] = out["accel"], out["steer"]
    return {name: out[name] for name in OUTPUT_COLUMNS}


def _fill(result, idx, cases, code, t_reached, n_done, kind, how, max_steps):
    """Statuses, messages and valid samples of one loop's cases (:data:`START_STATUS`,
    :data:`KERNEL_STATUS`); parked starts get their constant rows, other non-ok rows are
    NaN already. ``how`` names the integration in a failed case's message."""
    t = result.t
    for j, i in enumerate(idx):
        status = START_STATUS[int(kind[j])]
        if status is None:
            status, reason = KERNEL_STATUS[int(code[j])]
        if kind[j] == KIND_EXCLUDED:
            result.status[i], result.message[i] = status, excluded_message(cases[j])
        elif kind[j] == bicycle.KIND_PARKED:
            c = cases[j]
            parked = parked_columns(t, c.target[0], c.target[1], c.theta0)
            for name, row in result.columns.items():
                row[i] = parked[name]
            result.status[i], result.message[i] = status, ""
            result.n_valid[i] = len(t)
        elif status == STATUS_OK:
            result.status[i], result.message[i] = status, ""
            result.n_valid[i] = int(n_done[j])
            result.diverged[i] = code[j] == CODE_DIVERGED
        else:
            result.status[i] = STATUS_FAILED
            result.message[i] = (f"SimulationError: integrator failed at t={t_reached[j]:.6g} "
                                 f"({how}): {reason.format(max_steps=max_steps)}")


_summary_kernel = None
_scan_kernel = None


def scan_contact(*args):
    """:func:`bikepark.sim.contact.clearance_samples` compiled."""
    global _scan_kernel
    if _scan_kernel is None:
        _scan_kernel = compiled(clearance_samples, inline=False)
    return compile_once(_scan_kernel, "contact", *args)


def summarize(result: ChunkResult, cases: Sequence[Case]):
    """:func:`bikepark.sim.metrics.summarize_rows` compiled, over a chunk's ok rows.

    Returns
    -------
    summary : dict of str to ndarray, shape (n_cases,)
        Keys :data:`bikepark.sim.metrics.SUMMARY_COLUMNS` (``outcome`` as its code,
        ``cusps`` as a float); NaN for rows not ok or not finite.
    finite : ndarray of bool, shape (n_cases,)
    """
    global _summary_kernel
    if _summary_kernel is None:
        _summary_kernel = compiled(metrics.summarize_rows, inline=False)
    return summarize_with(lambda *args: compile_once(_summary_kernel, "summarize", *args),
                          result, cases)
