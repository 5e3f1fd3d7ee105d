"""The compiled kernel of the Cartesian loop under sampled-data control.

Between two events (a sample ``k Ts``, a command arriving at ``t_k + delay``, the end
of a rate-limited ramp) the plant is open-loop and each applied input is a closed form
(:func:`bikepark.plant.actuators.hold_piece`), so the kernel propagates the state
exactly over each piece (:func:`bikepark.sim.engines.numba.exact.propagate`) instead of
integrating an ODE: no tolerances, no step-size control, no step cap. A piece ends at
the next event or the next output time, whichever comes first; the events are the
sampled loop's own hooks (:func:`bikepark.sim.engines.numba.models._sampled_event`),
applied in their order at one instant, and an output time within
:data:`~bikepark.sim.engines.numba.models.EVENT_MERGE` of an event is recorded after it
(``docs/data.md``: the applied inputs at a sampling instant are the new command's).

The kernel is compiled per controller type from the project's sources
(:func:`bikepark.sim.engines.numba.compiler.compiled`, the controller's functions bound
by :func:`bikepark.sim.engines.numba.models.sampled_bindings`). Semantics:
``docs/realism.md``.
"""

from __future__ import annotations

import math

import numpy as np

from ....plant.actuators import hold_piece
from ...case import DIVERGED_RANGE_FACTOR, DIVERGED_RANGE_OFFSET, DIVERGED_SPEED
from .codes import CODE_DIVERGED, CODE_NONFINITE, CODE_OK, CODE_SKIP, finish_case
from .compiler import compiled
from .exact import MAX_NODES, START_HINT, propagate
from .models import (
    EVENT_MERGE,
    P_ACCEL_LAG,
    P_ACCEL_RATE,
    P_CONTROLLER,
    P_RHO0,
    P_STEER_LAG,
    P_STEER_RATE,
    P_TARGET_X,
    P_TARGET_Y,
    P_WHEELBASE,
    W_ACCEL_T0,
    W_ACCEL_TARGET,
    W_ACCEL_U0,
    W_STEER_T0,
    W_STEER_TARGET,
    W_STEER_U0,
    _diverged,
    _sampled_start,
    controller_bindings,
    controller_tag,
    sampled_bindings,
)

# Placeholders bound per controller type (models.sampled_bindings).
_sampled_event = _sampled_record = None


def _events_due(i, t, t_event, y, P, data, p, w, cp):
    """Apply every event due at ``t`` (within ``EVENT_MERGE``); the next event's time."""
    tiny = EVENT_MERGE * (1.0 + abs(t))
    code = CODE_OK
    while code == CODE_OK and t_event <= t + tiny:
        code, t_event = _sampled_event(i, 0, t, y, P, data, p, w, cp)
    return code, t_event


def _past_bound(y, p):
    """:func:`~bikepark.sim.engines.numba.models._diverged` of the state, called only
    where a test without its ``hypot`` does not rule a bound out already: the speed within
    its bound and the squared distance within a quarter of the squared range bound (a
    margin no rounding crosses). It runs at every event and output sample."""
    dx = y[0, 0] - p[0, P_TARGET_X]
    dy = y[0, 1] - p[0, P_TARGET_Y]
    half_range = 0.5 * (DIVERGED_RANGE_FACTOR * p[0, P_RHO0] + DIVERGED_RANGE_OFFSET)
    if abs(y[0, 3]) <= DIVERGED_SPEED and dx * dx + dy * dy <= half_range * half_range:
        return False
    return _diverged(y, 0, p)


def _piece_inputs(t, h, p, w):
    """Each applied input over ``[t, t + h]``: ``(base, slope, gap, lag)``
    (:func:`bikepark.plant.actuators.hold_piece`), acceleration then steering."""
    a_base, a_slope, a_gap = hold_piece(w[0, W_ACCEL_U0], w[0, W_ACCEL_TARGET],
                                        p[0, P_ACCEL_LAG], p[0, P_ACCEL_RATE],
                                        t - w[0, W_ACCEL_T0], h)
    p_base, p_slope, p_gap = hold_piece(w[0, W_STEER_U0], w[0, W_STEER_TARGET],
                                        p[0, P_STEER_LAG], p[0, P_STEER_RATE],
                                        t - w[0, W_STEER_T0], h)
    return (a_base, a_slope, a_gap, p[0, P_ACCEL_LAG]), (p_base, p_slope, p_gap,
                                                          p[0, P_STEER_LAG])


def _run_case(i, inputs, p, w, y, work, results):
    """Case ``i`` from its start to the horizon or a divergence bound.

    A case stops at the first output sample past a bound (``docs/realism.md``). If its
    state passed one between two output samples and the state or the controller's command
    is no longer finite before the next (unbounded commands blow up within a few
    samples), it stops there as diverged too, its trajectory ending at the last output
    sample."""
    y0, P, data, t_samples = inputs
    out, status, t_reached, pieces, n_done = results
    m = t_samples.shape[0]
    code, t_event = _sampled_start(i, 0, y0, P, data, p, w, y)
    cp = p[0, P_CONTROLLER:]  # the controller's parameters
    t = 0.0
    if code == CODE_OK:
        code, t_event = _events_due(i, t, t_event, y, P, data, p, w, cp)
    if code != CODE_OK:
        finish_case(i, code, t, 0, 0, status, t_reached, pieces, n_done)
        return
    # np.int64: a plain integer from the start, so the calls below are compiled for
    # int64 alone (a literal first would compile a second copy of each callee)
    jj = np.int64(0)
    _sampled_record(i, jj, t_samples[0], y, 0, p, w, out, cp)
    jj += 1
    if _past_bound(y, p):
        finish_case(i, CODE_DIVERGED, t, 0, jj, status, t_reached, pieces, n_done)
        return
    count = np.int64(0)
    hint = np.int64(START_HINT)
    past = False  # the state passed a bound at an event
    while jj < m:
        t_out = t_samples[jj]
        tiny = EVENT_MERGE * (1.0 + abs(t_out))
        event = t_event <= t_out + tiny  # an output that close is recorded after it
        t_end = t_event if event else t_out
        accel, steer = _piece_inputs(t, t_end - t, p, w)
        pieces_now, hint = propagate(t_end - t, y, 0, accel, steer, p[0, P_WHEELBASE], work,
                                     hint)
        count += pieces_now
        t = t_end
        code = CODE_OK
        if not math.isfinite(y[0, 0] + y[0, 1] + y[0, 2] + y[0, 3]):
            code = CODE_NONFINITE
        elif event:  # a piece ending at an output is recorded and checked below
            past = past or _past_bound(y, p)
            code, t_event = _events_due(i, t, t_event, y, P, data, p, w, cp)
        if code != CODE_OK:
            if past and code == CODE_NONFINITE:
                code = CODE_DIVERGED
            finish_case(i, code, t, count, jj, status, t_reached, pieces, n_done)
            return
        if abs(t_out - t) <= tiny:
            _sampled_record(i, jj, t_out, y, 0, p, w, out, cp)
            jj += 1
            if _past_bound(y, p):
                finish_case(i, CODE_DIVERGED, t, count, jj, status, t_reached, pieces,
                            n_done)
                return
    finish_case(i, CODE_OK, t, count, jj, status, t_reached, pieces, n_done)


def _solve_sampled_py(inputs, active, nw, results):
    """Every active case of a chunk (others get ``CODE_SKIP``).

    ``inputs`` are ``(y0, P, data, t_samples)``: starts ``x, y, theta, v``, the
    parameter rows (``models.P_*``), the per-case data (measurement noise) and the output
    times; ``nw`` the work slots per case; ``results`` ``(out, status, t_reached,
    pieces, n_done)``, as :func:`bikepark.sim.engines.numba.integrator._solve_range_py`'s
    with the pieces propagated in place of right-hand-side evaluations.
    """
    y0, P = inputs[0], inputs[1]
    status = results[1]
    p = np.empty((1, P.shape[1]))
    w = np.zeros((1, nw))
    y = np.empty((1, 4))
    work = np.empty((2, MAX_NODES))
    for i in range(y0.shape[0]):
        if not active[i]:
            status[i] = CODE_SKIP
            continue
        _run_case(i, inputs, p, w, y, work, results)


_KERNELS: dict[object, object] = {}


def sampled_kernel(ctype):
    """The compiled kernel of the sampled loop with the controller type ``ctype`` (a
    :class:`~bikepark.controllers.ControllerType`; signature of
    :func:`_solve_sampled_py`)."""
    tag = controller_tag(ctype)
    key = (tag, *controller_bindings(ctype).values())
    if key not in _KERNELS:
        hooks = sampled_bindings(ctype)
        events = compiled(_events_due,
                          bindings={"_sampled_event": hooks["_sampled_event"]}, tag=tag)
        # the per-case loop allocates nothing: compiled without reference counting
        run = compiled(_run_case, inline=False, tag=tag, refcount=False,
                       bindings={"_events_due": events,
                                 "propagate": compiled(propagate),
                                 "_sampled_record": hooks["_sampled_record"]})
        _KERNELS[key] = compiled(_solve_sampled_py, inline=False,
                                 bindings={"_run_case": run}, tag=tag)
    return _KERNELS[key]
