"""The reference simulator: one case at a time with scipy's DOP853, on two paths.

``method="normalized"`` integrates the paper's closed loop in
``(ln rho, bar_delta, bar_z, bar_v)`` (eq. polar_bicycle_singular with the law
substituted), where error control stays meaningful as ``rho -> 0``. It applies only
to the paper's setting (:attr:`bikepark.sim.case.Case.loop` is ``"normalized"``).

``method="cartesian"`` integrates the physical plant (eq. bicycle_cartesian, the
plant's own wheelbase) with its actuator chain and the controller in the loop:
continuously, the controller's state (for the paper's law the continuous delta,
``docs/numerics.md``, trap 2) integrated with the plant; or under sampled-data control,
segment by segment between the events (samples, command arrivals, ends of rate-limited
ramps), with the actuators' closed forms (``docs/realism.md``). The event logic here
is written independently of the compiled engine's (:mod:`bikepark.sim.engines.numba`);
the two share only the controller, the plant and the actuator functions, so their
agreement checks the loop.

The normalized and Cartesian paths share only the law's formulas, not the closed-loop
algebra, so their agreement on the paper's setting checks both.

No I/O and no plotting here: results are numpy arrays in a
:class:`~bikepark.sim.trajectory.Trajectory`.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers import STATE_SLOTS, controller_type
from ..controllers import polar_bicycle as law
from ..controllers.polar_bicycle import closed_loop_normalized
from ..errors import ExcludedSetError, ParameterError, SimulationError
from ..plant import actuators, bicycle
from .case import (
    DIVERGED_RANGE_FACTOR,
    DIVERGED_RANGE_OFFSET,
    DIVERGED_SPEED,
    LOOP_NORMALIZED,
    MAX_STEPS,
    Case,
    InitialState,
    controller_parameters,
    initial_state,
)
from .metrics import CERTIFIED_STATE_RATIO
from .trajectory import TRAJECTORY_COLUMNS, Trajectory, parked_columns

#: Default tolerances of scipy's DOP853 on each path (meet a 1e-6 state error on the
#: benchmark and on winding grids against rtol 1e-12, atol 1e-14; see tests).
DEFAULT_TOLERANCES = {"normalized": (1e-10, 1e-10), "cartesian": (1e-11, 1e-13)}
METHODS = tuple(DEFAULT_TOLERANCES)
#: Cap on the right-hand-side evaluations of one case: :data:`MAX_STEPS` DOP853 steps.
MAX_EVALUATIONS = 12 * MAX_STEPS


class _EvaluationCap(Exception):
    """Raised inside solve_ivp by :class:`_Budget` (caught around it)."""


class _Budget:
    """Counts the right-hand-side evaluations of one case against :data:`MAX_EVALUATIONS`
    (solve_ivp has no such cap, and an event cannot stop it: events are root-found)."""

    def __init__(self, limit: int | None = None):
        self.limit = MAX_EVALUATIONS if limit is None else limit
        self.count = 0
        self.t = 0.0

    def wrap(self, rhs):
        def counted(t, s):
            self.count += 1
            self.t = t
            if self.count > self.limit:
                raise _EvaluationCap
            return rhs(t, s)
        return counted

    def solve(self, rhs, t_span, y0, **options):
        """``solve_ivp(rhs, t_span, y0, method="DOP853", **options)`` under the cap, with
        floating-point warnings off: an overflowing *trial* stage gives an infinite error
        norm, which solve_ivp rejects (the step shrinks by 5), as it should; only
        non-finite accepted samples fail a case."""
        from scipy.integrate import solve_ivp

        try:
            with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                return solve_ivp(self.wrap(rhs), t_span, y0, method="DOP853", **options)
        except _EvaluationCap:
            raise SimulationError(f"integrator failed at t={self.t:.6g}: maximum number of "
                                  f"right-hand-side evaluations ({self.limit}) exceeded "
                                  f"({MAX_STEPS} DOP853 steps)") from None


def _check_initial_rhs(rhs, s0) -> None:
    """Fail at once where the right-hand side is not finite at the initial state: scipy's
    initial step would be NaN there and solve_ivp would loop forever."""
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        f0 = np.asarray(rhs(0.0, np.asarray(s0, dtype=float)), dtype=float)
    if not np.all(np.isfinite(f0)):
        raise SimulationError("integrator failed at t=0: non-finite right-hand side at the "
                              "initial state")


def outputs_from_normalized(case: Case, t, log_rho, bar_delta, bar_z, bar_v, theta_shift=0.0):
    """Build all output columns from a normalized-coordinate solution of the paper's loop.

    Parameters
    ----------
    case : Case
        The case (gains, wheelbase, target).
    t : ndarray
        Sample times [s].
    log_rho, bar_delta, bar_z, bar_v : ndarray
        Normalized states at ``t``.
    theta_shift : float
        Multiple of 2 pi removed from theta (see :class:`InitialState`) [rad].

    Returns
    -------
    Trajectory
    """
    k1, k2, k3, k4, L = case.controller.as_array()
    rho = np.exp(log_rho)
    rho, delta, gamma, v = law.normalized_to_polar(rho, bar_delta, bar_z, bar_v, k1, k2)
    x, y, theta = bicycle.polar_to_cartesian(rho, delta, gamma, case.target)
    accel, varphi = law.feedback_from_normalized(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, L)
    steer = law.steering_angle(varphi)
    cols = {
        "t": np.asarray(t, dtype=float),
        "x": x, "y": y, "theta": theta - theta_shift, "v": v,
        "accel": accel, "steer": steer, "accel_cmd": accel, "steer_cmd": steer,
        "rho": rho, "delta": delta, "gamma": gamma,
        "V": law.clf(rho, bar_delta, bar_z, bar_v),
    }
    return Trajectory(cols)


def parked_trajectory(case: Case) -> Trajectory:
    """The trajectory of a car that starts parked: it stays on the target at rest."""
    t = case.times
    return Trajectory({"t": t, **parked_columns(t, case.target[0], case.target[1],
                                                case.theta0)})


def _check_solution(sol, n_samples: int) -> None:
    if sol.status != 0:
        raise SimulationError(f"integrator failed at t={sol.t[-1] if len(sol.t) else 0.0}: "
                              f"{sol.message}")
    if sol.y.shape[1] != n_samples:
        raise SimulationError(
            f"integrator returned {sol.y.shape[1]} samples, expected {n_samples}"
        )
    if not np.all(np.isfinite(sol.y)):
        raise SimulationError("integrator produced non-finite states")


def certificate_weighted_rhs(t, log_rho, u_delta, u_z, u_v, k1, k2, k3, k4, wheelbase, lam,
                             t_f):
    """The normalized closed loop in the states weighted by Theorem 1's bound.

    ``u = exp(lam min(t, t_f)) (bar_delta, bar_z, bar_v)``: Theorem 1 bounds ``|u|`` by
    ``sqrt(2 V(0))``, so an absolute tolerance on ``u`` is one relative to the bound
    ``exp(-lam t)``, down to ``exp(-lam t_f)`` of it (``docs/numerics.md``, "Theorem 1's
    certificate"). ``ln rho`` is not weighted.

    Parameters
    ----------
    t : float
        Time [s].
    log_rho, u_delta, u_z, u_v : float
        ``ln rho`` [ln m] and the weighted states [1/m], [1/m], [1/s].
    k1, k2, k3, k4, wheelbase : float
        The law's gains and wheelbase L [m] (Theorem 1).
    lam : float
        Theorem 1's rate (:func:`bikepark.controllers.polar_bicycle.guaranteed_rate`) [1/s].
    t_f : float
        End of the weighting's growth [s].

    Returns
    -------
    tuple of float
        The four derivatives.
    """
    w = math.exp(lam * min(t, t_f))
    d0, d1, d2, d3 = closed_loop_normalized(log_rho, u_delta / w, u_z / w, u_v / w, k1, k2,
                                            k3, k4, wheelbase)
    g = lam if t < t_f else 0.0
    return d0, g * u_delta + w * d1, g * u_z + w * d2, g * u_v + w * d3


def certificate_weight_end(lam: float) -> float:
    """``t_f`` [s] of :func:`certificate_weighted_rhs`: ``exp(-lam t_f) =
    CERTIFIED_STATE_RATIO``."""
    return math.log(1.0 / CERTIFIED_STATE_RATIO) / lam


def _simulate_normalized(case: Case, init: InitialState, rtol: float, atol: float) -> Trajectory:
    k1, k2, k3, k4, L = case.controller.as_array()
    lam = law.guaranteed_rate(k1, k2, k3, k4)
    t_f = certificate_weight_end(lam)

    def rhs(tt, s):
        return certificate_weighted_rhs(tt, s[0], s[1], s[2], s[3], k1, k2, k3, k4, L, lam,
                                        t_f)

    t = case.times
    s0 = [math.log(init.rho), init.bar_delta, init.bar_z, init.bar_v]
    _check_initial_rhs(rhs, s0)
    sol = _Budget().solve(rhs, (0.0, t[-1]), s0, t_eval=t, rtol=rtol, atol=atol)
    _check_solution(sol, case.n_samples)
    w = np.exp(lam * np.minimum(t, t_f))
    return outputs_from_normalized(case, t, sol.y[0], sol.y[1] / w, sol.y[2] / w,
                                   sol.y[3] / w, theta_shift=init.theta_shift)


# ---------------------------------------------------------------------------
# The Cartesian loop
# ---------------------------------------------------------------------------


class _Loop:
    """Plant, actuators and controller of one case, in plain Python."""

    def __init__(self, case: Case):
        self.case = case
        self.plant = case.plant
        self.target = case.target
        self.funcs = controller_type(case.controller).functions
        self.p, self.plan_time = controller_parameters(case)
        limits = case.plant.actuator_array()
        self.steer = limits[:3]  # limit, rate, lag
        self.accel = limits[3:]
        _, _, _, _, self.theta_shift = bicycle.initial_polar(case.x0, case.y0, case.theta0,
                                                             case.v0, case.target)
        self.rho0 = math.hypot(case.x0 - case.target[0], case.y0 - case.target[1])

    def plant_rhs(self, x, y, theta, v, a, phi):
        return (v * math.cos(theta), v * math.sin(theta),
                v * math.tan(phi) / self.plant.wheelbase, a)

    def diverged(self, x, y, v) -> bool:
        rho = math.hypot(x - self.target[0], y - self.target[1])
        return (abs(v) > DIVERGED_SPEED
                or rho > DIVERGED_RANGE_FACTOR * self.rho0 + DIVERGED_RANGE_OFFSET)

    def columns(self, t, x, y, theta, v, accel, steer, accel_cmd, steer_cmd) -> dict:
        """The trajectory columns from the sampled plant states and inputs."""
        tx, ty, tth = self.target
        rho = np.hypot(x - tx, y - ty)
        delta = np.unwrap(bicycle.wrap_angle(np.arctan2(-(y - ty), -(x - tx)) - tth))
        gamma = delta - (theta + self.theta_shift) + tth
        V = np.array([self.funcs.lyapunov(r, d, g, s, self.p)
                      for r, d, g, s in zip(rho, delta, gamma, v, strict=True)], dtype=float)
        return {"t": t, "x": x, "y": y, "theta": theta, "v": v, "accel": accel,
                "steer": steer, "accel_cmd": accel_cmd, "steer_cmd": steer_cmd, "rho": rho,
                "delta": delta, "gamma": gamma, "V": V}


def _truncate_diverged(loop: _Loop, cols: dict) -> Trajectory:
    """Cut the columns after the first sample past a divergence bound."""
    for j in range(len(cols["t"])):
        if loop.diverged(cols["x"][j], cols["y"][j], cols["v"][j]):
            return Trajectory({k: v[:j + 1] for k, v in cols.items()}, diverged=True,
                              plan_time=loop.plan_time)
    return Trajectory(cols, plan_time=loop.plan_time)


def _simulate_continuous(case: Case, rtol: float, atol: float) -> Trajectory:
    """The Cartesian loop under continuous control (states: plant, controller slots,
    lagging actuators)."""
    loop = _Loop(case)
    funcs, p, target = loop.funcs, loop.p, loop.target
    s_lim, s_rate, s_lag = loop.steer
    a_lim, a_rate, a_lag = loop.accel

    def inputs(t, s):
        meas = (s[0], s[1], s[2], s[3])
        xc = tuple(s[4:4 + STATE_SLOTS])
        a_cmd, phi_cmd = funcs.output(t, xc, meas, target, p)
        phi = s[8] if s_lag > 0 else actuators.saturate(phi_cmd, s_lim)
        a = s[9] if a_lag > 0 else actuators.saturate(a_cmd, a_lim)
        return a_cmd, phi_cmd, a, phi, xc, meas

    def rhs(t, s):
        a_cmd, phi_cmd, a, phi, xc, meas = inputs(t, s)
        dxc = funcs.derivative(t, xc, meas, target, p)
        dphi = (actuators.lag_derivative(phi, actuators.saturate(phi_cmd, s_lim), s_lag, s_rate)
                if s_lag > 0 else 0.0)
        da = (actuators.lag_derivative(a, actuators.saturate(a_cmd, a_lim), a_lag, a_rate)
              if a_lag > 0 else 0.0)
        return [*loop.plant_rhs(s[0], s[1], s[2], s[3], a, phi), *dxc, dphi, da]

    meas0 = (case.x0, case.y0, case.theta0, case.v0)
    s0 = [*meas0, *funcs.initial_state(meas0, target, p), 0.0, 0.0]
    t = case.times
    _check_initial_rhs(rhs, s0)
    budget = _Budget()
    sol = budget.solve(rhs, (0.0, t[-1]), s0, t_eval=t, rtol=rtol, atol=atol,
                       events=_divergence_event(loop))
    stopped = sol.status == 1
    if sol.status == -1:
        raise SimulationError(f"integrator failed at t={sol.t[-1] if len(sol.t) else 0.0}: "
                              f"{sol.message}")
    if not np.all(np.isfinite(sol.y)):
        raise SimulationError("integrator produced non-finite states")
    if stopped:  # the sample after the divergence, as the compiled engine records it
        sol = _extend_one_sample(sol, rhs, t, rtol, atol, budget)
    states = sol.y
    ins = [inputs(tj, states[:, j]) for j, tj in enumerate(sol.t)]
    a_cmd, phi_cmd, a, phi = (np.array([q[k] for q in ins], dtype=float) for k in range(4))
    cols = loop.columns(sol.t, states[0], states[1], states[2], states[3], a, phi, a_cmd,
                        phi_cmd)
    return _truncate_diverged(loop, cols)


def _divergence_event(loop: _Loop):
    def event(t, s):
        rho = math.hypot(s[0] - loop.target[0], s[1] - loop.target[1])
        return min(DIVERGED_SPEED - abs(s[3]),
                   DIVERGED_RANGE_FACTOR * loop.rho0 + DIVERGED_RANGE_OFFSET - rho)

    event.terminal = True
    return event


def _extend_one_sample(sol, rhs, t, rtol, atol, budget):
    """After a terminal divergence event, integrate on to the next output sample."""
    n = len(sol.t)
    if n >= len(t):
        return sol
    t_event = sol.t_events[0][0]
    y_event = sol.y_events[0][0]
    more = budget.solve(rhs, (t_event, t[n]), y_event, t_eval=[t[n]], rtol=rtol, atol=atol)
    if more.status != 0 or not np.all(np.isfinite(more.y)):
        return sol
    sol.t = np.append(sol.t, more.t)
    sol.y = np.concatenate([sol.y, more.y], axis=1)
    return sol


def _simulate_sampled(case: Case, rtol: float, atol: float,
                      noise: np.ndarray | None) -> Trajectory:
    """The Cartesian loop under sampled-data control, segment by segment.

    Events, in order at one instant: a rate-limited ramp ending (nothing changes but the
    form of the input), the oldest command in flight arriving (a new hold segment per
    input), the controller sampling (measure, update, command). Between two events the
    inputs are the actuators' closed forms and the plant is integrated with DOP853.
    """
    budget = _Budget()

    loop = _Loop(case)
    funcs, p, target = loop.funcs, loop.p, loop.target
    ts = case.sensing.sample_time
    delay = case.plant.delay
    n_control = int(math.floor(case.horizon / ts * (1.0 + 1e-12))) + 1
    t_out = case.times
    horizon = t_out[-1]
    tiny = 1e-12
    # hold segments: (t0, u0, target, lag, rate) per input; actuators start at 0
    seg = {"accel": [0.0, 0.0, 0.0, loop.accel[2], loop.accel[1]],
           "steer": [0.0, 0.0, 0.0, loop.steer[2], loop.steer[1]]}
    limit = {"accel": loop.accel[0], "steer": loop.steer[0]}
    corner = {"accel": math.inf, "steer": math.inf}

    def applied(name, t):
        t0, u0, tgt, lag, rate = seg[name]
        return actuators.hold_response(u0, tgt, lag, rate, t - t0)[0]

    def rhs(t, s):
        return loop.plant_rhs(s[0], s[1], s[2], s[3], applied("accel", t), applied("steer", t))

    state = np.array([case.x0, case.y0, case.theta0, case.v0], dtype=float)
    xc = None
    pending: list[tuple[float, float, float]] = []  # (arrival time, a_cmd, phi_cmd)
    k_next = 0
    cmd = (0.0, 0.0)
    rows = {c: [] for c in ("t", "x", "y", "theta", "v", "accel", "steer", "accel_cmd",
                            "steer_cmd")}

    def record(tj, s):
        rows["t"].append(tj)
        for name, value in zip(("x", "y", "theta", "v"), s, strict=True):
            rows[name].append(value)
        rows["accel"].append(applied("accel", tj))
        rows["steer"].append(applied("steer", tj))
        rows["accel_cmd"].append(cmd[0])
        rows["steer_cmd"].append(cmd[1])

    t = 0.0
    j_out = 0
    while True:
        # events due now, until none is left (a new hold segment may end at once)
        changed = True
        while changed:
            changed = False
            for name in ("accel", "steer"):
                if corner[name] <= t + tiny * (1 + t):
                    corner[name] = math.inf
            while pending and pending[0][0] <= t + tiny * (1 + t):
                _, a_c, phi_c = pending.pop(0)
                for name, u_c in (("accel", a_c), ("steer", phi_c)):
                    u_now = applied(name, t)
                    u_s = actuators.saturate(u_c, limit[name])
                    lag, rate = seg[name][3], seg[name][4]
                    seg[name] = [t, u_now, u_s, lag, rate]
                    corner[name] = t + actuators.hold_corner(u_now, u_s, lag, rate)
                changed = True
            if k_next < n_control and k_next * ts <= t + tiny * (1 + t):
                meas = tuple(state + (noise[k_next] if noise is not None else 0.0))
                xc = (funcs.initial_state(meas, target, p) if k_next == 0
                      else funcs.update(t, xc, meas, target, p))
                cmd = funcs.output(t, xc, meas, target, p)
                if not all(math.isfinite(c) for c in cmd):
                    raise SimulationError(f"controller returned a non-finite command at "
                                          f"t={t:g}")
                pending.append((k_next * ts + delay, cmd[0], cmd[1]))
                k_next += 1
                changed = True
        # outputs at the current instant (after its events)
        while j_out < len(t_out) and abs(t_out[j_out] - t) <= tiny * (1 + t):
            record(t_out[j_out], state)
            j_out += 1
        if j_out > 0 and loop.diverged(rows["x"][-1], rows["y"][-1], rows["v"][-1]):
            break
        if j_out >= len(t_out) or t >= horizon:
            break
        t_next = min(k_next * ts if k_next < n_control else math.inf,
                     pending[0][0] if pending else math.inf, corner["accel"],
                     corner["steer"], horizon)
        inside = [tj for tj in t_out[j_out:] if tj < t_next - tiny * (1 + t_next)]
        sol = budget.solve(rhs, (t, t_next), state, rtol=rtol, atol=atol,
                           t_eval=[*inside, t_next] if inside else [t_next])
        if sol.status != 0 or not np.all(np.isfinite(sol.y)):
            raise SimulationError(f"integrator failed at t={t:g}: {sol.message}")
        stop = False
        for k, tj in enumerate(inside):
            record(tj, sol.y[:, k])
            j_out += 1
            if loop.diverged(rows["x"][-1], rows["y"][-1], rows["v"][-1]):
                stop = True
                break
        if stop:
            break
        state = sol.y[:, -1].copy()
        t = t_next
    cols = {name: np.asarray(values, dtype=float) for name, values in rows.items()}
    return _truncate_diverged(loop, loop.columns(
        cols["t"], cols["x"], cols["y"], cols["theta"], cols["v"], cols["accel"],
        cols["steer"], cols["accel_cmd"], cols["steer_cmd"]))


def simulate(case: Case, method: str | None = None, rtol: float | None = None,
             atol: float | None = None, noise: np.ndarray | None = None) -> Trajectory:
    """Simulate one closed-loop case with scipy's DOP853.

    Parameters
    ----------
    case : Case
        Start, controller, plant, sensing, target, horizon and step.
    method : {"normalized", "cartesian"}, optional
        Integration path (see the module docstring); default the case's own loop.
        ``"normalized"`` needs the paper's setting.
    rtol, atol : float, optional
        Tolerances; defaults in :data:`DEFAULT_TOLERANCES`.
    noise : ndarray, shape (n_control_samples, 4), optional
        Measurement noise of a sampled case (``x, y, theta, v`` per control sample);
        default none.

    Returns
    -------
    Trajectory
        Sampled at ``t = 0, dt, ..., T`` (shorter if the case diverged).

    Raises
    ------
    ExcludedSetError
        If the initial condition is on the excluded set.
    SimulationError
        If the integration fails or produces non-finite values.
    """
    method = case.loop if method is None else method
    if method not in DEFAULT_TOLERANCES:
        raise ParameterError("method", method, f"one of {', '.join(METHODS)}")
    if method == LOOP_NORMALIZED and case.loop != LOOP_NORMALIZED:
        raise ParameterError("method", method, "the normalized path needs the paper's "
                             "setting (its law, the ideal plant, continuous control)")
    d_rtol, d_atol = DEFAULT_TOLERANCES[method]
    rtol = d_rtol if rtol is None else rtol
    atol = d_atol if atol is None else atol
    init = initial_state(case)
    if init.parked:
        return parked_trajectory(case)
    if method == LOOP_NORMALIZED:
        return _simulate_normalized(case, init, rtol, atol)
    if case.sensing.sampled:
        if noise is None and case.sensing.noisy:
            raise ParameterError("noise", None, "a noisy case needs its noise samples")
        return _simulate_sampled(case, rtol, atol, noise)
    return _simulate_continuous(case, rtol, atol)


__all__ = ["DEFAULT_TOLERANCES", "ExcludedSetError", "METHODS", "TRAJECTORY_COLUMNS",
           "outputs_from_normalized", "parked_trajectory", "simulate"]
