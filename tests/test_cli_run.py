"""`bikepark run` and `bikepark validate`: exit codes, one-line errors, and resume after
kill -9 and Ctrl-C of a real subprocess (kill times decided from the files, not a clock)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from bikepark.cli import main
from bikepark.experiment import runner, spec
from bikepark.iotools import rundir as store

ROOT = Path(__file__).resolve().parents[1]

SMALL = """\
name: small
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

# 100 cases of 0.5 s at dt = 0.1 s in 50 chunks of 2: a few seconds of work.
MANY = """\
name: many
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 0.5
dt: 0.1
options: {engine: scipy, chunk_size: 2}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial:
      x: {linspace: [-1.0, 1.0, 10]}
      y: {linspace: [0.5, 1.5, 5]}
      theta: [0.0, 0.5]
      v: 0.0
"""
N_CHUNKS = 50


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(result) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    return lines[0]


@pytest.fixture()
def small(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    return p


def test_validate_counts():
    r = invoke("validate", ROOT / "experiments" / "grid.yaml")
    assert r.exit_code == 0, r.output
    assert "expands to 2704 cases (forward: 1352, reverse: 1352)" in r.stdout
    r = invoke("validate", ROOT / "experiments" / "paper.yaml")
    assert "expands to 4 cases" in r.stdout


@pytest.mark.parametrize("command", ["validate", "run"])
def test_missing_file(command, tmp_path):
    line = one_error_line(invoke(command, tmp_path / "nope.yaml"))
    assert line == f"Error: {tmp_path / 'nope.yaml'}: no such file"


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("old,new,expect", [
    ("k2: 1.4", "k2: 0.5", "cases.g.gains.k2 = 0.5: must satisfy k2 > 1"),
    ("gains:", "gain:", "cases.g.gain: unknown key; did you mean 'gains'?"),
    ("dt: 0.1", "dt: [0.1", "YAML syntax error"),
    ("horizon: 1.0", "horizon: .inf", "horizon = inf: must be finite"),
])
def test_bad_spec_one_line_exit_2(command, old, new, expect, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(SMALL.replace(old, new, 1))
    line = one_error_line(invoke(command, p, "--out", tmp_path / "out") if command == "run"
                          else invoke(command, p))
    assert line.startswith(f"Error: {p}")
    assert expect in line
    assert not (tmp_path / "out").exists()  # nothing else happened


def test_run_small_and_summary(small, tmp_path):
    out = tmp_path / "out"
    r = invoke("run", small, "--out", out, "--workers", "1")
    assert r.exit_code == 0, r.output
    assert "4 cases: 4 ok (0 parked, 4 not parked, 0 diverged), 0 failed, 0 excluded" in r.stdout
    assert str(out / "cases.parquet") in r.stdout
    assert "[4/4] 100.0%" in r.stderr  # not a terminal: line progress
    assert len(pd.read_parquet(out / "cases.parquet")) == 4
    r = invoke("run", small, "--out", out, "--workers", "1", "--quiet")
    assert r.exit_code == 0 and r.stdout == "" and r.stderr == ""


def test_run_refuses_other_spec(small, tmp_path):
    out = tmp_path / "out"
    assert invoke("run", small, "--out", out, "-q", "--workers", "1").exit_code == 0
    other = tmp_path / "other.yaml"
    other.write_text(SMALL.replace("k4: 2.0", "k4: 3.0"))
    line = one_error_line(invoke("run", other, "--out", out, "--workers", "1"))
    assert "holds a run of a different spec" in line and "--force" in line
    r = invoke("run", other, "--out", out, "--workers", "1", "--force", "-q")
    assert r.exit_code == 0
    assert (pd.read_parquet(out / "cases.parquet").k4 == 3.0).all()


def test_another_engine_without_a_manifest_is_one_line(small, tmp_path):
    """The manifest deleted, --engine numba over the scipy run's chunks: exit 2, one line
    naming a part and both engines (its chunks were reused as numba's before)."""
    out = tmp_path / "out"
    assert invoke("run", small, "--out", out, "-q", "--workers", "1").exit_code == 0
    (out / store.MANIFEST).unlink()
    line = one_error_line(invoke("run", small, "--out", out, "--workers", "1",
                                 "--engine", "numba"))
    assert line.startswith(f"Error: {out / store.CHUNKS}/summary-0000"), line
    assert "engine scipy, method DOP853, not spec_hash" in line
    assert "engine numba, method Tsit5; use --force" in line


def test_engine_option(small, tmp_path):
    r = invoke("run", small, "--out", tmp_path / "o", "--engine", "nosuch")
    assert r.exit_code == 2 and "nosuch" in r.stderr
    r = invoke("run", small, "--out", tmp_path / "o", "--engine", "scipy", "--workers", "1",
               "-q", "--no-trajectories")
    assert r.exit_code == 0
    m = store.read_manifest(tmp_path / "o")
    assert m["spec"]["options"]["engine"] == "scipy" and m["trajectories"] is False


def test_default_out_dir(small, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = invoke("run", small, "--workers", "1", "-q")
    assert r.exit_code == 0
    assert (tmp_path / "runs" / "small" / "cases.parquet").exists()


# ---------------------------------------------------------------------------
# kill -9 and Ctrl-C of a real subprocess, then resume
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def many(tmp_path_factory):
    d = tmp_path_factory.mktemp("many")
    p = d / "many.yaml"
    p.write_text(MANY)
    ref = d / "reference"
    result = runner.run(spec.load_spec(p), ref, workers=1)
    assert result.chunks_total == N_CHUNKS
    return p, ref


def _start(spec_path, out, workers=2):
    return subprocess.Popen(
        [sys.executable, "-m", "bikepark", "run", str(spec_path), "--out", str(out),
         "--workers", str(workers)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,  # its own process group: we signal parent and workers
        # a background shell may have set SIGINT to ignored; Python then keeps it ignored
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _wait_for_some_chunks(proc, out, deadline_s=120.0):
    """Poll the run directory until at least one chunk is complete."""
    t_end = time.monotonic() + deadline_s
    while time.monotonic() < t_end:
        chunks = out / store.CHUNKS
        if chunks.is_dir() and any(chunks.glob("summary-*.parquet")):
            return
        if proc.poll() is not None:
            pytest.fail(f"run ended before any chunk completed: {proc.communicate()}")
        time.sleep(0.005)
    pytest.fail("no chunk completed")


def _done(out):
    return len(list((out / store.CHUNKS).glob("summary-*.parquet")))


def assert_equal_runs(a, b):
    pd.testing.assert_frame_equal(pd.read_parquet(a / store.CASES),
                                  pd.read_parquet(b / store.CASES))
    pd.testing.assert_frame_equal(pd.read_parquet(a / store.TRAJECTORIES),
                                  pd.read_parquet(b / store.TRAJECTORIES))


def _resume(spec_path, out):
    r = subprocess.run([sys.executable, "-m", "bikepark", "run", str(spec_path), "--out",
                        str(out), "--workers", "2"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return r


@pytest.mark.slow
def test_resume_after_kill_9(many, tmp_path):
    spec_path, ref = many
    out = tmp_path / "killed"
    proc = _start(spec_path, out)
    _wait_for_some_chunks(proc, out)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = _done(out)
    assert 1 <= done < N_CHUNKS, done  # really interrupted mid-run
    assert not (out / store.CASES).exists()
    assert store.read_manifest(out)["status"] == "running"
    r = _resume(spec_path, out)
    assert f"({done} of {N_CHUNKS} chunks reused" in r.stdout
    assert_equal_runs(ref, out)
    leftovers = [p for p in out.rglob(".*") if p.is_file() and p.name.endswith(".tmp")]
    assert leftovers == []


@pytest.mark.slow
def test_ctrl_c_exits_130_and_resumes(many, tmp_path):
    spec_path, ref = many
    out = tmp_path / "interrupted"
    proc = _start(spec_path, out)
    _wait_for_some_chunks(proc, out)
    os.killpg(proc.pid, signal.SIGINT)  # like Ctrl-C on a terminal: the whole group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "run the same command again to resume" in stderr
    done = _done(out)
    assert 1 <= done < N_CHUNKS
    _resume(spec_path, out)
    assert_equal_runs(ref, out)
