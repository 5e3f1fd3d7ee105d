"""Hostile and careless input to validate, tune, animate, report and analyze
(docs/robustness.md): memory bombs refused by a rule before anything is allocated,
outputs checked before any work and refused writes in one line, a report that owns its
folder, a clip that ends at the end of the run, and messages that name the file, the key
and the rule in values a spec would write.

Full disks and read-only file systems are simulated through public seams (``os.open``,
``os.mkdir``, Pillow's ``Image.save``, :func:`bikepark.iotools.durable.atomic_write`),
as ``tests/test_stress.py`` does; ``/proc``, ``/sys``, a file in the way and a name too
long are real, and so is ``/dev/full`` for stdout. No test is timed: memory is measured
with :mod:`tracemalloc`.
"""

from __future__ import annotations

import errno
import io
import json
import math
import os
import re
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from PIL import Image

import bikepark.plotting.animation as animation
import bikepark.plotting.frames as frames
from bikepark.cli import main
from bikepark.cli.progress import RunProgress
from bikepark.controllers import CONTROLLERS
from bikepark.controllers.tracking import plan_samples, tracker_array
from bikepark.errors import short_repr
from bikepark.experiment import runner, spec
from bikepark.iotools import durable, rundir
from bikepark.params import Parameter
from bikepark.planning import reeds_shepp as rs
from bikepark.plotting.style import STYLE
from bikepark.progress import ProgressEvent
from bikepark.report import render

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: Peak Python memory that refusing one input may take [bytes].
MEMORY_BUDGET = 64 * 2**20
#: What a Python repr looks like in a message: None/True/False, a float with ".0", a
#: quoted item of a list, a numpy scalar or array.
PYTHON_REPR = re.compile(r"\bNone\b|\bTrue\b|\bFalse\b|\b\d+\.0\b|\['|'\]|\('|np\.\w+\(|"
                         r"array\(")

# 20 cases of 2 s in 5 chunks on the scipy engine: cheap, and 20 ids share first digits.
RUN = """\
name: hostile
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 2.0
dt: 0.1
options: {engine: scipy, chunk_size: 4}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: {linspace: [-2.0, 2.0, 5]}, y: [1.0, -1.0], theta: [0.0, 0.5], v: 0.0}
"""

RS = """\
name: rs
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 15.0
dt: 0.05
cases:
  rs:
    controller: {type: reeds_shepp, EXTRA}
    initial: {x: -6.0, y: [2.0, -2.0], theta: 0.0, v: 0.0}
"""

TUNE = """\
name: t
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.5
tune:
  parameters: {k1: {range: [0.1, 2]}, k2: 1.4, k3: 1.0, k4: 2.0}
  starts: {x: [1.0, 2.0], y: 1.0, theta: 0.0, v: 0.0}
  objective: {minimize: t_park, statistic: mean}
  budget: {generations: 1, population: 5}
  seed: 1
"""

AICARDI = """\
name: a
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 2.0
dt: 0.1
cases:
  a:
    controller: {type: aicardi}
    initial: {x: -3.0, y: 1.0, theta: 0.0, v: 0.0}
"""


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(result, code: int = 2) -> str:
    """The single ``Error: ...`` line of a refused command, its exit code, no traceback,
    no Python repr."""
    assert result.exit_code == code, (result.exit_code, result.output, result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.exception
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("Error: ") and "Traceback" not in result.output
    assert not PYTHON_REPR.search(lines[0]), lines[0]
    return lines[0]


def _measured(args):
    """Invoke the CLI with ``args``; its result and the peak Python memory [bytes]."""
    tracemalloc.start()
    try:
        result = invoke(*args)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("hostile") / "run"
    runner.run(spec.loads_spec(RUN), out, workers=1)
    return out


#: Two cases: a report of few pages and no maps.
SMALL = RUN.replace("{linspace: [-2.0, 2.0, 5]}", "0.0").replace("[0.0, 0.5]", "0.0")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "run"
    runner.run(spec.loads_spec(SMALL), out, workers=1)
    return out


# ---------------------------------------------------------------------------
# The attacks, again: one line and the exit code each, within a memory budget
# ---------------------------------------------------------------------------


def _write(tmp_path, text, name="s.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _long(tmp_path):
    return tmp_path / ("x" * 300 + ".gif")


ATTACKS = [
    # memory bombs that validation used to accept
    ("validate", RS.replace("EXTRA", "plan_dt: 1e-8"), [], 2,
     ["cases.rs.controller", "up to 5.665e+09 samples", "plan_dt 1e-08 s",
      "options.max_plan_samples"]),
    ("validate", RS.replace("EXTRA", "plan_dt: 1e-9"), [], 2,
     ["cases.rs.controller", "plan_dt 1e-09 s", "more than the limit 200000"]),
    ("validate", RS.replace("EXTRA", "v_max: 1e-9"), [], 2,
     ["cases.rs.controller", "v_max 1e-09 m/s", "more than the limit 200000"]),
    ("validate", RS.replace("EXTRA", "accel: 1e-9"), [], 2,
     ["cases.rs.controller", "accel 1e-09 m/s^2", "more than the limit 200000"]),
    ("tune", TUNE.replace("population: 5", "population: 1000000"), [], 2,
     ["tune.budget.population", "1000000 candidates per generation",
      "options.max_candidates"]),
    ("tune", TUNE.replace("population: 5", "population: 10000000"), [], 2,
     ["tune.budget.population", "more than the limit 10000"]),
    ("tune", TUNE.replace("x: [1.0, 2.0], y: 1.0",
                          "x: {linspace: [1, 10, 1000]}, y: {linspace: [1, 10, 1000]}"), [], 2,
     ["tune.starts", "1000000 scenarios", "options.max_scenarios"]),
    ("animate", None, ["--speed", "1e-9"], 2, ["--speed", "frames, at most 20000"]),
    ("animate", None, ["--speed", "1e-6"], 2, ["--speed", "2.4e+07 frames"]),
    ("animate", None, ["--speed", "1e-7"], 2, ["--speed", "frames, at most 20000"]),
    # unwritable outputs
    ("animate", None, ["--out", "/proc/bikepark-clip/c.gif"], 2,
     ["/proc/bikepark-clip: cannot create the folder of --out"]),
    ("animate", None, ["--out", "/sys/c.gif"], 2, ["/sys: cannot write into the folder"]),
    ("animate", None, ["--out", "FILE/c.gif"], 2, ["exists and is not a directory"]),
    ("animate", None, ["--out", "LONG"], 2, ["cannot write the clip (File name too long"]),
    ("report", None, ["--out", "/proc/bikepark-report"], 2,
     ["/proc/bikepark-report: cannot create the report folder"]),
    # messages
    ("animate", None, ["--size", "100000x100000"], 2,
     ["--size", '"100000x100000"', "between 120x80 and 3840x2160 pixels"]),
    ("analyze", AICARDI, [], 2,
     ["cases: no group runs the paper's law", "the groups run aicardi"]),
]


@pytest.mark.parametrize(("command", "text", "args", "code", "needles"), ATTACKS,
                         ids=[f"{a[0]}-{i}" for i, a in enumerate(ATTACKS)])
def test_a_rerun_of_the_attacks_is_one_line_each(run_dir, tmp_path, command, text, args,
                                                 code, needles):
    """Each reproduction of the hostile users' report, through the CLI: one line naming
    the file or option and the rule, the exit code, within the memory budget (a bomb
    refused before it is allocated), nothing written."""
    (tmp_path / "FILE").write_text("in the way")
    args = [str(_long(tmp_path)) if a == "LONG" else
            str(tmp_path / a) if a.startswith("FILE") else a for a in args]
    if command in ("animate", "report"):
        out = [] if "--out" in args else ["--out", tmp_path / "o" / "c.gif"]
        full = [command, run_dir, *out, *args]
    else:
        path = _write(tmp_path, text)
        full = [command, path, *args]
        if command == "tune":
            full += ["--out", tmp_path / "o", "--workers", "1"]
        if command == "analyze":
            full += ["--out", tmp_path / "o"]
    result, peak = _measured(full)
    line = one_error_line(result, code)
    if text is not None:
        assert line.startswith(f"Error: {tmp_path / 's.yaml'}: "), line
    for needle in needles:
        assert needle in line, (needle, line)
    assert peak < MEMORY_BUDGET, peak
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------
# Samples per plan: the bound of eq. rs_bound against rsplan's paths and real plans
# ---------------------------------------------------------------------------


def test_the_reeds_shepp_bounds_hold_for_random_poses():
    """rsplan's shortest path is never longer than the arc-tangent-arc bound, and a plan
    never lasts longer than the five-stretch bound of its length (with and without a
    steering rate limit), nor has the tracker more samples than the bound says."""
    rng = np.random.default_rng(24)
    R, L, dt = 4.6, 2.7, 0.05
    for _ in range(40):
        start = (*rng.uniform(-12, 12, 2), rng.uniform(-math.pi, math.pi))
        goal = (*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi))
        distance = math.dist(start[:2], goal[:2])
        length, _ = rs.shortest_path(start, goal, R)
        assert length <= rs.length_bound(distance, R)
        v, a = rng.uniform(0.3, 3.0), rng.uniform(0.2, 2.0)
        for rate in (None, math.radians(25)):
            plan = rs.plan(start, goal, R, v, a, dt, L, rate)
            dwell = math.pi / rate if rate else 0.0
            assert plan.duration <= rs.duration_bound(plan.length, v, a, dwell) + 1e-9
            bound = rs.duration_bound(rs.length_bound(distance, R), v, a, dwell)
            assert plan.duration <= bound
            p = tracker_array((0.5, 1.5, 2.0, 1.0, L), plan, dt)
            assert int(p[5]) <= plan_samples(bound, dt)


def test_the_plan_bound_takes_the_worst_of_every_sweep_and_plant():
    """The bound of a sweep is that of its slowest, least accelerating, finest-sampled,
    widest-turning values on the farthest start: the same as one spec of those values."""
    hook = CONTROLLERS["reeds_shepp"].plan_bound
    base = {p.name: (p.default,) for p in CONTROLLERS["reeds_shepp"].parameters}
    base["wheelbase"] = (2.7,)
    worst = dict(base, v_max=(0.5,), accel=(0.25,), plan_dt=(0.01,), radius_factor=(2.0,))
    swept = dict(base, v_max=(0.5, 1.5), accel=(0.25, 1.0), plan_dt=(0.01, 0.02),
                 radius_factor=(1.2, 2.0))
    plant = {"steer_limit": (math.radians(30), None), "accel_limit": (2.0, None),
             "steer_rate_limit": (None, 0.4)}
    one = {"steer_limit": (math.radians(30),), "steer_rate_limit": (0.4,)}
    assert hook(swept, plant, 9.0)[0] == hook(worst, one, 9.0)[0]
    # by hand: R = 2 x 2.7 / tan(30 deg), the path, five stretches, dwells of pi / 0.4
    radius = 2.0 * 2.7 / math.tan(math.radians(30))
    length = 9.0 + (2 + 4 * math.pi) * radius
    stretch = length / 5
    t_run = stretch / 0.5 + 0.5 / 0.25  # reaches v_max: 0.5^2 / 0.25 = 1 m < stretch
    assert hook(worst, one, 9.0)[0] == pytest.approx(5 * (t_run + math.pi / 0.4) / 0.01 + 2)


def test_a_spec_within_the_plan_limit_validates_and_a_raised_limit_lets_more_through(
        tmp_path):
    s = spec.loads_spec(RS.replace("EXTRA", "plan_dt: 0.02"))
    assert s.n_cases == 2
    with pytest.raises(spec.SpecError, match="max_plan_samples"):
        spec.loads_spec(RS.replace("EXTRA", "plan_dt: 1e-4"))
    raised = RS.replace("EXTRA", "plan_dt: 1e-4").replace(
        "cases:", "options: {max_plan_samples: 1000000, chunk_size: 1}\ncases:")
    assert spec.loads_spec(raised).n_cases == 2
    # a chunk's plans are in memory at once: chunk_size x samples per plan is bounded
    line = one_error_line(invoke("validate", _write(tmp_path, raised.replace(
        "chunk_size: 1", "chunk_size: 64"))))
    assert "options.chunk_size = 64: 64 plans of up to" in line and "5000000" in line


def test_a_tuned_range_is_bounded_at_its_worst_end():
    """A tune of reeds_shepp whose plan_dt range reaches 1e-9 is refused, naming the
    parameters; optimal's plans are bounded by its problem's T (200 s)."""
    text = TUNE.replace("parameters: {k1: {range: [0.1, 2]}, k2: 1.4, k3: 1.0, k4: 2.0}",
                        "controller: reeds_shepp\n  parameters: {plan_dt: {range: [1e-9, 0.1]}}")
    with pytest.raises(spec.SpecError, match=r"tune.parameters: a plan of reeds_shepp may "
                                             r"hold up to .* every plan_dt 1e-09 s"):
        spec.loads_tune_spec(text)
    assert spec.loads_tune_spec(text.replace("1e-9", "0.01")).bounds[0].low == 0.01
    opt = CONTROLLERS["optimal"]
    values = {"plan_dt": (1e-9, 0.02)}
    assert opt.plan_bound(values, {}, 10.0)[0] == pytest.approx(200.0 / 1e-9 + 2)


def test_a_candidates_scenarios_are_bounded_like_a_chunk():
    """A candidate simulates its training scenarios at once: 600 of 10,001 samples each
    are more than a chunk may hold; of 1,001 samples each they are not."""
    text = TUNE.replace("horizon: 1.0\ndt: 0.5", "horizon: 10.0\ndt: 0.001").replace(
        "x: [1.0, 2.0], y: 1.0", "x: {linspace: [1, 10, 300]}, y: [1.0, 2.0]")
    with pytest.raises(spec.SpecError, match=r"tune.starts: a candidate simulates its 600 "
                                             r"training scenarios at once: 6000600 samples"):
        spec.loads_tune_spec(text)
    assert len(spec.loads_tune_spec(text.replace("dt: 0.001", "dt: 0.01")).train) == 600


# ---------------------------------------------------------------------------
# animate: frames counted first, the last frame at the end, outputs checked first
# ---------------------------------------------------------------------------


def _frames(run_dir):
    run = rundir.open_run(run_dir)
    cases = run.cases.head(2)
    traj = rundir.read_trajectories(run, cases["case_id"], list(animation.REQUIRED_COLUMNS))
    return cases, traj


def test_the_last_frame_is_the_end_of_the_run(run_dir):
    """--speed 100 at 12 fps over 2 s: frames at 0 and 2 s (t_1 = 8.3 s is past the
    end); the drawn path ends at each trajectory's last sample and the clock says 2 s."""
    import matplotlib as mpl

    cases, traj = _frames(run_dir)
    with mpl.rc_context(STYLE):
        anim = animation.animate_cases(cases, traj, fps=12.0, speed=100.0, size=(320, 180))
        assert list(anim.times) == [0.0, 2.0]
        anim.draw_frame(anim.n_frames - 1)
    for cid in cases["case_id"]:
        last = traj[traj.case_id == cid].sort_values("t").iloc[-1]
        path = anim.fig.findobj(lambda a, c=cid: a.get_gid() == f"path:{c}")[0]
        np.testing.assert_allclose(path.get_xydata()[-1], [last["x"], last["y"]],
                                   atol=1e-12)
    clock = anim.fig.findobj(lambda a: a.get_gid() == "clock")[0]
    assert clock.get_text() == "t = 2.0 s"


def test_frame_times_end_on_the_run_and_count_without_allocating():
    assert list(frames.frame_times(2.0, 5.0, 4.0)) == pytest.approx([0, 0.8, 1.6, 2.0])
    assert list(frames.frame_times(2.0, 10.0, 1.0)) == pytest.approx(np.arange(21) / 10)
    assert frames.frame_count(15.0, 12.0, 1e-9) == math.ceil(15 * 12 / 1e-9) + 1
    assert frames.frame_count(1e300, 1e300, 1e-300) == 2**62


def test_ambiguous_and_unknown_case_prefixes_are_told_apart(run_dir, tmp_path):
    ids = list(pd.read_parquet(run_dir / rundir.CASES)["case_id"])
    firsts = [c[0] for c in ids]
    shared = next(c for c in firsts if firsts.count(c) > 1)  # 20 ids, 16 digits
    line = one_error_line(invoke("animate", run_dir, "--out", tmp_path / "c.gif", "--case",
                                 shared))
    matches = [i for i in ids if i.startswith(shared)]
    assert f'--case = "{shared}": ambiguous: the prefix of {len(matches)} cases: ' in line
    assert matches[0] in line
    line = one_error_line(invoke("animate", run_dir, "--out", tmp_path / "c.gif", "--case",
                                 "zz"))
    assert '--case = "zz": no such case' in line
    unique = next(i for i in ids if sum(j.startswith(i[:3]) for j in ids) == 1)
    r = invoke("animate", run_dir, "--out", tmp_path / "u.gif", "--case", unique[:3],
               "--size", "160x120", "--speed", "4")
    assert r.exit_code == 0, r.output


@pytest.fixture
def render_calls(monkeypatch):
    """Count the animations and report pages built (nothing may be drawn before an
    output is found unusable)."""
    calls = []
    real_anim, real_pages = animation.animate_cases, render.build_figures

    def anim(*a, **kw):
        calls.append("animate")
        return real_anim(*a, **kw)

    def pages(*a, **kw):
        calls.append("report")
        return real_pages(*a, **kw)

    monkeypatch.setattr(animation, "animate_cases", anim)
    monkeypatch.setattr(render, "build_figures", pages)
    return calls


def _read_only(monkeypatch, ro: Path):
    """The file system refuses to create anything under ``ro`` (EROFS; the suite may run
    as root, which ignores permission bits); an existing directory is still one."""
    real_open, real_mkdir = os.open, os.mkdir

    def refuse(path):
        if str(path).startswith(str(ro)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))

    def ro_open(path, flags, *a, **kw):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            refuse(path)
        return real_open(path, flags, *a, **kw)

    def ro_mkdir(path, *a, **kw):
        if Path(path).exists():
            raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(path))
        refuse(path)
        return real_mkdir(path, *a, **kw)

    monkeypatch.setattr(os, "open", ro_open)
    monkeypatch.setattr(os, "mkdir", ro_mkdir)


def test_a_read_only_out_is_refused_before_anything_is_drawn(run_dir, tmp_path, monkeypatch,
                                                             render_calls):
    ro = tmp_path / "ro"
    ro.mkdir()
    _read_only(monkeypatch, ro)
    line = one_error_line(invoke("animate", run_dir, "--out", ro / "c.gif"))
    assert line == f"Error: {ro}: cannot write into the folder of --out (Read-only file " \
                   "system)"
    line = one_error_line(invoke("animate", run_dir, "--out", ro / "sub" / "c.gif"))
    assert line == f"Error: {ro / 'sub'}: cannot create the folder of --out (Read-only " \
                   "file system)"
    line = one_error_line(invoke("report", run_dir, "--out", ro))
    assert line == f"Error: {ro}: cannot write into the report folder (Read-only file system)"
    assert render_calls == [] and list(ro.iterdir()) == []


def test_the_default_report_folder_of_a_read_only_run_says_how_to_write_elsewhere(
        run_dir, tmp_path, monkeypatch, render_calls):
    import shutil

    ro = tmp_path / "ro_run"
    shutil.copytree(run_dir, ro)
    _read_only(monkeypatch, ro)
    line = one_error_line(invoke("report", ro))
    assert line == (f"Error: {ro / 'report'}: cannot create the report folder (Read-only "
                    "file system); --out writes the report elsewhere")
    assert render_calls == []


def test_a_full_disk_while_the_clip_is_written_is_one_line_and_keeps_the_old_clip(
        run_dir, tmp_path, monkeypatch):
    out = tmp_path / "c.gif"
    out.write_bytes(b"an earlier clip")

    def full(self, *a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(Image.Image, "save", full)
    line = one_error_line(invoke("animate", run_dir, "--out", out, "--size", "160x120",
                                 "--speed", "4"), code=1)
    assert line == f"Error: {out}: cannot write (No space left on device); no clip written"
    assert out.read_bytes() == b"an earlier clip"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.gif"]  # no temporary


def test_a_full_disk_while_the_report_is_written_is_one_line_without_partial_files(
        small_run, tmp_path, monkeypatch):
    out = tmp_path / "rep"
    real = durable.atomic_write
    calls = []

    def full(path, write, durable=True):
        calls.append(Path(path))
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, write, durable)

    monkeypatch.setattr(durable, "atomic_write", full)
    line = one_error_line(invoke("report", small_run, "--out", out, "--format", "png"),
                          code=1)
    assert line == (f"Error: {calls[2]}: cannot write (No space left on device); the "
                    "report is incomplete; make room (or fix the file system) and run the "
                    "same command again")
    assert sorted(out.iterdir()) == sorted(calls[:2])  # complete files, no temporary
    for p in calls[:2]:
        with Image.open(p) as im:
            im.verify()


# ---------------------------------------------------------------------------
# report: the folder is the report's
# ---------------------------------------------------------------------------


def test_a_report_removes_an_earlier_reports_stale_pages_and_nothing_else(small_run,
                                                                          tmp_path):
    """The folder holds an earlier report of another run (its metrics.json, its map
    pages, a PDF, a tune's page); the new report (PNG only, a run without maps) removes
    those, keeps the files no report writes, and says so."""
    from bikepark.report.metrics import METRICS_SCHEMA, write_json
    from bikepark.report.pages import is_page_name
    from bikepark.report.tune import TUNE_PAGES

    out = tmp_path / "rep"
    out.mkdir()
    write_json({"schema": METRICS_SCHEMA, "run": "another"}, out / "metrics.json")
    stale = [out / "run_maps_t_park.png", out / "run_maps_peak_abs_steer.png",
             out / "analysis_rates.png", out / "report.pdf", out / "tune_pareto.png"]
    for p in stale:
        p.write_bytes(b"an earlier report's page")
    foreign = [out / "notes.txt", out / "holiday.png", out / "report.pdf.bak"]
    for p in foreign:
        p.write_text("not a report's")
    r = invoke("report", small_run, "--out", out, "--format", "png")
    assert r.exit_code == 0, r.output
    pages = [p.stem for p in out.glob("*.png") if p not in foreign]
    assert pages and all(is_page_name(name) for name in pages)
    assert not any(name.startswith("run_maps_") for name in pages)
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*(f"{name}.png" for name in pages), "metrics.json", *(p.name for p in foreign)])
    assert f"{len(pages)} pages, {len(pages) + 1} files" in r.stdout
    assert f"note: removed {len(stale)} file(s) of an earlier report in {out}" in r.stderr
    assert json.loads((out / "metrics.json").read_text())["run"] == "hostile"
    assert not any(is_page_name(name) for name in TUNE_PAGES)
    # a folder without a report's metrics.json is not a report's: nothing is removed
    other = tmp_path / "mine"
    other.mkdir()
    (other / "summary_old.png").write_bytes(b"x")
    (other / "run_maps_mine.png").write_bytes(b"x")
    assert not render.holds_report(other)
    assert [p.name for p in render.report_files(other)] == ["run_maps_mine.png"]


# ---------------------------------------------------------------------------
# stdout on a full device
# ---------------------------------------------------------------------------


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
@pytest.mark.parametrize("command", ["controllers", "validate", "run"])
def test_stdout_on_a_full_device_is_one_line_and_exit_1(tmp_path, command):
    path = _write(tmp_path, RUN.replace("linspace: [-2.0, 2.0, 5]", "linspace: [-2.0, 2.0, 1]"))
    args = {"controllers": [], "validate": [path],
            "run": [path, "--out", tmp_path / "r", "--workers", "1"]}[command]
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "bikepark", command, *map(str, args)],
                              env=ENV, stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=300)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines[-1] == "Error: stdout: cannot write (No space left on device)", proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr
    if command == "run":  # the results are complete and kept
        assert rundir.read_manifest(tmp_path / "r")["status"] == "complete"


# ---------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------


def test_values_are_written_as_a_spec_writes_them():
    assert short_repr((0.1, 0.0, 0.0, 0.0)) == "[0.1, 0, 0, 0]"
    assert short_repr([None, 0.5, None]) == "[null, 0.5, null]"
    assert short_repr({"rho": 0.1, "v": True}) == "{rho: 0.1, v: true}"
    assert short_repr(np.float64(1e-9)) == "1e-09"
    assert short_repr("x" * 200).startswith('"xxx') and len(short_repr("x" * 200)) < 80
    assert short_repr(list(range(100))) == "[0, 1, 2, 3, ...]"


def test_an_at_most_rule_is_stated_and_checked_as_written():
    p = Parameter("f", "-", "a factor", default=0.5, greater_than=0.0, at_most=1.0)
    assert p.rule() == "f > 0 and f <= 1"
    assert p.check(1.0) == 1.0
    with pytest.raises(ValueError, match=r"f = 1.5 violates f > 0 and f <= 1"):
        p.check(1.5)


def test_limit_factor_1_is_accepted_as_its_rule_says():
    pytest.importorskip("casadi")
    text = RS.replace("type: reeds_shepp, EXTRA", "type: optimal, limit_factor: LF")
    s = spec.loads_spec(text.replace("LF", "1"))
    assert {c.case.controller.limit_factor for c in spec.expand(s)} == {1.0}
    with pytest.raises(spec.SpecError) as err:
        spec.loads_spec(text.replace("LF", "1.0000005"))
    assert str(err.value).endswith("must satisfy limit_factor > 0 and limit_factor <= 1")


def test_a_complete_run_without_cases_parquet_says_what_is_missing(run_dir, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    (copy / rundir.CASES).unlink()
    line = one_error_line(invoke("report", copy))
    assert line == (f"Error: {copy / rundir.CASES} is missing, although the manifest says "
                    "the run is complete (the file was deleted or moved): run the same spec "
                    "into this directory again to write it from the kept chunks")
    r = invoke("run", _write(tmp_path, RUN), "--out", copy, "--workers", "1", "-q")
    assert r.exit_code == 0, r.output
    pd.testing.assert_frame_equal(pd.read_parquet(copy / rundir.CASES),
                                  pd.read_parquet(run_dir / rundir.CASES))


def test_the_resume_eta_counts_only_this_sessions_cases():
    """A resume with 60 of 100 cases reused: 10 cases in 5 s is 2 cases/s, so the 30
    left take 15 s (counting the reused ones would say 14 cases/s and 2 s)."""
    now = [0.0]
    buf = io.StringIO()
    show = RunProgress("lines", stream=buf, clock=lambda: now[0])
    show(ProgressEvent(60, 100, "cases"))
    now[0] = 5.0
    show(ProgressEvent(70, 100, "cases"))
    assert buf.getvalue().split() == ["[70/100]", "70.0%", "2.0", "cases/s", "ETA", "15s",
                                      "failed", "0"]


HEAD = """\
name: m
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 2.0
dt: 0.1
cases:
  g:
"""
GAINS = "    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}\n"
START = "    initial: {x: 0.0, y: 1.0, theta: 0.0, v: 0.0}\n"

#: (the group's lines, the key path, a word of the rule)
MESSAGES = [
    ("    gains: {k1: 0.6, k2: 1.0, k3: 1.0, k4: 2.0}\n" + START, "cases.g.gains.k2",
     "k2 > 1"),
    ("    gains: {k1: 0.6, k2: [1.4, 1.4], k3: 1.0, k4: 2.0}\n" + START, "cases.g.gains.k2",
     "distinct"),
    ("    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: true}\n" + START, "cases.g.gains.k4",
     "must be a number"),
    ("    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: null}\n" + START, "cases.g.gains.k4",
     "must be a number"),
    ("    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: [0.1, [1]]}\n" + START,
     "cases.g.gains.k4[1]", "must be a number"),
    (GAINS + "    initial: {x: {linspace: [0, 1, 2.5]}, y: 1.0, theta: 0.0, v: 0.0}\n",
     "cases.g.initial.x.linspace[2]", "integer"),
    (GAINS + "    initial: {x: {linspace: [0, 1]}, y: 1.0, theta: 0.0, v: 0.0}\n",
     "cases.g.initial.x.linspace", "[start, stop, num]"),
    (GAINS + START + "    plant: {steer_limit: {degrees: [null, 30, null]}}\n",
     "cases.g.plant.steer_limit", "distinct"),
    (GAINS + START + "    plant: {steer_limit: 0.5, steer_rate_limit: 0.4}\n",
     "cases.g.plant.steer_rate_limit", "needs a lag"),
    (GAINS + START + "    sensing: {noise: {x: 0.1}}\n", "cases.g.sensing.noise",
     "needs sampled control"),
    (GAINS + START + "    sensing: {sample_time: 0.02, seed: [1, 1.5]}\n",
     "cases.g.sensing.seed", "integer"),
    (GAINS + START + "    park_tolerance: {rho: [0.1, -1]}\n", "cases.g.park_tolerance.rho",
     "rho > 0"),
    (GAINS + START + "    park_tolerance: {theta: {degrees: -1}, v: 0.1}\n",
     "cases.g.park_tolerance.theta", "theta > 0"),
    ("    controller: {type: aicardi, k: [1, 0]}\n" + START, "cases.g.controller.k", "k > 0"),
    ("    controller: {type: reeds_shepp, radius_factor: 0.5}\n" + START,
     "cases.g.controller.radius_factor", "radius_factor >= 1"),
    ("    controller: {type: optimal, limit_factor: 1.5}\n" + START,
     "cases.g.controller.limit_factor", "limit_factor <= 1"),
    (GAINS + START + "    target: {x: 0.0, y: 0.0, theta: [0.0, 1.0]}\n",
     "cases.g.target.theta", "must be a number"),
    (GAINS + START + "    horizon: [2.0]\n", "cases.g.horizon", "must be a number"),
    (GAINS + START + "    dt: 0.3\n", "cases.g.dt", "multiple of dt"),
]


@pytest.mark.parametrize(("group", "path", "rule"), MESSAGES, ids=[m[1] for m in MESSAGES])
def test_every_spec_error_names_the_file_the_key_and_the_rule(tmp_path, group, path, rule):
    """A broad sweep of refused specs: one line, the file first, the key path, the rule,
    no Python repr."""
    if "optimal" in group:
        pytest.importorskip("casadi")
    p = _write(tmp_path, HEAD + group)
    message = one_error_line(invoke("validate", p))
    assert message.startswith(f"Error: {p}: {path}"), message
    assert rule in message, message
