"""Controllers from outside bikepark: the tutorial of docs/plugins.md run as it is written,
a plugin named "module:attribute" on both engines, an edit recompiling, broken plugins
refused in one line, the pool's start methods, capabilities in place of names, and the
example distribution of examples/softsteer installed and run.

The plugins' closed loops compile once per machine and source (numba's cache, keyed on
their contents): the tutorial's is the one this module compiles (its edit, in
tests/test_plugin_edits.py, the other).
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import (
    PLUGIN_SPEC,
    ROOT,
    broken_plugin,
    invoke,
    plugin_env,
    plugin_tutorial,
    read_run,
    run_cli,
    spec_head,
    with_options,
    write_tutorial,
)

from bikepark.controllers import CONTROLLERS, DEFAULT_CONTROLLER, distribution, lookup

EXAMPLE = ROOT / "examples" / "softsteer"


@pytest.fixture(scope="module")
def tutorial_run(tmp_path_factory):
    """The tutorial's shell blocks run in a folder holding only its files: the folder."""
    folder = write_tutorial(tmp_path_factory.mktemp("tutorial"))
    _, shell = plugin_tutorial()
    script = "set -e\n" + "\n".join(shell)
    result = subprocess.run(["bash", "-c", script], cwd=folder, env=plugin_env(),
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr
    return folder


def test_the_tutorial_goes_from_an_empty_folder_to_a_report(tutorial_run):
    report = tutorial_run / "report"
    assert (report / "report.pdf").stat().st_size > 0
    assert (report / "compare_trajectories.png").exists()  # two controllers: compared
    cases, _ = read_run(tutorial_run / "runs" / "mine")
    mine = cases[cases.group == "mine"]
    assert set(mine.controller) == {"my_law"}
    # no capability declared: the Cartesian loop, null Theorem 1 columns
    assert set(mine.loop) == {"cartesian"} and mine.lam.isna().all()
    # the clip at phi_max = 60 degrees is what the plant was commanded at most
    assert (mine.peak_abs_steer <= math.radians(60.0) + 1e-12).all()
    assert np.isclose(mine.peak_abs_steer, math.radians(60.0)).all()


def test_a_module_attribute_plugin_agrees_on_numba_and_scipy(tutorial_run):
    folder = tutorial_run
    spec = with_options(folder, "spec.yaml", "scipy.yaml", engine="scipy")
    run_cli(folder, "run", spec, "--out", "runs/scipy", "--workers", 1)
    a_cases, a = read_run(folder / "runs" / "mine")
    b_cases, b = read_run(folder / "runs" / "scipy")
    assert list(a_cases.case_id) == list(b_cases.case_id)
    assert list(a_cases.outcome) == list(b_cases.outcome)
    both = a.merge(b, on=["case_id", "t"])
    assert len(both) == len(a) == len(b)
    for c in ("x", "y", "theta", "v"):
        assert np.nanmax(np.abs(both[f"{c}_x"] - both[f"{c}_y"])) < 1e-6, c


# ---------------------------------------------------------------------------
# Workers, names, capabilities
# ---------------------------------------------------------------------------

#: Four cases of the tutorial's plugin in two chunks, on the scipy engine.
POOL_SPEC = (PLUGIN_SPEC.replace("name: broken",
                                 "name: pool\noptions: {engine: scipy, chunk_size: 2}")
             .replace("initial: {x: -1.0,", "initial: {x: [-1.0, -2.0],")
             .replace("y: 1.0,", "y: [1.0, -1.0],"))


def test_spawn_and_forkserver_reproduce_the_fork_table(tmp_path, monkeypatch):
    import multiprocessing

    from bikepark.experiment import runner, spec
    from bikepark.experiment.executors import LocalPoolExecutor

    write_tutorial(tmp_path / "plugin")
    monkeypatch.syspath_prepend(str(tmp_path / "plugin"))  # passed on to spawned workers
    s = spec.loads_spec(POOL_SPEC.replace("TYPE", "my_law:CONTROLLER"))
    assert s.n_cases == 4
    methods = [m for m in ("fork", "spawn", "forkserver")
               if m in multiprocessing.get_all_start_methods()]
    assert methods[0] == "fork"
    for method in methods:
        runner.run(s, tmp_path / method, workers=2,
                   executor=LocalPoolExecutor(2, start_method=method))
    fork_cases, fork_traj = read_run(tmp_path / "fork")
    assert set(fork_cases.controller) == {"my_law"} and (fork_cases.status == "ok").all()
    for method in methods[1:]:
        cases, traj = read_run(tmp_path / method)
        pd.testing.assert_frame_equal(fork_cases, cases)
        pd.testing.assert_frame_equal(fork_traj, traj)


def test_case_id_hashes_the_plugin_name_and_parameters(tmp_path, monkeypatch):
    from bikepark.experiment import spec

    write_tutorial(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    text = PLUGIN_SPEC.replace("TYPE", "my_law:CONTROLLER")
    ids = [c.case_id for c in spec.expand(spec.loads_spec(text))]
    other = text.replace("k4: 2.0}", "k4: 2.0, phi_max: 0.5}")
    assert [c.case_id for c in spec.expand(spec.loads_spec(other))] != ids
    case = spec.loads_spec(text).groups[0].case_at(0)
    assert case.controller.canonical()["type"] == "my_law"
    law = spec.loads_spec(text.replace('type: "my_law:CONTROLLER", ', "type: polar_bicycle, "))
    assert [c.case_id for c in spec.expand(law)] != ids


def test_capabilities_not_names_choose_the_loop(tmp_path, monkeypatch):
    """A variant of the law that declares nothing runs on the Cartesian loop with no rate,
    where the law itself (declaring both) runs on the normalized loop with Theorem 1's."""
    from bikepark.sim.case import LOOP_CARTESIAN, LOOP_NORMALIZED, Case

    write_tutorial(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    mine = lookup("my_law:CONTROLLER")
    law = CONTROLLERS[DEFAULT_CONTROLLER]
    gains = dict(k1=0.6, k2=1.4, k3=1.0, k4=2.0, wheelbase=2.7)
    ideal = [Case(-1.0, 1.0, 0.0, 0.0, t.make(**gains)) for t in (law, mine)]
    assert [c.loop for c in ideal] == [LOOP_NORMALIZED, LOOP_CARTESIAN]
    assert ideal[0].lam == pytest.approx(min(0.6, 0.6 * 0.4, 1.0, 2.0)) and ideal[1].lam is None
    assert mine.legend(ideal[1].controller) == "my_law"
    assert law.legend(ideal[0].controller) == "k = (0.6, 1.4, 1, 2)"
    assert dict(law.references)["paper_forward"] == dict(k1=0.6, k2=1.4, k3=1.0, k4=2.0)
    assert law.shorthand == ("k1", "k2", "k3", "k4") and mine.shorthand == ()


def test_the_name_of_the_law_is_only_in_its_module_and_the_registration():
    hits = sorted({p.relative_to(ROOT).as_posix() for p in (ROOT / "bikepark").rglob("*.py")
                   if '"polar_bicycle"' in p.read_text()})
    assert hits == ["bikepark/controllers/__init__.py", "bikepark/controllers/polar_bicycle.py"]
    registration = (ROOT / "pyproject.toml").read_text()
    own = [name for name in CONTROLLERS if distribution(name).split()[0] == "bikepark"]
    assert len(own) == 4
    for name in own:
        assert f'{name} = "bikepark.controllers.{name}:CONTROLLER"' in registration


# ---------------------------------------------------------------------------
# The example distribution
# ---------------------------------------------------------------------------


def test_the_example_distribution_installs_lists_and_runs(tmp_path):
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                          "--target", str(target), str(EXAMPLE)],
                         capture_output=True, text=True, timeout=600)
    assert pip.returncode == 0, pip.stderr
    listed = run_cli(tmp_path, "controllers", path=target).stdout
    assert re.search(r"^soft_steering: .*\(from bikepark-softsteer 0\.1\.0\)$", listed, re.M)
    assert re.search(r"^polar_bicycle: .*\(from bikepark \S+\)$", listed, re.M)
    spec = tmp_path / "soft.yaml"
    spec.write_text(PLUGIN_SPEC.replace('"TYPE"', "soft_steering").replace(
        "name: broken", "name: soft\noptions: {engine: scipy}").replace(
        "k4: 2.0}", "k4: 2.0, phi_max: {degrees: 20}}"))
    run_cli(tmp_path, "run", spec, "--out", "soft", "--workers", 1, path=target)
    cases, traj = read_run(tmp_path / "soft")
    assert list(cases.controller) == ["soft_steering"] and cases.lam.isna().all()
    # phi_max tanh(phi / phi_max): the command stays strictly inside the bound
    assert 0.0 < np.abs(traj.steer_cmd).max() < math.radians(20.0)


TUNE = spec_head("tune_mine", 2.7, 6.0, 0.1) + """\
sensing: {sample_time: 0.05}
park_tolerance: {rho: 0.1, theta: {degrees: 2}, v: 0.05}
options: {engine: scipy}
tune:
  controller: "my_law:CONTROLLER"
  parameters:
    phi_max: {range: [0.3, 1.2]}
    k1: 0.6
    k2: 1.4
    k3: 1.0
    k4: 2.0
  starts: {x: -2.0, y: [0.5, -0.5], theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  budget: {generations: 2, population: 2}
  seed: 3
"""


def test_tune_tunes_a_parameter_of_a_plugin(tmp_path, monkeypatch):
    """phi_max is the plugin's own parameter: candidates differ in it, the winner is the
    best candidate, best.yaml runs the plugin, and a type without reference sets is
    compared with nothing else."""
    from bikepark.iotools import rundir

    write_tutorial(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = tmp_path / "tune.yaml"
    spec.write_text(TUNE)
    result = invoke("tune", spec, "--out", tmp_path / "tune", "--workers", 1)
    assert result.exit_code == 0, result.output
    table = pd.read_parquet(tmp_path / "tune" / rundir.TUNING)
    assert table["phi_max"].nunique() >= 3
    assert table["phi_max"].between(0.3, 1.2).all()
    best = yaml.safe_load((tmp_path / "tune" / "best.yaml").read_text())
    groups = list(best["cases"].values())
    assert {g["controller"]["type"] for g in groups} == {"my_law:CONTROLLER"}
    winner = groups[0]["controller"]["phi_max"]
    assert winner == pytest.approx(table.loc[table["energy"].idxmin(), "phi_max"])
    comparison = pd.read_parquet(tmp_path / "tune" / rundir.COMPARISON)
    assert set(comparison["gains"]) == {"winner"}


def test_the_compile_stamp_holds_the_plugin_and_what_calls_it(tmp_path, monkeypatch):
    """Without compiling: a plugin's function, and a loop hook bound to it, carry the
    plugin's file, and its stamp moves with an edit of that file (and only then)."""
    from bikepark.sim.engines.numba import cache, models
    from bikepark.sim.engines.numba.compiler import compiled, sources_of

    monkeypatch.syspath_prepend(str(tmp_path))
    broken_plugin(tmp_path, "stamp_law", lambda c: c)  # a module of its own in this process
    mine = lookup("stamp_law:CONTROLLER")
    path = str((tmp_path / "stamp_law.py").resolve())
    output = compiled(mine.functions.output, inline=False)
    assert sources_of(output) == {path}
    assert sources_of(compiled(CONTROLLERS[DEFAULT_CONTROLLER].functions.output)) == set()
    hook = models.sampled_bindings(mine)["_sampled_event"]
    assert path in sources_of(hook)
    stamp = cache.function_stamp(sources_of(hook))
    assert stamp != cache.source_stamp()
    law = tmp_path / "stamp_law.py"
    law.write_text(law.read_text() + "\n# an edit\n")
    assert cache.function_stamp(sources_of(hook)) != stamp


def test_dask_workers_import_the_plugin_by_name(tmp_path, monkeypatch):
    """bikepark's own LocalCluster: its workers find the module on their PYTHONPATH, as a
    remote cluster's would where the plugin is installed; the tables equal a serial run."""
    from bikepark.experiment import runner, spec

    folder = write_tutorial(tmp_path / "plugin")
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("PYTHONPATH", str(folder))  # the workers' processes
    text = POOL_SPEC.replace("TYPE", "my_law:CONTROLLER")
    (tmp_path / "pool.yaml").write_text(text)
    runner.run(spec.loads_spec(text), tmp_path / "serial", workers=1)
    r = invoke("run", tmp_path / "pool.yaml", "--out", tmp_path / "dask", "--executor", "dask",
               "--workers", "2", "-q")
    assert r.exit_code == 0, r.output
    for a, b in zip(read_run(tmp_path / "serial"), read_run(tmp_path / "dask"), strict=True):
        pd.testing.assert_frame_equal(a, b)
