"""The contract between the runner and the executors that run its chunks.

A chunk task (:class:`ChunkTask`) is plain, picklable data. The runner gives an
executor a function ``fn`` and an iterable of tasks; the executor calls
``fn(task, writer=writer)`` somewhere and yields the :class:`ChunkReport` of each task,
in completion order:

* ``writer`` is ``None`` (the task writes its parts into the run directory itself, with
  :func:`bikepark.iotools.durable.write_part`) or a callable ``writer(table, path) -> path``
  that takes each part instead (the Dask executor encodes them in the worker and writes
  them in the client);
* ``KeyboardInterrupt`` propagates after the executor has stopped its workers; completed
  chunks are already on disk;
* a worker that dies becomes :class:`WorkerError`.

Implementations: :class:`~.local.SerialExecutor`, :class:`~.local.LocalPoolExecutor`
and :class:`~.dask.DaskExecutor`; :func:`bikepark.experiment.executors.make_executor`
picks one.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol

from ...errors import BikeparkError


class WorkerError(BikeparkError):
    """A worker process died (killed, out of memory, crashed); completed chunks are kept."""


@dataclass(frozen=True)
class ChunkTask:
    """Plain-data description of one work unit (picklable under any start method).

    The worker expands its own cases from the spec (``spec.chunk(index)``), so no list
    of cases crosses a pipe.
    """

    index: int
    spec: object  # bikepark.experiment.spec.Spec
    out_dir: str
    write_trajectories: bool
    trajectory_columns: tuple[str, ...]
    cases_schema: object  # pyarrow.Schema of cases.parquet
    #: What shaped the run's results (:func:`bikepark.iotools.schema.identity`, computed
    #: once by the runner): every part of the chunk carries it, with the chunk's place.
    identity: dict = field(compare=False)


@dataclass(frozen=True)
class ChunkReport:
    """What a worker sends back: counts, the summary part's path and its rows (a few KB),
    never trajectories."""

    index: int
    n_cases: int
    n_ok: int
    n_failed: int
    n_excluded: int
    n_flagged: int
    summary_path: str
    summary: object = field(default=None, repr=False, compare=False)  # pa.Table


#: ``writer(table, path) -> path``: where a chunk's parts go instead of the run directory.
Writer = Callable[[object, object], object]


class Executor(Protocol):
    """Runs chunk tasks somewhere and yields their reports in completion order (see the
    module docstring for the rules)."""

    def map_chunks(self, fn: Callable[..., ChunkReport],
                   tasks: Iterable[ChunkTask]) -> Iterator[ChunkReport]: ...
