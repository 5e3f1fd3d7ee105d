"""Batch simulation engines: many cases in, stacked arrays out.

An engine takes a chunk of :class:`~bikepark.simulate.Case` objects that share
``horizon`` and ``dt`` and returns a :class:`ChunkResult`: one
``(n_cases, n_samples)`` float64 array per trajectory column, plus a status and
a message per case. Cases on the excluded set are ``skipped``; cases whose
integration fails are ``failed`` (their rows are NaN); neither stops the chunk.

Engines
-------
``scipy``
    The reference: :func:`bikepark.simulate.simulate` (scipy DOP853 on the
    range-normalized closed loop) case by case.
``numba``
    :func:`bikepark.engine_numba.simulate_chunk_numba`: the same closed loop,
    compiled from the same law source, with an adaptive Runge-Kutta pair (Tsit5)
    looping over the chunk in compiled code (about 100 times faster per core;
    see ``benchmarks/RESULTS.md``). numba is imported only when this engine runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import BikeparkError, ExcludedSetError, ParameterError
from .simulate import TRAJECTORY_COLUMNS, Case, simulate

ENGINES = ("scipy", "numba")
#: Engine used when none is named (the runner, the CLI and make bench read this).
DEFAULT_ENGINE = "numba"

STATUS_OK = "ok"
STATUS_FAILED = "failed"
STATUS_SKIPPED = "skipped"


@dataclass
class ChunkResult:
    """Trajectories of a chunk of cases sharing one time grid.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Sample times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        Every column of :data:`~bikepark.simulate.TRAJECTORY_COLUMNS` except
        ``t``; rows of failed or skipped cases are NaN.
    status : list of str
        ``"ok"``, ``"failed"`` or ``"skipped"`` per case.
    message : list of str
        Empty for ``ok``; the reason otherwise.
    """

    t: np.ndarray
    columns: dict[str, np.ndarray]
    status: list[str]
    message: list[str]

    def __len__(self) -> int:
        return len(self.status)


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


def empty_chunk(t: np.ndarray, n_cases: int) -> ChunkResult:
    """A chunk result whose rows are all NaN and whose status is ``failed``."""
    cols = {c: np.full((n_cases, len(t)), np.nan) for c in TRAJECTORY_COLUMNS if c != "t"}
    return ChunkResult(t, cols, [STATUS_FAILED] * n_cases, ["not simulated"] * n_cases)


def simulate_chunk_scipy(cases: Sequence[Case], rtol: float | None = None,
                         atol: float | None = None) -> ChunkResult:
    """Reference engine: scipy DOP853 case by case (see :func:`bikepark.simulate.simulate`)."""
    t = check_chunk(cases)
    out = empty_chunk(t, len(cases))
    for i, case in enumerate(cases):
        try:
            traj = simulate(case, rtol=rtol, atol=atol)
        except ExcludedSetError as exc:
            out.status[i], out.message[i] = STATUS_SKIPPED, str(exc)
            continue
        except (BikeparkError, ArithmeticError, ValueError) as exc:
            out.status[i], out.message[i] = STATUS_FAILED, f"{type(exc).__name__}: {exc}"
            continue
        for name, row in out.columns.items():
            row[i] = traj[name]
        out.status[i], out.message[i] = STATUS_OK, ""
    return out


def simulate_chunk(cases: Sequence[Case], engine: str = DEFAULT_ENGINE,
                   rtol: float | None = None, atol: float | None = None) -> ChunkResult:
    """Simulate a chunk of cases sharing ``horizon`` and ``dt`` with the named engine.

    Parameters
    ----------
    cases : sequence of Case
        The chunk.
    engine : str
        One of :data:`ENGINES`.
    rtol, atol : float, optional
        Integrator tolerances; engine defaults when omitted.

    Returns
    -------
    ChunkResult
    """
    if engine == "scipy":
        return simulate_chunk_scipy(cases, rtol, atol)
    if engine == "numba":
        from .engine_numba import simulate_chunk_numba

        return simulate_chunk_numba(cases, rtol, atol)
    raise ParameterError("engine", engine, f"one of {', '.join(ENGINES)}")


def summarize_chunk(result: ChunkResult, rate, theta_target, engine: str = DEFAULT_ENGINE):
    """Summary metrics of a chunk's ``ok`` cases, and which of them are finite.

    ``numba``: :func:`bikepark.engine_numba.summarize` (one compiled pass per case);
    otherwise the numpy reference :func:`bikepark.metrics.summarize`, which
    ``tests/test_engine.py`` checks the compiled one against.

    Parameters
    ----------
    result : ChunkResult
        The engine's output.
    rate : array_like, shape (n_cases,)
        Theorem 1's lambda per case [1/s].
    theta_target : array_like, shape (n_cases,)
        Target heading theta* per case [rad].
    engine : str
        One of :data:`ENGINES`.

    Returns
    -------
    summary : dict of str to ndarray, shape (n_cases,)
        Keys :data:`bikepark.metrics.SUMMARY_COLUMNS`; NaN where a case is not
        ``ok`` or not finite.
    finite : ndarray of bool, shape (n_cases,)
        The case is ``ok`` and every value of its trajectory is finite.
    """
    rows = np.array([st == STATUS_OK for st in result.status], dtype=bool)
    if engine == "numba":
        from .engine_numba import summarize

        return summarize(result.t, result.columns, rate, theta_target, rows)
    if engine not in ENGINES:
        raise ParameterError("engine", engine, f"one of {', '.join(ENGINES)}")
    from . import metrics

    n = len(result)
    finite = rows & np.logical_and.reduce([np.isfinite(a).all(axis=1)
                                           for a in result.columns.values()])
    summary = {c: np.full(n, np.nan) for c in metrics.SUMMARY_COLUMNS}
    if finite.any():
        part = metrics.summarize(result.t, {c: a[finite] for c, a in result.columns.items()},
                                 np.asarray(rate, dtype=float)[finite],
                                 np.asarray(theta_target, dtype=float)[finite])
        for c, values in part.items():
            summary[c][finite] = values
    return summary, finite


def warm_up(engine: str = DEFAULT_ENGINE) -> None:
    """Load ``engine``'s compiled code now (a pool worker calls this as it starts).

    For ``numba`` this imports the engine and integrates one short case, which
    loads every kernel from the compile cache (or compiles it, on a cold cache);
    ``scipy`` needs nothing. Results are discarded.
    """
    if engine not in ENGINES:
        raise ParameterError("engine", engine, f"one of {', '.join(ENGINES)}")
    if engine == "numba":
        from .law import Gains
        from .simulate import Case

        simulate_chunk([Case(0.0, 1.0, 0.0, 0.0, Gains(0.6, 1.4, 1.0, 2.0), 4.5,
                             (0.0, 0.0, 0.0), 0.1, 0.05)], engine)
