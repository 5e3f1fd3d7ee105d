"""Run chunks on a Dask distributed cluster (``bikepark run SPEC --executor dask``).

:class:`DaskExecutor` implements the executor contract (:mod:`.base`) on Dask's
distributed scheduler: the same chunks, the same resume and the same tables as
the local process pool (the runner does the chunking and the resume; this
module only decides where a chunk is computed and who writes it).

Where the files are written
---------------------------
By the client (the ``bikepark run`` process), as results arrive. A worker
simulates a chunk and encodes its two Parquet parts in memory with the settings
of :func:`bikepark.iotools.durable.write_table`; it returns the
encoded bytes with the :class:`~.base.ChunkReport`, and the client
writes them atomically into the run directory in the local pool's order
(trajectory part, then summary part: a summary part still marks a complete
chunk). Consequences:

- workers never touch ``--out``: a remote cluster needs **no shared file
  system**, only the bikepark package (same version) installed on every worker;
- a worker killed mid-chunk leaves nothing on disk, and the scheduler's
  recomputation of its chunks is written once, by the client;
- the client does the disk I/O, and the parts cross the network: about as many
  bytes as the float64 trajectories (compression barely shrinks them; 2,000 cases of
  2,001 samples are 373 MiB). On a cluster, ``--no-trajectories`` (summaries
  only) sends a few hundred bytes per case.

Tasks
-----
One :meth:`distributed.Client.submit` per chunk, with a deterministic key
:func:`chunk_key` (a digest of the run's identity, the spec's hash, engine, method
and tolerances, and of the run directory, plus the chunk's index), ``retries`` for
exceptions, and at most
``max(4, 2 x cluster threads)`` chunks in flight (the case lists are not all
shipped to the scheduler at once). Results are taken with
:class:`distributed.as_completed` and released once written. When a worker dies
the scheduler reschedules its chunks on the others (a chunk that kills
``distributed.scheduler.allowed-failures`` + 1 workers fails with
``KilledWorker``, reported as :class:`~.base.WorkerError`). On Ctrl-C
(or any error) the futures in flight are cancelled and the completed chunks,
already on disk, are kept for a resume.

Without a scheduler address, a :class:`distributed.LocalCluster` of
``workers`` single-threaded worker processes (default: the core count) is
started on the loopback interface (``127.0.0.1``, no dashboard, logs at ERROR)
and closed at the end. ``dask`` and ``distributed`` are imported only when a
:class:`DaskExecutor` is created (the optional extra ``bikepark[dask]``).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

from ...errors import BikeparkError
from ...iotools import durable, rundir
from .base import ChunkTask, WorkerError
from .local import start_resource_tracker

#: The one-line hint printed when dask.distributed is missing.
INSTALL_HINT = "pip install 'bikepark[dask]'"

#: Retries of a chunk whose task raised (worker loss is handled by the scheduler).
RETRIES = 2

# Preload (as source text) of bikepark's own LocalCluster workers, run in each worker
# process at every (re)start: Ctrl-C reaches the whole foreground process group, and only
# the client handles it (it cancels the futures and closes the cluster), as in the local
# pool. Workers of a cluster given by --scheduler are left alone.
_IGNORE_SIGINT = (
    "import signal\n"
    "def dask_setup(worker):\n"
    "    signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
)


class DaskNotInstalledError(BikeparkError):
    """``--executor dask`` was chosen but dask.distributed cannot be imported."""


def import_distributed():
    """Import and return :mod:`distributed`, or raise :class:`DaskNotInstalledError`."""
    try:
        import distributed
    except ImportError as exc:
        raise DaskNotInstalledError(
            f"executor 'dask' needs dask.distributed, which cannot be imported ({exc}); "
            f"install the extra: {INSTALL_HINT}"
        ) from None
    return distributed


def chunk_key(task: ChunkTask) -> str:
    """Deterministic Dask key of a chunk task.

    Equal work gets an equal key (a rerun of the same spec into the same
    directory), different work a different one; the chunk index stays readable
    in the scheduler's task list.
    """
    content = repr((task.out_dir, sorted(task.identity.items()), task.write_trajectories,
                    task.trajectory_columns, task.index))
    digest = hashlib.sha256(content.encode()).hexdigest()
    return f"bikepark-chunk-{digest[:12]}-{task.index:06d}"


class _InMemoryWriter:
    """A ``writer`` (:mod:`.base`): encode each part as Parquet bytes (as
    :func:`bikepark.iotools.durable.write_table` would write it) and keep its path
    relative to the run directory."""

    def __init__(self, out_dir: str):
        self.out_dir = Path(out_dir)
        self.parts: list[tuple[str, bytes]] = []

    def __call__(self, table, path) -> Path:
        import pyarrow as pa

        sink = pa.BufferOutputStream()
        durable.write_parquet(table, sink)
        rel = Path(path).relative_to(self.out_dir).as_posix()
        self.parts.append((rel, sink.getvalue().to_pybytes()))
        return Path(path)


def task_key(task) -> str:
    """Dask key of a task: :func:`chunk_key` for a run's chunk; for any other task (a
    tune's candidate, which writes nothing) a digest of its pickled content, so equal
    work gets an equal key."""
    if isinstance(task, ChunkTask):
        return chunk_key(task)
    import pickle

    digest = hashlib.sha256(pickle.dumps(task)).hexdigest()
    return f"bikepark-task-{digest[:12]}-{task.index:06d}"


def compute_chunk(fn, task) -> tuple[object, list[tuple[str, bytes]]]:
    """Worker side: run ``fn(task, writer=...)`` and return its report and the encoded
    parts ``[(path relative to the run directory, Parquet bytes), ...]`` in write order
    (none for a task that is not a run's chunk: it writes nothing)."""
    if not isinstance(task, ChunkTask):
        return fn(task, writer=None), []
    writer = _InMemoryWriter(task.out_dir)
    report = fn(task, writer=writer)
    return report, writer.parts


def write_parts(task: ChunkTask, parts: list[tuple[str, bytes]]) -> None:
    """Client side: write a chunk's encoded parts atomically, in the order received."""
    if not parts:
        return
    out_dir = Path(task.out_dir)
    allowed = {f"{rundir.TRAJECTORIES}/{rundir.part_name(task.index)}",
               f"{rundir.CHUNKS}/{rundir.summary_name(task.index)}"}
    for rel, data in parts:
        if rel not in allowed:  # pragma: no cover (a worker running another bikepark)
            raise WorkerError(f"chunk {task.index}: a worker returned the unexpected part "
                              f"{rel!r}; are workers running the same bikepark version?")
        durable.atomic_write(out_dir / rel, lambda tmp, data=data: Path(tmp).write_bytes(data),
                           durable=False)  # made durable by the run's rundir.sync_chunks


class DaskExecutor:
    """Chunks on Dask distributed: a LocalCluster, or the cluster at ``scheduler``.

    Parameters
    ----------
    workers : int, optional
        Worker processes of the LocalCluster (one thread each); default the
        core count. Not allowed with ``scheduler`` (that cluster has its own).
    scheduler : str, optional
        Address of a running scheduler, e.g. ``tcp://10.0.0.5:8786``.
    client : distributed.Client, optional
        Use this client (not closed at the end) instead of either of the above.
    retries : int
        Retries of a chunk whose task raised an exception.
    keep_alive : bool
        Keep the connection (and bikepark's own LocalCluster) between calls of
        :meth:`map_chunks`, until :meth:`close`, for a caller that maps many small
        batches (the tuner maps one generation at a time); by default each call connects
        and closes.

    Raises
    ------
    DaskNotInstalledError
        If dask.distributed is not installed.
    BikeparkError
        If both ``workers`` and ``scheduler`` are given.
    """

    start_method = None

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 client=None, retries: int = RETRIES, keep_alive: bool = False):
        self._distributed = import_distributed()
        if workers is not None and workers < 1:
            raise ValueError(f"workers = {workers} must be >= 1")
        if workers is not None and scheduler is not None:
            raise BikeparkError(f"workers = {workers}: sizes the local cluster only; the "
                                f"cluster at {scheduler} runs the chunks on its own workers")
        self.requested_workers = workers
        self.scheduler = scheduler
        self.retries = retries
        self._client = client
        self.keep_alive = keep_alive
        self._kept = None  # (client, cluster, owned) between calls under keep_alive
        #: Threads of the cluster while running (recorded in the manifest's session).
        self.workers = workers

    # -- connection ---------------------------------------------------------

    def _connect(self):
        """Return ``(client, cluster or None, owned)``."""
        if self._kept is not None:
            return self._kept
        connection = self._open()
        if self.keep_alive:
            self._kept = connection
        return connection

    def close(self, wait: bool = True) -> None:
        """Close the connection kept under ``keep_alive`` (and bikepark's own cluster)."""
        kept, self._kept = self._kept, None
        if kept is not None:
            _close(*kept)

    def _open(self):
        dist = self._distributed
        if self._client is not None:
            return self._client, None, False
        if self.scheduler is not None:
            try:
                client = dist.Client(self.scheduler, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                msg = " ".join(str(exc).split())
                raise BikeparkError(f"scheduler {self.scheduler}: cannot connect ({msg})") \
                    from None
            return client, None, True
        n = self.requested_workers or os.cpu_count() or 1
        start_resource_tracker()  # before the cluster's processes: it survives a SIGHUP
        cluster = dist.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                    host="127.0.0.1", dashboard_address=None,
                                    silence_logs=logging.ERROR, preload=[_IGNORE_SIGINT])
        try:
            client = dist.Client(cluster, set_as_default=False)
        except BaseException:
            cluster.close()
            raise
        return client, cluster, True

    @staticmethod
    def _threads(client) -> int:
        return sum(client.nthreads().values())

    # -- Executor protocol --------------------------------------------------

    def map_chunks(self, fn, tasks):
        """Submit ``fn`` on each task (``fn(task, writer=...)``), write each finished
        chunk's parts, and yield its report, in completion order."""
        tasks = iter(tasks)
        first = next(tasks, None)
        if first is None:  # everything reused: no cluster needed
            return
        dist = self._distributed
        client, cluster, owned = self._connect()
        queue = _prepend(first, tasks)
        in_flight: dict = {}
        # Results come with the completion events: no blocking Future.result() (a
        # client.sync call) in this thread, where a Ctrl-C landing inside
        # distributed's sync() before its coroutine starts makes distributed log a
        # NameError traceback (distributed 2026.11, utils.sync.cancel).
        done = dist.as_completed(loop=client.loop, with_results=True, raise_errors=False)

        def top_up(window: int) -> None:
            while len(in_flight) < window:
                task = next(queue, None)
                if task is None:
                    return
                fut = client.submit(compute_chunk, fn, task, key=task_key(task),
                                    retries=self.retries)
                in_flight[fut.key] = (fut, task)
                done.add(fut)

        try:
            threads = self._threads(client)
            self.workers = threads or self.workers
            window = max(4, 2 * threads)
            top_up(window)
            for fut, result in done:
                _, task = in_flight.pop(fut.key)
                if fut.status == "error":
                    _, exc, tb = result
                    if isinstance(exc, dist.KilledWorker):
                        raise WorkerError(
                            f"chunk {task.index} killed the workers that ran it ({exc}); "
                            "completed chunks are kept, run the same command again to resume"
                        ) from None
                    raise exc.with_traceback(tb)
                report, parts = result
                write_parts(task, parts)
                fut.release()
                top_up(window)
                yield report
        finally:
            # Ctrl-C, an error, or the consumer stopping: cancel what is still running;
            # completed chunks are on disk already. The completion tracker is emptied first
            # and the teardown's own logging muted: a future still tracked when the
            # connection closes makes tornado log a CommClosedError traceback (distributed
            # 2026.11), which is noise once the run has stopped.
            stopping = bool(in_flight)
            if in_flight:
                client.cancel([f for f, _ in in_flight.values()])
            done.clear()
            with _quiet_teardown(stopping):
                if self._kept is None or stopping:
                    self._kept = None
                    _close(client, cluster, owned)


def _close(client, cluster, owned: bool) -> None:
    """Close a connection of :meth:`DaskExecutor._connect` (a given client stays open)."""
    if owned:
        client.close()
        if cluster is not None:
            cluster.close()


class _quiet_teardown:
    """Raise the level of tornado's and distributed's loggers while a stopped run closes
    its client (``active`` false: no change)."""

    NAMES = ("tornado.application", "tornado.general", "distributed", "asyncio")

    def __init__(self, active: bool):
        self.active = active
        self.saved: list = []

    def __enter__(self):
        if self.active:
            for name in self.NAMES:
                log = logging.getLogger(name)
                self.saved.append((log, log.level))
                log.setLevel(logging.CRITICAL)
        return self

    def __exit__(self, *exc):
        for log, level in self.saved:
            log.setLevel(level)


def _prepend(first, rest):
    yield first
    yield from rest
