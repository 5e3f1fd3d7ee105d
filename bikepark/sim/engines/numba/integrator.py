"""The compiled adaptive Runge-Kutta integrator, written once and bound per model.

One integrator serves the closed loops of bikepark whose inputs are functions of the state
(the paper's loop and the Cartesian loops under continuous control; sampled control has
its own exact kernel, :mod:`.sampled`). A *model* (:mod:`.models`) supplies its state
count and five hooks, compiled with numba; :func:`build_kernels`
binds them and a Runge-Kutta tableau (:mod:`.tableaus`) into a copy of the kernels
below, as compile-time constants, so each (model, method) pair is its own machine code
with the hooks inlined:

``MODEL_START(i, lane, y0, P, data, p, w, y) -> code``
    Load case ``i`` into ``lane``: its state ``y[lane]``, its parameters ``p[lane]``
    and its work slots ``w[lane]``.
``MODEL_RHS(t, y, lane, p, w, K, row) -> ok``
    ``K[lane, row] = f(t, y[lane])``; False if a component is not finite.
``MODEL_WEIGHT(t, y, y_new, lane, p, ascale) -> float``
    Factor on the error weights of a step from ``y`` to ``y_new`` ending at ``t``; it
    may also set ``ascale[lane, k]``, the factor on component ``k``'s absolute tolerance
    (1 unless the model sets it).
``MODEL_RECORD(i, jj, t, ys, lane, p, w, out)``
    Write the output columns of sample ``jj`` (time ``t``, state ``ys[lane]``) into
    ``out[:, i, jj]``.
``MODEL_DIVERGED(ys, lane, p) -> bool``
    The last sample recorded, ``ys[lane]``, is past a divergence bound: the case stops
    there.

The pieces of a step are separate functions: starting cases in idle lanes
(:func:`_start_lanes_py`), the step sizes (:func:`_choose_steps_py`), the stages
(:func:`_stages_py`), the error norm (:func:`_error_norm_py`), the step-size control and
acceptance (:func:`_conclude_py`), the stiffness test (:func:`_stiff_py`) and the dense
output (:func:`_dense_coefficients_py`, :func:`_interpolate_py`,
:func:`_record_step_py`). The step-size controller, the initial step and the dense
output are scipy's
(:mod:`scipy.integrate._ivp.rk`). Outputs on the case grid come from the dense
output, not from stopping at each sample.

Error norm: scipy's weighted RMS norm with weights ``atol ascale_k + rtol |y_k|``, times
the model's ``MODEL_WEIGHT``. For the range-normalized loop that factor is
``1 / max(1, rho)`` [1/m] (``docs/numerics.md``, "error weights"), and ``ascale`` of the
normalized states follows Theorem 1's bound (``docs/numerics.md``, "Theorem 1's
certificate").

Robustness (``docs/numerics.md``, "edges of the state space"):

* a trial stage whose right-hand side is not finite rejects the step (its size shrinks
  by 5, as scipy does with an infinite error norm); only a step that falls below the
  spacing of floats there fails the case, as ``non-finite``. The first step's probe is
  retried up to :data:`PROBE_RETRIES` times, each 100 times closer;
* where a model sets ``STIFF_STOP > 0``, Hairer's stiffness test (``h |f(y_new) -
  f(y_s)| / |y_new - y_s|``, ``y_s`` the last stage, both at ``t + h``) above
  ``STIFF_STOP`` on :data:`STIFF_STEPS` accepted steps (reset by
  :data:`NONSTIFF_RESET` steps below it) stops the case with :data:`CODE_STIFF`: its
  steps are limited by stability, not accuracy, and the driver hands it to an implicit
  solver.

:data:`N_LANES` cases are integrated side by side in one loop, their stages
interleaved: each stage of a Runge-Kutta step waits for the previous one, and two
independent chains let the CPU overlap one case's right-hand side with the other's.
Every case still takes exactly the steps it would take alone, so results do not depend
on the lanes (``tests/test_engine.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .codes import (
    CODE_DIVERGED,
    CODE_MAX_STEPS,
    CODE_NONFINITE,
    CODE_OK,
    CODE_SKIP,
    CODE_STEP_SMALL,
    CODE_STIFF,
    finish_case,
)
from .compiler import compiled, specialize
from .tableaus import TABLEAUS

#: Retries of the first step's probe, each 100 times closer, when it is not finite.
PROBE_RETRIES = 30
#: Accepted steps above the stiffness bound that stop a case as stiff, and steps below it
#: that reset the count (Hairer and Wanner, Solving ODEs II, IV.2, as in DOPRI5).
STIFF_STEPS, NONSTIFF_RESET = 100, 6

#: Cases integrated side by side in one loop of the kernels (see the module docstring).
N_LANES = 2
#: Cases per work item of the prange kernel.
PARALLEL_BLOCK = 8
# Placeholders: build_kernels binds the model's hooks and constants and the method's
# tableau in a copy of this module's namespace, as compile-time constants.
N = NP = STIFF_STOP = None
MODEL_START = MODEL_RHS = MODEL_WEIGHT = MODEL_RECORD = MODEL_DIVERGED = None
DENSE = ORDER = N_STAGES = N_EXT = N_DENSE = None
A = B = C = E = E3 = D = None
_solve_range = _initial_step = _stages = _error_norm = _dense_coefficients = None
_interpolate = _rms = _rhs_cold = _apply_step = _stiff = _record_step = None
_start_lanes = _choose_steps = _conclude = None


def _rms_py(v, lane, n):
    acc = 0.0
    for k in range(n):
        acc += v[lane, k] * v[lane, k]
    return math.sqrt(acc / n)


def _initial_step_py(lane, rtol, atol, t, t_bound, first_step, y, f, ytmp, K, scale, err,
                     err3, p, w):
    """``f = rhs(t, y)`` and scipy's ``select_initial_step`` for ``lane``, then the cap
    ``first_step`` (if > 0). Returns ``(code, first step [s], evaluations)``."""
    n = N
    evals = 1
    # np.int64 stage indices: one compiled copy of _rhs_cold, not one per literal
    if not _rhs_cold(t, y, lane, p, w, K, np.int64(0)):
        return CODE_NONFINITE, 0.0, evals
    for k in range(n):
        f[lane, k] = K[lane, 0, k]
    for k in range(n):
        scale[lane, k] = atol + abs(y[lane, k]) * rtol
        err[lane, k] = y[lane, k] / scale[lane, k]
        err3[lane, k] = f[lane, k] / scale[lane, k]
    d0 = _rms(err, lane, n)
    d1 = _rms(err3, lane, n)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, t_bound - t)
    ok = False
    for _ in range(PROBE_RETRIES + 1):
        for k in range(n):
            ytmp[lane, k] = y[lane, k] + h0 * f[lane, k]
        evals += 1
        if _rhs_cold(t + h0, ytmp, lane, p, w, K, np.int64(1)):
            ok = True
            break
        h0 *= 0.01
    if not ok:
        return CODE_NONFINITE, 0.0, evals
    for k in range(n):
        err[lane, k] = (K[lane, 1, k] - f[lane, k]) / scale[lane, k]
    d2 = _rms(err, lane, n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (ORDER + 1))
    h_abs = min(100.0 * h0, h1, t_bound - t)
    if first_step > 0.0:
        h_abs = min(h_abs, first_step)
    return CODE_OK, h_abs, evals


def _stages_py(s, lane, t, h, y, y_new, ytmp, K, p, w):
    """Stage ``s`` of a step of ``lane`` (the last one gives ``y_new`` and its FSAL
    derivative); False if the right-hand side is not finite."""
    n = N
    if s < N_STAGES:
        for k in range(n):
            acc = 0.0
            for q in range(s):
                acc += A[s, q] * K[lane, q, k]
            ytmp[lane, k] = y[lane, k] + h * acc
        return MODEL_RHS(t + C[s] * h, ytmp, lane, p, w, K, s)
    for k in range(n):
        acc = 0.0
        for q in range(N_STAGES):
            acc += B[q] * K[lane, q, k]
        y_new[lane, k] = y[lane, k] + h * acc
    return MODEL_RHS(t + h, y_new, lane, p, w, K, N_STAGES)


def _rhs_cold_py(t, y, lane, p, w, K, row):
    """The right-hand side where speed does not matter (first step, after an event, the
    extra stages of DOP853's dense output): a call, not an inlined copy, which keeps
    compile times down."""
    return MODEL_RHS(t, y, lane, p, w, K, row)


def _error_norm_py(lane, h_abs, rtol, atol, weight, ascale, y, y_new, K, scale, err, err3):
    """scipy's error norm of the step just taken (RMS; DOP853: its 5th/3rd-order blend)."""
    n = N
    for k in range(n):
        scale[lane, k] = ((atol * ascale[lane, k]
                           + max(abs(y[lane, k]), abs(y_new[lane, k])) * rtol) * weight)
        acc = 0.0
        acc3 = 0.0
        for q in range(N_STAGES + 1):
            acc += E[q] * K[lane, q, k]
            acc3 += E3[q] * K[lane, q, k]
        err[lane, k] = acc / scale[lane, k]
        err3[lane, k] = acc3 / scale[lane, k]
    if DENSE == 0:
        return _rms(err, lane, n) * h_abs
    e5 = 0.0
    e3 = 0.0
    for k in range(n):
        e5 += err[lane, k] * err[lane, k]
        e3 += err3[lane, k] * err3[lane, k]
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return h_abs * e5 / math.sqrt((e5 + 0.01 * e3) * n)


def _dense_coefficients_py(lane, hl, t_old, y, y_old, f, ytmp, K, F, p, w):
    """Coefficients ``F`` of the step's dense output; DOP853 evaluates its three extra
    stages here. Returns ``(ok, evaluations)``."""
    n = N
    if DENSE == 0:
        # RK45 layout: Q = h K^T P, y = y_old + Q (x, x^2, x^3, x^4)
        for k in range(n):
            for r in range(N_DENSE):
                acc = 0.0
                for q in range(N_STAGES + 1):
                    acc += K[lane, q, k] * D[q, r]
                F[r, k] = hl * acc
        return True, 0
    evals = 0
    for s in range(N_STAGES + 1, N_EXT):
        for k in range(n):
            acc = 0.0
            for q in range(s):
                acc += A[s, q] * K[lane, q, k]
            ytmp[lane, k] = y_old[lane, k] + hl * acc
        evals += 1
        if not _rhs_cold(t_old + C[s] * hl, ytmp, lane, p, w, K, s):
            return False, evals
    for k in range(n):
        dy = y[lane, k] - y_old[lane, k]
        F[0, k] = dy
        F[1, k] = hl * K[lane, 0, k] - dy
        F[2, k] = 2.0 * dy - hl * (f[lane, k] + K[lane, 0, k])
        for r in range(N_DENSE):
            acc = 0.0
            for q in range(N_EXT):
                acc += D[r, q] * K[lane, q, k]
            F[3 + r, k] = hl * acc
    return True, evals


def _interpolate_py(lane, x, y_old, F, ys):
    """``ys[lane]`` at the fraction ``x`` of the step from the dense coefficients."""
    n = N
    if DENSE == 0:
        for k in range(n):
            acc = F[N_DENSE - 1, k]
            for r in range(N_DENSE - 2, -1, -1):
                acc = acc * x + F[r, k]
            ys[lane, k] = y_old[lane, k] + acc * x
        return
    for k in range(n):
        acc = 0.0
        for r in range(6, -1, -1):
            acc += F[r, k]
            if (6 - r) % 2 == 0:
                acc *= x
            else:
                acc *= 1.0 - x
        ys[lane, k] = acc + y_old[lane, k]


def _apply_step_py(lane, y, y_new, y_old, f, K, lanes):
    """Accept the step of ``lane``: ``y_old`` the state before it, ``y`` after it, ``f`` its
    derivative there; returns ``(t_old, t)``."""
    n = N
    t = lanes[5]
    t_new = lanes[6]
    t_old = t[lane]
    t[lane] = t_new[lane]
    for k in range(n):
        y_old[lane, k] = y[lane, k]
        y[lane, k] = y_new[lane, k]
        f[lane, k] = K[lane, N_STAGES, k]
    return t_old, t[lane]


def _stiff_py(lane, h, y_new, ytmp, K, n_stiff, n_nonstiff):
    """Hairer's stiffness test on the step just accepted (see the module docstring):
    True once it has fired on :data:`STIFF_STEPS` steps without :data:`NONSTIFF_RESET`
    below it in between."""
    n = N
    num = 0.0
    den = 0.0
    for k in range(n):
        df = K[lane, N_STAGES, k] - K[lane, N_STAGES - 1, k]
        dy = y_new[lane, k] - ytmp[lane, k]
        num += df * df
        den += dy * dy
    if den > 0.0 and h * h * num > STIFF_STOP * STIFF_STOP * den:
        n_stiff[lane] += 1
        n_nonstiff[lane] = 0
        return n_stiff[lane] >= STIFF_STEPS
    n_nonstiff[lane] += 1
    if n_nonstiff[lane] >= NONSTIFF_RESET:
        n_stiff[lane] = 0
    return False


def _record_step_py(i, lane, jj, t_old, tl, hl, t_samples, bufs, evals, out):
    """Record the output samples on ``(t_old, tl]`` of the step just accepted, from the
    dense output (a sample exactly at ``tl``, the last of its kind, from the state
    itself). Returns ``(code, samples written so far)``."""
    K, y, y_new, y_old, ytmp, ys, f, scale, err, err3, ascale, F, p, w = bufs
    n = N
    m = t_samples.shape[0]
    if t_samples[jj] > tl:
        return CODE_OK, jj
    exact = t_samples[jj] == tl and (jj + 1 == m or t_samples[jj + 1] > tl)
    if not exact:
        ok, ev = _dense_coefficients(lane, hl, t_old, y, y_old, f, ytmp, K, F, p, w)
        evals[lane] += ev
        if not ok:
            return CODE_NONFINITE, jj
        inv_h = 1.0 / hl
        while jj < m and t_samples[jj] <= tl:
            if DENSE == 0:
                _interpolate(lane, (t_samples[jj] - t_old) * inv_h, y_old, F, ys)
            else:
                _interpolate(lane, (t_samples[jj] - t_old) / hl, y_old, F, ys)
            MODEL_RECORD(i, jj, t_samples[jj], ys, lane, p, w, out)
            jj += 1
    elif t_samples[jj] == tl:
        for k in range(n):
            ys[lane, k] = y[lane, k]
        MODEL_RECORD(i, jj, t_samples[jj], ys, lane, p, w, out)
        jj += 1
    return CODE_OK, jj


def _start_lanes_py(nxt, hi, inputs, settings, bufs, lanes, results):
    """Every idle lane takes the next active case (its start, its first sample and its
    first step); returns ``(next case, busy lanes)``."""
    y0, P, data, active, t_samples = inputs
    rtol, atol, max_steps, first_step, nw = settings
    K, y, y_new, y_old, ytmp, ys, f, scale, err, err3, ascale, F, p, w = bufs
    (case, busy, fresh, go, rejected, t, t_new, h, h_abs, min_step, j, steps, evals,
     nonfinite, n_stiff, n_nonstiff) = lanes
    out, status, t_reached, nfev, n_done = results
    n = N
    t_bound = t_samples[t_samples.shape[0] - 1]
    n_busy = 0
    for lane in range(N_LANES):
        while not busy[lane] and nxt < hi:
            i = nxt
            nxt += 1
            if not active[i]:
                status[i] = CODE_SKIP
                continue
            code = MODEL_START(i, lane, y0, P, data, p, w, y)
            if code != CODE_OK:
                finish_case(i, code, 0.0, 0, 0, status, t_reached, nfev, n_done)
                continue
            for k in range(n):
                ys[lane, k] = y[lane, k]
            MODEL_RECORD(i, np.int64(0), t_samples[0], ys, lane, p, w, out)
            code, h_first, ev = _initial_step(lane, rtol, atol, 0.0, t_bound, first_step,
                                              y, f, ytmp, K, scale, err, err3, p, w)
            if code != CODE_OK:
                finish_case(i, code, 0.0, ev, 1, status, t_reached, nfev, n_done)
                continue
            case[lane] = i
            busy[lane] = True
            fresh[lane] = True
            t[lane] = 0.0
            h_abs[lane] = h_first
            j[lane] = 1
            steps[lane] = 0
            evals[lane] = ev
            nonfinite[lane] = False
            n_stiff[lane] = 0
            n_nonstiff[lane] = 0
            for k in range(n):
                ascale[lane, k] = 1.0
        if busy[lane]:
            n_busy += 1
    return nxt, n_busy


def _choose_steps_py(t_bound, max_steps, f, K, lanes, results):
    """The step size of each busy lane's attempt (scipy ``RungeKutta._step_impl``); a lane
    past the step cap or below the spacing of floats finishes its case."""
    (case, busy, fresh, go, rejected, t, t_new, h, h_abs, min_step, j, steps, evals,
     nonfinite, n_stiff, n_nonstiff) = lanes
    out, status, t_reached, nfev, n_done = results
    n = N
    for lane in range(N_LANES):
        go[lane] = False
        if not busy[lane]:
            continue
        if fresh[lane]:
            min_step[lane] = 10.0 * abs(np.nextafter(t[lane], np.inf) - t[lane])
            if h_abs[lane] < min_step[lane]:
                h_abs[lane] = min_step[lane]
            rejected[lane] = False
            fresh[lane] = False
        steps[lane] += 1
        if steps[lane] > max_steps:
            finish_case(case[lane], CODE_MAX_STEPS, t[lane], evals[lane], j[lane], status,
                        t_reached, nfev, n_done)
            busy[lane] = False
            continue
        if h_abs[lane] < min_step[lane]:
            finish_case(case[lane], CODE_NONFINITE if nonfinite[lane] else CODE_STEP_SMALL,
                        t[lane], evals[lane], j[lane], status, t_reached, nfev, n_done)
            busy[lane] = False
            continue
        tn = t[lane] + h_abs[lane]
        if tn > t_bound:
            tn = t_bound
        t_new[lane] = tn
        h[lane] = tn - t[lane]
        h_abs[lane] = abs(h[lane])
        for k in range(n):
            K[lane, 0, k] = f[lane, k]
        go[lane] = True


def _conclude_py(lane, t_samples, settings, bufs, lanes, results):
    """Error norm, step-size control and, if the step is accepted, the stiffness test, the
    output samples it covers and the case's end (at the horizon or a divergence bound)."""
    rtol, atol, max_steps, first_step, nw = settings
    K, y, y_new, y_old, ytmp, ys, f, scale, err, err3, ascale, F, p, w = bufs
    (case, busy, fresh, go, rejected, t, t_new, h, h_abs, min_step, j, steps, evals,
     nonfinite, n_stiff, n_nonstiff) = lanes
    out, status, t_reached, nfev, n_done = results
    error_exponent = -1.0 / (ORDER + 1)
    weight = MODEL_WEIGHT(t_new[lane], y, y_new, lane, p, ascale)
    error_norm = _error_norm(lane, h_abs[lane], rtol, atol, weight, ascale, y, y_new, K,
                             scale, err, err3)
    if error_norm >= 1.0:
        h_abs[lane] *= max(0.2, 0.9 * error_norm ** error_exponent)
        rejected[lane] = True
        return
    if error_norm == 0.0:
        factor = 10.0
    else:
        factor = min(10.0, 0.9 * error_norm ** error_exponent)
    if rejected[lane]:
        factor = min(1.0, factor)
    h_abs[lane] *= factor
    # accept
    fresh[lane] = True
    i = case[lane]
    if STIFF_STOP > 0.0 and _stiff(lane, h[lane], y_new, ytmp, K, n_stiff, n_nonstiff):
        finish_case(i, CODE_STIFF, t[lane], evals[lane], j[lane], status, t_reached, nfev,
                    n_done)
        busy[lane] = False
        return
    t_old, tl = _apply_step(lane, y, y_new, y_old, f, K, lanes)
    code, jj = _record_step(i, lane, j[lane], t_old, tl, h[lane], t_samples, bufs, evals,
                            out)
    if code != CODE_OK:
        finish_case(i, code, tl, evals[lane], jj, status, t_reached, nfev, n_done)
        busy[lane] = False
        return
    if jj == j[lane]:
        return
    j[lane] = jj
    if MODEL_DIVERGED(ys, lane, p):
        finish_case(i, CODE_DIVERGED, tl, evals[lane], jj, status, t_reached, nfev, n_done)
        busy[lane] = False
    elif jj >= t_samples.shape[0]:
        finish_case(i, CODE_OK, tl, evals[lane], jj, status, t_reached, nfev, n_done)
        busy[lane] = False


def _solve_range_py(lo, hi, inputs, settings, results):
    """Integrate cases ``lo .. hi-1``, :data:`N_LANES` at a time; outputs into
    ``out[:, i, :]`` through ``MODEL_RECORD``.

    scipy's ``RungeKutta._step_impl`` per case (error norm: see the module
    docstring), with the stages of the cases in the lanes interleaved. ``inputs`` are
    ``(y0, P, data, active, t_samples)``, ``settings`` ``(rtol, atol, max_steps,
    first_step, work slots)``, ``results`` ``(out, status, t_reached, nfev, n_done)``
    (the samples written per case).
    """
    y0, P, data, active, t_samples = inputs
    rtol, atol, max_steps, first_step, nw = settings
    n = N
    K = np.empty((N_LANES, N_EXT, n))
    y = np.empty((N_LANES, n))
    ascale = np.ones((N_LANES, n))
    p = np.empty((N_LANES, max(NP, P.shape[1])))  # NP or more: per-case data (a plan)
    bufs = (K, y, np.empty((N_LANES, n)), np.empty((N_LANES, n)), np.empty((N_LANES, n)),
            np.empty((N_LANES, n)), np.empty((N_LANES, n)), np.empty((N_LANES, n)),
            np.empty((N_LANES, n)), np.empty((N_LANES, n)), ascale, np.empty((7, n)), p,
            np.zeros((N_LANES, nw)))
    y_new, ytmp, f = bufs[2], bufs[4], bufs[6]
    # per lane: case, busy, fresh (the next attempt starts a new step), go (attempts a step
    # in this round), rejected, t, t_new, h, h_abs, min_step, j (next sample), steps,
    # evals, nonfinite (a trial stage was not finite), n_stiff, n_nonstiff
    lanes = (np.zeros(N_LANES, dtype=np.int64), np.zeros(N_LANES, dtype=np.bool_),
             np.zeros(N_LANES, dtype=np.bool_), np.zeros(N_LANES, dtype=np.bool_),
             np.zeros(N_LANES, dtype=np.bool_), np.zeros(N_LANES), np.zeros(N_LANES),
             np.zeros(N_LANES), np.zeros(N_LANES), np.zeros(N_LANES),
             np.zeros(N_LANES, dtype=np.int64), np.zeros(N_LANES, dtype=np.int64),
             np.zeros(N_LANES, dtype=np.int64), np.zeros(N_LANES, dtype=np.bool_),
             np.zeros(N_LANES, dtype=np.int64), np.zeros(N_LANES, dtype=np.int64))
    go, rejected, t, h, h_abs, evals, nonfinite = (lanes[3], lanes[4], lanes[5], lanes[7],
                                                   lanes[8], lanes[12], lanes[13])
    t_bound = t_samples[t_samples.shape[0] - 1]
    nxt = np.int64(lo)  # not a literal: one compiled copy of the callees (see sampled.py)
    while True:
        nxt, n_busy = _start_lanes(nxt, hi, inputs, settings, bufs, lanes, results)
        if n_busy == 0:
            return
        _choose_steps(t_bound, max_steps, f, K, lanes, results)
        # the stages, interleaved across lanes
        for s in range(1, N_STAGES + 1):
            for lane in range(N_LANES):
                if not go[lane]:
                    continue
                ok = _stages(s, lane, t[lane], h[lane], y, y_new, ytmp, K, p, bufs[13])
                evals[lane] += 1
                if not ok:  # a rejected step (see the module docstring)
                    h_abs[lane] *= 0.2
                    rejected[lane] = True
                    nonfinite[lane] = True
                    go[lane] = False
        for lane in range(N_LANES):
            if go[lane]:
                _conclude(lane, t_samples, settings, bufs, lanes, results)


def _solve_chunk_py(inputs, settings, results):
    # np.int64: the same compiled _solve_range as the parallel kernel's (a literal 0
    # would compile a second copy)
    _solve_range(np.int64(0), inputs[0].shape[0], inputs, settings, results)


def _solve_chunk_parallel_py(inputs, settings, results):
    n = inputs[0].shape[0]
    n_blocks = (n + PARALLEL_BLOCK - 1) // PARALLEL_BLOCK
    for b in numba.prange(n_blocks):
        lo = b * PARALLEL_BLOCK
        _solve_range(lo, min(n, lo + PARALLEL_BLOCK), inputs, settings, results)


#: Helper kernels, specialized in this order (each may call the previous ones).
_HELPERS = ("_rms", "_rhs_cold", "_initial_step", "_stages", "_error_norm",
            "_dense_coefficients", "_interpolate", "_apply_step", "_stiff", "_record_step",
            "_start_lanes", "_choose_steps", "_conclude", "_solve_range")
#: Helpers compiled as calls, not inlined: the cold paths, and the kernel itself.
_CALLED = ("_rhs_cold", "_initial_step", "_dense_coefficients", "_start_lanes",
           "_solve_range")


def build_kernels(model, method: str, parallel: bool = False) -> dict:
    """The kernels of ``model`` integrated with ``method``.

    Parameters
    ----------
    model : Model
        The hooks and constants (:class:`bikepark.sim.engines.numba.models.Model`).
    method : {"Tsit5", "RK45", "DOP853"}
    parallel : bool
        Also build the ``numba.prange`` kernel (threads over blocks of cases).

    Returns
    -------
    dict
        ``"serial"`` (and ``"parallel"``): dispatchers with the signature of
        :func:`_solve_chunk_py`: ``(inputs, settings, results)`` as
        :func:`_solve_range_py`'s.
    """
    dense, order, n_stages, A_, B_, C_, E_, E3_, D_ = TABLEAUS[method]
    namespace = dict(globals())
    namespace.update(
        DENSE=dense, ORDER=order, N_STAGES=n_stages, N_EXT=A_.shape[0],
        N_DENSE=D_.shape[0] if dense == 1 else D_.shape[1], A=A_, B=B_, C=C_, E=E_,
        E3=E3_, D=D_, N=model.n_states, NP=model.n_params, STIFF_STOP=model.stiff_stop,
        MODEL_START=model.start, MODEL_RHS=model.rhs, MODEL_WEIGHT=model.weight,
        MODEL_RECORD=model.record, MODEL_DIVERGED=model.diverged,
        finish_case=compiled(finish_case),
    )
    suffix = f"{model.name}_{method}"
    for name in _HELPERS:
        inline = "never" if name in _CALLED else "always"
        namespace[name] = specialize(globals()[f"{name}_py"], namespace, suffix,
                                     inline=inline)
    kernels = {"serial": specialize(_solve_chunk_py, namespace, suffix)}
    if parallel:
        kernels["parallel"] = specialize(_solve_chunk_parallel_py, namespace, suffix,
                                         parallel=True)
    return kernels
