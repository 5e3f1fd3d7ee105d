"""`bikepark run` and `bikepark validate`: exit codes, one-line errors, and resume after
Ctrl-C of a real subprocess (the signal's time decided from the files, not a clock; kill -9
is tests/test_stress.py's)."""

from __future__ import annotations

import os
import signal

import pandas as pd
import pytest
from conftest import (
    N_MANY,
    ROOT,
    SCIPY_PAIRS,
    assert_equal_runs,
    complete_chunks,
    invoke,
    one_error_line,
    paper_law_spec,
    run_bikepark,
    start_python,
    wait_for_a_chunk,
)

from bikepark.iotools import rundir as store

SMALL = paper_law_spec("small", "{x: [0.0, 1.0], y: [1.0, -1.0], theta: 0.0, v: 0.0}",
                       options=SCIPY_PAIRS)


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
# Ctrl-C of a real subprocess, then resume
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_ctrl_c_exits_130_and_resumes(many, tmp_path):
    spec_path, ref = many
    out = tmp_path / "interrupted"
    proc = start_python("-m", "bikepark", "run", spec_path, "--out", out, "--workers", "2")
    wait_for_a_chunk(proc, out)
    os.killpg(proc.pid, signal.SIGINT)  # like Ctrl-C on a terminal: the whole group
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    assert "run the same command again to resume" in stderr
    done = complete_chunks(out)
    assert 1 <= done < N_MANY
    r = run_bikepark("run", spec_path, "--out", out, "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert f"({done} of {N_MANY} chunks reused" in r.stdout
    assert_equal_runs(ref, out)
