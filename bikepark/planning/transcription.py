"""The transcribed optimal control problem (eq. ocp_cost to eq. ocp_jerk) and one IPOPT
solve of it.

Direct multiple shooting with RK4 on a uniform grid over a free final time ``T``
(eq. ocp_shooting, ocp_rk4): :func:`build_nlp` builds the solver once per grid and
process, :func:`bounds` writes the limits, start and target into the bounds of the
decision vector (:func:`pack`, :func:`unpack`), and :func:`solve` runs IPOPT from a guess,
its failure an outcome (a status), never an exception. In a scene the separation and curb
rows come from :mod:`.scene_nlp`. CasADi and rsplan are imported lazily; without them
:func:`check_available` raises :class:`MissingDependencyError` in one line.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .. import interrupts
from ..errors import BikeparkError
from ..plant.bicycle import bicycle_rates
from .base import SOLVED
from .limits import Limits
from .scene_nlp import parameter_count, separation_rows
from .warm_start import N_INPUTS, N_STATES

#: The one line a caller sees when CasADi is not installed.
MISSING_CASADI = "controller type 'optimal' needs CasADi: pip install 'bikepark[optimal]'"
#: The one line a caller sees when rsplan (the Reeds-Shepp warm start) is not installed.
MISSING_RSPLAN = "controller type 'optimal' needs rsplan: pip install 'bikepark[optimal]'"

#: IPOPT's return status -> the plan's ``status``. Anything else is lower-cased.
STATUS = {
    "Solve_Succeeded": SOLVED,
    "Solved_To_Acceptable_Level": "acceptable",
    "Infeasible_Problem_Detected": "infeasible",
    "Maximum_Iterations_Exceeded": "max_iter",
    "Maximum_CpuTime_Exceeded": "max_time",
    "Maximum_WallTime_Exceeded": "max_time",
    "Restoration_Failed": "restoration_failed",
    "Search_Direction_Becomes_Too_Small": "step_too_small",
    "Diverging_Iterates": "diverging",
    "Error_In_Step_Computation": "step_error",
    "Invalid_Number_Detected": "invalid_number",
    "Not_Enough_Degrees_Of_Freedom": "too_few_degrees_of_freedom",
}
#: Statuses whose plan reaches the target within IPOPT's tolerances.
SUCCESS = (SOLVED, "acceptable")
#: Lower bound of the final time T [s] (T = 0 only for a start already parked).
MIN_DURATION = 1e-3


class MissingDependencyError(BikeparkError, ImportError):
    """An optional package of ``bikepark[optimal]`` (CasADi, rsplan) is not installed."""


def check_available() -> None:
    """:class:`MissingDependencyError` (one line) unless CasADi and rsplan import."""
    import_casadi()
    import_rsplan()


def import_casadi():
    """The ``casadi`` module, or one :class:`MissingDependencyError`."""
    try:
        import casadi
    except ImportError:
        raise MissingDependencyError(MISSING_CASADI) from None
    return casadi


def import_rsplan():
    """The ``rsplan`` module, or one :class:`MissingDependencyError`."""
    try:
        import rsplan
    except ImportError:
        raise MissingDependencyError(MISSING_RSPLAN) from None
    return rsplan


_NX, _NU = N_STATES, N_INPUTS


@functools.lru_cache(maxsize=16)
def build_nlp(n: int, substeps: int, jerk: bool, max_iter: int, n_obstacles: int = 0,
         curb: bool = False):
    """The IPOPT solver of the transcribed problem on ``n`` intervals, built once per process.

    Decision vector ``w = (T, X[:, 0], ..., X[:, n], U[:, 0], ..., U[:, n-1], S)``, with
    ``S`` the separating lines (eq. ocp_separation): ``(psi, c)`` per check point and
    obstacle, check point-major. Parameters ``p = (L [m], energy_weight [s^4/m^2],
    accel_rate_limit [m/s^3])``, in a scene followed by ``(length, width, rear_overhang,
    margin [m], the obstacles' corners (8 numbers each) [m], the curb's unit normal and
    offset (3 numbers) [-, -, m])``.
    Bounds (limits, start, target) are passed per call, so one solver serves every start,
    limit and scene with as many obstacles.
    """
    ca = import_casadi()
    scene = bool(n_obstacles or curb)
    n_p = parameter_count(n_obstacles, curb) if scene else 3
    z = ca.SX.sym("z", _NX)
    u = ca.SX.sym("u", _NU)
    h = ca.SX.sym("h")
    p = ca.SX.sym("p", n_p)
    wheelbase, weight, jerk_max = p[0], p[1], p[2]
    rhs = ca.vertcat(*bicycle_rates(z[2], z[3], u[0], z[4], wheelbase, ca.cos, ca.sin,
                                    ca.tan), u[1])                      # eq. ocp_dynamics
    f = ca.Function("f", [z, u, p], [rhs])
    zk = z
    hh = h / substeps
    stages = []
    for _ in range(substeps):                                           # eq. ocp_rk4
        k1 = f(zk, u, p)
        k2 = f(zk + hh / 2 * k1, u, p)
        k3 = f(zk + hh / 2 * k2, u, p)
        k4 = f(zk + hh * k3, u, p)
        zk = zk + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        stages.append(zk)
    step = ca.Function("F", [z, u, h, p], [zk])
    inner = ca.Function("Fi", [z, u, h, p], [ca.horzcat(*stages[:-1])]) \
        if substeps > 1 else None

    T = ca.SX.sym("T")
    X = ca.SX.sym("X", _NX, n + 1)
    U = ca.SX.sym("U", _NU, n)
    dt = T / n
    defects = [X[:, k + 1] - step(X[:, k], U[:, k], dt, p) for k in range(n)]  # eq. ocp_shooting
    g = [ca.vertcat(*defects)]
    n_jerk = 0
    if jerk:                                                            # eq. ocp_jerk
        da = U[0, 1:] - U[0, :-1]
        g += [(da - jerk_max * dt).T, (da + jerk_max * dt).T]
        n_jerk = n - 1
    n_points = n * substeps if scene else 0
    S = ca.SX.sym("S", 2 * n_obstacles * n_points) if n_obstacles else ca.SX(0, 1)
    if n_points:                                                        # eq. ocp_separation
        points = []
        for k in range(n):
            if inner is not None:
                mids = inner(X[:, k], U[:, k], dt, p)
                points += [mids[:, j] for j in range(substeps - 1)]
            points.append(X[:, k + 1])
        g.append(ca.vertcat(*separation_rows(ca, points, p, dt / substeps, S, n_obstacles,
                                             curb)))
    g = ca.vertcat(*g)
    cost = T + weight * dt * ca.sumsqr(U[0, :])                         # eq. ocp_cost
    w = ca.vertcat(T, ca.vec(X), ca.vec(U), S)
    opts = {"expand": True, "print_time": False, "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "max_iter": max_iter}}
    solver = ca.nlpsol("optimal", "ipopt", {"x": w, "f": cost, "g": g, "p": p}, opts)
    n_defect = _NX * n
    lbg = np.zeros(g.shape[0])
    ubg = np.zeros(g.shape[0])
    if jerk:
        lbg[n_defect:n_defect + n_jerk] = -np.inf
        lbg[n_defect + n_jerk:n_defect + 2 * n_jerk] = 0.0
        ubg[n_defect + n_jerk:n_defect + 2 * n_jerk] = np.inf
    ubg[n_defect + 2 * n_jerk:] = np.inf  # the separation and curb rows: >= 0
    return solver, lbg, ubg


def pack(T, X, U, S=()) -> np.ndarray:
    """``w`` from T [s], X (n+1 x 5), U (n x 2) and the separators S (column-major
    ``vec`` of CasADi)."""
    return np.concatenate(([T], np.asarray(X, float).ravel(), np.asarray(U, float).ravel(),
                           np.asarray(S, float).ravel()))


def unpack(w: np.ndarray, n: int):
    w = np.asarray(w, float).ravel()
    X = w[1:1 + _NX * (n + 1)].reshape(n + 1, _NX)
    U = w[1 + _NX * (n + 1):1 + _NX * (n + 1) + _NU * n].reshape(n, _NU)
    return float(w[0]), X, U, w[1 + _NX * (n + 1) + _NU * n:]


def bounds(n, z0, theta_end, limits: Limits, phi_end: str, max_duration: float,
            n_separators: int = 0):
    """``lbx``, ``ubx`` of ``w``: limits (eq. ocp_limits), start and target (eq.
    ocp_terminal); the separators are free."""
    inf = math.inf

    def lim(value):
        return inf if value is None else value

    lo_x = np.tile([-inf, -inf, -inf, -lim(limits.speed_limit), -limits.steer_limit], (n + 1, 1))
    lo_x[0] = z0
    lo_x[n, :4] = (0.0, 0.0, theta_end, 0.0)
    hi_x = -lo_x
    hi_x[0] = z0
    hi_x[n, :4] = (0.0, 0.0, theta_end, 0.0)
    if phi_end == "zero":
        lo_x[n, 4] = hi_x[n, 4] = 0.0
    lo_u = np.tile([-limits.accel_limit, -lim(limits.steer_rate_limit)], (n, 1))
    free = np.full(n_separators, inf)
    lbx = pack(MIN_DURATION, lo_x, lo_u, -free)
    ubx = pack(max_duration, hi_x, -lo_u, free)
    return lbx, ubx


def solve(n, substeps, max_iter, z0, theta_end, limits, phi_end, max_duration,
           energy_weight, guess, world=None):
    """One IPOPT solve from ``guess = (T, X, U)``: ``(status, iterations, cost, T, X, U)``.

    ``world`` (a :class:`~.scene_nlp.SceneWorld`, the scene in the target frame) adds the
    separation and curb constraints; the separators start from the guess's separating
    axes.
    """
    jerk = limits.accel_rate_limit is not None
    n_obstacles = 0 if world is None else len(world.obstacles)
    curb = world is not None and world.curb is not None
    solver, lbg, ubg = build_nlp(n, substeps, jerk, max_iter, n_obstacles, curb)
    S0 = () if not n_obstacles else world.separators(guess, substeps)
    lbx, ubx = bounds(n, z0, theta_end, limits, phi_end, max_duration, len(S0))
    w0 = np.clip(pack(*guess[:3], S0), lbx, ubx)
    p = [limits.wheelbase, energy_weight,
         0.0 if limits.accel_rate_limit is None else limits.accel_rate_limit]
    if world is not None:
        p += world.parameters()
    try:
        # CasADi runs Python's signal handlers inside IPOPT and swallows the
        # KeyboardInterrupt they raise (the solve just fails): a stop signal that came
        # meanwhile is raised again here (bikepark.interrupts).
        with interrupts.native_call():
            out = solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        status = STATUS.get(stats["return_status"], str(stats["return_status"]).lower())
        iterations = int(stats.get("iter_count", 0))
        w = np.array(out["x"]).ravel()
        cost = float(out["f"])
    except RuntimeError as exc:  # an evaluation error inside CasADi: an outcome, not a crash
        status, iterations, w, cost = f"error: {str(exc).splitlines()[0]}", 0, w0, math.inf
    if not np.all(np.isfinite(w)):
        status, w, cost = "invalid_number", w0, math.inf
    return (status, iterations, cost, *unpack(w, n)[:3])
