"""The run directory: the one owner of its format (file names, schemas, manifest, lock).

Layout of a run directory ``RUN/`` (documented column by column in ``docs/data.md``)::

    RUN/manifest.json                      canonical spec, hash, versions, counts, timing
    RUN/cases.parquet                      one row per case, in spec order
    RUN/timings.parquet                    the measured (wall-clock) columns per case
    RUN/trajectories.parquet/part-NNNNNN.parquet   one part per chunk (long format)
    RUN/.chunks/summary-NNNNNN.parquet     per-chunk rows of cases.parquet (resume state)
    RUN/.lock                              held by the run in progress (fcntl.flock)

Everything that writes or reads these files goes through this module: the runner and
the Dask executor write with it, the report and the animator read with it.

Atomicity: every file is written to a hidden temporary file in the same directory
(``.<name>.<pid>.tmp``, ignored by pyarrow datasets and by ``*.parquet`` globs) and
renamed over its final name with :func:`os.replace`, so a reader sees either no file or
the whole file, and a killed run leaves only complete parts (and perhaps temporaries,
removed by the next run, which holds the lock).

Durability: the manifest and ``cases.parquet`` are fsynced before their rename. The
per-chunk parts are fsynced all together (:func:`sync_chunks`) when the run ends or is
interrupted, not one by one as they are written; until then only a power loss or a
kernel crash can tear one, and :func:`chunk_done` detects that (footer, row count, the
chunk's case ids and the Parquet page checksums every file carries), so a resume
recomputes the chunk. See :func:`atomic_write`.

A *tune directory* (``bikepark tune``, format :data:`TUNE_FORMAT`) holds instead::

    TUNE/manifest.json                     canonical tune spec, hash, versions, result
    TUNE/tuning.parquet                    every candidate evaluated, generation by generation
    TUNE/comparison.parquet                winner and the paper's gains, per scenario
    TUNE/best.yaml                         a `bikepark run` spec of the winner (holdout)
    TUNE/.generations/gen-NNNNNN.parquet   the candidates of one generation (resume state)
    TUNE/.lock

:func:`run_kind` tells the two kinds apart; :func:`open_tune` reads a tune directory.

Columns of ``cases.parquet``: ``case_id``, ``group``, the case's parameters (derived
from its configurations by :func:`case_columns`), ``lam``, ``loop``, ``status``,
``message`` and the summary metrics (:data:`bikepark.sim.metrics.METRICS`) except the
measured ones (:data:`MEASURED_COLUMNS`, wall-clock times), which go to
``timings.parquet`` with ``case_id``: ``cases.parquet`` is then the same, byte for byte,
for every run of a spec, whatever the machine, its load or the number of workers.
:func:`open_run` joins the two.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import BikeparkError
from ..sim.case import Case
from ..sim.metrics import METRICS, OUTCOMES
from ..sim.trajectory import IDEAL_COLUMNS, TRAJECTORY_COLUMNS

#: Version of the run-directory format written here.
FORMAT = "bikepark-run/2"
MANIFEST = "manifest.json"
CASES = "cases.parquet"
TIMINGS = "timings.parquet"
TRAJECTORIES = "trajectories.parquet"
CHUNKS = ".chunks"
LOCK = ".lock"
#: Version of the tune-directory format (``bikepark tune``).
TUNE_FORMAT = "bikepark-tune/1"
TUNING = "tuning.parquet"
COMPARISON = "comparison.parquet"
BEST_SPEC = "best.yaml"
GENERATIONS = ".generations"
#: Parquet codec of every table: LZ4_RAW (the interoperable LZ4 of the Parquet format,
#: read by pyarrow, pandas, polars and duckdb); writing the parts is most of a
#: dt = 0.01 run's work, and LZ4_RAW encodes faster than zstd for files within 2%
#: (benchmarks/RESULTS.md).
COMPRESSION = "lz4_raw"
TMP_SUFFIX = ".tmp"


class RunDirError(BikeparkError):
    """The run directory cannot be used: another spec's run, foreign files, a run of an
    older format, unreadable or malformed files."""


class RunLockedError(RunDirError):
    """Another bikepark process holds the run directory's lock."""


# ---------------------------------------------------------------------------
# Columns
# ---------------------------------------------------------------------------

#: Sections of :meth:`bikepark.sim.Case.canonical` whose keys become bare column names
#: (``initial.x`` -> ``x0``; ``controller.k1`` -> ``k1``, ``controller.type`` ->
#: ``controller``); every other key joins its path with ``_`` (``plant.steer_limit`` ->
#: ``plant_steer_limit``, ``target.x`` -> ``target_x``).
_BARE = {"initial": "{}0", "controller": "{}"}


def _flatten(obj: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in obj.items():
        name = f"{prefix}_{key}" if prefix else key
        if isinstance(value, dict):
            out.update(_flatten(value, name))
        else:
            out[name] = value
    return out


def case_columns(case: Case) -> dict:
    """The parameter columns of ``case`` in ``cases.parquet``, from its configurations."""
    out = {}
    for section, value in case.canonical().items():
        if section in _BARE and isinstance(value, dict):
            for key, v in value.items():
                name = "controller" if (section, key) == ("controller", "type") \
                    else _BARE[section].format(key)
                out[name] = v
        elif isinstance(value, dict):
            out.update(_flatten(value, section))
        else:
            out[section] = value
    out["lam"] = case.lam
    out["loop"] = case.loop
    return out


def _arrow_type(value) -> pa.DataType:
    if isinstance(value, str):
        return pa.string()
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    return pa.float64()


#: The summary columns of ``cases.parquet``, after ``status`` and ``message``.
SUMMARY_FIELDS = tuple(
    pa.field(m.name, pa.string() if m.kind == "outcome" else
             (pa.int64() if m.kind == "int" else pa.float64()))
    for m in METRICS
)


#: The measured summary columns: in the per-chunk summaries and ``timings.parquet``, not in
#: ``cases.parquet``.
MEASURED_COLUMNS = tuple(m.name for m in METRICS if m.measured)


def split_measured(schema: pa.Schema) -> tuple[pa.Schema, pa.Schema]:
    """The schemas of ``cases.parquet`` and ``timings.parquet`` from the per-chunk
    summary schema (:func:`cases_schema`)."""
    cases = pa.schema([f for f in schema if f.name not in MEASURED_COLUMNS])
    timings = pa.schema([schema.field("case_id")]
                        + [schema.field(n) for n in MEASURED_COLUMNS])
    return cases, timings


def cases_schema(examples: Sequence[Case]) -> pa.Schema:
    """The schema of ``cases.parquet`` for a run whose groups are like ``examples`` (one
    case per group): ``case_id``, ``group``, the union of their parameter columns in
    first-seen order, ``status``, ``message``, the summaries."""
    params: dict[str, pa.DataType] = {}
    for case in examples:
        for name, value in case_columns(case).items():
            if name not in params or params[name] == pa.null():
                params[name] = pa.float64() if value is None and name != "controller" \
                    else _arrow_type(value)
    fields_ = [pa.field("case_id", pa.string(), nullable=False), pa.field("group", pa.string())]
    fields_ += [pa.field(n, t) for n, t in params.items()]
    fields_ += [pa.field("status", pa.string()), pa.field("message", pa.string())]
    return pa.schema(fields_ + list(SUMMARY_FIELDS))


def stored_columns(option, realistic: bool) -> tuple[str, ...]:
    """Trajectory columns a run writes (``t`` first): the spec's
    ``options.trajectory_columns`` if given, else every column, without the commanded
    inputs unless some case is not ideal (:attr:`bikepark.experiment.spec.Spec.realistic`)."""
    if option is not None:
        return ("t", *option)
    return TRAJECTORY_COLUMNS if realistic else IDEAL_COLUMNS


def trajectory_schema(columns=TRAJECTORY_COLUMNS) -> pa.Schema:
    """In-memory schema of a trajectory part holding ``columns`` (``t`` first).

    ``case_id`` is a dictionary array in memory; on disk it is a plain string column
    (dictionary-encoded by Parquet), see :func:`parquet_options`. Every column is
    non-nullable (Parquet ``REQUIRED``): a part holds rows of ``ok`` cases only, all
    finite (``V`` may be NaN for a controller without a CLF), so there is nothing to
    mark missing, and no definition levels to encode.
    """
    return pa.schema(
        [pa.field("case_id", pa.dictionary(pa.int32(), pa.string()), nullable=False)]
        + [pa.field(c, pa.float64(), nullable=False) for c in columns]
    )


# ---------------------------------------------------------------------------
# Paths
# ---------------------------------------------------------------------------


def part_name(index: int) -> str:
    """File name of chunk ``index``'s trajectory part."""
    return f"part-{index:06d}.parquet"


def summary_name(index: int) -> str:
    """File name of chunk ``index``'s summary part (under ``.chunks``)."""
    return f"summary-{index:06d}.parquet"


def part_path(run_dir, index: int) -> Path:
    return Path(run_dir) / TRAJECTORIES / part_name(index)


def summary_path(run_dir, index: int) -> Path:
    return Path(run_dir) / CHUNKS / summary_name(index)


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


# ---------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover (platforms without directory fds)
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write(path, write, durable: bool = True) -> Path:
    """Create ``path`` atomically: ``write(tmp_path)``, then (fsync and) rename.

    A reader, a killed process or Ctrl-C never shows a partial file: the name appears
    only once the content is complete.

    ``durable=True`` (manifest, ``cases.parquet``): the content is fsynced before the
    rename, so not even a power loss shows a partial file. ``durable=False`` (the
    per-chunk parts, written by the hundred while a run computes): the kernel is asked
    to start writing the file back now (``posix_fadvise(DONTNEED)``, which does not
    wait), and :func:`sync_chunks` fsyncs every part once, before the run writes
    ``cases.parquet`` and marks itself complete.

    Parameters
    ----------
    path : path-like
        Final file name; its directory is created if missing.
    write : callable
        Called with the temporary path (same directory); must create that file.
    durable : bool
        fsync before the rename (see above).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_path(path)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            if durable:
                os.fsync(fh.fileno())
            else:
                _start_writeback(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _start_writeback(fd: int) -> None:
    """Ask the kernel to start writing ``fd``'s dirty pages to disk, without waiting."""
    if hasattr(os, "posix_fadvise"):
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        except OSError:  # pragma: no cover (file systems that refuse the advice)
            pass


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def sync_run_dirs(run_dir) -> None:
    """fsync the run directory and its part directories (names durable on disk)."""
    run_dir = Path(run_dir)
    for d in (run_dir / TRAJECTORIES, run_dir / CHUNKS, run_dir):
        if d.is_dir():
            _fsync_dir(d)


def sync_chunks(run_dir, n_chunks: int) -> int:
    """fsync every existing part of chunks ``0 .. n_chunks-1`` and their directories.

    Returns the number of files synced.
    """
    n = 0
    for i in range(n_chunks):
        for path in (part_path(run_dir, i), summary_path(run_dir, i)):
            if path.exists():
                _fsync_file(path)
                n += 1
    sync_run_dirs(run_dir)
    return n


def parquet_options(table: pa.Table) -> dict:
    """Options of :func:`pyarrow.parquet.write_table` for a bikepark table.

    :data:`COMPRESSION`, one row group and Parquet page checksums (CRC32, verified by
    :func:`read_table`) for every table. Trajectory parts (``case_id`` held as a
    dictionary array) also store their float columns with the ``BYTE_STREAM_SPLIT``
    encoding, which compresses far better than plain float64, and ``case_id``
    dictionary-encoded; the Arrow schema is not embedded, so every reader sees
    ``case_id`` as a plain string column. Min/max statistics are kept for ``case_id``
    and ``t`` (what readers filter row groups on), not for the state columns.
    """
    opts = {"compression": COMPRESSION, "row_group_size": max(table.num_rows, 1),
            "write_page_checksum": True}
    if table.schema.equals(trajectory_schema(table.column_names[1:])):
        opts.update(use_dictionary=["case_id"], store_schema=False,
                    use_byte_stream_split=table.column_names[1:],
                    write_statistics=["case_id", "t"])
    return opts


def write_parquet(table: pa.Table, where) -> None:
    """Write ``table`` to ``where`` (a path or a writable binary file) with
    :func:`parquet_options`; not atomic by itself (see :func:`write_table`)."""
    pq.write_table(table, where, **parquet_options(table))


def write_table(table: pa.Table, path, durable: bool = True) -> Path:
    """Write a pyarrow table to Parquet atomically (see :func:`parquet_options` and
    :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: write_parquet(table, tmp), durable)


def write_part(table: pa.Table, path) -> Path:
    """Write a chunk's part: :func:`write_table` with ``durable=False``; the run makes it
    durable with :func:`sync_chunks` before it completes."""
    return write_table(table, path, durable=False)


def write_json(obj, path) -> Path:
    """Write ``obj`` as indented JSON (strict: no NaN) atomically."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def read_table(path, columns=None) -> pa.Table:
    """Read a bikepark Parquet file, verifying its page checksums.

    Raises
    ------
    RunDirError
        If the file is missing, unreadable or corrupt.
    """
    try:
        return pq.ParquetFile(path, page_checksum_verification=True).read(columns=columns)
    except FileNotFoundError:
        raise RunDirError(f"{path}: missing") from None
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise RunDirError(f"{path}: unreadable or corrupt Parquet file "
                          f"({' '.join(str(exc).split())[:160]})") from None


# ---------------------------------------------------------------------------
# The manifest and the directory
# ---------------------------------------------------------------------------


def read_manifest(run_dir) -> dict | None:
    """The run's manifest, or ``None`` if there is none.

    Raises
    ------
    RunDirError
        If ``manifest.json`` is not a JSON object (a directory, a list, invalid JSON).
    """
    path = Path(run_dir) / MANIFEST
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except IsADirectoryError:
        raise RunDirError(f"{path}: is a directory, not a manifest") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunDirError(f"{path}: cannot read ({exc})") from None
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise RunDirError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise RunDirError(f"{path}: holds a JSON {type(data).__name__}, not an object")
    return data


def check_format(manifest: dict, run_dir) -> None:
    """Refuse a run of another format with one line saying how to redo it."""
    fmt = manifest.get("format")
    if fmt != FORMAT:
        raise RunDirError(
            f"{run_dir}: a run directory of format {fmt!r}; this bikepark reads {FORMAT!r} "
            "(cases as plant and controller configurations); run its spec again with "
            "`bikepark run SPEC --out NEW_DIR` (or `--force` into this directory)")


def remove_temporaries(run_dir) -> int:
    """Delete temporaries left by a killed run (call with the lock held); return how many
    were removed."""
    n = 0
    run_dir = Path(run_dir)
    for d in (run_dir, run_dir / TRAJECTORIES, run_dir / CHUNKS, run_dir / GENERATIONS):
        if d.is_dir():
            for p in d.glob(f".*{TMP_SUFFIX}"):
                p.unlink(missing_ok=True)
                n += 1
    return n


def clear_run(run_dir) -> None:
    """Remove bikepark's own files from ``run_dir`` (for ``--force``); keep anything else."""
    run_dir = Path(run_dir)
    for name in (MANIFEST, CASES, TIMINGS, TUNING, COMPARISON, BEST_SPEC):
        target = run_dir / name
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)
    for name in (TRAJECTORIES, CHUNKS, GENERATIONS):
        if (run_dir / name).is_dir():
            shutil.rmtree(run_dir / name)
    remove_temporaries(run_dir)


def is_foreign(run_dir) -> bool:
    """The directory holds files that are not bikepark's."""
    own = {MANIFEST, CASES, TIMINGS, TRAJECTORIES, CHUNKS, LOCK, TUNING, COMPARISON, BEST_SPEC,
           GENERATIONS}
    return any(p.name not in own for p in Path(run_dir).iterdir())


class RunLock:
    """An exclusive lock on a run directory, held for a whole run (``fcntl.flock`` on
    ``RUN/.lock``, which records the holder's pid).

    A second run into a locked directory gets :class:`RunLockedError` at once, naming
    the holder; the lock goes with the holder's process, however that ends
    (docs/robustness.md).
    """

    def __init__(self, run_dir):
        self.path = Path(run_dir) / LOCK
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        import fcntl

        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise RunDirError(f"{self.path.parent}: cannot create the lock file "
                              f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = ""
            try:
                holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
            except OSError:
                pass
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                who = f"pid {holder}" if holder.isdigit() else "another process"
                raise RunLockedError(
                    f"{self.path.parent}: locked by a bikepark run in progress ({who}); "
                    "wait for it to finish or stop it (--force does not break a live "
                    "lock)") from None
            raise RunDirError(f"{self.path.parent}: cannot lock ({exc.strerror})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


# ---------------------------------------------------------------------------
# Tables of a chunk
# ---------------------------------------------------------------------------

_NUMPY_TYPES = {pa.float64(): np.float64, pa.int32(): np.int32, pa.int64(): np.int64}


def _numeric_array(values: np.ndarray, type_: pa.DataType) -> pa.Array:
    """Zero-copy Arrow array over a contiguous numpy array (no nulls).

    ``pa.array`` imports pandas (pyarrow's pandas shim), about a second in every worker
    process; building arrays from buffers does not.
    """
    values = np.ascontiguousarray(values, dtype=_NUMPY_TYPES[type_])
    return pa.Array.from_buffers(type_, len(values), [None, pa.py_buffer(values)])


def _string_array(strings) -> pa.Array:
    """Arrow string array from Python strings (None is null), built from buffers."""
    valid = np.array([s is not None for s in strings], dtype=bool)
    encoded = [("" if s is None else s).encode("utf-8") for s in strings]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    bitmap = None if valid.all() else pa.py_buffer(np.packbits(valid, bitorder="little"))
    return pa.Array.from_buffers(pa.string(), len(encoded),
                                 [bitmap, pa.py_buffer(offsets),
                                  pa.py_buffer(b"".join(encoded))])


def _nullable_array(values, type_: pa.DataType) -> pa.Array:
    """Arrow array of floats or ints from Python values, None (and NaN for ints) null."""
    def missing(v):
        return v is None or (isinstance(v, float) and math.isnan(v))

    if type_ == pa.float64():
        arr = np.array([np.nan if v is None else v for v in values], dtype=np.float64)
        valid = np.array([v is not None for v in values], dtype=bool)
    else:
        valid = np.array([not missing(v) for v in values], dtype=bool)
        arr = np.array([0 if missing(v) else int(v) for v in values], dtype=np.int64)
    bitmap = None if valid.all() else pa.py_buffer(np.packbits(valid, bitorder="little"))
    return pa.Array.from_buffers(type_, len(arr), [bitmap, pa.py_buffer(arr)])


def trajectory_table(case_ids, t: np.ndarray, columns: dict[str, np.ndarray],
                     n_valid: np.ndarray, names=TRAJECTORY_COLUMNS) -> pa.Table:
    """Long-format trajectory table of some cases sharing one time grid.

    Parameters
    ----------
    case_ids : sequence of str
        Ids of the rows of ``columns``, in the order they are written.
    t : ndarray, shape (n_samples,)
        Times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        Trajectory columns except ``t``.
    n_valid : ndarray of int, shape (n_cases,)
        Samples to write per case (a diverged case stops early).
    names : sequence of str
        Columns to store, ``t`` first (see :func:`stored_columns`).
    """
    n_cases, n_samples = len(case_ids), len(t)
    n_valid = np.asarray(n_valid, dtype=np.int64)
    full = bool(n_cases == 0 or (n_valid == n_samples).all())
    index = np.repeat(np.arange(n_cases, dtype=np.int32), n_valid)
    if full:
        tt = np.tile(np.asarray(t, dtype=np.float64), n_cases)
    else:
        mask = np.arange(n_samples)[None, :] < n_valid[:, None]
        tt = np.broadcast_to(np.asarray(t, dtype=np.float64), (n_cases, n_samples))[mask]
    data = {
        "case_id": pa.DictionaryArray.from_arrays(_numeric_array(index, pa.int32()),
                                                  _string_array(case_ids)),
        "t": _numeric_array(tt, pa.float64()),
    }
    for c in names[1:]:
        values = columns[c].reshape(-1) if full else columns[c][mask]
        data[c] = _numeric_array(values, pa.float64())
    return pa.table(data, schema=trajectory_schema(names))


def concat_trajectory_tables(parts, names=TRAJECTORY_COLUMNS) -> pa.Table:
    """One trajectory table from sub-batch tables, rows in the chunk's case order.

    Parameters
    ----------
    parts : list of (sequence of int, sequence of int, pa.Table)
        For each sub-batch (cases sharing one time grid): the chunk positions of its cases
        in row order, their row counts, and its :func:`trajectory_table`.
    names : sequence of str
        The tables' columns (for the empty table when there are no parts).
    """
    if not parts:
        return trajectory_schema(names).empty_table()
    if len(parts) == 1:
        return parts[0][2]
    table = pa.concat_tables([t for _, _, t in parts]).unify_dictionaries().combine_chunks()
    row_pos = np.concatenate([np.repeat(np.asarray(pos), np.asarray(rows))
                              for pos, rows, _ in parts])
    return table.take(pa.array(np.argsort(row_pos, kind="stable")))


def cases_table(rows: dict, schema: pa.Schema) -> pa.Table:
    """``cases.parquet`` rows from a dict of columns (keys: the names of ``schema``).

    Built from buffers, like :func:`trajectory_table`, so workers never import pandas.
    """
    arrays = []
    for f in schema:
        values = rows[f.name]
        if pa.types.is_string(f.type):
            arrays.append(_string_array(values))
        elif pa.types.is_boolean(f.type):
            arrays.append(pa.array(values, type=pa.bool_()))
        else:
            arrays.append(_nullable_array(values, f.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def outcome_names(codes) -> list[str | None]:
    """Outcome codes of :mod:`bikepark.sim.metrics` (NaN: none) as their names."""
    return [None if not math.isfinite(c) else OUTCOMES[int(c)] for c in codes]


def read_summaries(run_dir, n_chunks: int, schema: pa.Schema, known=None) -> pa.Table:
    """Concatenate the per-chunk summary parts ``0 .. n_chunks-1`` in order.

    Parameters
    ----------
    run_dir : path-like
    n_chunks : int
    schema : pa.Schema
        The run's :func:`cases_schema`.
    known : dict of int to pa.Table, optional
        Summary rows already in memory (chunks computed in this session); only the other
        parts are read from disk.
    """
    known = known or {}

    def part(i):
        if known.get(i) is not None:
            return known[i].cast(schema)
        return read_table(summary_path(run_dir, i)).cast(schema)

    tables = [part(i) for i in range(n_chunks)]
    return pa.concat_tables(tables) if tables else schema.empty_table()


def chunk_done(run_dir, index: int, trajectories: bool, case_ids: Sequence[str]) -> bool:
    """Whether chunk ``index`` is complete and holds exactly the cases ``case_ids``.

    The trajectory part is renamed into place before the summary part is written, so a
    summary part implies the chunk's trajectories were written if they were requested
    then. Each part must read as a whole Parquet file with valid page checksums, the
    summary must hold ``case_ids`` in order, and the trajectory part only rows of those
    cases: after a power loss an unsynced part can be torn, and a part copied from
    another chunk or run is not this chunk's. Then the chunk is computed again.
    """
    summary = summary_path(run_dir, index)
    if not summary.exists():
        return False
    traj = part_path(run_dir, index)
    if trajectories and not traj.exists():
        return False
    try:
        ids = read_table(summary, columns=["case_id"]).column("case_id").to_pylist()
        if ids != list(case_ids):
            return False
        if trajectories:
            stored = read_table(traj).column("case_id")
            if stored.num_chunks and not set(stored.unique().to_pylist()) <= set(ids):
                return False
    except RunDirError:
        return False
    return True


# ---------------------------------------------------------------------------
# Reading a run (the report, the animator, users)
# ---------------------------------------------------------------------------

#: Columns every ``cases.parquet`` of this format holds (the parameter columns depend on
#: the run's controllers).
REQUIRED_CASE_COLUMNS = ("case_id", "group", "x0", "y0", "theta0", "v0", "controller",
                         "target_x", "target_y", "target_theta", "horizon", "dt", "lam",
                         "loop", "status", "message", *(m.name for m in METRICS if not m.measured))


@dataclass
class Run:
    """A run directory, read lazily: ``cases`` and ``manifest`` in memory, trajectories
    as a sorted list of part files."""

    path: Path
    cases: object  # pandas.DataFrame
    manifest: dict
    parts: list[Path] = field(default_factory=list)
    #: Columns of the trajectory parts (``options.trajectory_columns`` may store fewer).
    trajectory_columns: tuple[str, ...] = ()
    #: Chunks whose trajectory part is missing although the run stored trajectories.
    missing_parts: list[int] = field(default_factory=list)

    @property
    def name(self) -> str:
        spec = self.manifest.get("spec") if isinstance(self.manifest, dict) else None
        if isinstance(spec, dict) and spec.get("name"):
            return str(spec["name"])
        return self.path.name


def open_run(run_dir) -> Run:
    """Open a complete run directory for reading.

    Raises
    ------
    RunDirError
        If the directory, ``cases.parquet`` or one of its columns is missing, the
        manifest is malformed or of another format, or a file is corrupt.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise RunDirError(f"run directory {str(path)!r} does not exist or is not a directory")
    manifest = read_manifest(path)
    if manifest is not None:
        check_format(manifest, path)
    cases_path = path / CASES
    if not cases_path.is_file():
        state = (" (its manifest says the run is still running or was interrupted: run the "
                 "same command again to finish it)" if manifest else "")
        raise RunDirError(f"{str(cases_path)!r} is missing: not a complete bikepark run "
                          f"directory{state} (run `bikepark run SPEC` first)")
    table = read_table(cases_path)
    missing = [c for c in REQUIRED_CASE_COLUMNS if c not in table.column_names]
    if missing:
        raise RunDirError(f"{str(cases_path)!r} lacks columns {missing} required by the data "
                          "contract (docs/data.md)")
    if table.num_rows == 0:
        raise RunDirError(f"{str(cases_path)!r} has no cases")
    cases = table.to_pandas()
    timings_path = path / TIMINGS
    timings = None
    if timings_path.is_file():
        timings = read_table(timings_path).to_pandas()
    for name in MEASURED_COLUMNS:
        if name in cases.columns:
            continue
        if timings is not None and name in timings.columns and len(timings) == len(cases) \
                and (timings["case_id"].to_numpy() == cases["case_id"].to_numpy()).all():
            cases[name] = timings[name].to_numpy()
        else:
            cases[name] = np.nan
    tdir = path / TRAJECTORIES
    parts = sorted(tdir.glob("part-*.parquet")) if tdir.is_dir() else []
    columns = ()
    if parts:
        try:
            columns = tuple(pq.read_schema(parts[0]).names)
        except (OSError, pa.ArrowException) as exc:
            raise RunDirError(f"trajectory part {str(parts[0])!r} is unreadable: {exc}") \
                from None
    missing_parts = []
    if manifest and manifest.get("trajectories"):
        have = {p.name for p in parts}
        missing_parts = [i for i in range(int(manifest.get("n_chunks", 0)))
                         if part_name(i) not in have]
    return Run(path, cases, manifest or {}, parts, columns, missing_parts)


def iter_parts(run: Run, columns):
    """Yield the trajectory parts one at a time, as dicts of numpy arrays.

    Parameters
    ----------
    run : Run
    columns : sequence of str
        Trajectory columns to read besides ``case_id``.

    Yields
    ------
    case_ids : list of str
        Ids of the cases in the part, in stored order.
    bounds : ndarray of int, shape (n_cases + 1,)
        Row offsets of each case's samples.
    data : dict of str to ndarray
        The requested columns (float64), for the part's rows.
    """
    import pyarrow.compute as pc

    for part in run.parts:
        table = read_table(part, columns=["case_id", *columns])
        if table.num_rows == 0:
            continue
        ids = pc.dictionary_encode(table.column("case_id").combine_chunks())
        codes = ids.indices.to_numpy(zero_copy_only=False)
        change = np.flatnonzero(np.diff(codes)) + 1
        bounds = np.concatenate([[0], change, [len(codes)]])
        names = ids.dictionary.to_pylist()
        case_ids = [names[codes[b]] for b in bounds[:-1]]
        data = {c: table.column(c).to_numpy() for c in columns}
        yield case_ids, bounds, data


def read_trajectories(run: Run, case_ids, columns=None):
    """The trajectories of some cases as one pandas DataFrame (long format), reading only
    the parts that hold them.

    Parameters
    ----------
    run : Run
    case_ids : iterable of str
    columns : sequence of str, optional
        Columns besides ``case_id`` (default: every stored column).
    """
    import pandas as pd

    wanted = set(case_ids)
    columns = list(columns or run.trajectory_columns[1:])
    frames = []
    for part in run.parts:
        ids = read_table(part, columns=["case_id"]).column("case_id")
        present = wanted.intersection(ids.unique().to_pylist())
        if not present:
            continue
        table = read_table(part, columns=["case_id", *columns]).to_pandas()
        frames.append(table[table["case_id"].isin(present)])
    if not frames:
        return pd.DataFrame(columns=["case_id", *columns])
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------------------
# Tune directories (bikepark tune)
# ---------------------------------------------------------------------------


def run_kind(run_dir) -> str | None:
    """``"tune"`` for a tune directory, ``"run"`` for anything else holding a manifest,
    ``None`` without a manifest."""
    manifest = read_manifest(run_dir)
    if manifest is None:
        return None
    return "tune" if manifest.get("format") == TUNE_FORMAT else "run"


def generation_path(run_dir, generation: int) -> Path:
    """The part holding the candidates of ``generation`` (0: the initial population)."""
    return Path(run_dir) / GENERATIONS / f"gen-{generation:06d}.parquet"


def columns_table(columns: dict) -> pa.Table:
    """A table from ``{name: values}`` (numpy arrays or lists; float NaN stays NaN),
    in the parent process only (``pa.array`` may import pandas)."""
    arrays = {}
    for name, values in columns.items():
        if isinstance(values, np.ndarray):
            arrays[name] = pa.array(values)
        else:
            arrays[name] = pa.array(list(values))
    return pa.table(arrays)


def write_generation(table: pa.Table, run_dir, generation: int) -> Path:
    """Write one generation's candidates (durable: a resume trusts every part it reads)."""
    return write_table(table, generation_path(run_dir, generation))


def read_generations(run_dir) -> list[pa.Table]:
    """The stored generations ``0, 1, ...`` up to the first missing or unreadable part
    (what a resume replays)."""
    out = []
    while True:
        path = generation_path(run_dir, len(out))
        if not path.is_file():
            return out
        try:
            out.append(read_table(path))
        except RunDirError:
            return out


def write_text(text: str, path) -> Path:
    """Write UTF-8 text atomically (``best.yaml``)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_tune_tables(run_dir, tuning: pa.Table, comparison: pa.Table) -> None:
    """``tuning.parquet`` and ``comparison.parquet``, atomically and durably."""
    write_table(tuning, Path(run_dir) / TUNING)
    write_table(comparison, Path(run_dir) / COMPARISON)


@dataclass
class TuneRun:
    """A complete tune directory: its manifest and its two tables (pandas)."""

    path: Path
    manifest: dict
    tuning: object  # pandas.DataFrame
    comparison: object  # pandas.DataFrame

    @property
    def name(self) -> str:
        spec = self.manifest.get("spec") or {}
        return str(spec.get("name") or self.path.name)


def open_tune(run_dir) -> TuneRun:
    """Open a complete tune directory for reading.

    Raises
    ------
    RunDirError
        If it is not a complete tune directory of this format, or a file is corrupt.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise RunDirError(f"tune directory {str(path)!r} does not exist or is not a directory")
    manifest = read_manifest(path)
    if manifest is None or manifest.get("format") != TUNE_FORMAT:
        raise RunDirError(f"{path}: not a tune directory (its manifest.json is missing or "
                          f"not of format {TUNE_FORMAT!r})")
    if manifest.get("status") != "complete":
        raise RunDirError(f"{path}: the tune is not complete (status "
                          f"{manifest.get('status')!r}); run the same `bikepark tune` "
                          "command again to finish it")
    tables = []
    for name in (TUNING, COMPARISON):
        if not (path / name).is_file():
            raise RunDirError(f"{str(path / name)!r} is missing: not a complete tune directory")
        tables.append(read_table(path / name).to_pandas())
    return TuneRun(path, manifest, *tables)


# ---------------------------------------------------------------------------
# The documentation of the columns (docs/data.md)
# ---------------------------------------------------------------------------

#: Markers around the generated table of summary columns in ``docs/data.md``.
DOCS_BEGIN = "<!-- summary columns: generated by `make docs` from bikepark/sim/metrics.py -->"
DOCS_END = "<!-- end of summary columns -->"


def summary_columns_markdown() -> str:
    """The table of the summary columns of ``cases.parquet``, from the metric registry."""
    types = {"float": "float64", "int": "int64 (nullable)", "outcome": "string"}
    lines = ["| column | type | unit | meaning |", "|---|---|---|---|"]
    for m in METRICS:
        note = " Null where Theorem 1 does not apply." if m.theorem1 else ""
        if m.measured:
            note += (" Measured, not computed: stored in `timings.parquet` (with `case_id`), "
                     "not in `cases.parquet`.")
        lines.append(f"| `{m.name}` | {types[m.kind]} | {m.unit} | {m.doc}.{note} |")
    return "\n".join(lines)


def update_docs(path) -> bool:
    """Rewrite the generated table of ``path`` (``docs/data.md``); True if it changed."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    head, rest = text.split(DOCS_BEGIN, 1)
    _, tail = rest.split(DOCS_END, 1)
    new = f"{head}{DOCS_BEGIN}\n{summary_columns_markdown()}\n{DOCS_END}{tail}"
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text
