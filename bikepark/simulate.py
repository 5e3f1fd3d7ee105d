"""Closed-loop simulation of one case, on two independent integration paths.

``method="normalized"`` (default) integrates the closed loop in
``(ln rho, bar_delta, bar_z, bar_v)`` (eq. polar_bicycle_singular with the law
substituted), where error control stays meaningful as ``rho -> 0``.
``method="cartesian"`` integrates the physical plant (eq. bicycle_cartesian)
with the printed law (``a`` from eq. acceleration_first, ``phi = arctan(varphi)``
from eq. steering_1) in the loop, carrying delta as a fifth state so it stays
continuous when the car winds around the target. The two share only the law's
formulas, not the closed-loop algebra, so their agreement checks both.

No I/O and no plotting here: results are numpy arrays in a :class:`Trajectory`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import law, model
from .errors import ExcludedSetError, ParameterError, SimulationError

#: Output columns of a trajectory, in order.
TRAJECTORY_COLUMNS = (
    "t", "x", "y", "theta", "v", "accel", "steer", "rho", "delta", "gamma", "V",
)

#: Default tolerances of scipy's DOP853 on each path (meet a 1e-6 state error on the
#: benchmark and on winding grids against rtol 1e-12, atol 1e-14; see tests).
DEFAULT_TOLERANCES = {"normalized": (1e-10, 1e-10), "cartesian": (1e-11, 1e-13)}


@dataclass(frozen=True)
class Case:
    """One closed-loop experiment.

    Parameters
    ----------
    x0, y0 : float
        Initial position [m].
    theta0 : float
        Initial heading [rad].
    v0 : float
        Initial velocity [m/s].
    gains : Gains
        Gains k1..k4 (validated by :class:`bikepark.law.Gains`).
    wheelbase : float
        Wheelbase L [m], > 0.
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    horizon : float
        Horizon T [s], > 0 and a multiple of ``dt``.
    dt : float
        Output step [s], ``0 < dt <= T``.
    """

    x0: float
    y0: float
    theta0: float
    v0: float
    gains: law.Gains
    wheelbase: float = 4.5
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    horizon: float = 20.0
    dt: float = 0.01
    n_samples: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "theta0", "v0"):
            object.__setattr__(self, name, law.check_finite(name, getattr(self, name)))
        if not isinstance(self.gains, law.Gains):
            raise ParameterError("gains", self.gains, "must be a bikepark.law.Gains")
        object.__setattr__(self, "wheelbase", law.check_wheelbase(self.wheelbase))
        if len(self.target) != 3:
            raise ParameterError(
                "target", self.target,
                f"expected 3 values (x, y, theta), received {len(self.target)}",
            )
        target = tuple(
            law.check_finite(f"target.{k}", v)
            for k, v in zip(("x", "y", "theta"), self.target, strict=True)
        )
        object.__setattr__(self, "target", target)
        horizon = law.check_finite("horizon", self.horizon)
        dt = law.check_finite("dt", self.dt)
        if not horizon > 0:
            raise ParameterError("horizon", horizon, "horizon T > 0")
        if not dt > 0:
            raise ParameterError("dt", dt, "dt > 0")
        if dt > horizon:
            raise ParameterError("dt", dt, f"dt <= horizon ({horizon})")
        steps = round(horizon / dt)
        if abs(steps * dt - horizon) > 1e-9 * horizon:
            raise ParameterError("dt", dt, f"horizon ({horizon}) must be a multiple of dt")
        object.__setattr__(self, "horizon", horizon)
        object.__setattr__(self, "dt", dt)
        object.__setattr__(self, "n_samples", steps + 1)

    @property
    def times(self) -> np.ndarray:
        """Output times ``0, dt, ..., T`` [s]."""
        return np.arange(self.n_samples) * self.dt


@dataclass(frozen=True)
class InitialState:
    """A case's initial condition in polar and range-normalized coordinates.

    ``parked`` is true for a car on the target, aligned and at rest; the
    normalized coordinates are then undefined (NaN) and the car stays put.
    ``theta_shift`` is the multiple of 2 pi to subtract from
    ``delta - gamma + theta*`` so that the output theta starts at ``theta0``.
    """

    rho: float
    delta: float
    gamma: float
    v: float
    bar_delta: float
    bar_z: float
    bar_v: float
    parked: bool
    theta_shift: float


def excluded_message(case: Case) -> str:
    """Why ``case`` starts on the excluded set (the message of :class:`ExcludedSetError`)."""
    return ("initial condition on the excluded set {rho = 0}: the car is on the target "
            f"(x0={case.x0}, y0={case.y0}) but not aligned and at rest "
            f"(theta0={case.theta0}, theta*={case.target[2]}, v0={case.v0}); the law is "
            "undefined there")


def initial_state(case: Case) -> InitialState:
    """Polar and range-normalized initial state of ``case``.

    Raises
    ------
    ExcludedSetError
        If ``rho0 = 0`` and the car is not aligned and at rest.
    """
    kind, *polar = model.initial_polar(case.x0, case.y0, case.theta0, case.v0, case.target)
    rho, delta, gamma, shift = (float(c) for c in polar)
    if kind == model.KIND_PARKED:
        nan = float("nan")
        return InitialState(0.0, 0.0, 0.0, 0.0, nan, nan, nan, True, shift)
    if kind == model.KIND_EXCLUDED:
        raise ExcludedSetError(excluded_message(case))
    k1, k2 = case.gains.k1, case.gains.k2
    _, bd, bz, bv = law.polar_to_normalized(rho, delta, gamma, case.v0, k1, k2)
    return InitialState(rho, delta, gamma, case.v0, float(bd), float(bz), float(bv), False, shift)


@dataclass
class Trajectory:
    """A sampled closed-loop trajectory: one numpy array per column.

    Columns are :data:`TRAJECTORY_COLUMNS`: ``t`` [s], ``x, y`` [m], ``theta``
    [rad] (continuous), ``v`` [m/s], ``accel`` a [m/s^2], ``steer`` phi [rad],
    ``rho`` [m], ``delta`` [rad] (continuous), ``gamma`` [rad], ``V`` [-] (CLF).
    """

    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"])

    def to_pandas(self):
        """The trajectory as a :class:`pandas.DataFrame` (pandas imported lazily)."""
        import pandas as pd

        return pd.DataFrame({c: self.columns[c] for c in TRAJECTORY_COLUMNS})


def outputs_from_normalized(case: Case, t, log_rho, bar_delta, bar_z, bar_v, theta_shift=0.0):
    """Build all output columns from a normalized-coordinate solution.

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
    k1, k2, k3, k4 = case.gains.as_tuple()
    L = case.wheelbase
    rho = np.exp(log_rho)
    rho, delta, gamma, v = law.normalized_to_polar(rho, bar_delta, bar_z, bar_v, k1, k2)
    x, y, theta = model.polar_to_cartesian(rho, delta, gamma, case.target)
    accel, varphi = law.feedback_from_normalized(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, L)
    cols = {
        "t": np.asarray(t, dtype=float),
        "x": x, "y": y, "theta": theta - theta_shift, "v": v,
        "accel": accel, "steer": law.steering_angle(varphi),
        "rho": rho, "delta": delta, "gamma": gamma,
        "V": law.clf(rho, bar_delta, bar_z, bar_v),
    }
    return Trajectory(cols)


def parked_trajectory(case: Case) -> Trajectory:
    """The trajectory of a car that starts parked: it stays on the target at rest."""
    t = case.times
    zeros = np.zeros_like(t)
    xs, ys, _ = case.target
    cols = {
        "t": t, "x": zeros + xs, "y": zeros + ys, "theta": zeros + case.theta0, "v": zeros,
        "accel": zeros, "steer": zeros, "rho": zeros, "delta": zeros, "gamma": zeros,
        "V": zeros,
    }
    return Trajectory(cols)


def _check_solution(sol, case: Case) -> None:
    if sol.status != 0:
        raise SimulationError(f"integrator failed at t={sol.t[-1] if len(sol.t) else 0.0}: "
                              f"{sol.message}")
    if sol.y.shape[1] != case.n_samples:
        raise SimulationError(
            f"integrator returned {sol.y.shape[1]} samples, expected {case.n_samples}"
        )
    if not np.all(np.isfinite(sol.y)):
        raise SimulationError("integrator produced non-finite states")


def _simulate_normalized(case: Case, init: InitialState, rtol: float, atol: float) -> Trajectory:
    from scipy.integrate import solve_ivp

    k1, k2, k3, k4 = case.gains.as_tuple()
    L = case.wheelbase

    def rhs(_t, s):
        return law.closed_loop_normalized(s[0], s[1], s[2], s[3], k1, k2, k3, k4, L)

    t = case.times
    s0 = [math.log(init.rho), init.bar_delta, init.bar_z, init.bar_v]
    with np.errstate(over="raise", invalid="raise"):
        try:
            sol = solve_ivp(rhs, (0.0, t[-1]), s0, method="DOP853", t_eval=t,
                            rtol=rtol, atol=atol)
        except FloatingPointError as exc:
            raise SimulationError(f"non-finite right-hand side: {exc}") from None
    _check_solution(sol, case)
    return outputs_from_normalized(case, t, *sol.y, theta_shift=init.theta_shift)


def cartesian_closed_loop(t, state, case: Case):
    """Right-hand side of the Cartesian plant with the printed law in the loop.

    Parameters
    ----------
    t : float
        Time [s].
    state : array_like, shape (5, ...)
        ``x, y`` [m], ``theta`` [rad], ``v`` [m/s] and the continuous polar
        angle ``delta`` [rad], carried as a state (numerics notes, trap 2).
    case : Case
        Gains, wheelbase and target.

    Returns
    -------
    ndarray, shape (5, ...)
        eq. bicycle_cartesian with ``a`` (eq. acceleration_first) and
        ``phi = arctan(varphi)`` (eq. steering_1), and ``delta' = v sin(gamma) / rho``
        (eq. dot_delta).
    """
    x, y, theta, v, delta = state
    xs, ys, ths = case.target
    k1, k2, k3, k4 = case.gains.as_tuple()
    rho = np.hypot(x - xs, y - ys)
    gamma = delta - theta + ths
    a, varphi = law.feedback_polar(rho, delta, gamma, v, k1, k2, k3, k4, case.wheelbase)
    phi = law.steering_angle(varphi)
    dx, dy, dtheta, dv = model.bicycle_cartesian(
        t, (x, y, theta, v), (a, phi), {"wheelbase": case.wheelbase}
    )
    return np.array([dx, dy, dtheta, dv, v * np.sin(gamma) / rho])


def _simulate_cartesian(case: Case, init: InitialState, rtol: float, atol: float) -> Trajectory:
    from scipy.integrate import solve_ivp

    xs, ys, ths = case.target
    k1, k2 = case.gains.k1, case.gains.k2
    theta_state0 = init.delta - init.gamma + ths  # = theta0 + theta_shift
    s0 = [case.x0, case.y0, theta_state0, case.v0, init.delta]
    t = case.times
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        try:
            sol = solve_ivp(cartesian_closed_loop, (0.0, t[-1]), s0, method="DOP853",
                            t_eval=t, rtol=rtol, atol=atol, args=(case,))
        except FloatingPointError as exc:
            raise SimulationError(f"non-finite right-hand side: {exc}") from None
    _check_solution(sol, case)
    x, y, theta, v, delta = sol.y
    rho = np.hypot(x - xs, y - ys)
    gamma = delta - theta + ths
    _, bd, bz, bv = law.polar_to_normalized(rho, delta, gamma, v, k1, k2)
    return outputs_from_normalized(case, t, np.log(rho), bd, bz, bv,
                                   theta_shift=init.theta_shift)


def simulate(case: Case, method: str = "normalized", rtol: float | None = None,
             atol: float | None = None) -> Trajectory:
    """Simulate one closed-loop case with scipy's DOP853.

    Parameters
    ----------
    case : Case
        Initial condition, gains, wheelbase, target, horizon and step.
    method : {"normalized", "cartesian"}
        Integration path (see module docstring).
    rtol, atol : float, optional
        Tolerances; defaults in :data:`DEFAULT_TOLERANCES`.

    Returns
    -------
    Trajectory
        Sampled at ``t = 0, dt, ..., T``.

    Raises
    ------
    ExcludedSetError
        If the initial condition is on the excluded set.
    SimulationError
        If the integration fails or produces non-finite values.
    """
    if method not in DEFAULT_TOLERANCES:
        raise ParameterError("method", method, f"one of {sorted(DEFAULT_TOLERANCES)}")
    d_rtol, d_atol = DEFAULT_TOLERANCES[method]
    rtol = d_rtol if rtol is None else rtol
    atol = d_atol if atol is None else atol
    init = initial_state(case)
    if init.parked:
        return parked_trajectory(case)
    if method == "normalized":
        return _simulate_normalized(case, init, rtol, atol)
    return _simulate_cartesian(case, init, rtol, atol)


def paper_cases(horizon: float = 20.0, dt: float = 0.01) -> dict[str, Case]:
    """The paper's parallel-parking benchmark (Sec. V): four cases, L = 4.5 m.

    Forward: ``v0 = 0``, gains 0.6, 1.4, 1, 2. Reverse: ``v0 = -1.6``, gains
    1.2, 1.5, 0.4, 0.8. Each from ``x0 = 0, y0 = +1`` and ``-1``, ``theta0 = 0``.
    """
    fwd = law.Gains(0.6, 1.4, 1.0, 2.0)
    rev = law.Gains(1.2, 1.5, 0.4, 0.8)
    cases = {}
    for label, gains, v0 in (("forward", fwd, 0.0), ("reverse", rev, -1.6)):
        for y0 in (1.0, -1.0):
            cases[f"{label} y0={y0:+g}"] = Case(0.0, y0, 0.0, v0, gains, 4.5,
                                                 (0.0, 0.0, 0.0), horizon, dt)
    return cases
