"""Signals stop runs and tunes whatever runs inside (CasADi's IPOPT swallows the
``KeyboardInterrupt`` of Python's handler), and a spec of two million cases is
interrupted and resumed at the cost of its chunks on disk, never of its cases
(docs/robustness.md).

Signals use real subprocesses (``python -m bikepark`` with this checkout on
``PYTHONPATH``) in their own process group; when to signal is decided from the files,
never from a clock, and a deadline only bounds a hang.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import redirect_stderr
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import DATA

from bikepark import interrupts
from bikepark.cli import main
from bikepark.experiment import spec
from bikepark.experiment.workdir import identity
from bikepark.iotools import rundir
from bikepark.iotools.schema import FORMAT, chunk_identity

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
#: Bound on how long a stopped command may take to exit [s]: a hang, not a timing.
DEADLINE = 60.0

pytest.importorskip("casadi")

# 16 cases of the time-optimal baseline in 16 chunks: each case is three IPOPT solves
# (most of its time: the numba engine simulates its 10 s in a blink).
OPTIMAL = """\
name: opt
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 10.0
dt: 0.1
options: {chunk_size: 1}
cases:
  g:
    controller: {type: optimal, n_intervals: 100}
    initial: {x: {linspace: [-6.0, -3.0, 8]}, y: [1.0, 2.0], theta: 0.0, v: 0.0}
"""
N_OPTIMAL = 16
#: How long after a chunk (a generation) is stored the signal comes [s]: not a timing of
#: the test, which holds wherever the signal lands; it aims the signal into the next
#: case's IPOPT solves, where CasADi swallowed it (the run then went on to the end).
AIM = 0.05

# An integer parameter of the optimal baseline tuned over one scenario (tests/data).
OPTIMAL_TUNE = (DATA / "optimal_tune.yaml").read_text()

# Two million cases (1000 x 1000 x 2 starts) of 3 samples each, in 31,250 chunks of 64.
BIG = """\
name: big
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 0.2
dt: 0.1
options: {engine: scipy}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial:
      x: {linspace: [-2.0, 2.0, 1000]}
      y: {linspace: [0.5, 1.5, 1000]}
      theta: [0.0, 0.5]
      v: 0.0
"""
N_BIG, BIG_CHUNKS, BIG_CHUNK = 2_000_000, 31_250, 64


class _Command:
    """``python -m bikepark ARGS`` in its own process group (parent and workers), its
    stderr read line by line as it comes."""

    def __init__(self, *args):
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "bikepark", *map(str, args)], env=ENV,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
            start_new_session=True,
            # a background shell may have set SIGINT to ignored; Python then keeps it so
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.stderr: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.stderr.append(line)

    def stop_when(self, ready, signum, what: str, aim: float = 0.0) -> list[str]:
        """Send ``signum`` to the group ``aim`` seconds after ``ready()`` holds; return
        the stderr lines after the command exited (within the deadline)."""
        t_end = time.monotonic() + 180.0
        try:
            while not ready():
                if self.proc.poll() is not None:
                    pytest.fail(f"it ended before {what}: {''.join(self.stderr)}")
                if time.monotonic() > t_end:
                    pytest.fail(f"no {what} within 180 s")
                time.sleep(0.005)
            time.sleep(aim)
            os.killpg(self.proc.pid, signum)
            self.proc.wait(timeout=DEADLINE)
            self._reader.join(timeout=DEADLINE)
            return [ln for ln in self.stderr if ln.strip()]
        finally:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()

    @property
    def returncode(self) -> int:
        return self.proc.returncode


def _count(directory: Path, pattern: str) -> int:
    return len(list(directory.glob(pattern))) if directory.is_dir() else 0


def _files(directory: Path, pattern: str, n: int):
    """``ready`` once ``n`` files of ``pattern`` are in ``directory``."""
    return lambda: _count(directory, pattern) >= n


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


# ---------------------------------------------------------------------------
# The record: a signal a library swallowed is raised again
# ---------------------------------------------------------------------------


def test_a_swallowed_signal_is_raised_again_until_the_end(capsys):
    """A library that catches the KeyboardInterrupt of the handler (as CasADi does inside
    IPOPT) cannot make the signal vanish: check() raises it again, each time, until the
    outermost stopping_on_signals ends and the previous handler is back."""
    before = signal.getsignal(signal.SIGTERM)
    with interrupts.stopping_on_signals():
        interrupts.check()  # nothing recorded yet
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # the handler runs at the next bytecode; never gets here
            pytest.fail("the handler did not raise")
        except KeyboardInterrupt:
            pass  # swallowed
        assert interrupts.received() == signal.SIGTERM
        for _ in range(2):
            with pytest.raises(KeyboardInterrupt):
                interrupts.check()
    assert signal.getsignal(signal.SIGTERM) is before
    assert interrupts.received() is None
    interrupts.check()


def test_native_call_drops_what_the_library_wrote_of_the_swallowed_interrupt():
    """Inside native_call, what is written to stderr is passed on afterwards; once a
    signal came it is dropped (the library's note of the interrupt) and the interrupt is
    raised."""
    out = io.StringIO()
    with redirect_stderr(out):
        with interrupts.stopping_on_signals():
            with interrupts.native_call():
                sys.stderr.write("a warning\n")
            assert out.getvalue() == "a warning\n"
            with pytest.raises(KeyboardInterrupt):
                with interrupts.native_call():
                    try:
                        os.kill(os.getpid(), signal.SIGINT)
                        time.sleep(1.0)
                    except KeyboardInterrupt:
                        sys.stderr.write('WARNING("KeyboardInterruptException")\n')
    assert out.getvalue() == "a warning\n"


# ---------------------------------------------------------------------------
# CasADi inside: run and tune stop on SIGINT, SIGTERM, SIGHUP
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def optimal_spec(tmp_path_factory):
    path = tmp_path_factory.mktemp("optimal") / "opt.yaml"
    path.write_text(OPTIMAL)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("workers,signum", [(1, signal.SIGTERM), (1, signal.SIGINT),
                                            (2, signal.SIGHUP)])
def test_a_run_of_the_optimal_baseline_stops_on_a_signal(optimal_spec, tmp_path, workers,
                                                         signum):
    """The signal comes once the first chunk is stored, while IPOPT solves the next: the
    run exits 130 with the one documented line (no CasADi warning), keeps what it stored
    and stops long before its 16 chunks are done."""
    out = tmp_path / "r"
    run = _Command("run", optimal_spec, "--out", out, "--workers", workers, "-q")
    stderr = run.stop_when(_files(out / rundir.CHUNKS, "summary-*.parquet", 1), signum,
                           "a chunk", AIM)
    assert run.returncode == 130, stderr
    kept = _count(out / rundir.CHUNKS, "summary-*.parquet")
    assert stderr == [f"interrupted: {kept} of {N_OPTIMAL} chunks are complete and kept in "
                      f"{out}; run the same command again to resume\n"]
    assert 1 <= kept < N_OPTIMAL
    s = spec.load_spec(optimal_spec)
    ident = identity(FORMAT, s.hash, s.options)
    assert all(rundir.chunk_done(out, i, True, chunk_identity(ident, i, 1))
               for i in rundir.present_chunks(out))


@pytest.mark.slow
def test_a_tune_of_the_optimal_baseline_stops_on_ctrl_c(tmp_path):
    path = tmp_path / "tune.yaml"
    path.write_text(OPTIMAL_TUNE.replace("generations: 1", "generations: 30").replace(
        "n_intervals: {range: [10, 20]}",
        "limit_factor: {range: [0.5, 0.9]}\n    n_intervals: 100"))
    out = tmp_path / "t"
    tune = _Command("tune", path, "--out", out, "--workers", 1, "-q")
    stderr = tune.stop_when(_files(out / rundir.GENERATIONS, "gen-*.parquet", 1),
                            signal.SIGINT, "a generation", AIM)
    assert tune.returncode == 130, stderr
    kept = _count(out / rundir.GENERATIONS, "gen-*.parquet")
    assert 1 <= kept < 31
    assert stderr == [f"interrupted: {kept} generation(s) are complete and kept in {out}; "
                      "run the same command again to resume\n"]


# ---------------------------------------------------------------------------
# Two million cases: interrupt and resume cost the chunks on disk
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_two_million_cases_stop_and_resume_at_the_cost_of_their_chunks(tmp_path):
    """Ctrl-C after the first chunk: the line, exit 130, within the deadline (counting
    the kept chunks rebuilt all 2,000,000 cases before). The resume's first progress line
    counts the reused chunks, the first one it computes is there, and SIGTERM then stops
    it the same way (the resume's scan rebuilt every case before)."""
    path = tmp_path / "big.yaml"
    path.write_text(BIG)
    out = tmp_path / "r"
    chunks = out / rundir.CHUNKS
    first = _Command("run", path, "--out", out, "--workers", 1, "-q")
    stderr = first.stop_when(_files(chunks, "summary-*.parquet", 1), signal.SIGINT, "a chunk")
    assert first.returncode == 130, stderr
    kept = _count(chunks, "summary-*.parquet")
    assert stderr == [f"interrupted: {kept} of {BIG_CHUNKS} chunks are complete and kept in "
                      f"{out}; run the same command again to resume\n"]

    resume = _Command("run", path, "--out", out, "--workers", 1)
    stderr = resume.stop_when(lambda: resume.stderr, signal.SIGTERM, "a progress line")
    assert resume.returncode == 130, stderr
    assert stderr[0].startswith(f"[{(kept + 1) * BIG_CHUNK}/{N_BIG}] ")
    now = _count(chunks, "summary-*.parquet")
    assert now > kept
    assert stderr[1:] == [f"interrupted: {now} of {BIG_CHUNKS} chunks are complete and kept "
                          f"in {out}; run the same command again to resume\n"]
    s = spec.load_spec(path)
    ident = identity(FORMAT, s.hash, s.options)
    assert all(rundir.chunk_done(out, i, True, chunk_identity(ident, i, BIG_CHUNK))
               for i in rundir.present_chunks(out))


def test_ctrl_c_while_the_parts_are_checked_is_the_line_not_aborted(small_spec_file,
                                                                    tmp_path, monkeypatch):
    """Ctrl-C during the resume's scan of the parts: the documented line and exit 130
    (click printed 'Aborted!' and exited 1 before), every part kept."""
    out = tmp_path / "r"
    first = CliRunner().invoke(main, ["run", str(small_spec_file), "--out", str(out),
                                      "--workers", "1", "-q"])
    assert first.exit_code == 0, first.output
    (out / rundir.MANIFEST).unlink()
    (out / rundir.CASES).unlink()

    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(rundir, "scan_chunks", interrupted)
    r = CliRunner().invoke(main, ["run", str(small_spec_file), "--out", str(out),
                                  "--workers", "1", "-q"])
    assert r.exit_code == 130, r.output
    assert _lines(r.stderr) == [f"interrupted: 1 of 1 chunks are complete and kept in {out}; "
                                "run the same command again to resume"]
    assert rundir.summary_parts(out)


def test_ctrl_c_while_the_spec_is_read_is_one_line(small_spec_file, monkeypatch):
    def interrupted(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(spec, "load_spec", interrupted)
    r = CliRunner().invoke(main, ["run", str(small_spec_file), "-q"])
    assert r.exit_code == 130, r.output
    assert _lines(r.stderr) == [f"interrupted: before the run of {small_spec_file} started; "
                                "nothing was written"]
