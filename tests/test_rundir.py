"""The run directory: atomic writes, the Parquet schemas of the data contract, four readers,
the lock, checksums and chunk verification."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import SCIPY_PAIRS, paper_law_spec

from bikepark.experiment import runner, spec
from bikepark.experiment.workdir import identity
from bikepark.iotools import durable, lock, rundir, tunedir
from bikepark.iotools.schema import (
    FORMAT,
    MEASURED_COLUMNS,
    case_columns,
    cases_schema,
    chunk_identity,
    concat_trajectory_tables,
    split_measured,
    trajectory_table,
)
from bikepark.sim import metrics
from bikepark.sim.reference import simulate
from bikepark.sim.trajectory import IDEAL_COLUMNS, TRAJECTORY_COLUMNS

SPEC = paper_law_spec("store", "{x: [0.0, 1.0], y: [1.0, -1.0], theta: 0.0, v: 0.0}",
                      options=SCIPY_PAIRS)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    runner.run(spec.loads_spec(SPEC), out, workers=1)
    return out


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "x.parquet"

    def boom(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        durable.atomic_write(target, boom)
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_replaces_whole_file(tmp_path):
    p = tmp_path / "m.json"
    durable.write_json({"a": 1}, p)
    durable.write_json({"a": 2}, p)
    assert json.loads(p.read_text()) == {"a": 2}
    assert [q.name for q in tmp_path.iterdir()] == ["m.json"]
    with pytest.raises(ValueError):
        durable.write_json({"a": float("nan")}, p)  # strict JSON, and the old file survives
    assert json.loads(p.read_text()) == {"a": 2}


def test_temporaries_are_invisible_to_readers_and_removed(run_dir, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    stray = copy / rundir.TRAJECTORIES / ".part-000009.parquet.123.tmp"
    stray.write_bytes(b"PAR1 half-written")
    full = pq.read_table(run_dir / rundir.TRAJECTORIES)
    assert pq.read_table(copy / rundir.TRAJECTORIES).num_rows == full.num_rows
    assert rundir.remove_temporaries(copy) == 1
    assert not stray.exists()


def test_cases_columns_are_derived_from_the_configurations(run_dir):
    t = pq.read_table(run_dir / rundir.CASES)
    s = spec.loads_spec(SPEC)
    cases, timings = split_measured(cases_schema([g.case_at(0) for g in s.groups]))
    assert t.schema.equals(cases)
    assert not set(MEASURED_COLUMNS) & set(t.schema.names)
    assert pq.read_table(run_dir / rundir.TIMINGS).schema.equals(timings)
    case = s.case_at(0).case
    params = list(case_columns(case))
    assert t.column_names == ["case_id", "group", *params, "status", "message",
                              *(c for c in metrics.SUMMARY_COLUMNS
                                if c not in MEASURED_COLUMNS)]
    # by hand: the start, the controller's parameters, every plant and sensing field
    for name in ("x0", "y0", "theta0", "v0", "controller", "k1", "k2", "k3", "k4",
                 "wheelbase", "plant_wheelbase", "plant_steer_limit", "plant_delay",
                 "sensing_sample_time", "sensing_noise_theta", "sensing_seed", "target_theta",
                 "park_tolerance_rho", "horizon", "dt", "lam", "loop"):
        assert name in params, name
    assert t.column("cusps").type == pa.int64() and t.column("outcome").type == pa.string()
    assert t.column("sensing_seed").type == pa.int64()
    assert t.column("plant_steer_limit").null_count == 4  # no limit: null
    ids = t.column("case_id").to_pylist()
    assert ids == [c.case_id for c in spec.expand(s)] and len(set(ids)) == 4


def test_trajectory_schema_and_order(run_dir):
    parts = sorted((run_dir / rundir.TRAJECTORIES).glob("part-*.parquet"))
    assert [p.name for p in parts] == ["part-000000.parquet", "part-000001.parquet"]
    for p in parts:
        f = pq.ParquetFile(p)
        assert f.schema_arrow.names == ["case_id", *IDEAL_COLUMNS]
        assert f.schema_arrow.field("case_id").type == pa.string()  # no dictionary on disk
        md = f.metadata.row_group(0)
        # pyarrow names the Parquet codec LZ4_RAW "LZ4" (see test_four_readers_agree)
        assert all(md.column(i).compression == "LZ4" for i in range(md.num_columns))
        for i in range(1, md.num_columns):  # float64 columns: byte-stream-split encoded
            assert "BYTE_STREAM_SPLIT" in md.column(i).encodings
        # REQUIRED columns: no definition levels (a part holds only finite rows of ok cases)
        assert all(f.schema.column(i).max_definition_level == 0 for i in range(md.num_columns))
    t = pq.read_table(run_dir / rundir.TRAJECTORIES)
    assert t.column_names == ["case_id", *IDEAL_COLUMNS]  # an ideal run: no commanded inputs
    assert all(t.schema.field(c).type == pa.float64() for c in IDEAL_COLUMNS)
    assert len(t) == 4 * 11


def test_trajectory_rows_equal_direct_simulation(run_dir):
    """Storage loses nothing: the stored rows are bit-equal to simulate()'s output (what
    the scipy engine computed)."""
    df = pq.read_table(run_dir / rundir.TRAJECTORIES).to_pandas()
    for cs in spec.expand(spec.loads_spec(SPEC)):
        traj = simulate(cs.case)
        rows = df[df.case_id == cs.case_id]
        for c in IDEAL_COLUMNS:
            np.testing.assert_array_equal(rows[c].to_numpy(), traj[c])


def test_four_readers_agree(run_dir):
    import duckdb
    import pandas as pd
    import polars as pl

    d = run_dir / rundir.TRAJECTORIES
    a = pd.read_parquet(d)
    b = pq.read_table(d).to_pandas()
    c = pl.read_parquet(str(d / "*.parquet")).to_pandas()
    e = duckdb.sql(f"select * from read_parquet('{d}/*.parquet')").df()
    # SQL names are case-insensitive: duckdb renames the CLF column V (clashing with v) to
    # V_1 (documented in docs/data.md)
    assert "V_1" in e.columns and "V" not in e.columns
    e = e.rename(columns={"V_1": "V"})
    for other in (b, c, e):
        np.testing.assert_array_equal(a["V"].to_numpy(), other["V"].to_numpy())
        assert list(a["case_id"]) == list(other["case_id"])
    cases = duckdb.sql(f"select count(*) from read_parquet('{run_dir}/cases.parquet') "
                       "where status = 'ok' and outcome is not null").fetchall()[0][0]
    assert cases == 4
    codecs = duckdb.sql(f"select distinct compression from parquet_metadata('{d}/*.parquet')"
                        ).fetchall()
    assert codecs == [("LZ4_RAW",)]  # the interoperable LZ4, not Hadoop's framed one


def _ids(i):
    return [c.case_id for c in spec.loads_spec(SPEC).chunk(i)]


def _identity(i):
    """Chunk ``i``'s identity (the spec's chunks hold 2 cases each)."""
    s = spec.loads_spec(SPEC)
    return chunk_identity(identity(FORMAT, s.hash, s.options), i, 2)


def test_chunk_done_requires_trajectory_part_when_wanted(run_dir, tmp_path):
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    assert rundir.chunk_done(copy, 0, True, _identity(0))
    rundir.part_path(copy, 0).unlink()
    assert not rundir.chunk_done(copy, 0, True, _identity(0))
    assert rundir.chunk_done(copy, 0, False, _identity(0))
    rundir.summary_path(copy, 1).unlink()
    assert not rundir.chunk_done(copy, 1, False, _identity(1))


def test_chunk_done_verifies_the_chunks_identity(run_dir, tmp_path):
    """Two summary parts swapped (same row count) are not each other's chunk, nor is
    another chunk's trajectory part."""
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    a, b = rundir.summary_path(copy, 0), rundir.summary_path(copy, 1)
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    assert not rundir.chunk_done(copy, 0, False, _identity(0))
    assert not rundir.chunk_done(copy, 1, False, _identity(1))
    a.write_bytes(data_a)
    shutil.copy(rundir.part_path(copy, 1), rundir.part_path(copy, 0))  # another chunk's rows
    assert not rundir.chunk_done(copy, 0, True, _identity(0))


def test_chunk_done_refuses_another_runs_parts_and_ignores_unmarked_ones(run_dir, tmp_path):
    """A part computed for another spec, engine or tolerances is refused in one line
    naming it and what differs; a part carrying no identity (an older bikepark's) is
    not complete (the chunk is computed again)."""
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    for change, words in (({"rtol": 1e-3}, "computed with rtol default, not rtol 0.001;"),
                          ({"engine": "numba", "method": "Tsit5"}, "engine scipy"),
                          ({"spec_hash": "0" * 64}, "not spec_hash 000000000000")):
        with pytest.raises(rundir.RunDirError, match="use --force") as info:
            rundir.chunk_done(copy, 0, True, {**_identity(0), **change})
        assert str(info.value).startswith(f"{rundir.summary_path(copy, 0)}: holds results "
                                          "computed with ")
        assert words in str(info.value)
    summary = rundir.summary_path(copy, 0)
    pq.write_table(pq.read_table(summary).replace_schema_metadata(None), summary)
    assert pq.ParquetFile(summary).metadata.metadata.keys() == {b"ARROW:schema"}
    assert not rundir.chunk_done(copy, 0, True, _identity(0))


def test_page_checksums_catch_flipped_bytes(run_dir, tmp_path):
    """64 bytes flipped inside a data page: the footer still parses, the checksum fails."""
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    part = rundir.part_path(copy, 0)
    data = bytearray(part.read_bytes())
    meta = pq.ParquetFile(part).metadata.row_group(0).column(3)  # a float column
    start = meta.data_page_offset + 40
    for k in range(start, start + 64):
        data[k] ^= 0xFF
    part.write_bytes(bytes(data))
    pq.read_metadata(part)  # the footer is intact ...
    with pytest.raises(rundir.RunDirError, match="corrupt"):
        rundir.read_table(part)  # ... the page checksum is not
    assert not rundir.chunk_done(copy, 0, True, _identity(0))


@pytest.mark.parametrize("name", [rundir.CASES, rundir.TIMINGS, ".chunks/summary-000000.parquet"])
def test_every_table_has_the_codec_and_the_page_checksums(run_dir, tmp_path, name):
    """cases.parquet (streamed by the runner), timings.parquet and the summary parts are
    written with the settings of every table: LZ4_RAW and page checksums. One bit of a
    dictionary page flipped changes a value silently for a reader that does not verify;
    read_table refuses the file."""
    path = run_dir / name
    md = pq.ParquetFile(path).metadata
    assert {md.row_group(g).column(i).compression for g in range(md.num_row_groups)
            for i in range(md.num_columns)} == {"LZ4"}
    col = next(md.row_group(0).column(i) for i in range(md.num_columns)
               if md.row_group(0).column(i).physical_type == "DOUBLE"
               and md.row_group(0).column(i).has_dictionary_page)
    data = bytearray(path.read_bytes())
    data[col.data_page_offset - 2] ^= 0x01  # the last literal of the dictionary page
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(bytes(data))
    name = col.path_in_schema
    unverified = pq.ParquetFile(bad, page_checksum_verification=False).read(columns=[name])
    assert unverified.column(name).to_pylist() != \
        pq.read_table(path, columns=[name]).column(name).to_pylist()
    with pytest.raises(rundir.RunDirError, match="corrupt"):
        rundir.read_table(bad)


def test_read_summaries_concatenates_the_chunks_and_prefers_those_in_memory(run_dir, tmp_path):
    import pandas as pd

    s = spec.loads_spec(SPEC)
    schema = cases_schema([g.case_at(0) for g in s.groups])
    table = rundir.read_summaries(run_dir, s.n_chunks(), schema)
    assert table.schema.equals(schema)
    assert table.column("case_id").to_pylist() == _ids(0) + _ids(1)
    cases = pq.read_table(run_dir / rundir.CASES)
    pd.testing.assert_frame_equal(table.select(cases.column_names).to_pandas(), cases.to_pandas())
    # chunk 1 held in memory: its part is not read (here: not even there)
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    rundir.summary_path(copy, 1).unlink()
    with pytest.raises(rundir.RunDirError, match="missing"):
        rundir.read_summaries(copy, s.n_chunks(), schema)
    known = {1: table.slice(0, 2).drop_columns(["message"]).append_column(
        "message", pa.array(["in memory"] * 2)).select(schema.names)}
    both = rundir.read_summaries(copy, s.n_chunks(), schema, known=known)
    assert both.column("message").to_pylist()[2:] == ["in memory"] * 2
    assert both.column("case_id").to_pylist() == _ids(0) * 2
    assert rundir.read_summaries(copy, 0, schema).equals(schema.empty_table())


def test_clear_run_keeps_foreign_files(run_dir, tmp_path):
    copy = tmp_path / "c"
    shutil.copytree(run_dir, copy)
    (copy / "notes.txt").write_text("mine")
    rundir.clear_run(copy)
    assert sorted(p.name for p in copy.iterdir()) == [rundir.LOCK, "notes.txt"]


def test_sub_batches_on_two_time_grids_are_written_in_case_order():
    """A chunk whose cases interleave two (horizon, dt) grids keeps the chunk's order;
    a case that stopped early keeps only its valid rows."""
    t1, t2 = np.arange(3) * 0.5, np.arange(5) * 0.1
    cols1 = {c: np.array([[1.0] * 3, [3.0] * 3]) for c in TRAJECTORY_COLUMNS[1:]}
    cols2 = {c: np.array([[2.0] * 5, [4.0] * 5]) for c in TRAJECTORY_COLUMNS[1:]}
    parts = [([0, 2], [3, 3], trajectory_table(["a", "c"], t1, cols1, [3, 3])),
             ([1, 3], [5, 2], trajectory_table(["b", "d"], t2, cols2, [5, 2]))]
    table = concat_trajectory_tables(parts)
    ids = table.column("case_id").to_pylist()
    assert ids == ["a"] * 3 + ["b"] * 5 + ["c"] * 3 + ["d"] * 2
    assert table.column("x").to_pylist() == [1.0] * 3 + [2.0] * 5 + [3.0] * 3 + [4.0] * 2
    assert table.column("t").to_pylist()[3:8] == list(t2)
    assert table.column("t").to_pylist()[-2:] == list(t2[:2])


def test_lock_refuses_a_second_holder_and_names_it(tmp_path):
    with lock.RunLock(tmp_path):
        with pytest.raises(lock.RunLockedError, match=r"pid \d+"):
            lock.RunLock(tmp_path).acquire()
    with lock.RunLock(tmp_path):  # released: free again
        pass


@pytest.mark.parametrize("content,rule", [
    (None, "is a directory"), ("[1, 2]", "JSON list, not an object"), ("{", "not valid JSON"),
])
def test_malformed_manifest_is_one_clear_error(tmp_path, content, rule):
    path = tmp_path / rundir.MANIFEST
    if content is None:
        path.mkdir()
    else:
        path.write_text(content)
    with pytest.raises(rundir.RunDirError, match=rule):
        rundir.read_manifest(tmp_path)


def test_a_run_of_the_old_format_says_how_to_redo_it(run_dir, tmp_path):
    copy = tmp_path / "old"
    shutil.copytree(run_dir, copy)
    manifest = rundir.read_manifest(copy)
    durable.write_json({**manifest, "format": "bikepark-run/1"}, copy / rundir.MANIFEST)
    with pytest.raises(rundir.RunDirError, match="bikepark-run/1.*bikepark run SPEC --out"):
        rundir.open_run(copy)


@pytest.mark.parametrize("manifest,name", [
    ({"spec": {"name": "paper"}}, "paper"), ({"spec": {"name": ""}}, "dir"),
    ({"spec": ["not", "a", "spec"]}, "dir"), ({}, "dir"), (None, "dir"),
])
def test_a_run_is_named_by_its_spec_else_by_its_directory(tmp_path, manifest, name):
    assert rundir.display_name(manifest, tmp_path / "dir") == name
    run = rundir.Run(tmp_path / "dir", None, manifest)
    tune = tunedir.TuneRun(tmp_path / "dir", manifest, None, None)
    assert run.name == tune.name == name


def test_open_run_names_the_run_by_its_spec(run_dir):
    assert rundir.open_run(run_dir).name == "store"
