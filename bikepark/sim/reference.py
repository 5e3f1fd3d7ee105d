"""The reference simulator: one case at a time with scipy's DOP853, on two paths.

``method="normalized"`` integrates the paper's closed loop in
``(ln rho, bar_delta, bar_z, bar_v)`` (eq. polar_bicycle_singular with the law
substituted), where error control stays meaningful as ``rho -> 0``. It applies only
to the paper's setting (:attr:`bikepark.sim.case.Case.loop` is ``"normalized"``).

``method="cartesian"`` integrates the physical plant (eq. bicycle_cartesian, the
plant's own wheelbase) with its actuator chain and the controller in the loop:
continuously, the controller's state (for the paper's law the continuous delta,
``docs/numerics.md``, trap 2) integrated with the plant; or under sampled-data control,
piece by piece between the events (samples, command arrivals, ends of rate-limited
ramps), with the actuators' closed forms (``docs/realism.md``): the speed and distance in
closed form, an arc where the steering is constant, DOP853 where it moves. The event
logic and the propagation here are written independently of the compiled engine's
(:mod:`bikepark.sim.engines.numba`, whose moving pieces are Gauss-Legendre collocation);
the two share only the controller, the plant's right-hand side and the actuator's
``hold_response``, so their agreement checks the loop.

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
    control_samples,
    controller_parameters,
    initial_state,
)
from .metrics import CERTIFIED_STATE_RATIO
from .trajectory import TRAJECTORY_COLUMNS, Trajectory, parked_columns

#: Default tolerances of scipy's DOP853 on each path (meet a 1e-6 state error on the
#: benchmark and on winding grids against rtol 1e-12, atol 1e-14; see tests).
DEFAULT_TOLERANCES = {"normalized": (1e-10, 1e-10), "cartesian": (1e-11, 1e-13)}
METHODS = tuple(DEFAULT_TOLERANCES)
#: Default tolerances under sampled control: of DOP853 on the increments of ``theta, x,
#: y`` over a piece where the steering moves (every other piece is a closed form).
SAMPLED_TOLERANCES = (1e-12, 1e-14)
#: Cap on the right-hand-side evaluations of one case of the adaptive paths (continuous
#: control): :data:`MAX_STEPS` DOP853 steps. The sampled path has none.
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
        return [*bicycle.bicycle_rates(s[2], s[3], a, phi, loop.plant.wheelbase), *dxc, dphi,
                da]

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


class _Input:
    """One actuator under sampled control: its hold segment and where its form changes.

    Written for the reference alone (the compiled engine derives the shapes its own way,
    :func:`bikepark.plant.actuators.hold_piece`): on a piece ``[t, t + h]`` with no
    event inside, the applied input is linear (a ramp at the rate limit before the
    segment's corner, a constant after it) or, with a lag, past the corner or without
    one, the lag's exponential ``target + (u(t) - target) e^(-s/tau)``.
    """

    def __init__(self, limit: float, rate: float, lag: float):
        self.limit, self.rate, self.lag = limit, rate, lag
        self.t0 = self.u0 = self.target = 0.0  # actuators start at 0
        self.corner = math.inf  # the segment's corner time (kept after it has passed)

    def value(self, t: float) -> float:
        return actuators.hold_response(self.u0, self.target, self.lag, self.rate,
                                       t - self.t0)[0]

    def hold(self, t: float, command: float) -> float:
        """A command arrives at ``t``: a new segment from the applied value. Returns the
        segment's corner time [s] (inf: none)."""
        u_now = self.value(t)
        self.target = actuators.saturate(command, self.limit)
        self.t0, self.u0 = t, u_now
        self.corner = t + actuators.hold_corner(u_now, self.target, self.lag, self.rate)
        return self.corner

    def shape(self, t: float, h: float):
        """``("linear", u(t), du/dt, tau)`` or ``("lag", u(t), target, tau)`` on
        ``[t, t + h]`` (which side of the corner: decided at the piece's middle)."""
        u, du = actuators.hold_response(self.u0, self.target, self.lag, self.rate,
                                        t - self.t0)
        if math.isfinite(self.corner) and t + 0.5 * h < self.corner:
            return "linear", u, du, self.lag  # the ramp
        if self.lag > 0.0 and u != self.target:
            return "lag", u, self.target, self.lag
        return "linear", u, 0.0, self.lag


def _speed_and_distance(shape, v0, s):
    """``v(s)`` and the signed distance ``S(s) = int_0^s v`` [m/s, m] at the times ``s``
    [s] into a piece, from the acceleration's shape (:meth:`_Input.shape`) and ``v0``.

    Linear: ``a = a0 + j s``, so ``v = v0 + a0 s + j s^2 / 2`` and ``S = v0 s + a0 s^2 / 2
    + j s^3 / 6``. Lag: ``a = A + (a0 - A) e^(-s/tau)``, so ``v = v0 + A s - (a0 - A) tau
    expm1(-s/tau)`` and ``S = v0 s + A s^2 / 2 + (a0 - A) tau^2 (s/tau + expm1(-s/tau))``.
    """
    kind, a0, third, tau = shape
    if kind == "linear":
        return (v0 + a0 * s + 0.5 * third * s * s,
                v0 * s + 0.5 * a0 * s * s + third * s * s * s / 6.0)
    g = a0 - third
    e = np.expm1(-s / tau) if isinstance(s, np.ndarray) else math.expm1(-s / tau)
    return v0 + third * s - g * tau * e, v0 * s + 0.5 * third * s ** 2 + g * tau * (s + tau * e)


def _propagate_piece(wheelbase, accel, steer, state, t, s, rtol, atol):
    """The plant's state at the times ``t + s`` of a piece with no event inside
    (``s[-1]`` its end), as an array of shape (4, len(s)).

    Steering constant: the arc ``theta = theta0 + kappa S``, ``x = x0 + S sinc(kappa S /
    2) cos(theta0 + kappa S / 2)`` (likewise ``y``), ``kappa = tan(phi) / L``; moving
    steering: DOP853 on the increments of ``theta, x, y`` at ``rtol, atol`` with ``v`` in
    closed form (:func:`_speed_and_distance`) and ``phi`` from the actuator's
    :func:`bikepark.plant.actuators.hold_response`.
    """
    from scipy.integrate import solve_ivp

    x0, y0, theta0, v0 = state
    a_shape = accel.shape(t, s[-1])
    v, dist = _speed_and_distance(a_shape, v0, s)
    kind, phi, rate, _ = steer.shape(t, s[-1])
    if kind == "linear" and rate == 0.0:
        kappa = bicycle.bicycle_rates(0.0, 1.0, 0.0, phi, wheelbase)[2]
        half = 0.5 * kappa * dist
        chord = dist * np.sinc(half / math.pi)
        return np.array([x0 + chord * np.cos(theta0 + half), y0 + chord * np.sin(theta0 + half),
                         theta0 + kappa * dist, v])

    def rhs(sigma, d):
        speed = _speed_and_distance(a_shape, v0, float(sigma))[0]
        dx, dy, dth, _ = bicycle.bicycle_rates(float(theta0 + d[0]), speed, 0.0,
                                               steer.value(t + sigma), wheelbase)
        return (dth, dx, dy)

    # the whole piece as the first step: the error control shrinks it where it must
    sol = solve_ivp(rhs, (0.0, s[-1]), [0.0, 0.0, 0.0], method="DOP853", t_eval=s,
                    rtol=rtol, atol=atol, first_step=s[-1])
    if sol.status != 0 or sol.y.shape[1] != len(s):
        raise SimulationError(f"integrator failed at t={t:g}: {sol.message}")
    return np.array([x0 + sol.y[1], y0 + sol.y[2], theta0 + sol.y[0], v])


class _SampledLoop:
    """The Cartesian loop under sampled-data control, piece by piece (:func:`_simulate_sampled`).

    Events, in order at one instant (:meth:`events`): a rate-limited ramp ending (nothing
    changes but the form of the input), the oldest command in flight arriving (a new hold
    segment per input), the controller sampling (measure, update, command; with no dead
    time its command arrives at once). Between two events the inputs are the actuators'
    closed forms and the plant is propagated by :func:`_propagate_piece`: closed forms,
    and DOP853 only where the steering moves; no evaluation cap (the pieces are at most
    ``Ts`` long and smooth).
    """

    def __init__(self, case: Case, rtol: float, atol: float, noise: np.ndarray | None):
        self.case, self.rtol, self.atol, self.noise = case, rtol, atol, noise
        self.loop = _Loop(case)
        self.inputs = {"accel": _Input(*self.loop.accel), "steer": _Input(*self.loop.steer)}
        self.corner = {"accel": math.inf, "steer": math.inf}  # corners still ahead
        self.state = np.array([case.x0, case.y0, case.theta0, case.v0], dtype=float)
        self.xc = None
        self.pending: list[tuple[float, float, float]] = []  # (arrival, a_cmd, phi_cmd)
        self.k_next = 0
        self.n_control = control_samples(case)
        self.cmd = (0.0, 0.0)
        self.t_out = case.times
        self.j_out = 0
        self.rows = {c: [] for c in ("t", "x", "y", "theta", "v", "accel", "steer",
                                     "accel_cmd", "steer_cmd")}

    def due(self, t_event: float, t: float) -> bool:
        return t_event <= t + SAMPLED_MERGE * (1 + t)

    def events(self, t: float) -> None:
        """Everything due at ``t``, until nothing is left (a new segment may end at once)."""
        funcs, p, target = self.loop.funcs, self.loop.p, self.loop.target
        ts, delay = self.case.sensing.sample_time, self.case.plant.delay
        changed = True
        while changed:
            changed = False
            for name in self.corner:
                if self.due(self.corner[name], t):
                    self.corner[name] = math.inf
            while self.pending and self.due(self.pending[0][0], t):
                _, a_c, phi_c = self.pending.pop(0)
                self.corner["accel"] = self.inputs["accel"].hold(t, a_c)
                self.corner["steer"] = self.inputs["steer"].hold(t, phi_c)
                changed = True
            k = self.k_next
            if k < self.n_control and self.due(k * ts, t):
                meas = tuple(self.state + (self.noise[k] if self.noise is not None else 0.0))
                self.xc = (funcs.initial_state(meas, target, p) if k == 0
                           else funcs.update(t, self.xc, meas, target, p))
                self.cmd = funcs.output(t, self.xc, meas, target, p)
                if not all(math.isfinite(c) for c in self.cmd):
                    raise SimulationError(f"controller returned a non-finite command at "
                                          f"t={t:g}")
                self.pending.append((k * ts + delay, self.cmd[0], self.cmd[1]))
                self.k_next = k + 1
                changed = True

    def record(self, tj: float, s) -> bool:
        """Output sample ``tj`` of the state ``s``; True if it is past a bound."""
        rows = self.rows
        rows["t"].append(tj)
        for name, value in zip(("x", "y", "theta", "v"), s, strict=True):
            rows[name].append(value)
        rows["accel"].append(self.inputs["accel"].value(tj))
        rows["steer"].append(self.inputs["steer"].value(tj))
        rows["accel_cmd"].append(self.cmd[0])
        rows["steer_cmd"].append(self.cmd[1])
        self.j_out += 1
        return self.loop.diverged(s[0], s[1], s[3])

    def piece(self, t: float) -> tuple[float, bool]:
        """Propagate to the next event (or the horizon), recording the output samples
        before it; returns its time and whether a sample was past a bound."""
        ts = self.case.sensing.sample_time
        t_next = min(self.k_next * ts if self.k_next < self.n_control else math.inf,
                     self.pending[0][0] if self.pending else math.inf,
                     self.corner["accel"], self.corner["steer"], self.t_out[-1])
        inside = [tj for tj in self.t_out[self.j_out:]
                  if tj < t_next - SAMPLED_MERGE * (1 + t_next)]
        states = _propagate_piece(self.case.plant.wheelbase, self.inputs["accel"],
                                  self.inputs["steer"], self.state, t,
                                  np.array([*inside, t_next]) - t, self.rtol, self.atol)
        if not np.all(np.isfinite(states)):
            raise SimulationError(f"non-finite state at t={t:g}")
        for k, tj in enumerate(inside):
            if self.record(tj, states[:, k]):
                return t_next, True
        self.state = states[:, -1].copy()
        return t_next, False

    def run(self) -> Trajectory:
        """To the horizon or the first output sample past a bound; a case whose state
        passed a bound at a piece's end and whose commands or state then blow up before
        the next output sample stops there, diverged (as the compiled engine's)."""
        t, past, blew_up = 0.0, False, False
        t_out, horizon = self.t_out, self.t_out[-1]
        while True:
            try:
                with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                    self.events(t)  # a non-finite command is caught below
                stop = False
                while self.j_out < len(t_out) and abs(t_out[self.j_out] - t) <= (
                        SAMPLED_MERGE * (1 + t)):  # outputs now, after the events
                    stop = self.record(t_out[self.j_out], self.state)
                if stop or self.j_out >= len(t_out) or t >= horizon:
                    break
                t, stop = self.piece(t)
            except SimulationError:
                if not past:
                    raise
                blew_up = True
                break
            if stop:
                break
            past = past or self.loop.diverged(self.state[0], self.state[1], self.state[3])
        cols = {name: np.asarray(values, dtype=float) for name, values in self.rows.items()}
        traj = _truncate_diverged(self.loop, self.loop.columns(
            cols["t"], cols["x"], cols["y"], cols["theta"], cols["v"], cols["accel"],
            cols["steer"], cols["accel_cmd"], cols["steer_cmd"]))
        traj.diverged = traj.diverged or blew_up
        return traj


#: Event times within ``SAMPLED_MERGE (1 + t)`` of ``t`` are due at ``t`` [-], and output
#: samples that close are recorded after its events (the reference's own constant).
SAMPLED_MERGE = 1e-12


def _simulate_sampled(case: Case, rtol: float, atol: float,
                      noise: np.ndarray | None) -> Trajectory:
    """The Cartesian loop under sampled-data control (:class:`_SampledLoop`)."""
    return _SampledLoop(case, rtol, atol, noise).run()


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
        Tolerances; defaults in :data:`DEFAULT_TOLERANCES` (:data:`SAMPLED_TOLERANCES`
        under sampled control, where they apply to the pieces with moving steering).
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
    d_rtol, d_atol = (SAMPLED_TOLERANCES if case.sensing.sampled
                      else DEFAULT_TOLERANCES[method])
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
