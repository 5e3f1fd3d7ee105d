"""The Dask executor: a LocalCluster run equals a serial run (tables and bytes), a worker
killed mid-run costs only recomputation, Ctrl-C keeps completed chunks, the missing extra
is one line. One 2-worker LocalCluster (1 thread each) is shared by the module."""

from __future__ import annotations

import filecmp
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import (
    DATA,
    MIXED,
    N_MIXED,
    assert_equal_runs,
    complete_chunks,
    invoke,
    one_error_line,
    one_line,
    read_run,
    run_python,
    start_python,
    wait_for_a_chunk,
)
from conftest import MANY as SUITE_MANY

from bikepark.experiment import runner, spec
from bikepark.experiment.workdir import identity
from bikepark.iotools import rundir as store
from bikepark.iotools.schema import FORMAT, MEASURED_COLUMNS, cases_schema, stored_columns

distributed = pytest.importorskip("distributed")

from bikepark.experiment.executors import dask as executor_dask  # noqa: E402 (after the importorskip)

# The suite's MANY (conftest.py) at T = 2 s and 80 cases in 40 chunks of 2: long enough that
# a worker is busy with a chunk when it is killed.
MANY = (SUITE_MANY.replace("name: many", "name: daskmany").replace("horizon: 0.5", "horizon: 2.0")
        .replace("[-1.0, 1.0, 10]", "[-2.0, 2.0, 10]").replace("[0.5, 1.5, 5]", "[0.5, 1.5, 4]"))
MANY_CHUNKS = 40


def assert_same_files(a, b):
    """Every Parquet file of run ``a`` exists in ``b`` with the same bytes, and nothing else
    (no temporaries) is in ``b``."""
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.suffix != ".json")
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.suffix != ".json")
    assert fa == fb
    for rel in fa:
        if rel.name == store.TIMINGS or rel.parts[0] == store.CHUNKS:
            # wall-clock columns differ from run to run; all the others must not
            ta = pq.read_table(a / rel).drop_columns(list(MEASURED_COLUMNS))
            tb = pq.read_table(b / rel).drop_columns(list(MEASURED_COLUMNS))
            assert ta.schema.equals(tb.schema), rel
            pd.testing.assert_frame_equal(ta.to_pandas(), tb.to_pandas(), obj=str(rel))
            continue
        assert filecmp.cmp(a / rel, b / rel, shallow=False), rel


@pytest.fixture(scope="module")
def specs(tmp_path_factory):
    d = tmp_path_factory.mktemp("specs")
    (d / "run.yaml").write_text(MIXED)
    (d / "many.yaml").write_text(MANY)
    return d / "run.yaml", d / "many.yaml"


@pytest.fixture(scope="module")
def serial_many(tmp_path_factory, specs):
    """The reference run of MANY with ``--workers 1`` (in-process)."""
    out = tmp_path_factory.mktemp("serial") / "many"
    runner.run(spec.load_spec(specs[1]), out, workers=1)
    return out


@pytest.fixture(scope="module")
def cluster():
    import logging

    cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  silence_logs=logging.ERROR)
    client = distributed.Client(cl, set_as_default=False)
    yield cl, client
    client.close()
    cl.close()


# ---------------------------------------------------------------------------
# Equal to the serial run
# ---------------------------------------------------------------------------


def test_cli_local_cluster_equals_serial(specs, serial, tmp_path):
    """``--executor dask`` without --scheduler: bikepark's own LocalCluster of 2 workers."""
    out = tmp_path / "dask"
    r = invoke("run", specs[0], "--out", out, "--executor", "dask", "--workers", "2")
    assert r.exit_code == 0, r.output
    assert "13 cases: 9 ok (1 parked, 8 not parked, 0 diverged), 1 failed, 3 excluded" in r.stdout
    assert_equal_runs(serial[0], out)
    assert_same_files(serial[0], out)  # byte for byte, and no temporaries
    session = store.read_manifest(out)["sessions"][-1]
    assert session["executor"] == "DaskExecutor" and session["workers"] == 2
    assert session["chunks_computed"] == N_MIXED


def test_cli_scheduler_address_equals_serial(specs, serial, cluster, tmp_path):
    cl, _ = cluster
    assert cl.scheduler_address.startswith("tcp://127.0.0.1:")
    out = tmp_path / "remote"
    r = invoke("run", specs[0], "--out", out, "--executor", "dask", "--scheduler",
               cl.scheduler_address, "-q")
    assert r.exit_code == 0, r.output
    assert_equal_runs(serial[0], out)
    assert_same_files(serial[0], out)
    # resume through the cluster: a missing chunk is recomputed, the others reused
    store.summary_path(out, 2).unlink()
    (out / store.CASES).unlink()
    r = invoke("run", specs[0], "--out", out, "--executor", "dask", "--scheduler",
               cl.scheduler_address)
    assert r.exit_code == 0, r.output
    assert f"({N_MIXED - 1} of {N_MIXED} chunks reused" in r.stdout
    assert_same_files(serial[0], out)


def test_everything_reused_starts_no_cluster(specs, serial, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(serial[0], out)
    ex = executor_dask.DaskExecutor(scheduler="tcp://127.0.0.1:1")  # nothing listens there
    r = runner.run(spec.load_spec(specs[0]), out, executor=ex)
    assert (r.chunks_computed, r.chunks_reused) == (0, N_MIXED)


def test_chunk_key_deterministic_and_distinct(specs):
    s = spec.load_spec(specs[0])
    n = s.n_chunks()
    schema = cases_schema([g.case_at(0) for g in s.groups])

    def task(i, out="/r", engine="scipy"):
        t = s.with_options(engine=engine)
        return runner.ChunkTask(i, t, out, True, stored_columns(None, False), schema,
                                identity(FORMAT, t.hash, t.options))

    keys = [executor_dask.chunk_key(task(i)) for i in range(n)]
    assert keys == [executor_dask.chunk_key(task(i)) for i in range(n)]
    assert len(set(keys)) == n
    assert keys[1].startswith("bikepark-chunk-") and keys[1].endswith("-000001")
    assert executor_dask.chunk_key(task(1, out="/other")) != keys[1]
    assert executor_dask.chunk_key(task(1, engine="numba")) != keys[1]


# ---------------------------------------------------------------------------
# Ctrl-C and a lost worker
# ---------------------------------------------------------------------------


def _bikepark_keys(client):
    def keys(dask_scheduler):
        return [str(k) for k in dask_scheduler.tasks if str(k).startswith("bikepark-")]

    return client.run_on_scheduler(keys)


def test_interrupt_cancels_and_keeps_completed_chunks(specs, serial_many, cluster, tmp_path):
    _, client = cluster
    s = spec.load_spec(specs[1])
    out = tmp_path / "interrupted"
    calls = []

    def interrupt_on_second(event):
        if event.info is None:
            return  # the start
        calls.append(event.info.index)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as if Ctrl-C arrived while showing progress

    ex = executor_dask.DaskExecutor(client=client)
    with pytest.raises(runner.RunInterrupted, match="run the same command again") as info:
        runner.run(s, out, executor=ex, progress=interrupt_on_second)
    # exactly the chunks handed to the runner are on disk: the client writes before yielding
    assert info.value.done == 2
    assert sorted(int(p.stem[-6:]) for p in (out / store.CHUNKS).glob("summary-*")) \
        == sorted(calls)
    assert store.read_manifest(out)["status"] == "running"
    deadline = time.monotonic() + 30
    while _bikepark_keys(client) and time.monotonic() < deadline:  # cancellation is async
        time.sleep(0.05)
    assert _bikepark_keys(client) == []  # nothing left running or held on the cluster
    r = runner.run(s, out, executor=ex)
    assert (r.chunks_computed, r.chunks_reused) == (MANY_CHUNKS - 2, 2)
    assert_equal_runs(serial_many, out)
    assert_same_files(serial_many, out)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGHUP])
def test_ctrl_c_of_cli_exits_130_quietly_and_resumes(specs, serial_many, cluster, tmp_path,
                                                     signum):
    """SIGINT (a terminal's Ctrl-C) or SIGHUP (a closed terminal) to the whole process
    group once a chunk is on disk: exit 130 with one message and no tracebacks, of the
    workers or of multiprocessing's resource tracker (which SIGHUP killed); the resume
    equals the serial run."""
    out = tmp_path / "ctrl-c"
    proc = start_python("-m", "bikepark", "run", specs[1], "--out", out, "--executor", "dask",
                        "--workers", "2")
    wait_for_a_chunk(proc, out)
    os.killpg(proc.pid, signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.strip().splitlines()[-1].endswith("run the same command again to resume")
    done = complete_chunks(out)
    assert 1 <= done < MANY_CHUNKS
    r = runner.run(spec.load_spec(specs[1]), out,
                   executor=executor_dask.DaskExecutor(client=cluster[1]))
    assert r.chunks_reused == done
    assert_same_files(serial_many, out)


# A tune of k1 over two starts of the paper's loop (15 candidates, numba engine).
TUNE = (DATA / "dask_tune.yaml").read_text()


def test_cli_tune_on_the_cluster_equals_one_worker(cluster, tmp_path):
    """``tune --executor dask --scheduler``: every generation's candidates on the cluster
    (one connection for the whole tune), tuning.parquet and comparison.parquet byte for
    byte those of ``--workers 1``, nothing left on the cluster."""
    cl, client = cluster
    path = tmp_path / "tune.yaml"
    path.write_text(TUNE)
    one = invoke("tune", path, "--out", tmp_path / "one", "--workers", "1", "-q")
    assert one.exit_code == 0, one.output
    r = invoke("tune", path, "--out", tmp_path / "dask", "--executor", "dask", "--scheduler",
               cl.scheduler_address, "-q")
    assert r.exit_code == 0, r.output
    for name in (store.TUNING, store.COMPARISON):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "one" / name).read_bytes()
    assert pq.read_table(tmp_path / "one" / store.TUNING).num_rows == 15

    def candidates_run(dask_scheduler):
        prefix = dask_scheduler.task_prefixes.get("bikepark-task")
        return 0 if prefix is None else sum(prefix.state_counts.values())

    assert client.run_on_scheduler(candidates_run) >= 15 + 3  # the candidates, the comparison
    assert _bikepark_keys(client) == []
    line = one_error_line(invoke("tune", path, "--out", tmp_path / "x", "--scheduler",
                                 cl.scheduler_address))
    assert line == f"Error: --scheduler {cl.scheduler_address}: needs --executor dask"


def test_worker_killed_mid_run(specs, serial_many, cluster, tmp_path):
    """Kill (SIGKILL) a worker that is computing a chunk once some chunks are on disk; the
    run completes with the tables of the ``--workers 1`` run, nothing duplicated or missing.
    Last in the module: the cluster's nanny restarts the killed worker."""
    _, client = cluster
    client.wait_for_workers(2)
    s = spec.load_spec(specs[1])
    out = tmp_path / "killed"
    killed = {}
    def kill_once_chunks_exist(event):
        done = list((out / store.CHUNKS).glob("summary-*.parquet"))
        processing = {w: ks for w, ks in client.processing().items() if ks}
        if not killed and len(done) >= 2 and processing:
            pids = client.run(os.getpid)
            worker = sorted(processing)[0]
            killed.update(worker=worker, pid=pids[worker], keys=list(processing[worker]),
                          done=len(done))
            os.kill(pids[worker], signal.SIGKILL)

    r = runner.run(s, out, executor=executor_dask.DaskExecutor(client=client),
                   progress=kill_once_chunks_exist)
    assert killed, "no worker was killed"
    assert 2 <= killed["done"] < MANY_CHUNKS and killed["keys"]  # really mid-run, busy
    assert killed["pid"] not in client.run(os.getpid).values()  # that process is gone
    assert r.chunks_computed == r.chunks_total == MANY_CHUNKS
    assert_equal_runs(serial_many, out)
    assert_same_files(serial_many, out)
    _, traj = read_run(out)
    n_samples = 21
    assert (traj.groupby("case_id").size() == n_samples).all()  # no duplicated rows
    assert traj.case_id.nunique() == 80  # none missing


# ---------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------


def test_missing_extra_one_line(specs, tmp_path):
    """A Python where dask and distributed cannot be imported (None in sys.modules)."""
    out = tmp_path / "never"
    code = ("import sys; sys.modules['distributed'] = None; sys.modules['dask'] = None; "
            "from bikepark.cli import main; main()")
    r = run_python("-c", code, "run", specs[0], "--out", out, "--executor", "dask",
                   timeout=120)
    assert r.returncode == 2, r.stderr
    line = one_line(r.stderr)
    assert line.startswith("Error: executor 'dask' needs dask.distributed")
    assert line.endswith("pip install 'bikepark[dask]'")
    assert not out.exists()


def test_missing_extra_in_library(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(executor_dask.DaskNotInstalledError, match=r"bikepark\[dask\]"):
        runner.make_executor(None, executor="dask")


def test_local_run_does_not_import_dask():
    code = ("import sys, bikepark.cli, bikepark.experiment.runner; "
            "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r


@pytest.mark.parametrize("args,expect", [
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler tcp://127.0.0.1:8786: needs "
                                              "--executor dask"),
    (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--workers", "3"],
     "workers = 3: sizes the local cluster only"),
])
def test_cli_option_errors(specs, tmp_path, args, expect):
    line = one_error_line(invoke("run", specs[0], "--out", tmp_path / "o", *args))
    assert expect in line
    assert not (tmp_path / "o").exists()


def test_unreachable_scheduler_one_line(specs, tmp_path):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        line = one_error_line(invoke("run", specs[0], "--out", tmp_path / "o", "--executor",
                                     "dask", "--scheduler", "tcp://127.0.0.1:1"))
    assert line.startswith("Error: scheduler tcp://127.0.0.1:1: cannot connect")
