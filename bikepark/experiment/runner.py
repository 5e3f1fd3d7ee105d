"""Run a spec: chunks of cases, an executor, resume, the run directory's lock.

The cases of a spec, in spec order (:meth:`bikepark.experiment.spec.Spec.iter_cases`),
are cut into consecutive chunks of ``options.chunk_size`` cases (never derived from the
worker count, so the stored tables do not depend on it). :func:`run_chunk` expands and
simulates one chunk, writes its trajectory part and its summary part atomically, and
returns only a small :class:`~.executors.ChunkReport`: trajectories never travel
through pipes.

A chunk is complete when its summary part exists (it is written after the trajectory
part) and its parts carry the run's identity, what shaped them, and the chunk's place
(:func:`bikepark.iotools.rundir.chunk_done`), checked without rebuilding its cases. The
whole run answers Ctrl-C, SIGTERM and SIGHUP (:mod:`bikepark.interrupts`), whatever runs
inside its chunks.
Rerunning the same spec into the same directory computes only incomplete chunks, then
assembles ``cases.parquet`` from all summary parts, streaming, so a resumed run and an
uninterrupted one give equal tables and memory does not grow with the number of cases.
The run holds the directory's lock (:class:`bikepark.iotools.lock.RunLock`) from
before it looks at the directory until it has written the manifest. What a kill, Ctrl-C
or a full disk leaves behind, and the exit codes: docs/robustness.md. Progress is
reported through :mod:`bikepark.progress` (the command line shows it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import interrupts
from ..iotools import durable, rundir
from ..iotools.rundir import RunDirError
from ..iotools.schema import (
    FORMAT,
    case_columns,
    cases_schema,
    cases_table,
    chunk_identity,
    concat_trajectory_tables,
    outcome_names,
    split_measured,
    stored_columns,
    trajectory_table,
    with_identity,
)
from ..progress import Progress, ProgressEvent, check_progress, fmt_duration
from ..sim import engines, metrics
from ..sim.case import Case
from .executors import (
    ChunkReport,
    ChunkTask,
    Executor,
    WorkerError,
    capped_workers,
    make_executor,
)
from .spec import CaseSpec, Spec
from .workdir import RunInterrupted, claim, holding, identity, short_path, storage_error, versions

#: Summary rows of chunks computed in this session kept in memory for the final
#: ``cases.parquet`` (beyond, the parts are read back from disk): bounds the parent's
#: memory whatever the number of cases.
KEEP_SUMMARY_ROWS = 100_000
#: Rows per row group of ``cases.parquet``.
CASES_ROW_GROUP = 65_536

__all__ = ["ChunkReport", "ChunkTask", "RunDirError", "RunInterrupted", "RunResult",
           "WorkerError", "make_executor", "run", "run_chunk"]


# ---------------------------------------------------------------------------
# One chunk
# ---------------------------------------------------------------------------


def noise_keys(items: Sequence[CaseSpec]) -> list[int]:
    """The noise stream of each case: 63 bits of its case id (so equal cases of two
    groups draw different noise, and a case draws the same noise in every run)."""
    return [int(c.case_id, 16) >> 1 for c in items]


def _simulate_robust(cases: Sequence[Case], keys, engine, rtol, atol) -> engines.ChunkResult:
    """Call the engine on cases sharing (horizon, dt); if it raises, retry case by case
    so one bad case cannot take the chunk down."""
    try:
        return engines.simulate_chunk(cases, engine, rtol, atol, keys)
    except Exception:  # noqa: BLE001 (any engine crash becomes per-case failures)
        pass
    out = engines.ChunkResult.empty(cases[0].times, len(cases))
    for i, case in enumerate(cases):
        interrupts.check()  # a stop signal an engine's library swallowed
        try:
            r = engines.simulate_chunk([case], engine, rtol, atol, [keys[i]])
        except Exception as exc:  # noqa: BLE001
            out.message[i] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
            continue
        out.status[i], out.message[i] = r.status[0], r.message[0]
        out.n_valid[i], out.diverged[i] = r.n_valid[0], r.diverged[0]
        for name, arr in out.columns.items():
            arr[i] = r.columns[name][0]
    return out


def simulate_summaries(items: Sequence[CaseSpec], engine: str, rtol=None, atol=None):
    """Simulate cases in memory and keep only their summaries (no trajectory, no file):
    what :func:`run_chunk` computes for ``cases.parquet``, for callers such as the tuner.

    Cases are simulated in sub-batches sharing ``(horizon, dt)`` with the noise streams of
    their case ids (:func:`noise_keys`), so a case gives the same summary here as in a
    run of a spec holding it.

    Returns
    -------
    status : list of str
        One of :data:`bikepark.sim.engines.STATUSES` per case (``failed`` also for a
        non-finite trajectory).
    summary : dict of str to ndarray, shape (n_cases,)
        :data:`bikepark.sim.metrics.SUMMARY_COLUMNS` (``outcome`` as its code); NaN where
        a case is not ``ok``.
    """
    n = len(items)
    status = [engines.STATUS_FAILED] * n
    summary = {c: np.full(n, np.nan) for c in metrics.SUMMARY_COLUMNS}
    by_grid: dict[tuple[float, float], list[int]] = {}
    for i, cs in enumerate(items):
        by_grid.setdefault((cs.case.horizon, cs.case.dt), []).append(i)
    for idx in by_grid.values():
        sub = [items[i].case for i in idx]
        res = _simulate_robust(sub, noise_keys([items[i] for i in idx]), engine, rtol, atol)
        summ, finite = engines.summarize_chunk(res, sub, engine)
        for j, i in enumerate(idx):
            st = res.status[j]
            if st == engines.STATUS_OK and not finite[j]:
                st = engines.STATUS_FAILED
            status[i] = st
            if st == engines.STATUS_OK:
                for c in metrics.SUMMARY_COLUMNS:
                    summary[c][i] = summ[c][j]
    return status, summary


def run_chunk(task: ChunkTask, writer=None) -> ChunkReport:
    """Simulate one chunk and write its parts atomically (trajectories first, then summary).

    Cases are simulated in sub-batches sharing ``(horizon, dt)`` (what engines require);
    rows are written in the chunk's order. A case whose integration fails or yields
    non-finite values is ``failed``, a start on the excluded set ``excluded``; neither
    stops the chunk.

    Parameters
    ----------
    task : ChunkTask
        The chunk (its spec and index), the run directory and what to store.
    writer : callable, optional
        ``writer(table, path) -> path`` writes each part (default
        :func:`bikepark.iotools.durable.write_part`); see :mod:`.executors.base`.

    Returns
    -------
    ChunkReport
    """
    spec = task.spec
    opts = spec.options
    items = spec.chunk(task.index)
    n = len(items)
    status = [engines.STATUS_FAILED] * n
    message = ["not simulated"] * n
    summary = {c: np.full(n, np.nan) for c in metrics.SUMMARY_COLUMNS}
    batches = []  # (chunk positions of a sub-batch's ok cases, their row counts, table)
    names = task.trajectory_columns

    by_grid: dict[tuple[float, float], list[int]] = {}
    for i, cs in enumerate(items):
        by_grid.setdefault((cs.case.horizon, cs.case.dt), []).append(i)
    for idx in by_grid.values():
        sub = [items[i].case for i in idx]
        res = _simulate_robust(sub, noise_keys([items[i] for i in idx]), opts.engine,
                               opts.rtol, opts.atol)
        summ, finite = engines.summarize_chunk(res, sub, opts.engine)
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
        if ok and task.write_trajectories:
            cols = (res.columns if len(ok) == len(idx)
                    else {c: a[ok] for c, a in res.columns.items()})
            n_valid = res.n_valid[ok]
            table = trajectory_table([items[idx[j]].case_id for j in ok], res.t, cols,
                                            n_valid, names)
            batches.append(([idx[j] for j in ok], n_valid, table))

    # The summary part is written only after the trajectory part, so a summary part
    # implies its trajectory part.
    ident = chunk_identity(task.identity, task.index, n)
    if task.write_trajectories:
        table = with_identity(concat_trajectory_tables(batches, names), ident)
        (writer or durable.write_part)(table, rundir.part_path(task.out_dir, task.index))

    schema = task.cases_schema
    rows: dict[str, list] = {f.name: [] for f in schema}
    for cs in items:
        params = case_columns(cs.case)
        rows["case_id"].append(cs.case_id)
        rows["group"].append(cs.group)
        for f in schema:
            if f.name in params:
                rows[f.name].append(params[f.name])
            elif f.name not in ("case_id", "group", "status", "message") \
                    and f.name not in summary:
                rows[f.name].append(None)
    rows["status"] = status
    rows["message"] = message
    for m in metrics.METRICS:
        values = summary[m.name]
        if m.kind == "outcome":
            rows[m.name] = outcome_names(values)
        elif m.kind == "int":
            rows[m.name] = [None if not math.isfinite(v) else int(v) for v in values]
        else:
            rows[m.name] = list(values)
    summary_table = cases_table(rows, schema)
    path = (writer or durable.write_part)(with_identity(summary_table, ident),
                                         rundir.summary_path(task.out_dir, task.index))
    with np.errstate(invalid="ignore"):
        flagged = int(np.sum(summary["bound_ratio"] > 1.0 + metrics.BOUND_TOLERANCE))
    return ChunkReport(task.index, n, status.count(engines.STATUS_OK),
                       status.count(engines.STATUS_FAILED),
                       status.count(engines.STATUS_EXCLUDED), flagged, str(path),
                       summary_table)


def run_task(task: ChunkTask, writer=None) -> ChunkReport:
    """The function the runner gives its executor (:mod:`.executors.base`)."""
    return run_chunk(task, writer)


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
    n_excluded: int
    outcomes: dict[str, int]
    n_certified: int
    n_flagged: int
    chunks_total: int
    chunks_computed: int
    chunks_reused: int
    wall_time: float
    trajectories: bool
    flagged_ids: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The end-of-run paragraph."""
        reuse = (f" ({self.chunks_reused} of {self.chunks_total} chunks reused from an earlier "
                 "run)" if self.chunks_reused else "")
        traj = (f" and trajectories in {self.out_dir / rundir.TRAJECTORIES}/"
                if self.trajectories else " (no trajectories)")
        outcomes = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in self.outcomes.items())
        text = (f"{self.n_cases} cases: {self.n_ok} ok ({outcomes}), {self.n_failed} failed, "
                f"{self.n_excluded} excluded, in {fmt_duration(self.wall_time)} wall time"
                f"{reuse}. Summaries in {self.out_dir / rundir.CASES}{traj}.")
        if self.n_certified:
            tol = metrics.BOUND_TOLERANCE
            text += (f" Theorem 1's bound V(t) <= V(0) exp(-2 lambda t) holds within {tol:g} "
                     f"on all {self.n_certified} ok case(s) of the paper's loop, certified "
                     f"down to V/V0 = {metrics.CERTIFIED_V_RATIO:.0e}."
                     if self.n_flagged == 0 else
                     f" WARNING: {self.n_flagged} of {self.n_certified} case(s) of the "
                     f"paper's loop exceed Theorem 1's bound by more than {tol:g}, e.g. "
                     f"{', '.join(self.flagged_ids[:5])}.")
        return text


def _refuse_other(out_dir: Path, spec_hash: str):
    """What :func:`~.workdir.claim` says of another manifest in a run directory."""
    def refuse(manifest: dict) -> None:
        if manifest.get("format") != FORMAT:
            rundir.check_format(manifest, out_dir)
        old = manifest.get("spec_hash", "?")
        raise RunDirError(
            f"{out_dir}: holds a run of a different spec (hash {str(old)[:12]}, this spec "
            f"{spec_hash[:12]}); use --force to overwrite it or --out for another directory")
    return refuse


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def run(spec: Spec, out_dir, workers: int = 2, *, force: bool = False,
        write_trajectories: bool = True, progress: Progress | None = None,
        start_method: str | None = None, executor: Executor | None = None) -> RunResult:
    """Simulate every case of ``spec`` into ``out_dir``, resuming an earlier partial run.

    Parameters
    ----------
    spec : Spec
        A validated spec (its options name engine, tolerances and chunk size).
    out_dir : path-like
        Run directory (created).
    workers : int
        Worker processes; 1 runs in-process. More than the available cores are capped
        to them (with a note in the result).
    force : bool
        Overwrite a run of a different spec (only bikepark's own files are removed); a
        live lock is never broken.
    write_trajectories : bool
        Store trajectories (``False``: summaries only).
    progress : callable, optional
        Called with a :class:`~bikepark.progress.ProgressEvent` of cases before the
        chunks run and after each chunk (``info``: its :class:`~.executors.ChunkReport`);
        see :mod:`bikepark.progress`.
    start_method : str, optional
        Multiprocessing start method (see :class:`~.executors.LocalPoolExecutor`).
    executor : Executor, optional
        Use this executor instead of :func:`~.executors.make_executor`.

    Returns
    -------
    RunResult

    Raises
    ------
    RunDirError
        If ``out_dir`` cannot be used (another spec's run and no ``force``, locked by
        another run, unwritable).
    RunInterrupted
        On Ctrl-C, SIGTERM or SIGHUP, after stopping the workers; completed chunks stay.
    """
    check_progress(progress)  # before anything is written
    t0 = time.monotonic()
    started = _utc_now()
    out_dir = Path(out_dir)
    notes = []
    n_chunks = spec.n_chunks()

    def kept():
        n_done = _kept_chunks(out_dir, n_chunks)
        return n_done, n_chunks, f"{n_done} of {n_chunks} chunks are"

    # Ctrl-C (SIGTERM, SIGHUP) at any point, and a write the file system refuses (ENOSPC,
    # EFBIG, EROFS, EIO) while results are written, keep every complete chunk and end in
    # one line (docs/robustness.md).
    with holding(out_dir, "run directory", kept):
        result = _locked_run(spec, out_dir, workers, force, write_trajectories, progress,
                             start_method, executor, t0, started, notes)
    result.notes = notes + result.notes
    return result


def _locked_run(spec, out_dir, workers, force, write_trajectories, progress, start_method,
                executor, t0, started, notes) -> RunResult:
    spec_hash = spec.hash
    try:
        old = claim(out_dir, spec_hash, force, FORMAT, "run", _refuse_other(out_dir, spec_hash))
        rundir.remove_temporaries(out_dir)
    except OSError as exc:
        raise RunDirError(f"{short_path(exc.filename or out_dir)}: cannot use the run "
                          f"directory ({exc.strerror or exc})") from None
    own_executor = executor is None
    if own_executor:
        want = capped_workers(2 if workers is None else workers, notes)
        # no more processes than chunks: a 4-case spec runs in-process
        executor = make_executor(max(1, min(want, spec.n_chunks())), start_method,
                                 warm_engine=spec.options.engine)
        if not (old or {}).get("status") == "complete" and hasattr(executor, "start"):
            executor.start()  # workers load the engine while the parts are checked
    stopped = True
    try:
        result = _run(spec, out_dir, executor, old, t0, started, spec_hash, workers,
                      write_trajectories, progress)
        stopped = False
        return result
    finally:
        if own_executor and hasattr(executor, "close"):
            executor.close(wait=not stopped)  # interrupted or failed: workers stop now


def _chunk_cases(spec: Spec, index: int) -> int:
    """The number of cases of chunk ``index`` (:meth:`Spec.chunk`), without building them."""
    size = spec.options.chunk_size
    return min(size, spec.n_cases - index * size)


def _todo(spec: Spec, out_dir: Path, write_trajectories: bool, ident: dict) -> list[int]:
    """The chunks to compute: those not complete on disk (:func:`rundir.scan_chunks`,
    which reads only the parts present and builds no case)."""
    complete = rundir.scan_chunks(out_dir, spec.n_chunks(), write_trajectories, ident,
                                  lambda i: _chunk_cases(spec, i))
    return [i for i in range(spec.n_chunks()) if i not in complete]


def _outcome_counts(counts: dict) -> dict:
    """Cases per outcome; ``collided`` only where some case collided (a run without a
    scene reports the outcomes it can have)."""
    return {k: v for k, v in counts["outcome"].items()
            if k != "collided" or v}


def _write_cases(out_dir: Path, n_chunks: int, schema, fresh: dict) -> dict:
    """Write ``cases.parquet`` and ``timings.parquet`` (the measured columns,
    :func:`bikepark.iotools.schema.split_measured`) from the summary parts, streaming;
    return the counts."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    counts = {"status": {s: 0 for s in engines.STATUSES},
              "outcome": {o: 0 for o in metrics.OUTCOMES},
              "certified": 0, "flagged": 0, "flagged_ids": []}
    case_schema, timing_schema = split_measured(schema)
    timings = []

    def write(tmp):
        pending, rows = [], 0
        with pq.ParquetWriter(tmp, case_schema, **durable.writer_options()) as w:
            for i in range(n_chunks):
                table = fresh.get(i)
                if table is None:
                    table = rundir.read_table(rundir.summary_path(out_dir, i))
                table = table.cast(schema)
                _count(table, counts)
                timings.append(table.select(timing_schema.names))
                pending.append(table.select(case_schema.names))
                rows += table.num_rows
                if rows >= CASES_ROW_GROUP:
                    w.write_table(pa.concat_tables(pending), row_group_size=rows)
                    pending, rows = [], 0
            if pending or n_chunks == 0:
                table = pa.concat_tables(pending) if pending else case_schema.empty_table()
                w.write_table(table, row_group_size=max(rows, 1))

    durable.atomic_write(out_dir / rundir.CASES, write)
    durable.write_table(pa.concat_tables(timings) if timings else timing_schema.empty_table(),
                       out_dir / rundir.TIMINGS)
    return counts


def _count(table, counts: dict) -> None:
    for s in table.column("status").to_pylist():
        counts["status"][s] = counts["status"].get(s, 0) + 1
    for o in table.column("outcome").to_pylist():
        if o is not None:
            counts["outcome"][o] += 1
    ratio = np.array(table.column("bound_ratio").to_pylist(), dtype=float)
    counts["certified"] += int(np.isfinite(ratio).sum())
    with np.errstate(invalid="ignore"):
        flag = ratio > 1.0 + metrics.BOUND_TOLERANCE
    if flag.any():
        ids = table.column("case_id").to_pylist()
        counts["flagged"] += int(flag.sum())
        counts["flagged_ids"].extend(ids[i] for i in np.flatnonzero(flag)[:5])


def _run(spec, out_dir, executor, old, t0, started, spec_hash, workers, write_trajectories,
         progress) -> RunResult:
    n_chunks = spec.n_chunks()
    examples = [g.case_at(0) for g in spec.groups]
    schema = cases_schema(examples)
    names = stored_columns(spec.options.trajectory_columns, spec.realistic)
    base = {
        "format": FORMAT,
        "spec_hash": spec_hash,
        "source": spec.source,
        "versions": versions(spec.options.engine),
        "n_cases": spec.n_cases,
        "n_chunks": n_chunks,
        "trajectory_columns": list(names) if write_trajectories else None,
        "sessions": list(old.get("sessions", [])) if old else [],
    }
    ident = identity(FORMAT, spec_hash, spec.options)
    try:
        todo = _todo(spec, out_dir, write_trajectories, ident)  # may refuse: before writing
    except OSError as exc:
        raise RunDirError(f"{short_path(exc.filename or out_dir)}: cannot use the run "
                          f"directory ({exc.strerror or exc})") from None
    try:
        # the running manifest names the spec by its hash; the complete one holds it too
        # (a spec of a million swept values is seconds of JSON)
        durable.write_json({**base, "status": "running"}, out_dir / rundir.MANIFEST)
    except OSError as exc:
        raise RunDirError(f"{short_path(out_dir)}: cannot write the manifest "
                          f"({exc.strerror or exc})") from None

    done_cases = spec.n_cases - sum(_chunk_cases(spec, i) for i in todo)
    report_progress = progress or (lambda event: None)
    done, failed = done_cases, 0
    tasks = (ChunkTask(i, spec, str(out_dir), write_trajectories, names, schema, ident)
             for i in todo)
    computed = 0
    fresh = {}  # chunk index -> summary rows computed in this session (bounded)
    kept_rows = 0
    try:
        report_progress(ProgressEvent(done, spec.n_cases, "cases"))
        for report in executor.map_chunks(run_task, tasks):
            computed += 1
            if kept_rows + report.n_cases <= KEEP_SUMMARY_ROWS:
                fresh[report.index] = report.summary
                kept_rows += report.n_cases
            done, failed = done + report.n_cases, failed + report.n_failed
            report_progress(ProgressEvent(done, spec.n_cases, "cases", failed, report))
        interrupts.check()  # a stop signal a library swallowed in the last chunk
        rundir.sync_chunks(out_dir, n_chunks)  # every part durable before the run completes
        counts = _write_cases(out_dir, n_chunks, schema, fresh)
    except OSError as exc:
        n_done = _kept_chunks(out_dir, n_chunks)
        raise storage_error(exc, out_dir, f"{n_done} of {n_chunks} chunks are") from None

    has_traj = write_trajectories and all(rundir.part_path(out_dir, i).exists()
                                          for i in range(n_chunks))
    wall = time.monotonic() - t0
    status = counts["status"]
    result = RunResult(
        out_dir, spec.n_cases, status.get("ok", 0), status.get("failed", 0),
        status.get("excluded", 0), _outcome_counts(counts), counts["certified"],
        counts["flagged"], n_chunks, computed, n_chunks - computed, wall, has_traj,
        counts["flagged_ids"],
    )
    session = {"started": started, "finished": _utc_now(), "wall_time_s": round(wall, 3),
               "chunks_computed": computed, "workers": getattr(executor, "workers", workers),
               "executor": type(executor).__name__,
               "start_method": getattr(executor, "start_method", None)}
    manifest = {
        **base,
        "spec": spec.canonical(),
        "status": "complete",
        "counts": {**{k: status.get(k, 0) for k in engines.STATUSES},
                   "outcomes": _outcome_counts(counts),
                   "certified": counts["certified"], "bound_flagged": counts["flagged"]},
        "bound_tolerance": metrics.BOUND_TOLERANCE,
        "trajectories": has_traj,
        "files": {"cases": rundir.CASES, "timings": rundir.TIMINGS,
                  "trajectories": rundir.TRAJECTORIES if has_traj else None},
        "sessions": base["sessions"] + [session],
        "timing": {"wall_time_s": round(wall, 3),
                   "wall_time_total_s": round(sum(s["wall_time_s"] for s in
                                                  base["sessions"] + [session]), 3)},
    }
    try:
        durable.write_json(manifest, out_dir / rundir.MANIFEST)
        rundir.sync_run_dirs(out_dir)
    except OSError as exc:  # cases.parquet is written: a rerun only rewrites it
        raise storage_error(exc, out_dir, f"{n_chunks} of {n_chunks} chunks are") from None
    return result


def _kept_chunks(out_dir: Path, n_chunks: int) -> int:
    """fsync the parts on disk and count the chunks kept (after an interrupt or a refused
    write): one listing, whatever the number of cases. A summary part is written last and
    atomically, so each one present is a chunk computed whole (a resume verifies it)."""
    try:
        rundir.sync_chunks(out_dir, n_chunks)
    except OSError:  # pragma: no cover (the file system failing further)
        pass
    return len({i for i in rundir.present_chunks(out_dir) if i < n_chunks})
