"""The run directory: the one owner of its layout (file names, paths, manifest) and its
readers.

Layout of a run directory ``RUN/`` (documented column by column in ``docs/data.md``)::

    RUN/manifest.json                      canonical spec, hash, versions, counts, timing
    RUN/cases.parquet                      one row per case, in spec order
    RUN/timings.parquet                    the measured (wall-clock) columns per case
    RUN/trajectories.parquet/part-NNNNNN.parquet   one part per chunk (long format)
    RUN/.chunks/summary-NNNNNN.parquet     per-chunk rows of cases.parquet (resume state)
    RUN/.lock                              held by the run in progress (fcntl.flock)

The file names of a tune directory (:mod:`.tunedir`) are defined here too: one directory
may hold either kind, ``--force`` clears both (:func:`clear_run`), and :func:`run_kind`
tells them apart. The columns are :mod:`.schema`'s, the writes :mod:`.durable`'s, the
lock :mod:`.lock`'s.

Everything that writes or reads these files goes through :mod:`bikepark.iotools`: the
runner and the Dask executor write with it, the report and the animator read with it
(:func:`open_run`, :func:`iter_parts`, :func:`read_trajectories`).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import BikeparkError
from .durable import fsync_dir, fsync_file, remove_temporaries_in
from .schema import (
    FORMAT,
    IDENTITY_KEY,
    MEASURED_COLUMNS,
    REQUIRED_CASE_COLUMNS,
    SHAPING_KEYS,
    TUNE_FORMAT,
    chunk_identity,
)

# A run directory (`bikepark run`)
MANIFEST = "manifest.json"
CASES = "cases.parquet"
TIMINGS = "timings.parquet"
TRAJECTORIES = "trajectories.parquet"
CHUNKS = ".chunks"
LOCK = ".lock"
# A tune directory (`bikepark tune`, :mod:`.tunedir`)
TUNING = "tuning.parquet"
COMPARISON = "comparison.parquet"
BEST_SPEC = "best.yaml"
GENERATIONS = ".generations"

#: Every name bikepark writes into a directory of either kind.
_OWN_FILES = (MANIFEST, CASES, TIMINGS, TUNING, COMPARISON, BEST_SPEC)
_OWN_DIRS = (TRAJECTORIES, CHUNKS, GENERATIONS)


class RunDirError(BikeparkError):
    """The run directory cannot be used: another spec's run, foreign files, a run of an
    older format, unreadable or malformed files."""


# ---------------------------------------------------------------------------
# Paths
# ---------------------------------------------------------------------------


#: Names of the per-chunk parts, ``{}`` standing for the chunk's six-digit index.
_PART = "part-{}.parquet"
_SUMMARY = "summary-{}.parquet"


def part_name(index: int) -> str:
    """File name of chunk ``index``'s trajectory part."""
    return _PART.format(f"{index:06d}")


def summary_name(index: int) -> str:
    """File name of chunk ``index``'s summary part (under ``.chunks``)."""
    return _SUMMARY.format(f"{index:06d}")


def part_path(run_dir, index: int) -> Path:
    return Path(run_dir) / TRAJECTORIES / part_name(index)


def summary_path(run_dir, index: int) -> Path:
    return Path(run_dir) / CHUNKS / summary_name(index)


def trajectory_parts(run_dir) -> list[Path]:
    """The trajectory parts present in ``run_dir``, in chunk order."""
    return sorted((Path(run_dir) / TRAJECTORIES).glob(_PART.format("*")))


def summary_parts(run_dir) -> list[Path]:
    """The summary parts present in ``run_dir``, in chunk order."""
    return sorted((Path(run_dir) / CHUNKS).glob(_SUMMARY.format("*")))


# ---------------------------------------------------------------------------
# Durability of the directory
# ---------------------------------------------------------------------------


def sync_run_dirs(run_dir) -> None:
    """fsync the run directory and its part directories (names durable on disk)."""
    run_dir = Path(run_dir)
    for d in (run_dir / TRAJECTORIES, run_dir / CHUNKS, run_dir):
        if d.is_dir():
            fsync_dir(d)


def sync_chunks(run_dir, n_chunks: int) -> int:
    """fsync the parts present of chunks ``0 .. n_chunks-1`` and their directories; the
    parts are found by listing the directories, so the cost grows with the parts on disk.

    Returns the number of files synced.
    """
    n = 0
    for path in (*trajectory_parts(run_dir), *summary_parts(run_dir)):
        i = part_index(path)
        if i is not None and i < n_chunks:
            fsync_file(path)
            n += 1
    sync_run_dirs(run_dir)
    return n


# ---------------------------------------------------------------------------
# Reading a file
# ---------------------------------------------------------------------------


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


def run_kind(run_dir) -> str | None:
    """``"tune"`` for a tune directory, ``"run"`` for anything else holding a manifest,
    ``None`` without a manifest."""
    manifest = read_manifest(run_dir)
    if manifest is None:
        return None
    return "tune" if manifest.get("format") == TUNE_FORMAT else "run"


def remove_temporaries(run_dir) -> int:
    """Delete temporaries left by a killed run (call with the lock held); return how many
    were removed."""
    run_dir = Path(run_dir)
    return sum(remove_temporaries_in(d) for d in (run_dir, *(run_dir / n for n in _OWN_DIRS)))


def clear_run(run_dir) -> None:
    """Remove bikepark's own files from ``run_dir`` (for ``--force``); keep anything else."""
    run_dir = Path(run_dir)
    for name in _OWN_FILES:
        target = run_dir / name
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink(missing_ok=True)
    for name in _OWN_DIRS:
        if (run_dir / name).is_dir():
            shutil.rmtree(run_dir / name)
    remove_temporaries(run_dir)


def is_foreign(run_dir) -> bool:
    """The directory holds files that are not bikepark's."""
    own = {*_OWN_FILES, *_OWN_DIRS, LOCK}
    return any(p.name not in own for p in Path(run_dir).iterdir())


# ---------------------------------------------------------------------------
# The chunks (resume state)
# ---------------------------------------------------------------------------


def read_summaries(run_dir, n_chunks: int, schema: pa.Schema, known=None) -> pa.Table:
    """Concatenate the per-chunk summary parts ``0 .. n_chunks-1`` in order.

    Parameters
    ----------
    run_dir : path-like
    n_chunks : int
    schema : pa.Schema
        The run's :func:`bikepark.iotools.schema.cases_schema`.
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


def part_index(path) -> int | None:
    """The chunk index in a part's file name (``part-000012.parquet`` -> 12), None for a
    name that is not a part's."""
    stem = Path(path).name.split(".")[0]
    head, _, digits = stem.rpartition("-")
    if head not in ("part", "summary") or len(digits) != 6 or not digits.isdigit():
        return None
    return int(digits)


def stored_identity(parquet_file: pq.ParquetFile) -> dict | None:
    """The identity a part carries (:func:`bikepark.iotools.schema.identity`), None if it
    carries none (written by an older bikepark) or a malformed one."""
    meta = parquet_file.metadata.metadata or {}
    raw = meta.get(IDENTITY_KEY.encode())
    try:
        value = json.loads(raw) if raw else None
    except ValueError:
        return None
    return value if isinstance(value, dict) else None


def _shown(ident: dict, keys) -> str:
    def value(k):
        v = ident.get(k)
        if v is None:
            return "default" if k in ("rtol", "atol") else "none"
        return str(v)[:12] if k == "spec_hash" else f"{v:g}" if isinstance(v, float) else str(v)
    return ", ".join(f"{k} {value(k)}" for k in keys)


def check_shaping(path, stored: dict | None, expected: dict) -> bool:
    """Whether a part's ``stored`` identity is ``expected`` (:func:`identity`), where it
    belongs included.

    Raises
    ------
    RunDirError
        If the part's results were shaped by anything else (:data:`SHAPING_KEYS`: another
        spec, engine, method, tolerances or format): the directory holds another run's
        or tune's results, with or without a manifest saying so.
    """
    if stored is None:
        return False
    differ = [k for k in SHAPING_KEYS if stored.get(k) != expected.get(k)]
    if differ:
        raise RunDirError(
            f"{path}: holds results computed with {_shown(stored, differ)}, not "
            f"{_shown(expected, differ)}; use --force to overwrite the directory or --out "
            "for another one")
    return stored == expected


def _verified(path, expected: dict, columns=None) -> pa.Table | None:
    """The table of a part that carries ``expected`` and whose every page reads with a
    valid checksum, else None (torn, unreadable, of another chunk or of no known
    identity). Raises :class:`RunDirError` for another run's part (:func:`check_shaping`)."""
    try:
        pf = pq.ParquetFile(path, page_checksum_verification=True)
        stored = stored_identity(pf)
    except (OSError, pa.ArrowException, ValueError):
        return None
    if not check_shaping(path, stored, expected):
        return None
    try:
        return read_table(path, columns)
    except RunDirError:
        return None


def chunk_done(run_dir, index: int, trajectories: bool, expected: dict) -> bool:
    """Whether chunk ``index`` is complete: its parts carry the identity ``expected``
    (:func:`bikepark.iotools.schema.identity` with the chunk's ``chunk`` and ``n_cases``)
    and are whole.

    The trajectory part is renamed into place before the summary part is written, so a
    summary part implies the chunk's trajectories were written if they were requested
    then. Each part must read as a whole Parquet file with valid page checksums (after a
    power loss an unsynced part can be torn) and carry this chunk's identity (a part
    copied from another chunk, or written by an older bikepark, is not this chunk's); the
    summary must hold ``n_cases`` rows, the trajectory part only rows of those cases. The
    chunk's cases are never rebuilt to tell: the check costs the same for any spec.
    Without trajectories requested, a trajectory part present is only checked for its
    identity.

    Raises
    ------
    RunDirError
        If a part holds another run's results (:func:`check_shaping`).
    """
    summary, traj = summary_path(run_dir, index), part_path(run_dir, index)
    if not summary.exists() or (trajectories and not traj.exists()):
        return False
    table = _verified(summary, expected)
    if table is None or table.num_rows != expected.get("n_cases"):
        return False
    if traj.exists():
        if not trajectories:
            try:
                stored = stored_identity(pq.ParquetFile(traj))
            except (OSError, pa.ArrowException, ValueError):
                return False
            return check_shaping(traj, stored, expected)
        stored = _verified(traj, expected)
        if stored is None:
            return False
        ids = stored.column("case_id")
        if ids.num_chunks and not set(ids.unique().to_pylist()) \
                <= set(table.column("case_id").to_pylist()):
            return False
    return True


def present_chunks(run_dir) -> set[int]:
    """Indices of the chunks with a summary part in ``run_dir`` (one directory listing)."""
    return {i for i in map(part_index, summary_parts(run_dir)) if i is not None}


def scan_chunks(run_dir, n_chunks: int, trajectories: bool, identity: dict,
                chunk_cases: Callable[[int], int]) -> set[int]:
    """The complete chunks of ``run_dir`` (:func:`chunk_done`), checking only the parts
    present (one listing): the cost grows with the chunks on disk, not with the cases.

    The parts of chunks that are not complete (torn, of another chunk, of an older
    bikepark, beyond ``n_chunks``) are removed, so none is left where the chunk is
    computed again without it. Call with the directory's lock held.

    Parameters
    ----------
    run_dir : path-like
    n_chunks : int
    trajectories : bool
        The run stores trajectories.
    identity : dict
        The run's :func:`bikepark.iotools.schema.identity` (without a chunk).
    chunk_cases : callable
        ``chunk_cases(index)``: the number of cases of chunk ``index``.

    Raises
    ------
    RunDirError
        If a part holds another run's results (:func:`check_shaping`); nothing is removed
        then.
    """
    parts = [*summary_parts(run_dir), *trajectory_parts(run_dir)]
    indices = sorted({i for i in map(part_index, parts) if i is not None})
    complete, stale = set(), []
    for i in indices:
        if i < n_chunks and chunk_done(run_dir, i, trajectories,
                                       chunk_identity(identity, i, chunk_cases(i))):
            complete.add(i)
            continue
        for path in (summary_path(run_dir, i), part_path(run_dir, i)):
            if not path.exists():
                continue
            try:
                stored = stored_identity(pq.ParquetFile(path))
            except (OSError, pa.ArrowException, ValueError):
                stored = None
            if stored is not None:  # another run's part is refused, not removed
                check_shaping(path, stored, {**stored, **identity})
            stale.append(path)
    for path in stale:
        path.unlink(missing_ok=True)
    return complete


# ---------------------------------------------------------------------------
# Reading a run (the report, the animator, users)
# ---------------------------------------------------------------------------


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
        return display_name(self.manifest, self.path)


def display_name(manifest, path) -> str:
    """The name of a run or tune: its spec's ``name``, else the directory's name."""
    spec = manifest.get("spec") if isinstance(manifest, dict) else None
    if isinstance(spec, dict) and spec.get("name"):
        return str(spec["name"])
    return Path(path).name


def _read_cases(path: Path, manifest: dict | None):
    """``cases.parquet`` as pandas, with the measured columns of ``timings.parquet``
    joined (NaN where they are missing or do not match the cases)."""
    cases_path = path / CASES
    if not cases_path.is_file():
        status = manifest.get("status") if isinstance(manifest, dict) else None
        if status == "complete":
            raise RunDirError(f"{cases_path} is missing, although the manifest says the run "
                              "is complete (the file was deleted or moved): run the same "
                              "spec into this directory again to write it from the kept "
                              "chunks")
        state = (" (its manifest says the run is still running or was interrupted: run the "
                 "same command again to finish it)" if manifest else "")
        raise RunDirError(f"{cases_path} is missing: not a complete bikepark run "
                          f"directory{state} (run `bikepark run SPEC` first)")
    table = read_table(cases_path)
    missing = [c for c in REQUIRED_CASE_COLUMNS if c not in table.column_names]
    if missing:
        raise RunDirError(f"{cases_path} lacks columns {', '.join(missing)} required by the data "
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
    return cases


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
    cases = _read_cases(path, manifest)
    parts = trajectory_parts(path)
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
