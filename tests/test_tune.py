"""bikepark tune: spec errors, a known optimum, infeasibility, determinism over worker
counts, resume, the winner's run spec, the CLI."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner
from conftest import DATA, artist, invoke, one_error_line, spec_head

from bikepark.cli import main
from bikepark.experiment import runner, tuning
from bikepark.experiment import spec as spec_mod
from bikepark.iotools import rundir, tunedir
from bikepark.plotting.tune import pareto_front

#: A small study on the realistic plant (Cartesian loop, sampled control).
REAL = spec_head("tiny", 2.7, 20.0, 0.1) + """\
plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
sensing: {sample_time: 0.02}
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
tune:
  parameters:
    k1: {range: [0.05, 5], log: true}
    k3: {range: [0.05, 5], log: true}
    k2: 1.4
    k4: 2.0
  starts: {x: [-4.0, 4.0], y: [-2.0, 2.0], theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  constraints: {success_rate: 0.5}
  budget: {generations: 2, population: 2}
  seed: 3
  holdout: {fraction: 0.25}
"""

#: The paper's loop (ideal plant, continuous control): k1 tuned, the rest fixed.
IDEAL = spec_head("ideal", 4.5, 20.0, 0.05) + """\
park_tolerance: {rho: 0.05, theta: {degrees: 2}, v: 0.05}
tune:
  parameters:
    k1: {range: [0.2, 3.0], log: true}
    k2: 1.4
    k3: 1.0
    k4: 2.0
  starts: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  budget: {generations: 12, population: 8}
  seed: 1
"""


#: An integer parameter (the optimal baseline's shooting intervals) over one scenario.
INTEGER = (DATA / "optimal_tune.yaml").read_text()


def _spec(text, **tune_changes):
    data = yaml.safe_load(text)
    data["tune"].update(tune_changes)
    return spec_mod.parse_tune_spec(data, "t.yaml")


def _table(path):
    return rundir.read_table(path)


@pytest.fixture(scope="module")
def real_tune(tmp_path_factory):
    """The REAL study tuned with one worker (the tests below read it, never write it)."""
    out = tmp_path_factory.mktemp("real") / "t"
    tuning.tune(_spec(REAL), out, workers=1)
    return out


@pytest.fixture(scope="module")
def infeasible_tune(tmp_path_factory):
    """The REAL study under a steering constraint no candidate meets (0.01 degrees)."""
    s = _spec(REAL, constraints={"peak_abs_steer": {"degrees": 0.01}})
    out = tmp_path_factory.mktemp("infeasible") / "t"
    return s, out, tuning.tune(s, out, workers=1)


# --- bad input ---------------------------------------------------------------------


@pytest.mark.parametrize("change, words", [
    ({"parameters": {"k1": {"range": [2.0, 1.0]}, "k2": 1.4, "k3": 1.0, "k4": 2.0}},
     ["tune.parameters.k1.range", "low < high"]),
    ({"parameters": {"k1": {"range": [1.0, 1.0]}, "k2": 1.4, "k3": 1.0, "k4": 2.0}},
     ["tune.parameters.k1.range", "low < high"]),
    ({"parameters": {"k1": 0.6, "k2": {"range": [0.5, 3.0]}, "k3": 1.0, "k4": 2.0}},
     ["tune.parameters.k2.range", "k2 > 1"]),
    ({"parameters": {"k1": 0.6, "k2": {"range": [1.0, 3.0]}, "k3": 1.0, "k4": 2.0}},
     ["tune.parameters.k2.range", "k2 > 1"]),
    ({"parameters": {"kk1": {"range": [0.1, 1.0]}, "k2": 1.4, "k3": 1.0, "k4": 2.0}},
     ["tune.parameters.kk1", "unknown parameter", "did you mean 'k1'"]),
    ({"objective": {"minimize": "t_prak", "statistic": "mean"}},
     ["tune.objective.minimize", "unknown objective", "did you mean 't_park'"]),
    ({"objective": {"minimize": "t_park", "statistic": "median"}},
     ["tune.objective.statistic", "unknown statistic"]),
    ({"constraints": {"sucess_rate": 0.9}},
     ["tune.constraints.sucess_rate", "did you mean 'success_rate'"]),
    ({"parameters": {"k1": {"range": [0.0, 1.0], "log": True}, "k2": 1.4, "k3": 1.0,
                     "k4": 2.0}}, ["tune.parameters.k1.range"]),
])
def test_bad_input_is_one_line(change, words):
    with pytest.raises(spec_mod.SpecError) as exc:
        _spec(IDEAL, **change)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("t.yaml: ")
    for w in words:
        assert w in msg, msg


def test_parsed_spec_is_frozen_and_split_is_a_partition():
    s = _spec(REAL)
    with pytest.raises(AttributeError):
        s.seed = 2
    assert sorted(s.train + s.holdout) == list(range(len(s.scenarios))) == [0, 1, 2, 3]
    assert len(s.holdout) == 1
    assert s.objective.penalty == spec_mod.DEFAULT_PENALTY_FACTOR * 20.0
    assert s.fixed() == {"k2": 1.4, "k4": 2.0, "wheelbase": 2.7}


# --- the optimum -------------------------------------------------------------------


def test_known_optimum_matches_a_dense_grid_of_bikepark_run(tmp_path):
    """A dense sweep of k1 with the run machinery (others fixed) gives the optimum
    independently; the tuner must reach the grid's best objective within one output
    sample (t_park lives on the dt grid), and no grid point may beat it by more."""
    s = _spec(IDEAL)
    grid = np.geomspace(0.2, 3.0, 61)
    run_spec = spec_mod.parse_spec({
        "name": "grid", "wheelbase": 4.5, "target": {"x": 0.0, "y": 0.0, "theta": 0.0},
        "horizon": 20.0, "dt": 0.05,
        "park_tolerance": {"rho": 0.05, "theta": {"degrees": 2}, "v": 0.05},
        "cases": {"g": {"gains": {"k1": [float(k) for k in grid], "k2": 1.4, "k3": 1.0,
                                  "k4": 2.0},
                        "initial": {"x": 0.0, "y": [1.0, -1.0], "theta": 0.0, "v": 0.0}}}})
    def mean_cost(spec, name):
        runner.run(spec, tmp_path / name, workers=1, write_trajectories=False)
        cases = pd.read_parquet(tmp_path / name / rundir.CASES)
        return cases, cases["t_park"].fillna(s.objective.penalty).groupby(cases["k1"]).mean()

    cases, by_k1 = mean_cost(run_spec, "grid")
    assert len(by_k1) == len(grid) and cases["outcome"].eq("parked").mean() > 0.5
    result = tuning.tune(s, tmp_path / "tune", workers=1)
    best = result.winner_score["objective"]
    tol = 0.05  # one output sample dt [s]
    assert abs(best - by_k1.min()) <= tol, (best, by_k1.min())
    # the winner lies in the grid's best basin: within a sixth of the log range
    k1 = result.winner["k1"]
    assert abs(math.log(k1) - math.log(by_k1.idxmin())) < math.log(3.0 / 0.2) / 6
    # and a run at the winner's k1 gives exactly the tuner's objective
    at_winner = run_spec.groups[0]
    axes = tuple(a if a.path != "controller.k1" else spec_mod.Axis(a.path, (k1,))
                 for a in at_winner.axes)
    one = spec_mod.Spec("one", (spec_mod.Group(*[getattr(at_winner, f) for f in (
        "name", "controller", "target", "horizon", "dt", "park_tolerance")], axes),))
    assert mean_cost(one, "one")[1].iloc[0] == best


def test_infeasible_constraint_is_a_result(infeasible_tune):
    s, out, result = infeasible_tune
    assert result.feasible is False
    assert "INFEASIBLE" in result.summary()
    table = pd.read_parquet(out / rundir.TUNING)
    assert not table["feasible"].any() and (table["violation"] > 0).all()
    assert (table["energy"] > s.objective.penalty).all()
    manifest = rundir.read_manifest(out)
    assert manifest["status"] == "complete" and manifest["result"]["feasible"] is False


def test_an_integer_parameter_is_tuned_over_integers(tmp_path):
    """Differential evolution proposes integers for n_intervals (scipy's integrality;
    before, 14.29 failed the integer check and scipy re-raised it as a RuntimeError), and
    best.yaml run by bikepark run gives the winner's objective."""
    pytest.importorskip("casadi")
    s = _spec(INTEGER)
    assert [(b.name, b.integer) for b in s.bounds] == [("n_intervals", True)]
    result = tuning.tune(s, tmp_path / "t", workers=1)
    table = pd.read_parquet(tmp_path / "t" / rundir.TUNING)
    n = table["n_intervals"].to_numpy()
    assert len(n) == 10 and (n == np.round(n)).all() and n.min() >= 10 and n.max() <= 20
    assert (table["z_n_intervals"].to_numpy() == n).all()
    assert result.winner["n_intervals"] == round(result.winner["n_intervals"])
    best = spec_mod.load_spec(tmp_path / "t" / rundir.BEST_SPEC)
    runner.run(best, tmp_path / "best", workers=1, write_trajectories=False)
    cases = pd.read_parquet(tmp_path / "best" / rundir.CASES)
    assert cases["n_intervals"].tolist() == [result.winner["n_intervals"]]
    assert cases["t_park"].mean() == result.winner_score["objective"]


def test_an_integer_parameter_on_a_log_scale_is_one_line():
    with pytest.raises(spec_mod.SpecError) as exc:
        _spec(INTEGER, parameters={"n_intervals": {"range": [10, 20], "log": True}})
    assert str(exc.value) == ("t.yaml: tune.parameters.n_intervals.log = true: n_intervals is "
                              "an integer, searched on a linear scale: drop 'log'")


# --- determinism and resume --------------------------------------------------------


def test_same_seed_same_table_with_one_and_two_workers(real_tune, tmp_path):
    s = _spec(REAL)
    tuning.tune(s, tmp_path / "w2", workers=2)
    a, b = _table(real_tune / rundir.TUNING), _table(tmp_path / "w2" / rundir.TUNING)
    members = max(5, s.population * len(s.bounds))  # scipy's popsize rule
    assert a.num_rows == (s.generations + 1) * members
    assert a.equals(b)
    assert (real_tune / rundir.TUNING).read_bytes() == \
        (tmp_path / "w2" / rundir.TUNING).read_bytes()


def test_resumed_equals_uninterrupted(tmp_path):
    s = _spec(REAL, budget={"generations": 3, "population": 2})
    tuning.tune(s, tmp_path / "full", workers=1)

    def stop_after_one(event):
        if event.info is not None and event.info.generation == 1:
            raise KeyboardInterrupt

    with pytest.raises(runner.RunInterrupted):
        tuning.tune(s, tmp_path / "cut", workers=1, progress=stop_after_one)
    assert rundir.read_manifest(tmp_path / "cut")["status"] == "running"
    assert tunedir.count_generations(tmp_path / "cut") == 2
    seen = []
    result = tuning.tune(s, tmp_path / "cut", workers=1, progress=seen.append)
    assert [(e.done, e.total, e.unit) for e in seen] == [(k, 4, "generations")
                                                          for k in range(5)]
    assert seen[0].info is None
    assert [e.info.replayed for e in seen[1:]] == [True, True, False, False]
    assert result.generations_computed == 2
    full, cut = _table(tmp_path / "full" / rundir.TUNING), _table(tmp_path / "cut" / rundir.TUNING)
    assert full.equals(cut)
    assert (tmp_path / "full" / rundir.TUNING).read_bytes() == \
        (tmp_path / "cut" / rundir.TUNING).read_bytes()


def test_best_yaml_runs_and_reproduces_the_holdout(real_tune, tmp_path):
    s = _spec(REAL)
    best = spec_mod.load_spec(real_tune / rundir.BEST_SPEC)
    assert [g.name for g in best.groups] == [spec_mod.scenario_name(k) for k in s.holdout]
    runner.run(best, tmp_path / "best", workers=1, write_trajectories=False)
    cases = pd.read_parquet(tmp_path / "best" / rundir.CASES).set_index("group")
    comp = pd.read_parquet(real_tune / rundir.COMPARISON)
    win = comp[(comp["gains"] == "winner") & (comp["split"] == "holdout")]
    for r in win.itertuples():
        assert cases.at[r.scenario, "outcome"] == r.outcome
        for col in ("rho_final", "peak_abs_steer_cmd", "path_length"):
            assert cases.at[r.scenario, col] == getattr(r, col)


def test_other_spec_in_the_directory_is_refused(real_tune, tmp_path):
    import shutil

    shutil.copytree(real_tune, tmp_path / "t")
    with pytest.raises(rundir.RunDirError, match="different spec"):
        tuning.tune(_spec(REAL, seed=4), tmp_path / "t", workers=1)


def test_generations_of_another_tune_are_refused(tmp_path):
    """The generations of a tune with another constraint, copied into a fresh directory:
    the coordinates the optimizer proposes are the same (same seed and bounds), so they
    were replayed and the report mixed the two specs; now one line, nothing written."""
    import shutil

    tuning.tune(_spec(REAL), tmp_path / "a", workers=1)
    (tmp_path / "b").mkdir()
    shutil.copytree(tmp_path / "a" / rundir.GENERATIONS, tmp_path / "b" / rundir.GENERATIONS)
    other = _spec(REAL, constraints={"success_rate": 0.75})
    with pytest.raises(rundir.RunDirError) as info:
        tuning.tune(other, tmp_path / "b", workers=1)
    message = str(info.value)
    gen0 = tunedir.generation_path(tmp_path / "b", 0)
    assert message == (f"{gen0}: holds results computed with spec_hash "
                       f"{_spec(REAL).hash[:12]}, not spec_hash {other.hash[:12]}; use --force "
                       "to overwrite the directory or --out for another one")
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [rundir.GENERATIONS,
                                                                    rundir.LOCK]
    result = tuning.tune(other, tmp_path / "b", workers=1, force=True)
    assert result.generations_computed == result.generations_run


@pytest.mark.parametrize("where", ["generation", "tables"])
def test_a_full_disk_is_one_line_and_the_resume_is_identical(tmp_path, monkeypatch, where):
    """ENOSPC while the second generation or the final tables are written: exit 1 (as
    run's), one line naming the file, the complete generations kept; the resume (room
    again) gives tuning.parquet byte for byte as an uninterrupted tune."""
    import errno
    import os

    good = tmp_path / "tiny.yaml"
    good.write_text(REAL)
    tuning.tune(_spec(REAL), tmp_path / "full", workers=1)
    out = tmp_path / "t"
    write_generation, write_tune_tables = tunedir.write_generation, tunedir.write_tune_tables
    refused = []

    def full(path):
        refused.append(path)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    def generation(table, run_dir, g, ident):
        if g == 1:
            full(tunedir.generation_path(run_dir, g))
        return write_generation(table, run_dir, g, ident)

    if where == "generation":
        monkeypatch.setattr(tunedir, "write_generation", generation)
    else:
        monkeypatch.setattr(tunedir, "write_tune_tables",
                            lambda run_dir, *tables: full(run_dir / rundir.TUNING))
    res = CliRunner().invoke(main, ["tune", str(good), "--out", str(out), "--workers", "1",
                                    "-q"])
    assert res.exit_code == 1, res.output
    kept = 1 if where == "generation" else 3
    assert res.stderr.splitlines() == [
        f"Error: {refused[0]}: cannot write (No space left on device); {kept} generation(s) "
        f"are complete and kept in {out}: make room (or fix the file system) and run the "
        "same command again to resume"]
    assert tunedir.count_generations(out) == kept
    monkeypatch.setattr(tunedir, "write_generation", write_generation)
    monkeypatch.setattr(tunedir, "write_tune_tables", write_tune_tables)
    res = CliRunner().invoke(main, ["tune", str(good), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert (out / rundir.TUNING).read_bytes() == \
        (tmp_path / "full" / rundir.TUNING).read_bytes()


# --- CLI ---------------------------------------------------------------------------


def test_cli_tune_exit_codes(real_tune, tmp_path):
    good = tmp_path / "tiny.yaml"
    good.write_text(REAL)
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["tune", str(good), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "generation 2/2" in res.output
    assert (out / rundir.BEST_SPEC).read_text() == (real_tune / rundir.BEST_SPEC).read_text()
    assert _table(out / rundir.TUNING).equals(_table(real_tune / rundir.TUNING))
    bad = tmp_path / "bad.yaml"
    bad.write_text(REAL.replace("t_park", "t_prak"))
    one_error_line(invoke("tune", bad, "--out", tmp_path / "o2"), str(bad),
                   "did you mean 't_park'")
    assert not (tmp_path / "o2").exists()


def test_cli_tune_help():
    res = CliRunner().invoke(main, ["tune", "--help"])
    assert res.exit_code == 0 and "--workers" in res.output and "--out" in res.output


def test_report_of_an_infeasible_tune_says_so(infeasible_tune, tmp_path):
    from bikepark import report

    _, out, _ = infeasible_tune
    res = CliRunner().invoke(main, ["report", str(out), "--out", str(tmp_path / "r"),
                                    "--format", "png"])
    assert res.exit_code == 0, res.output
    assert {p.name for p in (tmp_path / "r").glob("*.png")} == {
        "tune_summary.png", "tune_convergence.png", "tune_pareto.png",
        "tune_comparison.png"}
    manifest = rundir.read_manifest(out)
    answer = report.tune_answer(manifest)
    assert answer.startswith("INFEASIBLE") and "closest candidate" in answer
    metrics = report.read_metrics(tmp_path / "r" / "metrics.json")
    assert metrics["result"]["feasible"] is False
    assert set(metrics["result"]["comparison"]) == {"winner", "paper_forward",
                                                    "paper_reverse"}
    for key in ("winner", "winner_score", "comparison", "generations_run", "evaluations"):
        assert metrics["result"][key] == manifest["result"][key], key
    # the Pareto page draws every candidate of tuning.parquet, none feasible, and its front
    tune_run = tunedir.open_tune(out)
    table = pd.read_parquet(out / rundir.TUNING)
    pages = dict(report.build_tune_figures(tune_run))
    x = np.degrees(table["peak_abs_steer_cmd"].to_numpy(dtype=float))
    y = table["objective"].to_numpy(dtype=float)
    drawn = artist(pages["tune_pareto"], "candidates:infeasible").get_offsets()
    np.testing.assert_array_equal(np.asarray(drawn), np.column_stack([x, y]))
    front = pareto_front(x, y)
    assert len(front) >= 1 and not (table["feasible"]).any()
    np.testing.assert_array_equal(artist(pages["tune_pareto"], "pareto_front").get_xydata(),
                                  np.column_stack([x[front], y[front]]))


def test_pareto_front_by_hand():
    x = [1.0, 2.0, 3.0, 1.5, 2.5]
    y = [5.0, 3.0, 1.0, 6.0, 3.0]
    assert pareto_front(x, y).tolist() == [0, 1, 2]
