"""The tune directory (``bikepark tune``, format
:data:`bikepark.iotools.schema.TUNE_FORMAT`): its generations, its tables and its reader.

A tune directory ``TUNE/`` holds (file names in :mod:`.rundir`, which tells the two kinds
apart: :func:`bikepark.iotools.rundir.run_kind`)::

    TUNE/manifest.json                     canonical tune spec, hash, versions, result
    TUNE/tuning.parquet                    every candidate evaluated, generation by generation
    TUNE/comparison.parquet                winner and the paper's gains, per scenario
    TUNE/best.yaml                         a `bikepark run` spec of the winner (holdout)
    TUNE/.generations/gen-NNNNNN.parquet   the candidates of one generation (resume state)
    TUNE/.lock

:func:`open_tune` reads a complete tune directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .durable import write_table
from .rundir import (
    COMPARISON,
    GENERATIONS,
    TUNING,
    RunDirError,
    check_shaping,
    display_name,
    read_manifest,
    read_table,
    stored_identity,
)
from .schema import TUNE_FORMAT, with_identity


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


def write_generation(table: pa.Table, run_dir, generation: int, ident: dict) -> Path:
    """Write one generation's candidates, carrying the tune's identity ``ident``
    (:func:`bikepark.iotools.schema.identity`) and the generation (durable: a resume
    trusts every part it reads)."""
    return write_table(with_identity(table, {**ident, "generation": generation}),
                       generation_path(run_dir, generation))


def read_generations(run_dir, ident: dict) -> list[pa.Table]:
    """The stored generations ``0, 1, ...`` of the tune of identity ``ident``, up to the
    first missing, unreadable or misplaced part (what a resume replays), without their
    identity.

    Raises
    ------
    RunDirError
        If a generation was computed by another tune (another spec, engine, method,
        tolerances or format: :func:`bikepark.iotools.rundir.check_shaping`).
    """
    out = []
    while True:
        g = len(out)
        path = generation_path(run_dir, g)
        if not path.is_file():
            return out
        try:
            stored = stored_identity(pq.ParquetFile(path))
        except (OSError, pa.ArrowException, ValueError):
            return out
        if not check_shaping(path, stored, {**ident, "generation": g}):
            return out
        try:
            out.append(read_table(path).replace_schema_metadata(None))
        except RunDirError:
            return out


def count_generations(run_dir) -> int:
    """How many generations ``0, 1, ...`` are stored in a row (a listing, no reading)."""
    n = 0
    while generation_path(run_dir, n).is_file():
        n += 1
    return n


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
        return display_name(self.manifest, self.path)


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
