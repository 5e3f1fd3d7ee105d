"""Batch simulation engines: many cases in, stacked arrays out.

An engine takes a chunk of :class:`~bikepark.sim.case.Case` objects that share
``horizon`` and ``dt`` and returns a :class:`~.base.ChunkResult`; :func:`summarize_chunk`
turns it into the summary metrics of :mod:`bikepark.sim.metrics`.

``scipy`` (:mod:`.scipy`)
    The reference: :func:`bikepark.sim.reference.simulate` (scipy's DOP853) case by case.
``numba`` (:mod:`.numba`)
    The same closed loops compiled: the paper's loop and continuous control through one
    adaptive Runge-Kutta integrator, sampled control propagated exactly between its
    events; the law, plant, controllers and metrics compiled from their own source
    (``benchmarks/RESULTS.md`` has the figures). numba is imported only when this engine
    runs.
"""

from __future__ import annotations

from collections.abc import Sequence

from ...errors import ParameterError
from ..case import Case
from ..contact import simulate_with_contact
from .base import (
    METHODS,
    STATUS_EXCLUDED,
    STATUS_FAILED,
    STATUS_OK,
    STATUSES,
    ChunkResult,
    check_chunk,
)

ENGINES = ("scipy", "numba")
#: Engine used when none is named (the runner, the CLI and make bench read this).
DEFAULT_ENGINE = "numba"


def _check(engine: str) -> None:
    if engine not in ENGINES:
        raise ParameterError("engine", engine, f"one of {', '.join(ENGINES)}")


def simulate_chunk(cases: Sequence[Case], engine: str = DEFAULT_ENGINE,
                   rtol: float | None = None, atol: float | None = None,
                   keys: Sequence[int] | None = None) -> ChunkResult:
    """Simulate a chunk of cases sharing ``horizon`` and ``dt`` with the named engine.

    Parameters
    ----------
    cases : sequence of Case
        The chunk.
    engine : str
        One of :data:`ENGINES`.
    rtol, atol : float, optional
        Integrator tolerances; engine defaults when omitted.
    keys : sequence of int, optional
        Noise stream per case (the runner passes the case ids).

    Returns
    -------
    ChunkResult
        Cases with a scene are checked for contact (:mod:`bikepark.sim.contact`).
    """
    _check(engine)
    if engine == "scipy":
        from .scipy import scan_contact, simulate_chunk_scipy

        def run(sub, sub_keys):
            return simulate_chunk_scipy(sub, rtol, atol, sub_keys)
    else:
        from .numba.engine import scan_contact, simulate_chunk_numba

        def run(sub, sub_keys):
            return simulate_chunk_numba(sub, rtol, atol, keys=sub_keys)
    if all(c.scene is None for c in cases):
        return run(cases, keys)
    return simulate_with_contact(run, cases, keys, scan_contact)


def summarize_chunk(result: ChunkResult, cases: Sequence[Case], engine: str = DEFAULT_ENGINE):
    """Summary metrics of a chunk's ``ok`` cases, and which of them are finite.

    Returns
    -------
    summary : dict of str to ndarray, shape (n_cases,)
        Keys :data:`bikepark.sim.metrics.SUMMARY_COLUMNS` (``outcome`` as its code);
        NaN where a case is not ``ok`` or not finite.
    finite : ndarray of bool, shape (n_cases,)
        The case is ``ok`` and every value of its trajectory is finite.
    """
    _check(engine)
    if engine == "numba":
        from .numba.engine import summarize
    else:
        from .scipy import summarize
    return summarize(result, cases)


def check_controller(engine: str, ctype) -> None:
    """Check that ``engine`` can run the controller type ``ctype`` (a
    :class:`~bikepark.controllers.ControllerType`) before any work: ``numba`` compiles
    the functions of a type from outside bikepark (bikepark's own are tested) for the
    argument types the loops call them with and checks what they return; ``scipy`` runs
    Python and needs nothing.

    Raises
    ------
    PluginError
        One line naming the plugin, the function and the reason.
    """
    _check(engine)
    if engine == "numba" and not ctype.functions.__name__.startswith("bikepark."):
        from .numba.models import check_controller as check

        check(ctype)


def warm_up(engine: str = DEFAULT_ENGINE) -> None:
    """Load ``engine``'s compiled code now (a pool worker calls this as it starts).

    For ``numba`` this integrates and summarizes one short case of the paper's loop,
    which loads those kernels from the compile cache (or compiles them, on a cold
    cache); ``scipy`` needs nothing. Results are discarded.
    """
    _check(engine)
    if engine == "numba":
        from ...controllers import PolarBicycle

        cases = [Case(0.0, 1.0, 0.0, 0.0, PolarBicycle(0.6, 1.4, 1.0, 2.0, 4.5),
                      horizon=0.1, dt=0.05)]
        summarize_chunk(simulate_chunk(cases, engine), cases, engine)


__all__ = ["DEFAULT_ENGINE", "ENGINES", "METHODS", "STATUSES", "STATUS_EXCLUDED", "STATUS_FAILED",
           "STATUS_OK", "ChunkResult", "check_chunk", "check_controller", "simulate_chunk",
           "summarize_chunk", "warm_up"]
