"""Shared helpers, specs and reference runs of the test suite (golden data lives in
tests/data/; what benchmarks/bench.py shares with the suite, in tests/helpers.py)."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from helpers import ROOT, checkout_env, paper_law_spec, run_python  # noqa: F401 (ROOT: for the tests)

from bikepark.controllers import PolarBicycle
from bikepark.sim.case import Case

DATA = ROOT / "tests" / "data"

#: The paper's gain sets (Sec. V), by hand from the paper.
FORWARD = (0.6, 1.4, 1.0, 2.0)
REVERSE = (1.2, 1.5, 0.4, 0.8)
STATE = ("x", "y", "theta", "v")


def spec_head(name: str, wheelbase: float, horizon: float, dt: float) -> str:
    """The top of a test spec's YAML: its ``name``, the wheelbase L [m], the target at the
    origin, the horizon T [s] and the output step dt [s]."""
    return (f"name: {name}\nwheelbase: {wheelbase}\ntarget: {{x: 0.0, y: 0.0, theta: 0.0}}\n"
            f"horizon: {horizon}\ndt: {dt}\n")


#: A small spec of the paper's law (one group, two cases).
SMALL_SPEC = spec_head("t", 4.5, 2.0, 0.1) + """\
cases:
  forward:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
"""


def law(gains=FORWARD, wheelbase: float = 4.5) -> PolarBicycle:
    """The paper's law with ``gains`` (k1..k4) and wheelbase L [m]."""
    return PolarBicycle(*gains, wheelbase)


def case(x0, y0, theta0, v0, gains=FORWARD, wheelbase=4.5, target=(0.0, 0.0, 0.0),
         horizon=20.0, dt=0.01, **kw) -> Case:
    """A case of the paper's law on the ideal plant (unless ``plant=`` says otherwise)."""
    return Case(x0, y0, theta0, v0, law(gains, wheelbase), target=target, horizon=horizon,
                dt=dt, **kw)


def winding_sample(n=12, seed=7, horizon=20.0, dt=0.05):
    """Seeded starts, many behind or beside the car, both gain sets, v0 != 0."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gains = FORWARD if i % 2 == 0 else REVERSE
        out.append(case(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)),
                        float(rng.choice([-np.pi, -np.pi / 2, np.pi / 2, np.pi])),
                        float(rng.uniform(-2, 2)), gains, horizon=horizon, dt=dt))
    return out


def engine_sample(n: int = 16, seed: int = 6, horizon: float = 20.0, dt: float = 0.01):
    """Seeded sample for the engines: winding starts (theta0 = +-pi), targets behind the
    car, v0 != 0, forward and reverse gains, a non-zero target pose."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gains = FORWARD if i % 2 == 0 else REVERSE
        theta0 = (math.pi, -math.pi, 0.0, rng.uniform(-math.pi, math.pi))[i % 4]
        x0 = rng.uniform(0.5, 5.0) if i % 3 == 0 else rng.uniform(-5.0, 5.0)  # behind: x0 > 0
        y0 = rng.uniform(-5.0, 5.0)
        v0 = 0.0 if i % 4 == 1 else rng.uniform(-3.0, 3.0)
        target = (0.0, 0.0, 0.0) if i % 5 else (0.5, -0.3, 0.4)
        out.append(case(x0, y0, theta0, v0, gains, 4.5, target, horizon, dt))
    return out


@pytest.fixture
def small_spec_file(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(SMALL_SPEC)
    return path


# ---------------------------------------------------------------------------
# The command line, in this process
# ---------------------------------------------------------------------------


def invoke(*args, **kw):
    """``bikepark ARGS`` in this process through click's ``CliRunner`` (arguments
    ``str``-ed; ``kw`` goes to ``CliRunner.invoke``, e.g. ``env``)."""
    from click.testing import CliRunner

    from bikepark.cli import main

    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def one_line(text: str) -> str:
    """The one non-blank line of ``text`` (a command's stderr), with no traceback."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1, text
    assert "Traceback" not in text, text
    return lines[0]


def one_error_line(result, *needles: str, code: int = 2) -> str:
    """The line of a refused command (docs/robustness.md): exit ``code`` (2, bad input;
    1, the environment), no exception but click's exit, nothing on stdout, and on stderr
    one line that starts with ``Error: `` and holds every one of ``needles``."""
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.exception
    assert result.stdout == "", result.stdout
    line = one_line(result.stderr)
    assert line.startswith("Error: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    return line


# ---------------------------------------------------------------------------
# The command line, in a child process (signals, the lock, kill -9)
# ---------------------------------------------------------------------------


def run_bikepark(*args, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m bikepark ARGS`` in a child process of this checkout, to its end."""
    return run_python("-m", "bikepark", *args, timeout=timeout)


def start_python(*args, cwd=None, env: dict | None = None) -> subprocess.Popen:
    """``python ARGS`` started in a child process of this checkout (in ``cwd``, with the
    variables ``env`` added), in its own process group (so that a signal reaches the
    parent and its workers), SIGINT at its default (a background shell may have set it
    to ignored, which Python would keep)."""
    return subprocess.Popen(
        [sys.executable, *map(str, args)], cwd=cwd, env={**checkout_env(), **(env or {})},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def complete_chunks(out: Path) -> int:
    """How many chunks of the run directory ``out`` have their summary part."""
    from bikepark.iotools import rundir

    d = out / rundir.CHUNKS
    return len(list(d.glob("summary-*.parquet"))) if d.is_dir() else 0


def wait_for_a_chunk(proc: subprocess.Popen, out: Path, deadline_s: float = 120.0) -> None:
    """Poll the run directory until a chunk is complete (a deadline, not a timing)."""
    t_end = time.monotonic() + deadline_s
    while time.monotonic() < t_end:
        if complete_chunks(out):
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before a chunk completed: {proc.communicate()}")
        time.sleep(0.005)
    pytest.fail("no chunk completed")


def temporaries(out: Path) -> list[Path]:
    """The temporaries of atomic writes left anywhere in ``out``."""
    from bikepark.iotools import durable

    return [p for p in out.rglob(".*") if p.is_file() and p.name.endswith(durable.TMP_SUFFIX)]


# ---------------------------------------------------------------------------
# Runs and reference runs
# ---------------------------------------------------------------------------


def read_run(run_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``cases.parquet`` and ``trajectories.parquet`` of a run directory."""
    from bikepark.iotools import rundir

    return (pd.read_parquet(run_dir / rundir.CASES),
            pd.read_parquet(run_dir / rundir.TRAJECTORIES))


def assert_equal_runs(a: Path, b: Path, trajectories: bool = True) -> None:
    """Runs ``a`` and ``b`` hold equal cases (and trajectory) tables."""
    from bikepark.iotools import rundir

    pd.testing.assert_frame_equal(pd.read_parquet(a / rundir.CASES),
                                  pd.read_parquet(b / rundir.CASES))
    if trajectories:
        pd.testing.assert_frame_equal(pd.read_parquet(a / rundir.TRAJECTORIES),
                                      pd.read_parquet(b / rundir.TRAJECTORIES))


#: Options of the small runs: the scipy engine (no compiling) in chunks of two cases.
SCIPY_PAIRS = "{engine: scipy, chunk_size: 2}"

#: 100 cases of 0.5 s at dt = 0.1 s in 50 chunks of 2: a few seconds of work, long enough
#: to interrupt a run of it between chunks.
MANY = paper_law_spec("many", "{x: {linspace: [-1.0, 1.0, 10]}, y: {linspace: [0.5, 1.5, "
                              "5]}, theta: [0.0, 0.5], v: 0.0}", horizon=0.5,
                      options=SCIPY_PAIRS)
N_MANY = 50

#: The mixed spec (ok, parked, excluded and failed cases; two (horizon, dt) grids):
#: 13 cases in 5 chunks of 3.
MIXED = (DATA / "mixed.yaml").read_text()
N_MIXED = 5


def reference_run(tmp_path_factory, name: str, text: str, n_chunks: int):
    """Write the spec ``text`` to ``<name>.yaml`` in a new directory and run it there
    uninterrupted (in-process, one worker) into ``reference``: both paths."""
    from bikepark.experiment import runner, spec

    d = tmp_path_factory.mktemp(name)
    path = d / f"{name}.yaml"
    path.write_text(text)
    ref = d / "reference"
    result = runner.run(spec.load_spec(path), ref, workers=1)
    assert result.chunks_total == n_chunks
    return path, ref


@pytest.fixture(scope="session")
def many(tmp_path_factory):
    """The MANY spec's file and its uninterrupted reference run (in-process, one worker)."""
    return reference_run(tmp_path_factory, "many", MANY, N_MANY)


@pytest.fixture(scope="session")
def serial(tmp_path_factory):
    """The mixed spec's reference run with one worker (in-process): its run directory and
    its :class:`bikepark.experiment.runner.RunResult`."""
    from bikepark.experiment import runner, spec

    out = tmp_path_factory.mktemp("serial") / "run"
    result = runner.run(spec.loads_spec(MIXED), out, workers=1)
    assert result.chunks_total == N_MIXED
    return out, result


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------


def artist(fig, gid):
    """The line or collection of ``fig`` whose gid is ``gid`` (the plots' artists carry
    gids such as ``traj:<case_id>``)."""
    for ax in fig.axes:
        for a in [*ax.get_lines(), *ax.collections, *ax.patches]:
            if a.get_gid() == gid:
                return a
    raise AssertionError(f"no artist with gid {gid!r}")


def assert_paper_pages_draw_the_run(run_dir) -> list[str]:
    """Build the report pages of a small run (at most eight cases, all ``ok``) and check
    that the paper's figures draw the run's own data, read independently from its
    Parquet files: each case's path (Fig. 2), heading (Fig. 3), steering angle in degrees
    (Fig. 4), V(t) under its bound ``V(0) exp(-2 lambda t)`` (where Theorem 1 applies) and
    rho(t) with one threshold line per park tolerance of the cases. Returns the page
    names, in order."""
    import pandas as pd

    from bikepark import report
    from bikepark.iotools.rundir import open_run

    pages, _ = report.build_figures(open_run(run_dir))
    figs = dict(pages)
    cases = pd.read_parquet(Path(run_dir) / "cases.parquet").set_index("case_id")
    traj = pd.read_parquet(Path(run_dir) / "trajectories.parquet")
    assert set(traj["case_id"]) == set(cases.index) and (cases["status"] == "ok").all()
    for cid, d in traj.groupby("case_id"):
        d = d.sort_values("t")
        np.testing.assert_array_equal(artist(figs["fig2_trajectories"], f"traj:{cid}")
                                      .get_xydata(), d[["x", "y"]].to_numpy())
        np.testing.assert_array_equal(artist(figs["fig3_theta_v"], f"theta:{cid}")
                                      .get_ydata(), d["theta"].to_numpy())
        np.testing.assert_allclose(artist(figs["fig4_inputs"], f"steer:{cid}").get_ydata(),
                                   np.degrees(d["steer"].to_numpy()), rtol=1e-15)
        np.testing.assert_array_equal(artist(figs["run_rho"], f"rho:{cid}").get_ydata(),
                                      d["rho"].to_numpy())
        if "run_clf" in figs:
            t, V = d["t"].to_numpy(), d["V"].to_numpy()
            bound = artist(figs["run_clf"], f"bound:{cid}").get_ydata()
            np.testing.assert_allclose(bound, V[0] * np.exp(-2 * cases.at[cid, "lam"] * t),
                                       rtol=1e-12)
            assert np.all(V <= bound * (1 + 1e-6))  # Theorem 1
    lines = [ln for ln in figs["run_rho"].axes[0].get_lines()
             if (ln.get_gid() or "").startswith("park_tolerance:")]
    assert sorted(float(ln.get_ydata()[0]) for ln in lines) == sorted(
        set(cases["park_tolerance_rho"]))
    return [name for name, _ in pages]


# ---------------------------------------------------------------------------
# Plugins: the tutorial of docs/plugins.md and a child bikepark on a plugin's path
# ---------------------------------------------------------------------------

#: The plugin tutorial, whose code blocks the plugin tests run.
TUTORIAL = ROOT / "docs" / "plugins.md"
#: This venv's scripts (a child ``bikepark``).
BIN = Path(sys.executable).parent


def plugin_tutorial() -> tuple[dict[str, str], list[str]]:
    """The tutorial's files (``<!-- file: NAME -->`` before a code block) and its shell
    blocks, in order."""
    text = TUTORIAL.read_text()
    files = dict(re.findall(r"<!-- file: (\S+) -->\n```\w*\n(.*?)```", text, re.S))
    shell = re.findall(r"```sh\n(.*?)```", text, re.S)
    return files, shell


def write_tutorial(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    files, _ = plugin_tutorial()
    for name, content in files.items():
        (folder / name).write_text(content)
    return folder


def plugin_env(path: Path | None = None) -> dict:
    """The environment of a child ``bikepark``: this venv first on PATH, ``path`` (a
    plugin's folder) the PYTHONPATH."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    if path is not None:
        env["PYTHONPATH"] = str(path)
    return env


def run_cli(folder: Path, *args, path: Path | None = None) -> subprocess.CompletedProcess:
    result = subprocess.run([str(BIN / "bikepark"), *map(str, args)], cwd=folder,
                            env=plugin_env(folder if path is None else path),
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return result


def with_options(folder: Path, source: str, target: str, **options) -> Path:
    """The spec ``source`` of ``folder`` with ``options`` set, as ``target``."""
    doc = yaml.safe_load((folder / source).read_text())
    doc.setdefault("options", {}).update(options)
    (folder / target).write_text(yaml.safe_dump(doc, sort_keys=False))
    return folder / target


PLUGIN_SPEC = """name: broken
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.1
cases:
  g:
    controller: {type: "TYPE", k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    sensing: {sample_time: 0.05}
    initial: {x: -1.0, y: 1.0, theta: 0.0, v: 0.0}
"""


def broken_plugin(folder: Path, module: str, edit) -> str:
    """The tutorial's plugin as ``module.py`` in ``folder``, its code passed through ``edit``."""
    files, _ = plugin_tutorial()
    code = files["my_law.py"].replace('"my_law"', f'"{module}"')
    (folder / f"{module}.py").write_text(edit(code))
    return module
