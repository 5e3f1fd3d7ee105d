"""The closed loops of the compiled engine, as hooks: of the integrator
(:mod:`.integrator`) and of the sampled-data kernel (:mod:`.sampled`).

``normalized``
    The paper's closed loop in ``(ln rho, bar_delta, bar_z, bar_v)``
    (:func:`bikepark.controllers.polar_bicycle.closed_loop_normalized`). Its samples
    are the four states; :func:`bikepark.sim.engines.numba.engine.outputs` turns them
    into the output columns afterwards.
``continuous_<controller>``
    The Cartesian plant (true wheelbase) with its actuator chain (saturation; a lag,
    with or without a rate limit) and a controller evaluated on the true state,
    continuously. States: ``x, y, theta, v``, the controller's four state slots, the
    applied steering angle and acceleration (used only where the actuator lags).
The sampled-data loop
    The same plant under sampled-data control: at ``t_k = k Ts`` the controller
    measures (with noise), updates its state and computes a command, which takes effect
    ``delay`` later and is held; each actuator follows its closed form on every hold
    segment (:func:`bikepark.plant.actuators.hold_response`). Its event hooks
    (:func:`_sampled_event`: the samples, the arrivals and the ends of rate-limited
    ramps) drive :mod:`.sampled`, which propagates the plant exactly between them.

The semantics are stated in ``docs/realism.md``. Layouts of the per-case parameters
``P`` and the per-lane work ``w`` are the ``P_*`` and ``W_*`` constants below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ....controllers import STATE_SLOTS, ControllerType
from ....controllers.base import unwrap_to
from ....controllers.polar_bicycle import closed_loop_normalized, guaranteed_rate
from ....plant.actuators import hold_corner, hold_response, lag_derivative, saturate
from ....plant.bicycle import bicycle_rates, wrap_angle
from ...case import DIVERGED_RANGE_FACTOR, DIVERGED_RANGE_OFFSET, DIVERGED_SPEED
from ...metrics import CERTIFIED_STATE_RATIO
from .codes import CODE_NONFINITE, CODE_OK
from .compiler import compiled


@dataclass(frozen=True)
class Model:
    """A closed loop for :func:`bikepark.sim.engines.numba.integrator.build_kernels`."""

    name: str
    n_states: int
    n_params: int
    n_out: int
    start: object
    rhs: object
    weight: object
    record: object
    diverged: object
    #: Hairer's stiffness bound on ``h |lambda|`` that stops a case as stiff (0: no test;
    #: :mod:`.integrator`).
    stiff_stop: float = 0.0


# ---------------------------------------------------------------------------
# The paper's loop in range-normalized coordinates
# ---------------------------------------------------------------------------

#: Parameters of the normalized loop per case: ``k1, k2, k3, k4, L``.
NORMALIZED_PARAMS = 5
#: Stiffness bound of the normalized loop: ``h |lambda|`` above 3 on many steps in a row
#: means the explicit pairs' steps are limited by their stability regions (Tsit5's and
#: Dormand-Prince's reach about 3.3 to 3.5 on the negative real axis). Far starts (the
#: loop's gains grow like rho^2) and starts a few millimetres from the target (like
#: 1/rho^2) get there; ``docs/numerics.md``, "edges of the state space".
NORMALIZED_STIFF_STOP = 3.0


def _normalized_start(i, lane, y0, P, data, p, w, y):
    for k in range(4):
        y[lane, k] = y0[i, k]
    for k in range(NORMALIZED_PARAMS):
        p[lane, k] = P[i, k]
    return CODE_OK


def _normalized_rhs(t, y, lane, p, w, K, row):
    """``K[lane, row] = closed_loop_normalized(y[lane])``; False if not finite.

    Indices rather than array views: numba reference-counts views, and that cost per
    stage is comparable to the law itself.
    """
    a, b, c, d = closed_loop_normalized(y[lane, 0], y[lane, 1], y[lane, 2], y[lane, 3],
                                        p[lane, 0], p[lane, 1], p[lane, 2], p[lane, 3],
                                        p[lane, 4])
    K[lane, row, 0] = a
    K[lane, row, 1] = b
    K[lane, row, 2] = c
    K[lane, row, 3] = d
    return math.isfinite(a + b + c + d)


def _normalized_weight(t, y, y_new, lane, p, ascale):
    """``1 / max(1, rho)`` over the step: the stored x, y, theta, v carry rho times the
    errors of the normalized states (``docs/numerics.md``, "error weights").

    The absolute tolerance of ``bar_delta, bar_z, bar_v`` follows Theorem 1's bound
    ``exp(-lam t)`` on their size, down to :data:`CERTIFIED_STATE_RATIO` of it: the
    error is controlled relative to the bound, which is what the certificate compares V
    with (``docs/numerics.md``, "Theorem 1's certificate"). ``ln rho``'s absolute
    tolerance is already relative on rho.
    """
    lam = guaranteed_rate(p[lane, 0], p[lane, 1], p[lane, 2], p[lane, 3])
    g = max(CERTIFIED_STATE_RATIO, math.exp(-lam * t))
    ascale[lane, 1] = g
    ascale[lane, 2] = g
    ascale[lane, 3] = g
    return 1.0 / max(1.0, math.exp(max(y[lane, 0], y_new[lane, 0])))


def _normalized_record(i, jj, t, ys, lane, p, w, out):
    for k in range(4):
        out[k, i, jj] = ys[lane, k]


def _never_diverged(y, lane, p):
    return False


# ---------------------------------------------------------------------------
# The Cartesian loop: plant, actuators, controller
# ---------------------------------------------------------------------------

# Per-case parameters P[i] (and per-lane p[lane]) of the Cartesian loops.
P_WHEELBASE, P_STEER_LIMIT, P_STEER_RATE, P_STEER_LAG = 0, 1, 2, 3
P_ACCEL_LIMIT, P_ACCEL_RATE, P_ACCEL_LAG, P_DELAY, P_SAMPLE_TIME = 4, 5, 6, 7, 8
P_TARGET_X, P_TARGET_Y, P_TARGET_THETA, P_THETA_SHIFT, P_RHO0 = 9, 10, 11, 12, 13
P_QUEUE, P_N_SAMPLES, P_NOISY = 14, 15, 16
#: First of the controller's own parameters (``p`` of the controller's functions).
P_CONTROLLER = 17

# Per-lane work slots w[lane] of the Cartesian loops.
W_XC = 0  # the controller's state, STATE_SLOTS slots
W_NEXT_SAMPLE = 4  # index k of the next sampling instant
W_NEXT_ARRIVAL = 5  # index of the next command to take effect
W_STEER_T0, W_STEER_U0, W_STEER_TARGET, W_STEER_CORNER = 6, 7, 8, 9  # hold segment
W_ACCEL_T0, W_ACCEL_U0, W_ACCEL_TARGET, W_ACCEL_CORNER = 10, 11, 12, 13
W_ACCEL_CMD, W_STEER_CMD = 14, 15  # the latest command computed
W_DELTA = 16  # delta of the previous output sample (to unwrap it)
W_QUEUE = 17  # commands in flight: (a, phi) per slot, P_QUEUE slots
#: Work slots before the command queue.
N_WORK_FIXED = W_QUEUE

# Continuous-loop state layout: x, y, theta, v, the controller's slots, phi, a.
S_XC = 4
S_STEER = S_XC + STATE_SLOTS
S_ACCEL = S_STEER + 1
N_CONTINUOUS = S_ACCEL + 1

# Placeholders bound per controller type (compiled(..., bindings=...)).
CTRL_INITIAL = CTRL_UPDATE = CTRL_DERIVATIVE = CTRL_OUTPUT = CTRL_LYAPUNOV = None


def _state_tuple(w, lane, off):
    return (w[lane, off], w[lane, off + 1], w[lane, off + 2], w[lane, off + 3])


def _diverged(y, lane, p):
    rho = math.hypot(y[lane, 0] - p[lane, P_TARGET_X], y[lane, 1] - p[lane, P_TARGET_Y])
    return (abs(y[lane, 3]) > DIVERGED_SPEED
            or rho > DIVERGED_RANGE_FACTOR * p[lane, P_RHO0] + DIVERGED_RANGE_OFFSET)


def _record_common(i, jj, t, x, y, theta, v, accel, steer, accel_cmd, steer_cmd, lane, p, w,
                   out, cp):
    """The twelve output columns of a Cartesian loop's sample (``cp``: the controller's
    parameters, ``p[lane, P_CONTROLLER:]``)."""
    tx = p[lane, P_TARGET_X]
    ty = p[lane, P_TARGET_Y]
    tth = p[lane, P_TARGET_THETA]
    rho = math.hypot(x - tx, y - ty)
    delta = wrap_angle(math.atan2(-(y - ty), -(x - tx)) - tth)
    if jj > 0:
        delta = unwrap_to(delta, w[lane, W_DELTA])
    w[lane, W_DELTA] = delta
    gamma = delta - (theta + p[lane, P_THETA_SHIFT]) + tth
    out[0, i, jj] = x
    out[1, i, jj] = y
    out[2, i, jj] = theta
    out[3, i, jj] = v
    out[4, i, jj] = accel
    out[5, i, jj] = steer
    out[6, i, jj] = accel_cmd
    out[7, i, jj] = steer_cmd
    out[8, i, jj] = rho
    out[9, i, jj] = delta
    out[10, i, jj] = gamma
    out[11, i, jj] = CTRL_LYAPUNOV(rho, delta, gamma, v, cp)


def _load_case(i, lane, y0, P, p, y):
    for k in range(p.shape[1]):
        p[lane, k] = P[i, k]
    for k in range(4):
        y[lane, k] = y0[i, k]


# -- continuous control --------------------------------------------------------------


def _continuous_start(i, lane, y0, P, data, p, w, y):
    _load_case(i, lane, y0, P, p, y)
    meas = (y[lane, 0], y[lane, 1], y[lane, 2], y[lane, 3])
    target = (p[lane, P_TARGET_X], p[lane, P_TARGET_Y], p[lane, P_TARGET_THETA])
    xc = CTRL_INITIAL(meas, target, p[lane, P_CONTROLLER:])
    for k in range(STATE_SLOTS):
        y[lane, S_XC + k] = xc[k]
    y[lane, S_STEER] = 0.0
    y[lane, S_ACCEL] = 0.0
    return CODE_OK


def _continuous_inputs(t, y, lane, p):
    """``(a_cmd, phi_cmd, a, phi, xc')`` of the continuous loop at state ``y[lane]``."""
    meas = (y[lane, 0], y[lane, 1], y[lane, 2], y[lane, 3])
    target = (p[lane, P_TARGET_X], p[lane, P_TARGET_Y], p[lane, P_TARGET_THETA])
    xc = (y[lane, S_XC], y[lane, S_XC + 1], y[lane, S_XC + 2], y[lane, S_XC + 3])
    cp = p[lane, P_CONTROLLER:]
    a_cmd, phi_cmd = CTRL_OUTPUT(t, xc, meas, target, cp)
    dxc = CTRL_DERIVATIVE(t, xc, meas, target, cp)
    phi = saturate(phi_cmd, p[lane, P_STEER_LIMIT])
    if p[lane, P_STEER_LAG] > 0.0:
        phi = y[lane, S_STEER]
    a = saturate(a_cmd, p[lane, P_ACCEL_LIMIT])
    if p[lane, P_ACCEL_LAG] > 0.0:
        a = y[lane, S_ACCEL]
    return a_cmd, phi_cmd, a, phi, dxc


def _continuous_rhs(t, y, lane, p, w, K, row):
    a_cmd, phi_cmd, a, phi, dxc = _continuous_inputs(t, y, lane, p)
    K[lane, row, 0], K[lane, row, 1], K[lane, row, 2], K[lane, row, 3] = bicycle_rates(
        y[lane, 2], y[lane, 3], a, phi, p[lane, P_WHEELBASE])
    for k in range(STATE_SLOTS):
        K[lane, row, S_XC + k] = dxc[k]
    dphi = 0.0
    lag = p[lane, P_STEER_LAG]
    if lag > 0.0:
        dphi = lag_derivative(phi, saturate(phi_cmd, p[lane, P_STEER_LIMIT]), lag,
                              p[lane, P_STEER_RATE])
    da = 0.0
    lag = p[lane, P_ACCEL_LAG]
    if lag > 0.0:
        da = lag_derivative(a, saturate(a_cmd, p[lane, P_ACCEL_LIMIT]), lag,
                            p[lane, P_ACCEL_RATE])
    K[lane, row, S_STEER] = dphi
    K[lane, row, S_ACCEL] = da
    acc = 0.0
    for k in range(N_CONTINUOUS):
        acc += K[lane, row, k]
    return math.isfinite(acc)


def _unit_weight(t, y, y_new, lane, p, ascale):
    return 1.0


def _continuous_record(i, jj, t, ys, lane, p, w, out):
    a_cmd, phi_cmd, a, phi, dxc = _continuous_inputs(t, ys, lane, p)
    _record_common(i, jj, t, ys[lane, 0], ys[lane, 1], ys[lane, 2], ys[lane, 3], a, phi,
                   a_cmd, phi_cmd, lane, p, w, out, p[lane, P_CONTROLLER:])


# -- sampled-data control ------------------------------------------------------------

#: Events closer than ``EVENT_MERGE (1 + |t|)`` to the current time are applied now, and
#: output samples that close to an event are recorded after it [-]: an event time and a
#: sample time computed in different ways may differ by a few ulps.
EVENT_MERGE = 1e-12


def _applied(t, lane, p, w):
    """Applied ``(a, phi)`` at ``t`` from the current hold segments."""
    a, _ = hold_response(w[lane, W_ACCEL_U0], w[lane, W_ACCEL_TARGET], p[lane, P_ACCEL_LAG],
                         p[lane, P_ACCEL_RATE], t - w[lane, W_ACCEL_T0])
    phi, _ = hold_response(w[lane, W_STEER_U0], w[lane, W_STEER_TARGET],
                           p[lane, P_STEER_LAG], p[lane, P_STEER_RATE],
                           t - w[lane, W_STEER_T0])
    return a, phi


def _sampled_start(i, lane, y0, P, data, p, w, y):
    """Load case ``i``; its first event (the first sample) is at 0."""
    _load_case(i, lane, y0, P, p, y)
    for k in range(w.shape[1]):
        w[lane, k] = 0.0
    # actuators start at 0 (straight wheels, no acceleration) until a command arrives
    w[lane, W_STEER_CORNER] = math.inf
    w[lane, W_ACCEL_CORNER] = math.inf
    return CODE_OK, 0.0


def _next_event(lane, p, w):
    ts = p[lane, P_SAMPLE_TIME]
    t_sample = w[lane, W_NEXT_SAMPLE] * ts
    if w[lane, W_NEXT_SAMPLE] >= p[lane, P_N_SAMPLES]:
        t_sample = math.inf
    t_arrival = math.inf
    if w[lane, W_NEXT_ARRIVAL] < w[lane, W_NEXT_SAMPLE]:
        t_arrival = w[lane, W_NEXT_ARRIVAL] * ts + p[lane, P_DELAY]
    return min(t_sample, t_arrival, w[lane, W_STEER_CORNER], w[lane, W_ACCEL_CORNER])


def _arrive(t, tiny, lane, p, w):
    """The next command in flight takes effect at ``t`` if it is due: a new hold segment
    per input."""
    ts = p[lane, P_SAMPLE_TIME]
    if (w[lane, W_NEXT_ARRIVAL] < w[lane, W_NEXT_SAMPLE]
            and w[lane, W_NEXT_ARRIVAL] * ts + p[lane, P_DELAY] <= t + tiny):
        k = int(w[lane, W_NEXT_ARRIVAL])
        slot = W_QUEUE + 2 * (k % int(p[lane, P_QUEUE]))
        a_now, phi_now = _applied(t, lane, p, w)
        a_target = saturate(w[lane, slot], p[lane, P_ACCEL_LIMIT])
        phi_target = saturate(w[lane, slot + 1], p[lane, P_STEER_LIMIT])
        w[lane, W_ACCEL_T0] = t
        w[lane, W_ACCEL_U0] = a_now
        w[lane, W_ACCEL_TARGET] = a_target
        w[lane, W_ACCEL_CORNER] = t + hold_corner(a_now, a_target, p[lane, P_ACCEL_LAG],
                                                  p[lane, P_ACCEL_RATE])
        w[lane, W_STEER_T0] = t
        w[lane, W_STEER_U0] = phi_now
        w[lane, W_STEER_TARGET] = phi_target
        w[lane, W_STEER_CORNER] = t + hold_corner(phi_now, phi_target, p[lane, P_STEER_LAG],
                                                  p[lane, P_STEER_RATE])
        w[lane, W_NEXT_ARRIVAL] = k + 1


def _sampled_event(i, lane, t, y, P, data, p, w, cp):
    """Everything due at ``t``: ramps ending, commands arriving, the controller sampling,
    and (without dead time) the command just computed arriving, in that order (``cp``:
    the controller's parameters, ``p[lane, P_CONTROLLER:]``, a view made once per
    case)."""
    tiny = EVENT_MERGE * (1.0 + abs(t))
    ts = p[lane, P_SAMPLE_TIME]
    queue = int(p[lane, P_QUEUE])
    if w[lane, W_STEER_CORNER] <= t + tiny:
        w[lane, W_STEER_CORNER] = math.inf
    if w[lane, W_ACCEL_CORNER] <= t + tiny:
        w[lane, W_ACCEL_CORNER] = math.inf
    _arrive(t, tiny, lane, p, w)
    # the controller samples
    if (w[lane, W_NEXT_SAMPLE] < p[lane, P_N_SAMPLES]
            and w[lane, W_NEXT_SAMPLE] * ts <= t + tiny):
        k = int(w[lane, W_NEXT_SAMPLE])
        x = y[lane, 0]
        yy = y[lane, 1]
        theta = y[lane, 2]
        v = y[lane, 3]
        if p[lane, P_NOISY] > 0.0:
            x += data[i, 4 * k]
            yy += data[i, 4 * k + 1]
            theta += data[i, 4 * k + 2]
            v += data[i, 4 * k + 3]
        meas = (x, yy, theta, v)
        target = (p[lane, P_TARGET_X], p[lane, P_TARGET_Y], p[lane, P_TARGET_THETA])
        if k == 0:
            xc = CTRL_INITIAL(meas, target, cp)
        else:
            xc = CTRL_UPDATE(t, _state_tuple(w, lane, W_XC), meas, target, cp)
        for s in range(STATE_SLOTS):
            w[lane, W_XC + s] = xc[s]
        a_cmd, phi_cmd = CTRL_OUTPUT(t, xc, meas, target, cp)
        if not (math.isfinite(a_cmd) and math.isfinite(phi_cmd)):
            return CODE_NONFINITE, t
        slot = W_QUEUE + 2 * (k % queue)
        w[lane, slot] = a_cmd
        w[lane, slot + 1] = phi_cmd
        w[lane, W_ACCEL_CMD] = a_cmd
        w[lane, W_STEER_CMD] = phi_cmd
        w[lane, W_NEXT_SAMPLE] = k + 1
        # with no dead time the command takes effect now: here, rather than in a second
        # call of this hook at the same instant (the same operations in the same order)
        _arrive(t, tiny, lane, p, w)
    return CODE_OK, _next_event(lane, p, w)


def _sampled_record(i, jj, t, ys, lane, p, w, out, cp):
    a, phi = _applied(t, lane, p, w)
    _record_common(i, jj, t, ys[lane, 0], ys[lane, 1], ys[lane, 2], ys[lane, 3], a, phi,
                   w[lane, W_ACCEL_CMD], w[lane, W_STEER_CMD], lane, p, w, out, cp)


# ---------------------------------------------------------------------------
# Building the models
# ---------------------------------------------------------------------------

_MODELS: dict[object, Model] = {}


def normalized_model() -> Model:
    """The paper's loop in range-normalized coordinates (four states, four outputs)."""
    if "normalized" not in _MODELS:
        _MODELS["normalized"] = Model(
            "normalized", 4, NORMALIZED_PARAMS, 4, compiled(_normalized_start),
            compiled(_normalized_rhs), compiled(_normalized_weight),
            compiled(_normalized_record), compiled(_never_diverged),
            stiff_stop=NORMALIZED_STIFF_STOP)
    return _MODELS["normalized"]


#: The controller functions the loops call, by the placeholder each is bound to.
CONTROLLER_FUNCTIONS = (("CTRL_INITIAL", "initial_state"), ("CTRL_UPDATE", "update"),
                        ("CTRL_DERIVATIVE", "derivative"), ("CTRL_OUTPUT", "output"),
                        ("CTRL_LYAPUNOV", "lyapunov"))


def controller_bindings(ctype: ControllerType) -> dict:
    """The controller's functions, each compiled as its own function (called, not
    inlined: the law is large, and inlining it at every call site of the loop's hooks
    costs minutes of compile time for no measurable speed), as the bindings of the
    hooks' placeholders ``CTRL_*``."""
    funcs = ctype.functions
    return {name: compiled(getattr(funcs, attr), inline=False)
            for name, attr in CONTROLLER_FUNCTIONS}


def check_controller(ctype: ControllerType) -> None:
    """Compile the functions of ``ctype`` for the argument types the loops call them
    with (``meas``, ``target``, ``xc`` tuples of floats, ``p`` a 1-D float array) and
    check what they return: a state tuple of :data:`STATE_SLOTS` numbers, ``(a, phi)``,
    a number ``V``.

    Raises
    ------
    PluginError
        ``controller 'NAME': module.function cannot be compiled by numba: <reason>`` (or
        returns what the loops cannot use), one line.
    """
    import numba
    import numpy as np
    from numba.core import types as nt

    from ....errors import PluginError

    f64 = nt.float64
    xc, meas, target = (nt.UniTuple(f64, STATE_SLOTS), nt.UniTuple(f64, 4),
                        nt.UniTuple(f64, 3))
    p = numba.typeof(np.zeros(2))
    state = (f64, xc, meas, target, p)
    calls = {"initial_state": ((meas, target, p), STATE_SLOTS),
             "update": (state, STATE_SLOTS), "derivative": (state, STATE_SLOTS),
             "output": (state, 2), "lyapunov": ((f64, f64, f64, f64, p), 0)}
    for _, attr in CONTROLLER_FUNCTIONS:
        func = getattr(ctype.functions, attr)
        where = f"controller {ctype.name!r}: {func.__module__}.{attr}"
        args, n_out = calls[attr]
        try:
            dispatcher = compiled(func, inline=False)
            dispatcher.compile(args)
            returned = dispatcher.overloads[args].signature.return_type
        except Exception as exc:
            raise PluginError(f"{where} cannot be compiled by numba: {_reason(exc)}") from None
        if n_out == 0:
            ok = isinstance(returned, (nt.Float, nt.Integer))
            wanted = "a number"
        else:
            ok = (isinstance(returned, nt.BaseTuple) and len(returned) == n_out
                  and all(isinstance(r, (nt.Float, nt.Integer)) for r in returned))
            wanted = f"a tuple of {n_out} numbers"
        if not ok:
            raise PluginError(f"{where} returns {returned}, not {wanted}")


def _reason(exc: Exception) -> str:
    """The informative line of a numba error (its messages span many lines)."""
    import re

    text = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    skip = ("Failed in ", "During:", "File ", "Resolution failure", "- Resolution",
            "Rewrite", "The above", "See ", "This error may")
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith(skip) and not line.startswith(("^", "<")):
            return line[:300]
    return type(exc).__name__


def controller_tag(ctype: ControllerType) -> str:
    """The name part of the kernels of ``ctype``: its name, and for a type outside
    bikepark a digest of its module's name, so two plugins of one name keep apart in
    the compile cache."""
    module = ctype.functions.__name__
    if module.startswith("bikepark."):
        return ctype.name
    import hashlib

    return f"{ctype.name}_{hashlib.sha256(module.encode()).hexdigest()[:8]}"


def cartesian_params(ctype: ControllerType) -> int:
    """Parameters per case of the Cartesian loops with ``ctype``, at least (a
    controller with per-case data, a plan, makes the rows longer)."""
    return P_CONTROLLER + len(ctype.parameters)


def _functions_key(ctype: ControllerType) -> tuple:
    """The functions a model of ``ctype`` binds (a reloaded plugin gets new ones)."""
    return tuple(getattr(ctype.functions, attr) for _, attr in CONTROLLER_FUNCTIONS)


def continuous_model(ctype: ControllerType) -> Model:
    """The Cartesian loop with the controller type ``ctype`` under continuous control."""
    tag = controller_tag(ctype)
    key = (f"continuous_{tag}", _functions_key(ctype))
    if key in _MODELS:
        return _MODELS[key]
    bindings = controller_bindings(ctype)

    def bound(func, inline=False):
        return compiled(func, inline=inline, bindings=bindings, tag=tag)

    # Only the right-hand side is inlined into the integrator (it runs at every stage);
    # the other hooks run once per sample and are calls, which keeps compile times down.
    inputs = bound(_continuous_inputs)
    model = Model(key[0], N_CONTINUOUS, cartesian_params(ctype), 12,
                  start=bound(_continuous_start),
                  rhs=compiled(_continuous_rhs, bindings={"_continuous_inputs": inputs},
                               tag=tag),
                  weight=compiled(_unit_weight),
                  record=compiled(_continuous_record, inline=False,
                                  bindings={"_continuous_inputs": inputs,
                                            "_record_common": bound(_record_common)},
                                  tag=tag),
                  diverged=compiled(_diverged))
    _MODELS[key] = model
    return model


def sampled_bindings(ctype: ControllerType) -> dict:
    """The sampled loop's hooks with the controller type ``ctype``: the bindings of
    :mod:`.sampled`'s kernel. Each is compiled once as a function of its own and called
    (inlined at every site, they made the kernel slow to compile), without reference
    counting: a call with arrays otherwise costs an atomic increment and decrement per
    array, which at a few calls per sample is a sixth of the kernel's time."""
    tag = controller_tag(ctype)
    bindings = controller_bindings(ctype)
    record_common = compiled(_record_common, bindings=bindings, tag=tag)
    return {"_sampled_event": compiled(_sampled_event, inline=False, refcount=False,
                                       bindings=bindings, tag=tag),
            "_sampled_record": compiled(_sampled_record, inline=False, refcount=False,
                                        bindings={"_record_common": record_common},
                                        tag=tag)}


def queue_slots(delay: float, sample_time: float) -> int:
    """Slots of the command queue for a dead time ``delay`` at period ``sample_time``."""
    return int(math.floor(delay / sample_time)) + 2


def work_size(queue: int) -> int:
    """Per-lane work slots of the Cartesian loops with ``queue`` command slots."""
    return N_WORK_FIXED + 2 * queue
