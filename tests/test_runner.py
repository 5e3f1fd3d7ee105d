"""The runner: statuses inside a batch, worker-count and start-method independence, resume,
refusal of another spec's directory, interruption."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import MIXED as SPEC
from conftest import assert_equal_runs, read_run

from bikepark.errors import BikeparkError
from bikepark.experiment import runner, spec
from bikepark.experiment.executors import LocalPoolExecutor, SerialExecutor
from bikepark.experiment.workdir import identity
from bikepark.iotools import rundir as store
from bikepark.iotools.schema import FORMAT, chunk_identity
from bikepark.sim import metrics
from bikepark.sim.reference import simulate

# ``serial`` (conftest.py): the reference run of the mixed spec (ok, parked, excluded and
# failed cases, two (horizon, dt) grids; tests/data/mixed.yaml) with one worker.


def test_statuses_inside_one_batch(serial):
    out, result = serial
    cases, traj = read_run(out)
    assert (result.n_cases, result.n_ok, result.n_failed, result.n_excluded) == (13, 9, 1, 3)
    assert result.outcomes == {"parked": 1, "not_parked": 8, "diverged": 0}
    origin = cases[cases.group == "origin"].set_index(["theta0", "v0"])
    assert origin.loc[(0.0, 0.0), "status"] == "ok"  # parked: aligned and at rest
    for key in [(0.0, 0.5), (1.0, 0.0), (1.0, 0.5)]:
        assert origin.loc[key, "status"] == "excluded"
        assert "excluded set" in origin.loc[key, "message"]
    tiny = cases[cases.group == "tiny"].iloc[0]
    assert tiny.status == "failed" and "non-finite" in tiny.message
    assert np.isnan(tiny.rho_final) and pd.isna(tiny.cusps)
    ok = cases[cases.status == "ok"]
    assert (ok.message == "").all()
    assert set(traj.case_id) == set(ok.case_id)  # no rows for failed or excluded cases
    parked = origin.loc[(0.0, 0.0)]
    assert parked.V0 == 0.0 and np.isnan(parked.bound_ratio) and parked.path_length == 0.0


def _numpy_metrics(tr, row):
    """A few summaries recomputed here with numpy, independently of bikepark.sim.metrics."""
    t, v, rho = tr["t"], tr["v"], tr["rho"]
    tol_rho, tol_theta, tol_v = row.park_tolerance_rho, row.park_tolerance_theta, \
        row.park_tolerance_v
    wrapped = np.angle(np.exp(1j * (tr["theta"] - row.target_theta)))
    inside = (rho < tol_rho) & (np.abs(wrapped) < tol_theta) & (np.abs(v) < tol_v)
    bad = np.flatnonzero(~inside)
    t_park = np.nan if inside[-1] is False or not inside[-1] else (
        t[0] if len(bad) == 0 else t[bad[-1] + 1])
    signs = np.sign(v[np.abs(v) > metrics.GEAR_HYSTERESIS])
    V = tr["V"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.nanmax(V * np.exp(2 * row.lam * t) / V[0]) if V[0] > 0 else np.nan
    return {
        "t_end": t[-1], "x_final": tr["x"][-1], "rho_final": rho[-1], "t_park": t_park,
        "peak_abs_steer": np.abs(tr["steer"]).max(), "peak_abs_accel": np.abs(tr["accel"]).max(),
        "peak_abs_jerk": np.abs(np.diff(tr["accel"]) / np.diff(t)).max(),
        "path_length": np.sum(0.5 * (np.abs(v[1:]) + np.abs(v[:-1])) * np.diff(t)),
        "cusps": int(np.count_nonzero(np.diff(signs))), "V0": V[0], "bound_ratio": ratio,
    }


def test_summaries_equal_an_independent_numpy_computation(serial):
    """Second path: each ok case simulated alone and summarized with numpy here."""
    out, _ = serial
    cases, _ = read_run(out)
    s = spec.loads_spec(SPEC)
    by_id = {c.case_id: c.case for c in spec.expand(s)}
    for row in cases[cases.status == "ok"].itertuples():
        case = by_id[row.case_id]
        assert row.lam == min(row.k1, row.k1 * (row.k2 - 1), row.k3, row.k4)
        tr = simulate(case)
        for name, want in _numpy_metrics(tr, row).items():
            np.testing.assert_allclose(float(getattr(row, name)), float(want), rtol=1e-12,
                                       atol=1e-15, err_msg=name)


def test_numba_run_summaries_equal_numpy_metrics_of_its_stored_trajectories(serial, tmp_path):
    """The numba engine's compiled summaries against numpy on what it stored."""
    text = SPEC.replace("engine: scipy", "engine: numba")
    assert text != SPEC
    out = tmp_path / "numba"
    runner.run(spec.loads_spec(text), out, workers=1)
    cases, traj = read_run(out)
    assert list(cases.status) == list(read_run(serial[0])[0].status)
    ok = cases[cases.status == "ok"]
    assert len(ok) == 9
    for row in ok.itertuples():
        tr = {c: v.to_numpy() for c, v in traj[traj.case_id == row.case_id].items()}
        for name, want in _numpy_metrics(tr, row).items():
            np.testing.assert_allclose(float(getattr(row, name)), float(want), rtol=1e-12,
                                       atol=1e-15, err_msg=name)


def test_theorem_bound_holds_and_is_counted(serial):
    out, result = serial
    cases, _ = read_run(out)
    ok = cases[(cases.status == "ok") & (cases.V0 > 0)]
    assert (ok.bound_ratio <= 1 + metrics.BOUND_TOLERANCE).all()
    assert result.n_flagged == 0 and result.n_certified == len(ok)
    assert "Theorem 1's bound V(t) <= V(0) exp(-2 lambda t) holds" in result.summary()


def test_workers_and_spawn_give_equal_tables(serial, tmp_path):
    out, _ = serial
    pool = LocalPoolExecutor(2, start_method="spawn")
    assert pool.start_method == "spawn"
    r = runner.run(spec.loads_spec(SPEC), tmp_path / "spawn", workers=2,
                   executor=pool)
    assert r.chunks_computed == r.chunks_total == 5
    assert_equal_runs(out, tmp_path / "spawn")


def test_fork_pool_gives_equal_tables(serial, tmp_path):
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    out, _ = serial
    runner.run(spec.loads_spec(SPEC), tmp_path / "fork", workers=2,
               start_method="fork")
    assert_equal_runs(out, tmp_path / "fork")


def test_chunks_are_consecutive_slices_in_spec_order(serial):
    out, _ = serial
    cases, _ = read_run(out)
    ids = list(cases.case_id)
    assert ids == [c.case_id for c in spec.expand(spec.loads_spec(SPEC))]
    assert list(cases.group) == ["grid"] * 8 + ["origin"] * 4 + ["tiny"]
    for i in range(5):
        part = pq.read_table(store.summary_path(out, i)).column("case_id").to_pylist()
        assert part == ids[3 * i: 3 * i + 3]
        traj_ids = pq.read_table(store.part_path(out, i)).column("case_id").to_pylist()
        assert set(traj_ids) <= set(part)


def test_resume_computes_only_missing_chunks(serial, tmp_path):
    import shutil

    out, _ = serial
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    store.summary_path(copy, 1).unlink()
    store.part_path(copy, 3).unlink()
    (copy / store.CASES).unlink()
    before = {p.name: p.stat().st_mtime_ns for p in (copy / store.CHUNKS).iterdir()}
    events = []
    r = runner.run(spec.loads_spec(SPEC), copy, workers=1, progress=events.append)
    assert (r.chunks_computed, r.chunks_reused) == (2, 3)
    # chunks of 3, 3, 3, 3, 1 cases: the start counts the 7 cases of the reused ones
    assert [(e.done, None if e.info is None else e.info.index) for e in events] == \
        [(7, None), (10, 1), (13, 3)]
    after = {p.name: p.stat().st_mtime_ns for p in (copy / store.CHUNKS).iterdir()}
    changed = {n for n in after if before.get(n) != after[n]}
    assert changed == {store.summary_name(1), store.summary_name(3)}
    assert_equal_runs(out, copy)
    manifest = store.read_manifest(copy)
    assert manifest["status"] == "complete" and len(manifest["sessions"]) == 2


@pytest.mark.parametrize("tear", ["empty summary", "truncated summary", "summary of other size",
                                  "truncated trajectories"])
def test_resume_recomputes_torn_parts(serial, tmp_path, tear):
    """Parts are fsynced once per run, so a power loss mid-run can leave a renamed but
    torn part; a resume must treat its chunk as not done and recompute it."""
    import shutil

    out, _ = serial
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / store.CASES).unlink()
    summary, part = store.summary_path(copy, 2), store.part_path(copy, 2)
    if tear == "empty summary":
        summary.write_bytes(b"")
    elif tear == "truncated summary":
        summary.write_bytes(summary.read_bytes()[:-9])
    elif tear == "summary of other size":
        shutil.copy(store.summary_path(copy, 4), summary)  # the last chunk has 1 case, not 3
    else:
        part.write_bytes(part.read_bytes()[: part.stat().st_size // 2])
    s = spec.loads_spec(SPEC)
    assert not store.chunk_done(copy, 2, True, chunk_identity(
        identity(FORMAT, s.hash, s.options), 2, len(s.chunk(2))))
    r = runner.run(spec.loads_spec(SPEC), copy, workers=1)
    assert (r.chunks_computed, r.chunks_reused) == (1, 4)
    assert_equal_runs(out, copy)


def test_parts_are_synced_before_the_run_completes(tmp_path, monkeypatch):
    synced = []
    real = store.sync_chunks

    def spy(run_dir, n):
        state = (store.read_manifest(run_dir)["status"], (run_dir / store.CASES).exists())
        synced.append((*state, real(run_dir, n)))
        return synced[-1][-1]

    monkeypatch.setattr(store, "sync_chunks", spy)
    runner.run(spec.loads_spec(SPEC), tmp_path / "r", workers=1)
    # once, before cases.parquet and the complete manifest: 5 summary + 5 trajectory parts
    assert synced == [("running", False, 10)]
    assert store.read_manifest(tmp_path / "r")["status"] == "complete"


def test_trajectory_columns_store_a_subset_with_equal_values(serial, tmp_path):
    out, _ = serial
    text = SPEC.replace("options: {engine: scipy, chunk_size: 3}",
                        "options: {engine: scipy, chunk_size: 3, "
                        "trajectory_columns: [theta, x, v, y]}")
    assert text != SPEC
    sub = tmp_path / "subset"
    runner.run(spec.loads_spec(text), sub, workers=1)
    full_cases, full_traj = read_run(out)
    sub_cases, sub_traj = read_run(sub)
    assert list(sub_traj.columns) == ["case_id", "t", "x", "y", "theta", "v"]
    pd.testing.assert_frame_equal(sub_traj, full_traj[list(sub_traj.columns)])
    # the summaries still come from every column (peaks of steer and accel, V0, bound)
    pd.testing.assert_frame_equal(sub_cases, full_cases)
    for i in range(5):
        names = pq.read_schema(store.part_path(sub, i)).names
        assert names == ["case_id", "t", "x", "y", "theta", "v"]


def test_interrupt_keeps_completed_chunks(tmp_path):
    class InterruptAfterTwo(SerialExecutor):
        def map_chunks(self, fn, tasks):
            for k, task in enumerate(tasks):
                if k == 2:
                    raise KeyboardInterrupt
                yield fn(task, writer=None)

    s = spec.loads_spec(SPEC)
    with pytest.raises(runner.RunInterrupted, match="run the same command again") as info:
        runner.run(s, tmp_path / "r", executor=InterruptAfterTwo())
    assert (info.value.done, info.value.total) == (2, 5)
    assert store.read_manifest(tmp_path / "r")["status"] == "running"
    assert not (tmp_path / "r" / store.CASES).exists()
    r = runner.run(s, tmp_path / "r", workers=1)
    assert (r.chunks_computed, r.chunks_reused) == (3, 2)


def test_other_spec_refused_unless_force(serial, tmp_path):
    import shutil

    out, _ = serial
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    other = spec.loads_spec(SPEC.replace("k4: 2.0}\n    initial: {x: [-1.0", "k4: 2.5}\n"
                                         "    initial: {x: [-1.0"))
    with pytest.raises(runner.RunDirError, match="different spec.*--force"):
        runner.run(other, copy, workers=1)
    assert_equal_runs(out, copy)  # untouched
    r = runner.run(other, copy, workers=1, force=True)
    assert r.chunks_computed == r.chunks_total
    assert store.read_manifest(copy)["spec_hash"] == other.hash


@pytest.mark.parametrize("change,shown", [
    ({"rtol": 1e-3, "atol": 1e-3}, ("rtol default, atol default, not spec_hash",
                                    "rtol 0.001, atol 0.001;")),
    ({"engine": "numba"}, ("engine scipy, method DOP853, not spec_hash",
                           "engine numba, method Tsit5;")),
])
def test_without_a_manifest_another_settings_chunks_are_refused(serial, tmp_path, change,
                                                                shown):
    """The manifest deleted, the same spec with other tolerances or another engine into
    the directory: its chunks are not reused (they were, all of them, recording the new
    settings over the old results); one line names a part and what differs, nothing is
    touched, and --force recomputes every chunk."""
    import shutil

    out, _ = serial
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / store.MANIFEST).unlink()
    before = {p: p.read_bytes() for p in copy.rglob("*.parquet") if p.is_file()}
    other = spec.loads_spec(SPEC).with_options(**change)
    with pytest.raises(runner.RunDirError) as info:
        runner.run(other, copy, workers=1)
    message = str(info.value)
    assert message.startswith(f"{copy / store.CHUNKS}/summary-0000")
    assert all(words in message for words in shown), message
    assert message.endswith("; use --force to overwrite the directory or --out for another "
                            "one")
    assert {p: p.read_bytes() for p in copy.rglob("*.parquet") if p.is_file()} == before
    assert not (copy / store.MANIFEST).exists()
    r = runner.run(other, copy, workers=1, force=True)
    assert (r.chunks_computed, r.chunks_reused) == (5, 0)


def test_unmarked_and_stray_parts_are_computed_again(serial, tmp_path):
    """A part without an identity (an older bikepark's) is computed again, a stray part
    beyond the spec's chunks is removed; the tables equal the uninterrupted run's."""
    import shutil

    out, _ = serial
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / store.CASES).unlink()
    summary = store.summary_path(copy, 1)
    pq.write_table(pq.read_table(summary).replace_schema_metadata(None), summary)
    stray = store.summary_path(copy, 9)
    shutil.copy(store.summary_path(copy, 4), stray)
    r = runner.run(spec.loads_spec(SPEC), copy, workers=1)
    assert (r.chunks_computed, r.chunks_reused) == (1, 4)
    assert not stray.exists()
    assert_equal_runs(out, copy)


def test_foreign_directory_refused(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "thesis.tex").write_text("keep me")
    with pytest.raises(runner.RunDirError, match="holds no bikepark run"):
        runner.run(spec.loads_spec(SPEC), tmp_path / "d", workers=1)


def test_no_trajectories_then_with(serial, tmp_path):
    out, _ = serial
    s = spec.loads_spec(SPEC)
    r = runner.run(s, tmp_path / "n", workers=1, write_trajectories=False)
    assert not r.trajectories and not (tmp_path / "n" / store.TRAJECTORIES).exists()
    pd.testing.assert_frame_equal(read_run(out)[0], pd.read_parquet(tmp_path / "n" / store.CASES))
    assert store.read_manifest(tmp_path / "n")["trajectories"] is False
    r = runner.run(s, tmp_path / "n", workers=1)
    assert r.trajectories and r.chunks_computed == 5
    assert_equal_runs(out, tmp_path / "n")


def test_line_progress(tmp_path):
    """The command line's line display of the library's events (bikepark.cli.progress)."""
    import io

    from bikepark.cli.progress import RunProgress

    buf = io.StringIO()
    runner.run(spec.loads_spec(SPEC), tmp_path / "p", workers=1,
               progress=RunProgress("lines", stream=buf))
    last = buf.getvalue().strip().splitlines()[-1]
    assert last.startswith("[13/13] 100.0%") and "failed 1" in last


def test_manifest_contents(serial):
    out, result = serial
    m = store.read_manifest(out)
    s = spec.loads_spec(SPEC)
    assert m["spec_hash"] == s.hash and m["spec"] == s.canonical()
    assert m["format"] == FORMAT
    assert m["counts"] == {"ok": 9, "failed": 1, "excluded": 3, "certified": 8,
                           "outcomes": {"parked": 1, "not_parked": 8, "diverged": 0},
                           "bound_flagged": 0}
    assert m["n_cases"] == 13 and m["n_chunks"] == 5
    assert {"bikepark", "numpy", "scipy", "pyarrow", "python"} <= set(m["versions"])
    assert m["timing"]["wall_time_s"] >= 0


def test_engine_crash_becomes_failed_cases(monkeypatch, tmp_path):
    """An engine that raises on one case (not a status) still yields a complete chunk."""
    from bikepark.sim import engines

    real = engines.simulate_chunk

    def flaky(cases, engine="scipy", rtol=None, atol=None, keys=None):
        if any(c.x0 == 1.0 and c.y0 == 1.0 for c in cases):
            raise RuntimeError("solver crashed")
        return real(cases, engine, rtol, atol, keys)

    monkeypatch.setattr(engines, "simulate_chunk", flaky)
    r = runner.run(spec.loads_spec(SPEC), tmp_path / "f", workers=1)
    cases = pd.read_parquet(tmp_path / "f" / store.CASES)
    crashed = cases[(cases.x0 == 1.0) & (cases.y0 == 1.0)]
    assert len(crashed) == 2 and (crashed.status == "failed").all()
    assert crashed.message.str.contains("RuntimeError: solver crashed").all()
    assert r.n_ok == 7


def test_progress_events_count_the_cases_and_the_failures(tmp_path):
    """The library prints nothing: the caller's callable gets a start event, then one per
    chunk with that chunk's report, the cases done so far and the failures so far."""
    from bikepark.progress import ProgressEvent

    events = []
    r = runner.run(spec.loads_spec(SPEC), tmp_path / "events", workers=1,
                   progress=events.append)
    assert events[0] == ProgressEvent(0, 13, "cases")
    chunks = events[1:]
    assert [e.info.index for e in chunks] == list(range(r.chunks_total))
    assert [e.done for e in chunks] == list(np.cumsum([e.info.n_cases for e in chunks]))
    assert chunks[-1].done == chunks[-1].total == 13 and chunks[-1].failed == r.n_failed == 1
    with pytest.raises(BikeparkError, match="progress"):
        runner.run(spec.loads_spec(SPEC), tmp_path / "nobar", workers=1, progress="bar")
    assert not (tmp_path / "nobar").exists()  # refused before anything was written


def _gc_state(task, writer=None):
    import gc
    import types

    return types.SimpleNamespace(index=task, frozen=gc.get_freeze_count(),
                                 tracked=len(gc.get_objects()))


def test_pool_workers_freeze_their_start_up_heap():
    """Workers move their start-up objects out of the cyclic collector's reach (gc.freeze);
    the parent's heap is left alone."""
    import gc

    before = gc.get_freeze_count()
    ex = LocalPoolExecutor(1, warm_engine="numba")
    (state,) = list(ex.map_chunks(_gc_state, [0]))
    assert state.frozen > 10_000  # numpy, pyarrow, numba: tens of thousands of objects
    assert state.tracked < state.frozen / 10
    assert gc.get_freeze_count() == before
