"""Durable writes: atomic files, fsync, and the Parquet settings of every bikepark table.

Atomicity: every file is written to a hidden temporary file in the same directory
(``.<name>.<pid>.tmp``, ignored by pyarrow datasets and by ``*.parquet`` globs) and
renamed over its final name with :func:`os.replace`, so a reader sees either no file or
the whole file, and a killed run leaves only complete parts (and perhaps temporaries,
removed by the next run, which holds the lock: :func:`remove_temporaries_in`).

Durability: the manifest and ``cases.parquet`` are fsynced before their rename. The
per-chunk parts are fsynced all together (:func:`bikepark.iotools.rundir.sync_chunks`)
when the run ends or is interrupted, not one by one as they are written; until then only
a power loss or a kernel crash can tear one, and
:func:`bikepark.iotools.rundir.chunk_done` detects that (footer, identity, row count and
the Parquet page checksums every file carries), so a resume recomputes the chunk. See
:func:`atomic_write`.

Parquet: :func:`parquet_options` is the one owner of how a table is encoded (codec
:data:`COMPRESSION`, page checksums, the encodings of a trajectory part).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .schema import trajectory_schema

#: Parquet codec of every table: LZ4_RAW (the interoperable LZ4 of the Parquet format,
#: read by pyarrow, pandas, polars and duckdb); writing the parts is most of a
#: dt = 0.01 run's work, and LZ4_RAW encodes faster than zstd for files within 2%
#: (benchmarks/RESULTS.md).
COMPRESSION = "lz4_raw"
#: Suffix of the temporary files of :func:`atomic_write` (``.<name>.<pid>.tmp``).
TMP_SUFFIX = ".tmp"


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")


def remove_temporaries_in(directory) -> int:
    """Delete the temporaries :func:`atomic_write` left in ``directory`` (a killed
    process's; call with the directory's lock held); return how many were removed."""
    n = 0
    directory = Path(directory)
    if directory.is_dir():
        for p in directory.glob(f".*{TMP_SUFFIX}"):
            p.unlink(missing_ok=True)
            n += 1
    return n


# ---------------------------------------------------------------------------
# fsync
# ---------------------------------------------------------------------------


def fsync_dir(directory) -> None:
    """fsync a directory (the names in it become durable), where the platform can."""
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


def fsync_file(path) -> None:
    """fsync a file's content."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _start_writeback(fd: int) -> None:
    """Ask the kernel to start writing ``fd``'s dirty pages to disk, without waiting."""
    if hasattr(os, "posix_fadvise"):
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        except OSError:  # pragma: no cover (file systems that refuse the advice)
            pass


# ---------------------------------------------------------------------------
# Atomic writes
# ---------------------------------------------------------------------------


def atomic_write(path, write, durable: bool = True) -> Path:
    """Create ``path`` atomically: ``write(tmp_path)``, then (fsync and) rename.

    A reader, a killed process or Ctrl-C never shows a partial file: the name appears
    only once the content is complete.

    ``durable=True`` (manifest, ``cases.parquet``): the content is fsynced before the
    rename, so not even a power loss shows a partial file. ``durable=False`` (the
    per-chunk parts, written by the hundred while a run computes): the kernel is asked
    to start writing the file back now (``posix_fadvise(DONTNEED)``, which does not
    wait), and :func:`bikepark.iotools.rundir.sync_chunks` fsyncs every part once,
    before the run writes ``cases.parquet`` and marks itself complete.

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


def write_text(text: str, path) -> Path:
    """Write UTF-8 text atomically and durably (``best.yaml``)."""
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def write_json(obj, path) -> Path:
    """Write ``obj`` as indented JSON (strict: no NaN) atomically and durably."""
    return write_text(json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n",
                      path)


# ---------------------------------------------------------------------------
# Parquet
# ---------------------------------------------------------------------------


def writer_options() -> dict:
    """Options every bikepark Parquet file is written with, whatever writes it
    (:func:`pyarrow.parquet.write_table` or a streaming
    :class:`pyarrow.parquet.ParquetWriter`): :data:`COMPRESSION` and Parquet page
    checksums (CRC32, verified by :func:`bikepark.iotools.rundir.read_table`)."""
    return {"compression": COMPRESSION, "write_page_checksum": True}


def parquet_options(table: pa.Table) -> dict:
    """Options of :func:`pyarrow.parquet.write_table` for a bikepark table.

    :func:`writer_options` and one row group for every table. Trajectory parts
    (``case_id`` held as a dictionary array) also store their float columns with the
    ``BYTE_STREAM_SPLIT`` encoding, which compresses far better than plain float64, and
    ``case_id`` dictionary-encoded; the Arrow schema is not embedded, so every reader
    sees ``case_id`` as a plain string column. Min/max statistics are kept for
    ``case_id`` and ``t`` (what readers filter row groups on), not for the state columns.
    """
    opts = {**writer_options(), "row_group_size": max(table.num_rows, 1)}
    if table.schema.equals(trajectory_schema(table.column_names[1:])):
        opts.update(use_dictionary=["case_id"], store_schema=False,
                    use_byte_stream_split=table.column_names[1:],
                    write_statistics=["case_id", "t"])
    return opts


def write_parquet(table: pa.Table, where) -> None:
    """Write ``table`` to ``where`` (a path or a writable binary file) with
    :func:`parquet_options`; not atomic by itself (see :func:`write_table`).

    The schema's metadata (a part's identity,
    :func:`bikepark.iotools.schema.with_identity`) becomes the file's key-value metadata,
    also for a trajectory part, whose Arrow schema is not embedded."""
    opts = parquet_options(table)
    meta = table.schema.metadata
    if opts.get("store_schema", True) or not meta:
        pq.write_table(table, where, **opts)
        return
    rows = opts.pop("row_group_size")
    with pq.ParquetWriter(where, table.schema, **opts) as writer:
        writer.write_table(table, row_group_size=rows)
        writer.add_key_value_metadata(meta)


def write_table(table: pa.Table, path, durable: bool = True) -> Path:
    """Write a pyarrow table to Parquet atomically (see :func:`parquet_options` and
    :func:`atomic_write`)."""
    return atomic_write(path, lambda tmp: write_parquet(table, tmp), durable)


def write_part(table: pa.Table, path) -> Path:
    """Write a chunk's part: :func:`write_table` with ``durable=False``; the run makes it
    durable with :func:`bikepark.iotools.rundir.sync_chunks` before it completes."""
    return write_table(table, path, durable=False)
