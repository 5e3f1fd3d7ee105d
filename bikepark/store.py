"""Run-directory storage: Parquet tables and the manifest, every file written atomically.

Layout of a run directory ``RUN/`` (documented column by column in ``docs/data.md``)::

    RUN/manifest.json                      normalized spec, hash, versions, counts, timing
    RUN/cases.parquet                      one row per case, sorted by case_id
    RUN/trajectories.parquet/part-NNNNNN.parquet   one part per chunk (long format)
    RUN/.chunks/summary-NNNNNN.parquet     per-chunk rows of cases.parquet (resume state)

Atomicity: every file is written to a hidden temporary file in the same directory
(``.<name>.<pid>.tmp``, ignored by pyarrow datasets and by ``*.parquet`` globs)
and renamed over its final name with :func:`os.replace`, so a reader sees either
no file or the whole file, and a killed run leaves only complete parts (and
perhaps temporaries, removed by :func:`remove_temporaries`).

Durability: the manifest and ``cases.parquet`` are fsynced before their rename.
The per-chunk parts are fsynced all together (:func:`sync_chunks`) when the run
ends or is interrupted, not one by one as they are written (waiting for the disk
after every part cost a run up to a quarter of its time); until then only a
power loss or a kernel crash can tear one, and :func:`chunk_done` detects that,
so a resume recomputes the chunk. See :func:`atomic_write`.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .metrics import SUMMARY_COLUMNS
from .simulate import TRAJECTORY_COLUMNS

MANIFEST = "manifest.json"
CASES = "cases.parquet"
TRAJECTORIES = "trajectories.parquet"
CHUNKS = ".chunks"
#: Parquet codec of every table: LZ4_RAW (the interoperable LZ4 of the Parquet format,
#: read by pyarrow, pandas, polars and duckdb). On BYTE_STREAM_SPLIT float64 trajectories
#: it compresses within 2% of zstd at level 1 and encodes 20% faster; writing the parts
#: is most of a dt = 0.01 run's work (benchmarks/RESULTS.md).
COMPRESSION = "lz4_raw"
TMP_SUFFIX = ".tmp"

#: Case-parameter columns of cases.parquet, after ``case_id`` and ``group``.
PARAMETER_COLUMNS = (
    "x0", "y0", "theta0", "v0", "k1", "k2", "k3", "k4", "wheelbase",
    "target_x", "target_y", "target_theta", "horizon", "dt", "rate",
)

CASES_SCHEMA = pa.schema(
    [pa.field("case_id", pa.string(), nullable=False), pa.field("group", pa.string())]
    + [pa.field(c, pa.float64()) for c in PARAMETER_COLUMNS]
    + [pa.field("status", pa.string()), pa.field("message", pa.string())]
    + [pa.field(c, pa.int64() if c == "cusps" else pa.float64()) for c in SUMMARY_COLUMNS]
)

def trajectory_schema(columns=TRAJECTORY_COLUMNS) -> pa.Schema:
    """In-memory schema of a trajectory part holding ``columns`` (``t`` first).

    ``case_id`` is a dictionary array in memory; on disk it is a plain string column
    (dictionary-encoded by Parquet), see :func:`parquet_options`. Every column is
    non-nullable (Parquet ``REQUIRED``): a part holds rows of ``ok`` cases only, all
    finite, so there is nothing to mark missing, and no definition levels to encode
    (15% of a part's encoding time, ``benchmarks/RESULTS.md``).
    """
    return pa.schema(
        [pa.field("case_id", pa.dictionary(pa.int32(), pa.string()), nullable=False)]
        + [pa.field(c, pa.float64(), nullable=False) for c in columns]
    )


def stored_columns(option) -> tuple[str, ...]:
    """Trajectory columns written for a spec's ``options.trajectory_columns`` (``t`` first;
    ``None`` means all of :data:`bikepark.simulate.TRAJECTORY_COLUMNS`)."""
    return TRAJECTORY_COLUMNS if option is None else ("t", *option)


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


#: Schema every reader sees in a trajectory part file.
TRAJECTORY_FILE_SCHEMA = pa.schema(
    [pa.field("case_id", pa.string(), nullable=False)]
    + [pa.field(c, pa.float64(), nullable=False) for c in TRAJECTORY_COLUMNS]
)


def atomic_write(path, write, durable: bool = True) -> Path:
    """Create ``path`` atomically: ``write(tmp_path)``, then (fsync and) rename.

    A reader, a killed process or Ctrl-C never shows a partial file: the name
    appears only once the content is complete.

    ``durable=True`` (manifest, ``cases.parquet``): the content is fsynced before the
    rename, so not even a power loss shows a partial file. ``durable=False`` (the
    per-chunk parts, written by the hundred while a run computes): the kernel is
    asked to start writing the file back now (``posix_fadvise(DONTNEED)``, which
    does not wait), and :func:`sync_chunks` fsyncs every part once, before the run
    writes ``cases.parquet`` and marks itself complete. Between the two only a
    power loss or a kernel crash can tear a part; :func:`chunk_done` then reads it
    as incomplete and a resume recomputes it. The directory entries are fsynced
    once per run as well (:func:`sync_run_dirs`).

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

    Parts are written with ``durable=False`` (see :func:`atomic_write`); this makes
    them durable. Most pages are already on disk by then, so it is quick.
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

    :data:`COMPRESSION` and one row group for every table. Trajectory parts
    (``case_id`` held as a dictionary array) also store their float columns with
    the ``BYTE_STREAM_SPLIT`` encoding, which compresses far better than plain
    float64, and ``case_id`` dictionary-encoded; the Arrow schema is not
    embedded, so every reader sees ``case_id`` as a plain string column.
    Min/max statistics are kept for ``case_id`` and ``t`` (what readers filter
    row groups on), not for the state columns, which costs ~10% of the write.
    """
    opts = {"compression": COMPRESSION, "row_group_size": max(table.num_rows, 1)}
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
    """Write a chunk's part: :func:`write_table` with ``durable=False``; the run makes
    it durable with :func:`sync_chunks` before it completes."""
    return write_table(table, path, durable=False)


def write_json(obj, path) -> Path:
    """Write ``obj`` as indented JSON (strict: no NaN) atomically."""
    text = json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def read_manifest(run_dir) -> dict | None:
    """The run's manifest, or ``None`` if there is none."""
    path = Path(run_dir) / MANIFEST
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None


def remove_temporaries(run_dir) -> int:
    """Delete temporaries left by a killed run; return how many were removed."""
    n = 0
    run_dir = Path(run_dir)
    for d in (run_dir, run_dir / TRAJECTORIES, run_dir / CHUNKS):
        if d.is_dir():
            for p in d.glob(f".*{TMP_SUFFIX}"):
                p.unlink(missing_ok=True)
                n += 1
    return n


def clear_run(run_dir) -> None:
    """Remove bikepark's own files from ``run_dir`` (for ``--force``); keep anything else."""
    run_dir = Path(run_dir)
    for name in (MANIFEST, CASES):
        (run_dir / name).unlink(missing_ok=True)
    for name in (TRAJECTORIES, CHUNKS):
        if (run_dir / name).is_dir():
            shutil.rmtree(run_dir / name)
    remove_temporaries(run_dir)


_NUMPY_TYPES = {pa.float64(): np.float64, pa.int32(): np.int32, pa.int64(): np.int64}


def _numeric_array(values: np.ndarray, type_: pa.DataType) -> pa.Array:
    """Zero-copy Arrow array over a contiguous numpy array (no nulls).

    ``pa.array`` imports pandas (pyarrow's pandas shim), about a second in every
    worker process; building arrays from buffers does not.
    """
    values = np.ascontiguousarray(values, dtype=_NUMPY_TYPES[type_])
    return pa.Array.from_buffers(type_, len(values), [None, pa.py_buffer(values)])


def _string_array(strings) -> pa.Array:
    """Arrow string array from Python strings, built from buffers (see _numeric_array)."""
    encoded = [s.encode("utf-8") for s in strings]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(encoded),
                                 [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))])


def trajectory_table(case_ids, t: np.ndarray, columns: dict[str, np.ndarray],
                     names=TRAJECTORY_COLUMNS) -> pa.Table:
    """Long-format trajectory table of some cases sharing one time grid.

    Parameters
    ----------
    case_ids : sequence of str
        Ids of the rows of ``columns``, in the order they are written.
    t : ndarray, shape (n_samples,)
        Times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        Trajectory columns except ``t``.
    names : sequence of str
        Columns to store, ``t`` first (see :func:`stored_columns`).
    """
    n_cases, n_samples = len(case_ids), len(t)
    index = np.repeat(np.arange(n_cases, dtype=np.int32), n_samples)
    data = {
        "case_id": pa.DictionaryArray.from_arrays(_numeric_array(index, pa.int32()),
                                                  _string_array(case_ids)),
        "t": _numeric_array(np.tile(np.asarray(t, dtype=np.float64), n_cases), pa.float64()),
    }
    for c in names[1:]:
        data[c] = _numeric_array(columns[c].reshape(-1), pa.float64())
    return pa.table(data, schema=trajectory_schema(names))


def concat_trajectory_tables(parts, names=TRAJECTORY_COLUMNS) -> pa.Table:
    """One trajectory table from sub-batch tables, rows in the chunk's case order.

    Parameters
    ----------
    parts : list of (sequence of int, pa.Table)
        For each sub-batch (cases sharing one time grid), the chunk positions of
        its cases in row order and its :func:`trajectory_table`.
    names : sequence of str
        The tables' columns (for the empty table when there are no parts).
    """
    if not parts:
        return empty_trajectory_table(names)
    if len(parts) == 1:
        return parts[0][1]
    table = pa.concat_tables([t for _, t in parts]).unify_dictionaries().combine_chunks()
    row_pos = np.concatenate([np.repeat(np.asarray(pos), t.num_rows // max(len(pos), 1))
                              for pos, t in parts])
    return table.take(pa.array(np.argsort(row_pos, kind="stable")))


def empty_trajectory_table(names=TRAJECTORY_COLUMNS) -> pa.Table:
    return trajectory_schema(names).empty_table()


def cases_table(rows: dict) -> pa.Table:
    """cases.parquet rows from a dict of columns (keys: :data:`CASES_SCHEMA` names).

    Built from buffers, like :func:`trajectory_table`, so workers never import pandas.
    """
    arrays = []
    for f in CASES_SCHEMA:
        values = rows[f.name]
        if pa.types.is_string(f.type):
            arrays.append(_string_array(values))
        elif pa.types.is_int64(f.type):  # nullable (cusps of non-ok cases)
            valid = np.array([v is not None for v in values], dtype=bool)
            ints = np.array([0 if v is None else int(v) for v in values], dtype=np.int64)
            bitmap = None if valid.all() else pa.py_buffer(np.packbits(valid,
                                                                       bitorder="little"))
            arrays.append(pa.Array.from_buffers(pa.int64(), len(ints),
                                                [bitmap, pa.py_buffer(ints)]))
        else:
            arrays.append(_numeric_array(np.asarray(values, dtype=np.float64), f.type))
    return pa.Table.from_arrays(arrays, schema=CASES_SCHEMA)


def read_summaries(run_dir, n_chunks: int, known=None) -> pa.Table:
    """Concatenate the per-chunk summary parts ``0 .. n_chunks-1`` in order.

    Parameters
    ----------
    run_dir : path-like
    n_chunks : int
    known : dict of int to pa.Table, optional
        Summary rows already in memory (chunks computed in this session); only the
        other parts are read from disk.
    """
    known = known or {}

    def part(i):
        if known.get(i) is not None:
            return known[i].cast(CASES_SCHEMA)
        # ParquetFile.read, not read_table: no dataset discovery per file (~10x faster)
        return pq.ParquetFile(summary_path(run_dir, i)).read().cast(CASES_SCHEMA)

    tables = [part(i) for i in range(n_chunks)]
    return pa.concat_tables(tables) if tables else CASES_SCHEMA.empty_table()


def chunk_done(run_dir, index: int, trajectories: bool, n_cases: int | None = None) -> bool:
    """Whether chunk ``index`` is complete (summary part, and trajectory part if wanted).

    The trajectory part is renamed into place before the summary part is written,
    so a summary part implies the chunk's trajectories were written if they were
    requested then. Each part must also read as a whole Parquet file (its footer
    parses; the summary has ``n_cases`` rows when given): after a power loss or a
    kernel crash an unsynced part can be torn (:func:`atomic_write`), and then the
    chunk is computed again.
    """
    summary = summary_path(run_dir, index)
    if not summary.exists():
        return False
    if trajectories and not part_path(run_dir, index).exists():
        return False
    try:
        rows = pq.read_metadata(summary).num_rows
        if trajectories:
            pq.read_metadata(part_path(run_dir, index))
    except (OSError, pa.ArrowInvalid):
        return False
    return n_cases is None or rows == n_cases
