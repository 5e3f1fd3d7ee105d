"""What every engine returns: a chunk's stacked trajectories, statuses and messages.

An engine takes a chunk of :class:`~bikepark.sim.case.Case` objects that share
``horizon`` and ``dt`` and returns a :class:`ChunkResult`. A start on the excluded set is
``excluded``; a case whose integration fails is ``failed`` (its rows are NaN); neither
stops the chunk. An ``ok`` case that diverged stopped early: its rows are NaN after
``n_valid`` samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import ParameterError
from .. import metrics
from ..case import Case
from ..trajectory import OUTPUT_COLUMNS

#: The case was simulated (to the horizon, or to a divergence bound).
STATUS_OK = "ok"
#: The integrator could not simulate the case; ``message`` says why.
STATUS_FAILED = "failed"
#: The case starts on the excluded set ``{rho = 0}`` (on the target, not aligned and at
#: rest), where the law is undefined.
STATUS_EXCLUDED = "excluded"
STATUSES = (STATUS_OK, STATUS_FAILED, STATUS_EXCLUDED)
#: The integration method each engine runs, recorded with every stored result: scipy's
#: DOP853 (:mod:`bikepark.sim.reference`) and the compiled integrator's default pair
#: (:data:`bikepark.sim.engines.numba.engine.DEFAULT_METHOD` is this entry).
METHODS = {"scipy": "DOP853", "numba": "Tsit5"}


@dataclass
class ChunkResult:
    """Trajectories of a chunk of cases sharing one time grid.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Sample times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        Every column of :data:`~bikepark.sim.trajectory.OUTPUT_COLUMNS`; rows of failed
        or excluded cases are NaN.
    status : list of str
        One of :data:`STATUSES` per case.
    message : list of str
        Empty for ``ok``; the reason otherwise.
    n_valid : ndarray of int64, shape (n_cases,)
        Valid samples per case (``n_samples`` unless it diverged; 0 unless ok).
    diverged : ndarray of bool, shape (n_cases,)
        The case stopped past a divergence bound.
    plan_time : ndarray, shape (n_cases,) or None
        Wall time of the controller's planning per case [s] (None: not measured).
    compute_time : ndarray, shape (n_cases,) or None
        Wall time per case: its planning and its share of the simulation [s].
    min_clearance, t_contact : ndarray, shape (n_cases,) or None
        The contact checks' least clearance [m] and first contact [s] per case (NaN: no
        scene, no contact; :mod:`bikepark.sim.contact`); None: not checked.
    collided : ndarray of bool, shape (n_cases,) or None
        The case stopped at its first contact (``min_clearance < 0``).
    """

    t: np.ndarray
    columns: dict[str, np.ndarray]
    status: list[str]
    message: list[str]
    n_valid: np.ndarray
    diverged: np.ndarray
    plan_time: np.ndarray | None = None
    compute_time: np.ndarray | None = None
    min_clearance: np.ndarray | None = None
    t_contact: np.ndarray | None = None
    collided: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.status)

    @classmethod
    def empty(cls, t: np.ndarray, n_cases: int) -> ChunkResult:
        """All rows NaN, status ``failed`` ("not simulated")."""
        cols = {c: np.full((n_cases, len(t)), np.nan) for c in OUTPUT_COLUMNS}
        return cls(t, cols, [STATUS_FAILED] * n_cases, ["not simulated"] * n_cases,
                   np.zeros(n_cases, dtype=np.int64), np.zeros(n_cases, dtype=np.bool_))


def check_chunk(cases: Sequence[Case]) -> np.ndarray:
    """Return the common time grid of ``cases`` or raise if they do not share one."""
    if not cases:
        raise ParameterError("cases", [], "a chunk holds at least one case")
    first = cases[0]
    for c in cases[1:]:
        if c.horizon != first.horizon or c.dt != first.dt:
            raise ParameterError(
                "cases", (c.horizon, c.dt),
                f"all cases of a chunk share horizon and dt ({first.horizon}, {first.dt})",
            )
    return first.times


def summarize_with(kernel, result: ChunkResult, cases: Sequence[Case]):
    """``kernel`` (:func:`bikepark.sim.metrics.summarize_rows`, compiled or not) on a
    chunk: the arrays it takes, built from the cases."""
    n = len(cases)
    cols = [np.ascontiguousarray(result.columns[name]) for name in OUTPUT_COLUMNS]
    lam = np.array([np.nan if c.lam is None else c.lam for c in cases], dtype=float)
    target_theta = np.array([c.target[2] for c in cases], dtype=float)
    tol = np.array([(c.park_tolerance.rho, c.park_tolerance.theta, c.park_tolerance.v)
                    for c in cases], dtype=float).reshape(n, 3)
    limits = np.array([(math.inf if c.plant.steer_limit is None else c.plant.steer_limit,
                        math.inf if c.plant.accel_limit is None else c.plant.accel_limit)
                       for c in cases], dtype=float).reshape(n, 2)
    rows = np.array([s == STATUS_OK for s in result.status], dtype=np.bool_)
    out = np.empty((metrics.N_METRICS, n))
    finite = np.zeros(n, dtype=np.bool_)
    collided = (np.zeros(n, dtype=np.bool_) if result.collided is None
                else np.asarray(result.collided, dtype=np.bool_))
    stopped = np.ascontiguousarray(result.diverged | collided)  # neither is parked
    kernel(np.ascontiguousarray(result.t), np.ascontiguousarray(result.n_valid), *cols, lam,
           target_theta, tol, limits, stopped, rows, out, finite)
    if result.min_clearance is not None:  # the engines' contact checks
        out[metrics.I_CLEARANCE] = np.where(finite, result.min_clearance, np.nan)
        out[metrics.I_T_CONTACT] = np.where(finite, result.t_contact, np.nan)
        out[metrics.I_OUTCOME] = np.where(finite & collided, metrics.OUTCOME_COLLIDED,
                                          out[metrics.I_OUTCOME])
    for name, values in (("plan_time", result.plan_time),
                         ("compute_time", result.compute_time)):
        if values is not None:  # measured, not computed from the trajectory
            out[metrics.INDEX[name]] = np.where(finite, values, np.nan)
    return dict(zip(metrics.SUMMARY_COLUMNS, out, strict=True)), finite
