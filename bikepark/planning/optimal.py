"""Time-optimal point-to-point plans of the kinematic bicycle, with CasADi and IPOPT.

The plan drives the bicycle (eq. bicycle_cartesian) from a start ``(x, y, theta, v)`` to a
target pose at rest in the least time (optionally plus an energy term) under the limits
``|phi| <= steer_limit``, ``|dphi/dt| <= steer_rate_limit``, ``|a| <= accel_limit``,
``|v| <= speed_limit`` and a discrete jerk bound. The steering angle ``phi`` is a state
and the steering rate ``omega = dphi/dt`` and the acceleration ``a`` are the inputs
(eq. ocp_dynamics), so the rate limit is a plain input bound. The optimal control problem
(eq. ocp_cost to eq. ocp_jerk) is transcribed by direct multiple shooting with RK4 on a
uniform grid over a free final time ``T``, warm-started from a Reeds-Shepp path and from
a straight-line guess at a coarse grid, and refined on a fine grid from the better of the
two (``docs/optimal.md`` states the problem, the guesses and the refinement). The
limits are :class:`~.limits.Limits` (re-exported here), the warm starts
:mod:`.warm_start`, the transcribed problem and its solve :mod:`.transcription`.

In a scene (parked cars, obstacles and a curb, :mod:`bikepark.plant.scene`) the body keeps
a margin from every obstacle at every check point, exactly: a separating line per check
point and obstacle (eq. ocp_separation), the body's corners on the road side of the curb
(eq. ocp_curb), the margin grown by the travel bound of a sub-step (eq. ocp_travel); the
warm start is a multi-move path into the slot (:mod:`.parking`, eq. park_unpark), and the
plan may change gear as often as it needs (``docs/optimal.md``, "parking in a scene").
That part of the problem is :mod:`.scene_nlp`.

IPOPT is a local method: the plan is a locally optimal open-loop reference, not a
certificate of the global minimum time. A solver failure is the plan's ``status``, never
an exception. CasADi and rsplan are imported lazily (``pip install 'bikepark[optimal]'``);
without them :func:`plan_optimal` raises :class:`MissingDependencyError` in one line.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_finite
from ..plant.bicycle import bicycle_rates
from .base import SOLVED
from .limits import Limits
from .scene_nlp import (
    FALLBACK_MAX_ITER,
    GUESS_MARGIN,
    MARGIN,
    TRAVEL_FACTOR,
    TRAVEL_SMOOTHING,
    check_scene,
    parking_guess,
    scene_world,
)
from .transcription import (
    MIN_DURATION,
    MISSING_CASADI,
    MISSING_RSPLAN,
    STATUS,
    SUCCESS,
    MissingDependencyError,
    check_available,
    solve,
)
from .warm_start import N_INPUTS, reeds_shepp_guess, resample_solution, straight_guess

#: Default upper bound of the final time T [s] (``max_duration`` of :func:`plan_optimal`):
#: it bounds the samples of every plan before one is solved.
MAX_DURATION = 200.0
#: A start closer to the target than this (position [m], heading [rad]) and at rest is
#: already parked: the plan is the single sample of the start.
PARKED_TOLERANCE = 1e-12

_NU = N_INPUTS


# ---------------------------------------------------------------------------
# Inputs and outputs
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class OptimalPlan:
    """A plan: states and inputs sampled at the shooting nodes ``t_0 = 0 < ... < t_N = T``.

    All arrays have the same length (``N + 1``). The inputs are piecewise constant:
    ``accel[k]`` and ``steer_rate[k]`` act on ``[t_k, t_{k+1})``; the last entry repeats
    ``accel[N-1]``, ``steer_rate[N-1]`` so that the arrays line up (eq. ocp_shooting;
    the paper's ``a``, ``omega``).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times [s], from 0 to ``T``.
    x, y : numpy.ndarray
        Rear-axle position [m] (eq. bicycle_cartesian).
    theta : numpy.ndarray
        Heading [rad], continuous (not wrapped), starting at the start's heading.
    v : numpy.ndarray
        Velocity [m/s], negative when reversing.
    steer : numpy.ndarray
        Steering angle phi [rad].
    accel : numpy.ndarray
        Acceleration a [m/s^2] (input).
    steer_rate : numpy.ndarray
        Steering rate omega = dphi/dt [rad/s] (input).
    T : float
        Duration [s]; 0 for a start already parked.
    solve_time : float
        Wall-clock time of :func:`plan_optimal` [s], including building the NLP the first
        time a grid size is used in the process (it is cached afterwards).
    status : str
        ``"solved"``, ``"acceptable"``, ``"infeasible"``, ``"max_iter"``, ... (:data:`STATUS`),
        of the solve whose solution this is. Only :data:`SUCCESS` statuses reach the target.
    iterations : int
        IPOPT iterations summed over every solve of the call.
    cusps : int
        Number of direction reversals (sign changes of ``v``).
    n_intervals : int
        Number of shooting intervals N of this solution (the fine grid, or the coarse
        one when the refinement failed).
    guess : str
        Warm start the solution descends from: ``"reeds_shepp"``, ``"straight"`` or
        ``"parked"``.
    wheelbase : float
        Wheelbase L [m] the plan was made for (used by :func:`resample`).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    v: np.ndarray
    steer: np.ndarray
    accel: np.ndarray
    steer_rate: np.ndarray
    T: float
    solve_time: float
    status: str
    iterations: int
    cusps: int
    n_intervals: int
    guess: str
    wheelbase: float

    #: Names of the sampled arrays, in order.
    ARRAYS = ("t", "x", "y", "theta", "v", "steer", "accel", "steer_rate")

    @property
    def success(self) -> bool:
        """The solver reached the target (status in :data:`SUCCESS`)."""
        return self.status in SUCCESS


# ---------------------------------------------------------------------------
# The planner
# ---------------------------------------------------------------------------


def count_cusps(v) -> int:
    """Number of direction reversals of a sampled velocity ``v`` [m/s].

    Samples with ``|v| <= 1e-6 max|v|`` (at rest) separate runs but do not count.
    """
    v = np.asarray(v, float)
    if v.size == 0:
        return 0
    tol = 1e-6 * float(np.max(np.abs(v)))
    signs = np.sign(v[np.abs(v) > tol])
    return int(np.count_nonzero(np.diff(signs)))


def _wrap(angle: float) -> float:
    """``angle`` [rad] into ``[-pi, pi)``."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def plan_optimal(start, target=(0.0, 0.0, 0.0), *, limits: Limits, phi_start: float = 0.0,
                 phi_end: str = "free", energy_weight: float = 0.0, n_coarse: int = 40,
                 n_fine: int | None = 100, substeps: int = 2, max_iter: int = 3000,
                 max_duration: float = MAX_DURATION, scene=None, body=None,
                 margin: float = MARGIN) -> OptimalPlan:
    """A time-optimal (optionally energy-weighted) plan from ``start`` to ``target`` at rest.

    Solves eq. ocp_cost subject to eq. ocp_dynamics, ocp_limits, ocp_terminal and
    ocp_jerk, transcribed by eq. ocp_shooting and ocp_rk4: first on ``n_coarse``
    intervals from the Reeds-Shepp and the straight-line warm starts, then on ``n_fine``
    intervals from the coarse solution of least cost (``docs/optimal.md``). The problem is
    solved in the target's frame with the start heading wrapped to ``[-pi, pi)``; the
    target heading's branch is the one each warm start ends on.

    Parameters
    ----------
    start : sequence of float
        ``(x [m], y [m], theta [rad], v [m/s])``.
    target : sequence of float
        Target pose ``(x [m], y [m], theta [rad])``; the plan ends there at ``v = 0``.
    limits : Limits
        Wheelbase [m] and limits of the car.
    phi_start : float
        Steering angle at the start [rad], ``|phi_start| <= steer_limit``. Default 0.
    phi_end : {"free", "zero"}
        Steering angle at the target [rad]: free, or straight wheels. Default ``"free"``.
    energy_weight : float
        ``w >= 0`` [s^4/m^2] of the cost ``T + w * integral(a^2 dt)`` [s] (eq. ocp_cost).
        Default 0: minimum time.
    n_coarse : int
        Shooting intervals of the warm-started solves, >= 2. Default 40.
    n_fine : int or None
        Shooting intervals of the refinement, >= 2; None: no refinement. Default 100.
    substeps : int
        RK4 steps per shooting interval, >= 1 (eq. ocp_rk4). Default 2.
    max_iter : int
        IPOPT iteration limit per solve, >= 1. Default 3000.
    max_duration : float
        Upper bound of the final time T [s], > 0. Default :data:`MAX_DURATION` (200).
    scene : bikepark.plant.scene.Scene or None
        Obstacles and curb (world frame) the body keeps ``margin`` from at every check
        point (eq. ocp_separation, ocp_curb); then the warm start is the multi-move path
        into the slot (eq. park_unpark), or the Reeds-Shepp and straight ones where that
        is not found. Default None: an empty plane.
    body : bikepark.plant.body.Body or None
        The car's body; required with a scene.
    margin : float
        Clearance [m] the plan keeps from the scene at the check points, >= 0 (at most
        half the body's clearance parked at the target). Default :data:`MARGIN`.

    Returns
    -------
    OptimalPlan
        The plan at the nodes of its grid, in the world frame. A solver failure is its
        ``status``; when the refinement fails the coarse solution is returned.

    Raises
    ------
    MissingDependencyError
        CasADi or rsplan is not installed.
    ParameterError
        A bad argument (one line naming it and its rule), or a scene that the body
        parked at the target touches.
    """
    t_begin = time.perf_counter()
    if not isinstance(limits, Limits):
        raise ParameterError("limits", limits, "must be a bikepark.planning.optimal.Limits")
    start = _vector("start", start, 4)
    target = _vector("target", target, 3)
    phi_start = check_finite("phi_start", phi_start)
    if not abs(phi_start) <= limits.steer_limit:
        raise ParameterError("phi_start", phi_start, "|phi_start| <= steer_limit")
    if limits.speed_limit is not None and not abs(start[3]) <= limits.speed_limit:
        raise ParameterError("start", start, "|v| <= speed_limit at the start")
    if phi_end not in ("free", "zero"):
        raise ParameterError("phi_end", phi_end, "phi_end is 'free' or 'zero'")
    energy_weight = check_finite("energy_weight", energy_weight)
    if not energy_weight >= 0:
        raise ParameterError("energy_weight", energy_weight, "energy_weight >= 0")
    max_duration = check_finite("max_duration", max_duration)
    if not max_duration > MIN_DURATION:
        raise ParameterError("max_duration", max_duration, f"max_duration > {MIN_DURATION} s")
    n_coarse = _count("n_coarse", n_coarse, 2)
    n_fine = None if n_fine is None else _count("n_fine", n_fine, 2)
    substeps = _count("substeps", substeps, 1)
    max_iter = _count("max_iter", max_iter, 1)
    world_scene = check_scene(scene, body, margin)
    check_available()

    # the target frame: target at the origin, heading 0 (eq. ocp_terminal)
    c, s = math.cos(target[2]), math.sin(target[2])
    dx, dy = start[0] - target[0], start[1] - target[1]
    z0 = np.array([c * dx + s * dy, -s * dx + c * dy, _wrap(start[2] - target[2]),
                   start[3], phi_start])
    theta_shift = start[2] - z0[2]  # world heading = local heading + theta_shift

    def world(sol, status, iterations, guess, n):
        T, X, U = sol
        Uext = np.vstack([U, U[-1:]]) if len(U) else np.zeros((1, _NU))
        xw = target[0] + c * X[:, 0] - s * X[:, 1]
        yw = target[1] + s * X[:, 0] + c * X[:, 1]
        return OptimalPlan(
            t=np.linspace(0.0, T, len(X)), x=xw, y=yw, theta=X[:, 2] + theta_shift,
            v=X[:, 3].copy(), steer=X[:, 4].copy(), accel=Uext[:, 0].copy(),
            steer_rate=Uext[:, 1].copy(), T=float(T),
            solve_time=time.perf_counter() - t_begin, status=status,
            iterations=int(iterations), cusps=count_cusps(X[:, 3]), n_intervals=n,
            guess=guess, wheelbase=limits.wheelbase)

    parked = (max(abs(z0[0]), abs(z0[1]), abs(z0[2])) <= PARKED_TOLERANCE and z0[3] == 0.0
              and (phi_end == "free" or z0[4] == 0.0))
    if parked:
        return world((0.0, z0[None, :], np.zeros((0, _NU))), SOLVED, 0, "parked", 0)

    solve_in = None if world_scene is None else scene_world(world_scene, target, body, margin)
    sol, status, name, n, iterations = _best_solution(
        z0, limits, phi_end, energy_weight, n_coarse, n_fine, substeps, max_iter, max_duration,
        solve_in)
    return world(sol, status, iterations, name, n)


def _best_solution(z0, limits, phi_end, energy_weight, n_coarse, n_fine, substeps, max_iter,
                   max_duration, solve_in=None):
    """``(solution, status, guess, intervals, iterations)``: the coarse solves from each
    warm start, the best of them (solved first, then least cost) refined on ``n_fine``
    intervals where it solved (the coarse one kept where the refinement fails). In a scene
    (``solve_in``, a :class:`~.scene_nlp.SceneWorld`) one solve on the fine grid from the
    multi-move warm start: a coarse grid's sparse check points, with their travel margins,
    make the slot look too small (eq. ocp_travel)."""
    guesses = []
    n_first = n_coarse
    if solve_in is not None:
        n_first = n_coarse if n_fine is None else n_fine
        parking = parking_guess(z0, n_first, limits, solve_in)
        if parking is not None:
            guesses.append(("parking", parking))
    if not guesses:
        rs = reeds_shepp_guess(z0, n_first, limits)
        if rs is not None:
            guesses.append(("reeds_shepp", rs))
        guesses.append(("straight", straight_guess(z0, n_first)))

    iterations = 0
    candidates = []
    for name, guess in guesses:
        # the branch of the target heading: where the guess ends (eq. ocp_terminal)
        theta_end = 2 * math.pi * round(guess[1][-1, 2] / (2 * math.pi))
        # in a scene, a scene-blind guess gets few iterations (it crosses the obstacles)
        cap = max_iter if solve_in is None or name == "parking" else min(max_iter,
                                                                         FALLBACK_MAX_ITER)
        status, its, cost, *sol = solve(n_first, substeps, cap, z0, theta_end, limits,
                                         phi_end, max_duration, energy_weight, guess,
                                         solve_in)
        iterations += its
        candidates.append((status not in SUCCESS, cost, name, status, theta_end, sol))
    # solved first, then least cost; ties keep the order of the guesses (stable sort)
    candidates.sort(key=lambda cand: (cand[0], cand[1]))
    _, _, name, status, theta_end, sol = candidates[0]
    best = (sol, status, name, n_first)
    if status in SUCCESS and n_fine is not None and n_fine != n_first:
        f_status, its, _, *f_sol = solve(n_fine, substeps, max_iter, z0, theta_end, limits,
                                          phi_end, max_duration, energy_weight,
                                          resample_solution(sol, n_fine), solve_in)
        iterations += its
        if f_status in SUCCESS:
            best = (f_sol, f_status, name, n_fine)
    return (*best, iterations)


def _vector(name: str, value, size: int) -> np.ndarray:
    try:
        items = list(value)
    except TypeError:
        raise ParameterError(name, value, f"must be a sequence of {size} numbers") from None
    if len(items) != size:
        raise ParameterError(name, value, f"must be a sequence of {size} numbers")
    return np.array([check_finite(f"{name}[{i}]", v) for i, v in enumerate(items)])


def _count(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, value, f"{name} is an integer >= {minimum}")
    if value < minimum:
        raise ParameterError(name, value, f"{name} >= {minimum}")
    return int(value)


# ---------------------------------------------------------------------------
# Resampling for a tracker
# ---------------------------------------------------------------------------


def _rhs(z, u, wheelbase):
    """eq. ocp_dynamics on arrays: :func:`bikepark.plant.bicycle.bicycle_rates` and
    ``phi' = omega``."""
    return np.stack([*bicycle_rates(z[2], z[3], u[0], z[4], wheelbase, np.cos, np.sin,
                                    np.tan), u[1]])


def resample(plan: OptimalPlan, dt: float, steps: int = 8) -> OptimalPlan:
    """The plan sampled every ``dt`` [s], for a tracker.

    Samples ``t_j = j dt`` for ``j = 0 .. ceil(T / dt)``. A sample inside shooting
    interval k is integrated from node k with the interval's constant inputs by ``steps``
    RK4 steps (eq. ocp_rk4), so it lies on the plan's own trajectory, not on a chord
    between nodes. Samples at or after ``T`` hold the target at rest (``v = a =
    phi_rate = 0``). The inputs of a sample are those of its interval.

    Parameters
    ----------
    plan : OptimalPlan
        A plan from :func:`plan_optimal`.
    dt : float
        Sample step [s], > 0.
    steps : int
        RK4 steps from the node to the sample, >= 1. Default 8.

    Returns
    -------
    OptimalPlan
        The same plan (status, T, solve_time, ...) with arrays at the new samples.
    """
    dt = check_finite("dt", dt)
    if not dt > 0:
        raise ParameterError("dt", dt, "dt > 0")
    steps = _count("steps", steps, 1)
    n = plan.n_intervals
    count = int(math.ceil(plan.T / dt - 1e-9)) + 1 if plan.T > 0 else 1
    t = np.arange(count) * dt
    nodes = np.stack([plan.x, plan.y, plan.theta, plan.v, plan.steer])
    if n == 0:
        z = np.repeat(nodes[:, :1], count, axis=1)
        u = np.zeros((2, count))
    else:
        h_node = plan.T / n
        k = np.clip(np.floor(t / h_node).astype(int), 0, n - 1)
        tau = np.clip(t - plan.t[k], 0.0, None)
        after = t >= plan.T
        k = np.where(after, n, k)
        tau = np.where(after, 0.0, tau)
        z = nodes[:, k].copy()
        ku = np.minimum(k, n - 1)
        u = np.stack([plan.accel[ku], plan.steer_rate[ku]])
        u[:, after] = 0.0
        h = tau / steps
        for _ in range(steps):
            k1 = _rhs(z, u, plan.wheelbase)
            k2 = _rhs(z + h / 2 * k1, u, plan.wheelbase)
            k3 = _rhs(z + h / 2 * k2, u, plan.wheelbase)
            k4 = _rhs(z + h * k3, u, plan.wheelbase)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return OptimalPlan(t=t, x=z[0], y=z[1], theta=z[2], v=z[3], steer=z[4], accel=u[0],
                       steer_rate=u[1], T=plan.T, solve_time=plan.solve_time,
                       status=plan.status, iterations=plan.iterations, cusps=plan.cusps,
                       n_intervals=plan.n_intervals, guess=plan.guess,
                       wheelbase=plan.wheelbase)


def as_plan(plan: OptimalPlan, dt: float):
    """The common :class:`bikepark.planning.Plan` of an optimal plan, for the tracker.

    A solved plan is :func:`resample`-d every ``dt`` [s] (samples on its own trajectory)
    and its steering turned into curvature (:meth:`Plan.from_steering`, ``kappa =
    tan(phi) / L``). A failed one (``status`` not in :data:`SUCCESS`) becomes a plan that
    stays at rest at the start: following it leaves the car where it is, so the failure
    is the case's outcome (``not_parked``), not a crash.

    Parameters
    ----------
    plan : OptimalPlan
    dt : float
        Sample step [s], > 0.

    Returns
    -------
    bikepark.planning.Plan
        With the solver's ``status`` and ``solve_time`` [s].
    """
    from .base import Plan

    if plan.success:
        s = resample(plan, dt)
        t, x, y, theta, v, phi, a = s.t, s.x, s.y, s.theta, s.v, s.steer, s.accel
    else:
        t = np.zeros(1)
        x, y, theta = plan.x[:1], plan.y[:1], plan.theta[:1]
        v, phi, a = np.zeros(1), np.zeros(1), np.zeros(1)
    if len(t) < 2:  # already parked, or failed: hold the pose for one step
        t = np.array([0.0, dt])
        x, y, theta, v, phi, a = (np.repeat(arr[:1], 2) for arr in (x, y, theta, v, phi, a))
        v = np.zeros(2)
        a = np.zeros(2)
    return Plan.from_steering(t, x, y, theta, v, phi, a, plan.wheelbase,
                              solve_time=plan.solve_time, status=plan.status)


__all__ = ["FALLBACK_MAX_ITER", "GUESS_MARGIN", "MARGIN", "MAX_DURATION", "MIN_DURATION",
           "MISSING_CASADI", "MISSING_RSPLAN", "PARKED_TOLERANCE", "STATUS", "SUCCESS",
           "TRAVEL_FACTOR", "TRAVEL_SMOOTHING", "Limits", "MissingDependencyError",
           "OptimalPlan", "as_plan", "check_available", "count_cusps", "plan_optimal",
           "resample"]
