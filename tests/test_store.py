"""Storage: atomic writes, the Parquet schemas of the data contract, and four readers."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from bikepark import metrics, runner, spec, store
from bikepark.simulate import TRAJECTORY_COLUMNS, simulate

SPEC = """\
name: store
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.1
options: {engine: scipy, chunk_size: 2}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: [0.0, 1.0], y: [1.0, -1.0], theta: 0.0, v: 0.0}
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    runner.run(spec.loads_spec(SPEC), out, workers=1, progress="quiet")
    return out


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "x.parquet"

    def boom(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        store.atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "m.json"
    store.write_json({"a": 1}, p)
    store.write_json({"a": 2}, p)
    assert json.loads(p.read_text()) == {"a": 2}
    assert [q.name for q in tmp_path.iterdir()] == ["m.json"]
    with pytest.raises(ValueError):
        store.write_json({"a": float("nan")}, p)  # strict JSON, and the old file survives
    assert json.loads(p.read_text()) == {"a": 2}


def test_temporaries_are_invisible_to_readers_and_removed(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    stray = copy / store.TRAJECTORIES / ".part-000009.parquet.123.tmp"
    stray.write_bytes(b"PAR1 half-written")
    full = pq.read_table(run_dir / store.TRAJECTORIES)
    assert pq.read_table(copy / store.TRAJECTORIES).num_rows == full.num_rows
    assert store.remove_temporaries(copy) == 1
    assert not stray.exists()


def test_cases_schema(run_dir):
    t = pq.read_table(run_dir / store.CASES)
    assert t.schema.equals(store.CASES_SCHEMA)
    expected = (["case_id", "group", "x0", "y0", "theta0", "v0", "k1", "k2", "k3", "k4",
                 "wheelbase", "target_x", "target_y", "target_theta", "horizon", "dt", "rate",
                 "status", "message"] + list(metrics.SUMMARY_COLUMNS))
    assert t.column_names == expected
    ids = t.column("case_id").to_pylist()
    assert ids == sorted(ids) and len(ids) == 4
    assert t.column("cusps").type == pa.int64()


def test_trajectory_schema_and_order(run_dir):
    parts = sorted((run_dir / store.TRAJECTORIES).glob("part-*.parquet"))
    assert [p.name for p in parts] == ["part-000000.parquet", "part-000001.parquet"]
    for p in parts:
        f = pq.ParquetFile(p)
        assert f.schema_arrow.equals(store.TRAJECTORY_FILE_SCHEMA)
        md = f.metadata.row_group(0)
        # pyarrow names the Parquet codec LZ4_RAW "LZ4" (see test_four_readers_agree)
        assert all(md.column(i).compression == "LZ4" for i in range(md.num_columns))
        for i in range(1, md.num_columns):  # float64 columns: byte-stream-split encoded
            assert "BYTE_STREAM_SPLIT" in md.column(i).encodings
        # REQUIRED columns: no definition levels (a part holds only finite rows of ok cases)
        assert all(f.schema.column(i).max_definition_level == 0 for i in range(md.num_columns))
    t = pq.read_table(run_dir / store.TRAJECTORIES)
    assert t.column_names == ["case_id", *TRAJECTORY_COLUMNS]
    assert all(t.schema.field(c).type == pa.float64() for c in TRAJECTORY_COLUMNS)
    df = t.to_pandas()
    assert df.equals(df.sort_values(["case_id", "t"], kind="stable").reset_index(drop=True))
    assert len(df) == 4 * 11


def test_trajectory_rows_equal_direct_simulation(run_dir):
    """Second path: the stored rows are simulate()'s output for that case."""
    df = pq.read_table(run_dir / store.TRAJECTORIES).to_pandas()
    for cs in spec.expand(spec.loads_spec(SPEC)):
        traj = simulate(cs.case)
        rows = df[df.case_id == cs.case_id]
        for c in TRAJECTORY_COLUMNS:
            np.testing.assert_array_equal(rows[c].to_numpy(), traj[c])


def test_four_readers_agree(run_dir):
    import duckdb
    import pandas as pd
    import polars as pl

    d = run_dir / store.TRAJECTORIES
    a = pd.read_parquet(d)
    b = pq.read_table(d).to_pandas()
    c = pl.read_parquet(str(d / "*.parquet")).to_pandas()
    e = duckdb.sql(f"select * from read_parquet('{d}/*.parquet') order by case_id, t").df()
    # SQL names are case-insensitive: duckdb renames the CLF column V (clashing with v) to
    # V_1 (documented in docs/data.md)
    assert "V_1" in e.columns and "V" not in e.columns
    e = e.rename(columns={"V_1": "V"})
    for other in (b, c, e):
        np.testing.assert_array_equal(a["V"].to_numpy(), other["V"].to_numpy())
        assert list(a["case_id"]) == list(other["case_id"])
    cases = duckdb.sql(f"select count(*) from read_parquet('{run_dir}/cases.parquet') "
                       "where status = 'ok'").fetchall()[0][0]
    assert cases == 4
    codecs = duckdb.sql(f"select distinct compression from parquet_metadata('{d}/*.parquet')"
                        ).fetchall()
    assert codecs == [("LZ4_RAW",)]  # the interoperable LZ4, not Hadoop's framed one


def test_chunk_done_requires_trajectory_part_when_wanted(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    assert store.chunk_done(copy, 0, True)
    store.part_path(copy, 0).unlink()
    assert not store.chunk_done(copy, 0, True)
    assert store.chunk_done(copy, 0, False)
    store.summary_path(copy, 1).unlink()
    assert not store.chunk_done(copy, 1, False)


def test_clear_run_keeps_foreign_files(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    (copy / "notes.txt").write_text("mine")
    store.clear_run(copy)
    assert [p.name for p in copy.iterdir()] == ["notes.txt"]


def test_sub_batches_on_two_time_grids_are_written_in_case_order():
    """A chunk whose cases interleave two (horizon, dt) grids keeps case_id order."""
    t1, t2 = np.arange(3) * 0.5, np.arange(5) * 0.1
    cols1 = {c: np.array([[1.0] * 3, [3.0] * 3]) for c in TRAJECTORY_COLUMNS[1:]}
    cols2 = {c: np.array([[2.0] * 5, [4.0] * 5]) for c in TRAJECTORY_COLUMNS[1:]}
    parts = [([0, 2], store.trajectory_table(["a", "c"], t1, cols1)),
             ([1, 3], store.trajectory_table(["b", "d"], t2, cols2))]
    table = store.concat_trajectory_tables(parts)
    ids = table.column("case_id").to_pylist()
    assert ids == ["a"] * 3 + ["b"] * 5 + ["c"] * 3 + ["d"] * 5
    assert table.column("x").to_pylist() == [1.0] * 3 + [2.0] * 5 + [3.0] * 3 + [4.0] * 5
    assert table.column("t").to_pylist()[3:8] == list(t2)
