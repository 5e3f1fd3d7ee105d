"""Run an expanded spec: chunks of cases, an executor, resume, progress.

The cases of a spec, sorted by ``case_id``, are cut into consecutive chunks of
``options.chunk_size`` cases (never derived from the worker count, so the
stored tables do not depend on it). :func:`run_chunk` simulates one chunk,
writes its trajectory part and its summary part atomically, and returns only a
small :class:`ChunkReport`: trajectories never travel through pipes.

A chunk is complete when its summary part exists (it is written after the
trajectory part). Rerunning the same spec into the same directory computes
only incomplete chunks, then assembles ``cases.parquet`` from all summary parts,
so a resumed run and an uninterrupted one give equal tables.

Executors (:class:`Executor`): :class:`SerialExecutor` runs chunks in-process;
:class:`LocalPoolExecutor` runs them in a process pool under any
multiprocessing start method (``fork``, ``spawn``, ``forkserver``);
:class:`bikepark.executor_dask.DaskExecutor` (``executor="dask"`` of
:func:`make_executor`) runs them on a Dask cluster, where the client writes the parts.
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from . import __version__, engines, metrics, store
from .errors import BikeparkError, ParameterError
from .spec import CaseSpec, Spec, expand

#: Environment variable naming the multiprocessing start method (fork, spawn, forkserver).
START_METHOD_ENV = "BIKEPARK_START_METHOD"


class RunDirError(BikeparkError):
    """The output directory holds something else (another spec's run, foreign files)."""


class WorkerError(BikeparkError):
    """A worker process died (killed, out of memory, crashed); completed chunks are kept."""


class RunInterrupted(BikeparkError):
    """The run was interrupted (Ctrl-C); completed chunks are kept for a resume."""

    def __init__(self, message: str, done: int, total: int):
        super().__init__(message)
        self.done = done
        self.total = total


# ---------------------------------------------------------------------------
# Chunks
# ---------------------------------------------------------------------------


def make_chunks(cases: Sequence[CaseSpec], chunk_size: int) -> list[list[CaseSpec]]:
    """Consecutive slices of ``chunk_size`` cases, in the given (case_id) order."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size} must be >= 1")
    return [list(cases[i:i + chunk_size]) for i in range(0, len(cases), chunk_size)]


@dataclass(frozen=True)
class ChunkTask:
    """Plain-data description of one work unit (picklable under any start method)."""

    index: int
    cases: tuple[CaseSpec, ...]
    out_dir: str
    engine: str
    rtol: float | None
    atol: float | None
    write_trajectories: bool
    trajectory_columns: tuple[str, ...] | None = None


@dataclass(frozen=True)
class ChunkReport:
    """What a worker sends back: counts, the summary part's path and its rows (a few KB),
    never trajectories. The rows spare the parent re-reading every summary part."""

    index: int
    n_cases: int
    n_ok: int
    n_failed: int
    n_skipped: int
    n_flagged: int
    summary_path: str
    summary: object = field(default=None, repr=False, compare=False)  # pa.Table


def _simulate_robust(cases, engine, rtol, atol) -> engines.ChunkResult:
    """Call the engine on cases sharing (horizon, dt); if it raises, retry case by case
    so one bad case cannot take the chunk down."""
    try:
        return engines.simulate_chunk(cases, engine, rtol, atol)
    except Exception:  # noqa: BLE001 (any engine crash becomes per-case failures)
        pass
    t = cases[0].times
    out = engines.empty_chunk(t, len(cases))
    for i, case in enumerate(cases):
        try:
            r = engines.simulate_chunk([case], engine, rtol, atol)
        except Exception as exc:  # noqa: BLE001
            out.message[i] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            continue
        out.status[i], out.message[i] = r.status[0], r.message[0]
        for name, arr in out.columns.items():
            arr[i] = r.columns[name][0]
    return out


def run_chunk(index: int, cases: Sequence[CaseSpec], out_dir: str, engine: str,
              rtol: float | None, atol: float | None,
              write_trajectories: bool = True, writer=None,
              trajectory_columns: tuple[str, ...] | None = None) -> ChunkReport:
    """Simulate one chunk and write its parts atomically (trajectories first, then summary).

    Cases are simulated in sub-batches sharing ``(horizon, dt)`` (what engines
    require); rows are written in the chunk's (case_id) order. A case whose
    integration raises or yields non-finite values is ``failed``, a case on the
    excluded set ``skipped``; neither stops the chunk.

    Parameters
    ----------
    index : int
        Chunk number (names the part files).
    cases : sequence of CaseSpec
        The chunk, in case_id order.
    out_dir : str
        Run directory.
    engine : str
        One of :data:`bikepark.engines.ENGINES`.
    rtol, atol : float or None
        Integrator tolerances (None: the engine's defaults).
    write_trajectories : bool
        Write ``trajectories.parquet/part-<index>.parquet``.
    writer : callable, optional
        ``writer(table, path) -> path`` writes each part (default
        :func:`bikepark.store.write_part`); the Dask executor passes one that
        encodes the Parquet file in memory so the client writes it.
    trajectory_columns : tuple of str, optional
        The spec's ``options.trajectory_columns`` (None: every column is stored).

    Returns
    -------
    ChunkReport
    """
    n = len(cases)
    status = [engines.STATUS_FAILED] * n
    message = ["not simulated"] * n
    summary = {c: np.full(n, np.nan) for c in metrics.SUMMARY_COLUMNS}
    cusps: list[int | None] = [None] * n
    batches = []  # (chunk positions of a sub-batch's ok cases, t, their columns)

    by_grid: dict[tuple[float, float], list[int]] = {}
    for i, cs in enumerate(cases):
        by_grid.setdefault((cs.case.horizon, cs.case.dt), []).append(i)
    for idx in by_grid.values():
        sub = [cases[i].case for i in idx]
        res = _simulate_robust(sub, engine, rtol, atol)
        summ, finite = engines.summarize_chunk(res, [c.gains.rate for c in sub],
                                               [c.target[2] for c in sub], engine)
        ok = []
        for j, i in enumerate(idx):
            st, msg = res.status[j], res.message[j]
            if st == engines.STATUS_OK and not finite[j]:
                st, msg = engines.STATUS_FAILED, "non-finite values in the trajectory"
            status[i], message[i] = st, msg
            if st == engines.STATUS_OK:
                ok.append(j)
                for c in metrics.SUMMARY_COLUMNS:
                    summary[c][i] = summ[c][j]
                cusps[i] = int(summ["cusps"][j])
        if ok and write_trajectories:
            cols = (res.columns if len(ok) == len(idx)
                    else {c: a[ok] for c, a in res.columns.items()})
            batches.append(([idx[j] for j in ok], res.t, cols))

    # The summary part is written only after the trajectory part, so a summary part
    # implies its trajectory part.
    if write_trajectories:
        names = store.stored_columns(trajectory_columns)
        table = store.concat_trajectory_tables(
            [(pos, store.trajectory_table([cases[i].case_id for i in pos], t, cols, names))
             for pos, t, cols in batches], names)
        (writer or store.write_part)(table, store.part_path(out_dir, index))

    rows = {
        "case_id": [c.case_id for c in cases], "group": [c.group for c in cases],
        "x0": [c.case.x0 for c in cases], "y0": [c.case.y0 for c in cases],
        "theta0": [c.case.theta0 for c in cases], "v0": [c.case.v0 for c in cases],
        "k1": [c.case.gains.k1 for c in cases], "k2": [c.case.gains.k2 for c in cases],
        "k3": [c.case.gains.k3 for c in cases], "k4": [c.case.gains.k4 for c in cases],
        "wheelbase": [c.case.wheelbase for c in cases],
        "target_x": [c.case.target[0] for c in cases],
        "target_y": [c.case.target[1] for c in cases],
        "target_theta": [c.case.target[2] for c in cases],
        "horizon": [c.case.horizon for c in cases], "dt": [c.case.dt for c in cases],
        "rate": [c.case.gains.rate for c in cases],
        "status": status, "message": message,
        **{c: summary[c] for c in metrics.SUMMARY_COLUMNS if c != "cusps"},
        "cusps": cusps,
    }
    summary_table = store.cases_table(rows)
    path = (writer or store.write_part)(summary_table, store.summary_path(out_dir, index))
    flagged = int(np.sum(summary["bound_ratio"] > 1.0 + metrics.BOUND_TOLERANCE))
    return ChunkReport(index, n, status.count(engines.STATUS_OK),
                       status.count(engines.STATUS_FAILED),
                       status.count(engines.STATUS_SKIPPED), flagged, str(path), summary_table)


def run_task(task: ChunkTask, writer=None) -> ChunkReport:
    """:func:`run_chunk` on a :class:`ChunkTask` (the function executors map)."""
    return run_chunk(task.index, task.cases, task.out_dir, task.engine, task.rtol,
                     task.atol, task.write_trajectories, writer, task.trajectory_columns)


# ---------------------------------------------------------------------------
# Executors
# ---------------------------------------------------------------------------


class Executor(Protocol):
    """Runs chunk tasks somewhere and yields their reports in completion order.

    Implementations: :class:`SerialExecutor`, :class:`LocalPoolExecutor` and
    :class:`bikepark.executor_dask.DaskExecutor`. ``map_chunks`` must let
    ``KeyboardInterrupt`` propagate after stopping its workers; completed chunks are
    already on disk.
    """

    def map_chunks(self, fn: Callable[[ChunkTask], ChunkReport],
                   tasks: Iterable[ChunkTask]) -> Iterator[ChunkReport]: ...


class SerialExecutor:
    """Runs chunks one after the other in this process (``--workers 1``)."""

    workers = 1

    def map_chunks(self, fn, tasks):
        for task in tasks:
            yield fn(task)


def _worker_init(warm_engine: str | None = None) -> None:
    # Ctrl-C goes to the whole foreground process group; only the parent handles it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if warm_engine is not None:
        try:
            engines.warm_up(warm_engine)
        except Exception:  # noqa: BLE001 (the first real chunk reports the engine's error)
            pass
    # The worker's long-lived objects (numpy, pyarrow, numba's dispatchers and type
    # caches: about 116,000 tracked objects) move to the permanent generation, so the
    # cyclic collector stops re-scanning them while the worker runs chunks (6-7% of a
    # worker's steady-state CPU time at dt = 0.01 before, by perf; benchmarks/RESULTS.md).
    # Only in pool workers: the library never freezes its caller's heap.
    gc.collect()
    gc.freeze()


def _noop() -> None:
    return None


class LocalPoolExecutor:
    """A local process pool (:class:`concurrent.futures.ProcessPoolExecutor`).

    Parameters
    ----------
    workers : int
        Number of worker processes (>= 1).
    start_method : str, optional
        ``fork``, ``spawn`` or ``forkserver``; default: the environment variable
        :data:`START_METHOD_ENV`, else the platform default.
    """

    def __init__(self, workers: int = 2, start_method: str | None = None,
                 warm_engine: str | None = None):
        import multiprocessing

        if workers < 1:
            raise ValueError(f"workers = {workers} must be >= 1")
        self.workers = workers
        method = start_method or os.environ.get(START_METHOD_ENV) or None
        valid = multiprocessing.get_all_start_methods()
        if method is not None and method not in valid:
            raise BikeparkError(f"start method {method!r} is not one of {', '.join(valid)}")
        self.context = multiprocessing.get_context(method)
        self.start_method = self.context.get_start_method()
        self.warm_engine = warm_engine
        self._pool = None

    def start(self) -> None:
        """Start the workers now, so they load the engine (``warm_engine``) while the
        parent is still expanding and checking the spec."""
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=self.context,
                                             initializer=_worker_init,
                                             initargs=(self.warm_engine,))
            for _ in range(self.workers):
                self._pool.submit(_noop)

    def close(self) -> None:
        """Stop workers started by :meth:`start` that never got to :meth:`map_chunks`."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def map_chunks(self, fn, tasks):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        self.start()
        pool, self._pool = self._pool, None
        pending = set()
        tasks = iter(tasks)
        window = 2 * self.workers
        try:
            while True:
                while len(pending) < window:
                    task = next(tasks, None)
                    if task is None:
                        break
                    pending.add(pool.submit(fn, task))
                if not pending:
                    break
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in sorted(finished, key=lambda f: f.result().index):
                    yield fut.result()
        except BrokenProcessPool as exc:
            _terminate(pool)
            raise WorkerError(f"a worker process died ({exc}); completed chunks are kept, "
                              "run the same command again to resume") from None
        except BaseException:
            _terminate(pool)
            raise
        pool.shutdown(wait=True)


def _terminate(pool) -> None:
    """Stop a ProcessPoolExecutor now: cancel queued work and kill its workers."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


def make_executor(workers: int | None, start_method: str | None = None,
                  executor: str = "local", scheduler: str | None = None,
                  warm_engine: str | None = None) -> Executor:
    """Serial executor for one worker, a local pool otherwise; with ``executor="dask"``
    a :class:`bikepark.executor_dask.DaskExecutor` (a LocalCluster of ``workers``
    processes, default the core count, or the cluster at ``scheduler``). A local
    pool's workers load ``warm_engine`` as they start."""
    if executor == "dask":
        from .executor_dask import DaskExecutor

        return DaskExecutor(workers, scheduler)
    if executor != "local":
        raise BikeparkError(f"executor = {executor!r}: must be 'local' or 'dask'")
    if scheduler is not None:
        raise BikeparkError(f"scheduler = {scheduler!r}: only used with executor 'dask'")
    workers = 2 if workers is None else workers
    if workers == 1:
        return SerialExecutor()
    return LocalPoolExecutor(workers, start_method, warm_engine)


# ---------------------------------------------------------------------------
# Progress
# ---------------------------------------------------------------------------


def _fmt_duration(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


class Progress:
    """Progress of a run: a bar (from the caller's ``bar_factory``), lines, or nothing.

    Parameters
    ----------
    total : int
        Cases in the run.
    done : int
        Cases already complete (resume).
    mode : {"bar", "lines", "quiet"}
    stream : file
        Where progress lines go (default stderr).
    bar_factory : callable, optional
        Needed for ``mode="bar"``; see :func:`run`.
    """

    def __init__(self, total: int, done: int = 0, failed: int = 0, mode: str = "lines",
                 stream=None, bar_factory=None):
        self.total, self.done, self.failed = total, done, failed
        self.start_done = done
        self.mode = mode
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self._last = 0.0
        self._bar = None
        if mode == "bar":
            if bar_factory is None:
                raise ParameterError("progress", mode, "a bar needs a bar_factory")
            self._bar = bar_factory(total, done, self._info)

    def _info(self) -> str:
        elapsed = time.monotonic() - self.t0
        new = self.done - self.start_done
        rate = new / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        return f"{rate:.1f} cases/s  ETA {_fmt_duration(eta)}  failed {self.failed}"

    def update(self, report: ChunkReport) -> None:
        self.done += report.n_cases
        self.failed += report.n_failed
        if self.mode == "bar":
            self._bar.update(report.n_cases)
        elif self.mode == "lines":
            now = time.monotonic()
            if now - self._last >= 1.0 or self.done >= self.total:
                self._last = now
                pct = 100.0 * self.done / self.total if self.total else 100.0
                print(f"[{self.done}/{self.total}] {pct:5.1f}%  {self._info()}",
                      file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


# ---------------------------------------------------------------------------
# The run
# ---------------------------------------------------------------------------


@dataclass
class RunResult:
    """Outcome of :func:`run`."""

    out_dir: Path
    n_cases: int
    n_ok: int
    n_failed: int
    n_skipped: int
    n_flagged: int
    chunks_total: int
    chunks_computed: int
    chunks_reused: int
    wall_time: float
    trajectories: bool
    flagged_ids: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The end-of-run paragraph."""
        reuse = (f" ({self.chunks_reused} of {self.chunks_total} chunks reused from an earlier "
                 "run)" if self.chunks_reused else "")
        traj = (f" and trajectories in {self.out_dir / store.TRAJECTORIES}/"
                if self.trajectories else " (no trajectories)")
        bound = (f"All ok cases satisfy Theorem 1's bound V(t) <= V(0) exp(-2 lambda t) "
                 f"within {metrics.BOUND_TOLERANCE:g}."
                 if self.n_flagged == 0 else
                 f"WARNING: {self.n_flagged} case(s) exceed Theorem 1's bound by more than "
                 f"{metrics.BOUND_TOLERANCE:g} (bound_ratio > 1 + {metrics.BOUND_TOLERANCE:g}), "
                 f"e.g. {', '.join(self.flagged_ids[:5])}.")
        return (f"{self.n_cases} cases: {self.n_ok} ok, {self.n_failed} failed, "
                f"{self.n_skipped} skipped, in {_fmt_duration(self.wall_time)} wall time"
                f"{reuse}. Summaries in {self.out_dir / store.CASES}{traj}. {bound}")


def _versions(engine: str) -> dict:
    import platform
    from importlib.metadata import PackageNotFoundError, version

    out = {"bikepark": __version__, "python": platform.python_version()}
    libs = ["numpy", "scipy", "pyarrow", "PyYAML"] + (["numba"] if engine == "numba" else [])
    for lib in libs:
        try:
            out[lib] = version(lib)
        except PackageNotFoundError:  # pragma: no cover
            out[lib] = None
    return out


def _check_run_dir(out_dir: Path, spec_hash: str, force: bool) -> dict | None:
    """Refuse a directory holding another spec's run (unless ``force``); return the old
    manifest of a resumable run of the same spec."""
    if not out_dir.exists():
        return None
    if not out_dir.is_dir():
        raise RunDirError(f"{out_dir}: exists and is not a directory")
    try:
        manifest = store.read_manifest(out_dir)
    except ValueError:
        manifest = {}
    if manifest is not None and manifest.get("spec_hash") == spec_hash:
        return manifest
    if force:
        store.clear_run(out_dir)
        return None
    if manifest is not None:
        old = manifest.get("spec_hash", "?")
        raise RunDirError(
            f"{out_dir}: holds a run of a different spec (hash {str(old)[:12]}, this spec "
            f"{spec_hash[:12]}); use --force to overwrite it or --out for another directory"
        )
    if any(out_dir.iterdir()):
        raise RunDirError(f"{out_dir}: is not empty and holds no bikepark run; use --force "
                          "to write into it anyway or --out for another directory")
    return None


def _sigterm_as_interrupt() -> Callable[[], None]:
    """Treat SIGTERM like Ctrl-C while chunks run (workers stopped, chunks kept);
    return a function restoring the previous handler. No-op outside the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    return lambda: signal.signal(signal.SIGTERM, previous)


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def run(spec: Spec, out_dir, workers: int = 2, *, force: bool = False,
        write_trajectories: bool = True, progress: str = "lines",
        start_method: str | None = None, executor: Executor | None = None,
        stream=None, bar_factory=None) -> RunResult:
    """Simulate every case of ``spec`` into ``out_dir``, resuming an earlier partial run.

    Parameters
    ----------
    spec : Spec
        A validated spec (its options name engine, tolerances and chunk size).
    out_dir : path-like
        Run directory (created).
    workers : int
        Worker processes; 1 runs in-process.
    force : bool
        Overwrite a run of a different spec (only bikepark's own files are removed).
    write_trajectories : bool
        Store trajectories (``False``: summaries only).
    progress : {"bar", "lines", "quiet"}
        Progress display on ``stream`` (default stderr).
    bar_factory : callable, optional
        For ``progress="bar"``: ``bar_factory(total, done, info) -> bar`` returns an
        object with ``update(n_cases)`` and ``close()``; ``info()`` gives the rate,
        ETA and failures text. The CLI passes a click progress bar; the library
        itself never imports click.
    start_method : str, optional
        Multiprocessing start method (see :class:`LocalPoolExecutor`).
    executor : Executor, optional
        Use this executor instead of :func:`make_executor`.

    Returns
    -------
    RunResult

    Raises
    ------
    RunDirError
        If ``out_dir`` holds another spec's run and ``force`` is false.
    RunInterrupted
        On Ctrl-C, after stopping the workers; completed chunks stay on disk.
    """
    if progress not in ("bar", "lines", "quiet"):
        raise ParameterError("progress", progress, "one of bar, lines, quiet")
    if progress == "bar" and bar_factory is None:
        raise ParameterError("progress", progress, "a bar needs a bar_factory")
    t0 = time.monotonic()
    started = _utc_now()
    out_dir = Path(out_dir)
    spec_hash = spec.hash
    old = _check_run_dir(out_dir, spec_hash, force)
    out_dir.mkdir(parents=True, exist_ok=True)
    store.remove_temporaries(out_dir)
    own_executor = executor is None
    if own_executor:
        # no more processes than chunks: a 4-case spec runs in-process
        n_chunks = -(-spec.n_cases // spec.options.chunk_size)
        executor = make_executor(max(1, min(2 if workers is None else workers, n_chunks)),
                                 start_method,
                                 warm_engine=spec.options.engine)
        if not (old or {}).get("status") == "complete" and hasattr(executor, "start"):
            executor.start()  # workers load the engine while the cases are expanded
    try:
        return _run(spec, out_dir, executor, old, t0, started, spec_hash, workers,
                    write_trajectories, progress, stream, bar_factory)
    finally:
        if own_executor and hasattr(executor, "close"):
            executor.close()


def _run(spec, out_dir, executor, old, t0, started, spec_hash, workers, write_trajectories,
         progress, stream, bar_factory) -> RunResult:
    cases = expand(spec)
    chunks = make_chunks(cases, spec.options.chunk_size)
    opts = spec.options
    base = {
        "format": "bikepark-run/1",
        "spec_hash": spec_hash,
        "spec": spec.normalized(),
        "source": spec.source,
        "versions": _versions(opts.engine),
        "n_cases": len(cases),
        "n_chunks": len(chunks),
        "sessions": list(old.get("sessions", [])) if old else [],
    }
    store.write_json({**base, "status": "running"}, out_dir / store.MANIFEST)

    todo = [i for i in range(len(chunks))
            if not store.chunk_done(out_dir, i, write_trajectories, len(chunks[i]))]
    done_cases = len(cases) - sum(len(chunks[i]) for i in todo)
    prog = Progress(len(cases), done_cases, 0, progress, stream, bar_factory)
    tasks = (ChunkTask(i, tuple(chunks[i]), str(out_dir), opts.engine, opts.rtol, opts.atol,
                       write_trajectories, opts.trajectory_columns) for i in todo)
    computed = 0
    fresh = {}  # chunk index -> summary rows computed in this session
    restore = _sigterm_as_interrupt()
    try:
        for report in executor.map_chunks(run_task, tasks):
            computed += 1
            fresh[report.index] = report.summary
            prog.update(report)
    except KeyboardInterrupt:
        prog.close()
        store.sync_chunks(out_dir, len(chunks))  # what is complete stays on disk
        n_done = sum(store.chunk_done(out_dir, i, write_trajectories, len(chunks[i]))
                     for i in range(len(chunks)))
        raise RunInterrupted(
            f"interrupted: {n_done} of {len(chunks)} chunks are complete and kept in "
            f"{out_dir}; run the same command again to resume", n_done, len(chunks)
        ) from None
    finally:
        restore()
        prog.close()

    store.sync_chunks(out_dir, len(chunks))  # every part durable before the run completes
    table = store.read_summaries(out_dir, len(chunks), fresh)
    store.write_table(table, out_dir / store.CASES)
    status = table.column("status").to_pylist()
    ratio = np.array(table.column("bound_ratio").to_pylist(), dtype=float)  # no pandas
    with np.errstate(invalid="ignore"):
        flag = ratio > 1.0 + metrics.BOUND_TOLERANCE
    ids = table.column("case_id").to_pylist()
    flagged_ids = [ids[i] for i in np.flatnonzero(flag)]
    has_traj = all(store.part_path(out_dir, i).exists() for i in range(len(chunks)))
    wall = time.monotonic() - t0
    result = RunResult(
        out_dir, len(cases), status.count("ok"), status.count("failed"),
        status.count("skipped"), len(flagged_ids), len(chunks), computed,
        len(chunks) - computed, wall, has_traj, flagged_ids,
    )
    session = {"started": started, "finished": _utc_now(), "wall_time_s": round(wall, 3),
               "chunks_computed": computed, "workers": getattr(executor, "workers", workers),
               "executor": type(executor).__name__,
               "start_method": getattr(executor, "start_method", None)}
    manifest = {
        **base,
        "status": "complete",
        "counts": {"ok": result.n_ok, "failed": result.n_failed, "skipped": result.n_skipped,
                   "bound_flagged": result.n_flagged},
        "bound_tolerance": metrics.BOUND_TOLERANCE,
        "trajectories": has_traj,
        "files": {"cases": store.CASES, "trajectories": store.TRAJECTORIES if has_traj else None},
        "sessions": base["sessions"] + [session],
        "timing": {"wall_time_s": round(wall, 3),
                   "wall_time_total_s": round(sum(s["wall_time_s"] for s in
                                                  base["sessions"] + [session]), 3)},
    }
    store.write_json(manifest, out_dir / store.MANIFEST)
    store.sync_run_dirs(out_dir)
    return result
