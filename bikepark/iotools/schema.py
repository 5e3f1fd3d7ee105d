"""The Arrow schemas of a run's tables: the one owner of their columns and of the format
strings (documented column by column in ``docs/data.md``).

Columns of ``cases.parquet``: ``case_id``, ``group``, the case's parameters (derived
from its configurations by :func:`case_columns`), ``lam``, ``loop``, ``status``,
``message`` and the summary metrics (:data:`bikepark.sim.metrics.METRICS`) except the
measured ones (:data:`MEASURED_COLUMNS`, wall-clock times), which go to
``timings.parquet`` with ``case_id`` (:func:`split_measured`): ``cases.parquet`` is then
the same, byte for byte, for every run of a spec, whatever the machine, its load or the
number of workers. :func:`bikepark.iotools.rundir.open_run` joins the two.

A trajectory part is long format: ``case_id`` and the stored trajectory columns
(:func:`stored_columns`, ``t`` first), one row per sample (:func:`trajectory_schema`).

The tables of a chunk are built here from numpy buffers (:func:`trajectory_table`,
:func:`cases_table`), so pool workers never import pandas.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from ..sim.case import Case
from ..sim.metrics import METRICS, OUTCOMES
from ..sim.trajectory import IDEAL_COLUMNS, TRAJECTORY_COLUMNS

#: Version of the run-directory format (``bikepark run``), in every run's manifest.
FORMAT = "bikepark-run/2"
#: Version of the tune-directory format (``bikepark tune``), in every tune's manifest.
TUNE_FORMAT = "bikepark-tune/1"


# ---------------------------------------------------------------------------
# The identity a stored part carries
# ---------------------------------------------------------------------------

#: Key of the Parquet key-value metadata holding a stored part's identity (a chunk's
#: summary and trajectory parts, a tune's generations): :func:`identity`, as JSON.
IDENTITY_KEY = "bikepark.identity"
#: What shapes the results of a run or a tune, in a part's identity (:func:`identity`).
SHAPING_KEYS = ("format", "spec_hash", "engine", "method", "rtol", "atol")


def identity(fmt: str, spec_hash: str, engine: str, method: str, rtol: float | None,
             atol: float | None) -> dict:
    """What shaped the results of a run or a tune (:data:`SHAPING_KEYS`): the directory's
    format, the spec's hash, the engine, its integration method and the tolerances (None:
    the engine's defaults).

    Every stored part carries it with where it belongs (:func:`chunk_identity`, a tune's
    ``generation``); a resume reuses a part only if both match
    (:func:`bikepark.iotools.rundir.chunk_done`,
    :func:`bikepark.iotools.tunedir.read_generations`), with or without a manifest.
    """
    return {"format": fmt, "spec_hash": spec_hash, "engine": engine, "method": method,
            "rtol": rtol, "atol": atol}


def chunk_identity(ident: dict, index: int, n_cases: int) -> dict:
    """The identity of chunk ``index`` of ``n_cases`` cases of the run of ``ident``."""
    return {**ident, "chunk": index, "n_cases": n_cases}


def with_identity(table: pa.Table, ident: dict) -> pa.Table:
    """``table`` carrying ``ident`` in its schema's metadata, which
    :func:`bikepark.iotools.durable.write_parquet` writes into the file's key-value
    metadata."""
    return table.replace_schema_metadata({IDENTITY_KEY: json.dumps(ident, sort_keys=True)})


# ---------------------------------------------------------------------------
# Columns of cases.parquet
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

#: Columns every ``cases.parquet`` of this format holds (the parameter columns depend on
#: the run's controllers).
REQUIRED_CASE_COLUMNS = ("case_id", "group", "x0", "y0", "theta0", "v0", "controller",
                         "target_x", "target_y", "target_theta", "horizon", "dt", "lam",
                         "loop", "status", "message", *(m.name for m in METRICS if not m.measured))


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


def outcome_names(codes) -> list[str | None]:
    """Outcome codes of :mod:`bikepark.sim.metrics` (NaN: none) as their names."""
    return [None if not math.isfinite(c) else OUTCOMES[int(c)] for c in codes]


# ---------------------------------------------------------------------------
# Columns of a trajectory part
# ---------------------------------------------------------------------------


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
    (dictionary-encoded by Parquet), see :func:`bikepark.iotools.durable.parquet_options`.
    Every column is non-nullable (Parquet ``REQUIRED``): a part holds rows of ``ok``
    cases only, all finite (``V`` may be NaN for a controller without a CLF), so there is
    nothing to mark missing, and no definition levels to encode.
    """
    return pa.schema(
        [pa.field("case_id", pa.dictionary(pa.int32(), pa.string()), nullable=False)]
        + [pa.field(c, pa.float64(), nullable=False) for c in columns]
    )


# ---------------------------------------------------------------------------
# Tables of a chunk, from buffers
# ---------------------------------------------------------------------------

_NUMPY_TYPES = {pa.float64(): np.float64, pa.int32(): np.int32, pa.int64(): np.int64}


def _numeric_array(values: np.ndarray, type_: pa.DataType) -> pa.Array:
    """Zero-copy Arrow array over a contiguous numpy array (no nulls).

    ``pa.array`` imports pandas (pyarrow's pandas shim), about a second in every worker
    process; building arrays from buffers does not.
    """
    values = np.ascontiguousarray(values, dtype=_NUMPY_TYPES[type_])
    return pa.Array.from_buffers(type_, len(values), [None, pa.py_buffer(values)])


def _validity(valid: np.ndarray):
    """Arrow validity bitmap of a boolean mask (``None``: no nulls)."""
    return None if valid.all() else pa.py_buffer(np.packbits(valid, bitorder="little"))


def _string_array(strings) -> pa.Array:
    """Arrow string array from Python strings (None is null), built from buffers."""
    valid = np.array([s is not None for s in strings], dtype=bool)
    encoded = [("" if s is None else s).encode("utf-8") for s in strings]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(encoded),
                                 [_validity(valid), pa.py_buffer(offsets),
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
    return pa.Array.from_buffers(type_, len(arr), [_validity(valid), pa.py_buffer(arr)])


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
