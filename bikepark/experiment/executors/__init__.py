"""Where chunks run: this process, a local process pool, or a Dask cluster.

:mod:`.base` states the contract; :mod:`.local` and :mod:`.dask` implement it;
:func:`make_executor` picks one.
"""

from __future__ import annotations

import os

from ...errors import BikeparkError
from .base import ChunkReport, ChunkTask, Executor, WorkerError
from .local import START_METHOD_ENV, LocalPoolExecutor, SerialExecutor

EXECUTORS = ("local", "dask")


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform says)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover (no affinity API)
        return os.cpu_count() or 1


def capped_workers(workers: int, notes: list[str]) -> int:
    """``workers`` capped at :func:`available_cores`; a note in ``notes`` when capped."""
    cores = available_cores()
    if workers > cores:
        notes.append(f"--workers {workers} capped at the {cores} available cores")
        return cores
    return workers


def make_executor(workers: int | None, start_method: str | None = None,
                  executor: str = "local", scheduler: str | None = None,
                  warm_engine: str | None = None, keep_alive: bool = False) -> Executor:
    """Serial executor for one worker, a local pool otherwise; with ``executor="dask"``
    a :class:`bikepark.experiment.executors.dask.DaskExecutor` (a LocalCluster of
    ``workers`` processes, default the core count, or the cluster at ``scheduler``). A
    local pool's workers load ``warm_engine`` as they start; with ``keep_alive`` a pool's
    workers, or a Dask connection, stay between calls of ``map_chunks`` until
    ``close()``."""
    if executor == "dask":
        from .dask import DaskExecutor

        return DaskExecutor(workers, scheduler, keep_alive=keep_alive)
    if executor != "local":
        raise BikeparkError(f"executor = {executor!r}: must be one of {', '.join(EXECUTORS)}")
    if scheduler is not None:
        raise BikeparkError(f"scheduler = {scheduler!r}: only used with executor 'dask'")
    workers = 2 if workers is None else workers
    if workers == 1:
        return SerialExecutor()
    return LocalPoolExecutor(workers, start_method, warm_engine, keep_alive)


__all__ = ["EXECUTORS", "START_METHOD_ENV", "ChunkReport", "ChunkTask", "Executor",
           "LocalPoolExecutor", "SerialExecutor", "WorkerError", "available_cores",
           "capped_workers", "make_executor"]
