"""make bench: the benchmark workload, engines side by side, end-to-end ``bikepark run``.

Workload: 1,000 initial conditions, x0 in 25 values and y0 in 10 values
over [-5, 5] m, theta0 in {-pi, -pi/2, 0, pi/2}, v0 = 0, forward gains
0.6/1.4/1/2, L = 4.5 m, T = 20 s, dt = 0.01 s (2,001 samples). Accuracy bar:
max error in x, y, theta, v over all samples <= 1e-6 against DOP853 at
rtol 1e-12, atol 1e-14.

Printed in one run: per-case solve_ivp (``simulate.simulate``, on a subset,
extrapolated), python-control ``input_output_response`` (subset), the numba
engine on 1 core, on 2 processes and on 2 prange threads, the right-hand-side
floor, the max error against the tight reference, compile times (cold/warm, in
a fresh cache directory), peak RSS, the end-to-end ``bikepark run`` figures, the
seconds per frame of ``bikepark animate`` and the compute time per case of each
controller type (polar_bicycle compiled, aicardi, reeds_shepp, optimal) on the same
starts, as ratios against the compiled law, and the interrupt and resume times of a
2,000,000-case spec against a 2-case one and against the code before they cost O(chunks).
Times are medians over repeats (wall clock; CPU time of this process in
brackets where it is meaningful): the machine is shared, so wall-clock minima
and CPU times are printed as well.

The realistic workload (:func:`realistic_workload`: a car with steering, steering-rate
and acceleration limits, sampled at 0.02 s, T = 30 s, summaries only) is timed on the
numba engine against the scipy engine on a subset, against the previous engine (the
commit :data:`PREVIOUS_ENGINE`, extracted by ``git archive`` and run in a child process
beside this one, alternating), and ``bikepark run experiments/realism.yaml`` end to end.

Usage: ``python benchmarks/bench.py [--quick] [--scipy-reference] [--no-e2e]
[--realistic] [--tune-only] [--controllers-only] [--resume-only]`` (each ``--*-only`` /
``--realistic``: only that section).
"""

from __future__ import annotations

import argparse
import functools
import math
import multiprocessing
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from bikepark.controllers import PolarBicycle
from bikepark.controllers import polar_bicycle as law
from bikepark.sim import reference as simulate
from bikepark.sim.case import Case, initial_state
from bikepark.sim.engines.numba import engine as en
from bikepark.sim.engines.numba.compiler import compiled
from bikepark.sim.engines.numba.integrator import CODE_OK
from bikepark.sim.metrics import OUTCOMES

ROOT = Path(__file__).resolve().parent.parent


def _load_by_path(name: str, path: Path):
    """The module at ``path`` (imported by its file name, sys.path untouched)."""
    import importlib.util

    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


#: What the test suite and this script share: small specs of the paper's law, and child
#: processes that import this checkout (tests/helpers.py).
helpers = _load_by_path("bikepark_test_helpers", ROOT / "tests" / "helpers.py")
FORWARD = PolarBicycle(0.6, 1.4, 1.0, 2.0, 4.5)
BAR = 1e-6
STATE = ("x", "y", "theta", "v")


# ---------------------------------------------------------------------------
# Workload and helpers
# ---------------------------------------------------------------------------


def workload(dt: float = 0.01) -> list[Case]:
    """The benchmark's 1,000 cases."""
    thetas = (-math.pi, -math.pi / 2, 0.0, math.pi / 2)
    return [Case(float(x), float(y), th, 0.0, FORWARD, horizon=20.0, dt=dt)
            for x in np.linspace(-5, 5, 25) for y in np.linspace(-5, 5, 10) for th in thetas]


def timed(fn, repeats: int):
    """Run ``fn`` ``repeats`` times; return (median wall, min wall, median CPU, last result)."""
    walls, cpus, result = [], [], None
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), min(walls), statistics.median(cpus), result


def line(label: str, value: str) -> None:
    print(f"  {label:<58} {value}")


def state_columns(states, params, target, shift, ok):
    cols = en.outputs(states, params, target, shift, ok)
    return {name: cols[en.NORMALIZED_OUTPUTS.index(name)] for name in STATE}


def max_error(result_columns, ref_columns, rows=None) -> float:
    rows = slice(None) if rows is None else rows
    return max(float(np.nanmax(np.abs(result_columns[c][rows] - ref_columns[c][rows])))
               for c in STATE)


# ---------------------------------------------------------------------------
# Reference
# ---------------------------------------------------------------------------


def _scipy_tight(case):
    traj = simulate.simulate(case, rtol=1e-12, atol=1e-14)
    return np.stack([traj[c] for c in STATE])


def reference(cases, scipy_all: bool, n_check: int):
    """Tight reference: DOP853 at rtol 1e-12, atol 1e-14.

    By default the numba engine's DOP853 (scipy's algorithm and controller) at
    those tolerances on all cases, checked against ``simulate.simulate`` (scipy)
    on ``n_check`` cases; ``--scipy-reference``: scipy on every case (2 processes).
    """
    y0, params, target, shift, _ = en.prepare(cases)
    t = cases[0].times
    states, code, _, _ = en.integrate_normalized(y0, params, t, method="DOP853",
                                                 rtol=1e-12, atol=1e-14)
    ref = state_columns(states, params, target, shift, code == CODE_OK)
    idx = np.linspace(0, len(cases) - 1, n_check).astype(int)
    if scipy_all:
        idx = np.arange(len(cases))
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork")) as pool:
        sc = list(pool.map(_scipy_tight, [cases[i] for i in idx], chunksize=4))
    diff = max(float(np.max(np.abs(sc[k][j] - ref[c][i])))
               for k, i in enumerate(idx) for j, c in enumerate(STATE))
    if scipy_all:
        for k, i in enumerate(idx):
            for j, c in enumerate(STATE):
                ref[c][i] = sc[k][j]
    return ref, diff, len(idx)


# ---------------------------------------------------------------------------
# The realistic workload: a car with limits under sampled control
# ---------------------------------------------------------------------------

#: The realistic workload's car: |phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2,
#: the law's own wheelbase (2.7 m).
REAL_WHEELBASE = 2.7
REAL_SAMPLE_TIME = 0.02
REAL_HORIZON = 30.0
REAL_DT = 0.05


def realistic_workload() -> list[Case]:
    """The benchmark's 1,000 starts on a car with steering, steering-rate and acceleration
    limits, sampled at Ts = 0.02 s, T = 30 s (output step 0.05 s: what the summaries
    read)."""
    from bikepark.plant import Plant
    from bikepark.sim.case import Sensing

    deg = math.pi / 180
    plant = Plant(REAL_WHEELBASE, steer_limit=35 * deg, steer_rate_limit=25 * deg,
                  accel_limit=2.0)
    ctl = PolarBicycle(0.6, 1.4, 1.0, 2.0, REAL_WHEELBASE)
    thetas = (-math.pi, -math.pi / 2, 0.0, math.pi / 2)
    return [Case(float(x), float(y), th, 0.0, ctl, plant, horizon=REAL_HORIZON, dt=REAL_DT,
                 sensing=Sensing(REAL_SAMPLE_TIME))
            for x in np.linspace(-5, 5, 25) for y in np.linspace(-5, 5, 10) for th in thetas]


def _summaries(cases, engine: str):
    """Simulate and summarize a chunk (what a run with ``--no-trajectories`` computes)."""
    from bikepark.sim import engines

    result = engines.simulate_chunk(cases, engine)
    summary, _ = engines.summarize_chunk(result, cases, engine)
    return result, summary


def _worker_summaries(bounds):
    lo, hi = bounds
    c0 = time.process_time()
    result, _ = _summaries(_WORKLOAD[lo:hi], "numba")
    return result.status.count("ok") + result.status.count("excluded"), \
        time.process_time() - c0


def bench_realistic(repeats: int, n_scipy: int):
    """The realistic workload, summaries only: the numba engine on 1 core and on 2
    processes, against the scipy engine (the same semantics, one case at a time) on an
    evenly spaced subset, measured here. Returns the printed rows' numbers."""
    cases = realistic_workload()
    n = len(cases)
    _summaries(cases[:2], "numba")  # compiled kernels loaded
    wall1, low1, cpu1, (result, summary) = timed(lambda: _summaries(cases, "numba"), repeats)
    idx = np.linspace(0, n - 1, n_scipy).astype(int)
    sub = [cases[i] for i in idx]
    wall_s, _, cpu_s, ref = timed(lambda: [_summaries([c], "scipy") for c in sub], 1)
    w2, l2, c2 = bench_two_processes(cases, repeats, _worker_summaries, chunk=64)
    outcomes = {}
    for code in summary["outcome"]:
        if np.isfinite(code):
            outcomes[int(code)] = outcomes.get(int(code), 0) + 1
    same = sum(int(summary["outcome"][i] == r[1]["outcome"][0]) for i, r in zip(
        idx, ref, strict=True))
    return dict(n=n, wall1=wall1, low1=low1, cpu1=cpu1, w2=w2, l2=l2, c2=c2,
                scipy_rate=n_scipy / wall_s, scipy_cpu=n_scipy / cpu_s, n_scipy=n_scipy,
                same_outcome=same, outcomes=outcomes,
                failed=result.status.count("failed"))


def realistic_spec(repeats: int = 1) -> dict:
    """:func:`realistic_workload` as JSON-able data, for a child process that may import
    another checkout's bikepark (:data:`CASES_FROM_SPEC`)."""
    cases = realistic_workload()
    c = cases[0]
    plant = c.plant
    return {"starts": [[k.x0, k.y0, k.theta0, k.v0] for k in cases],
            "gains": [*c.controller.gains(), c.controller.wheelbase],
            "plant": {"wheelbase": plant.wheelbase, "steer_limit": plant.steer_limit,
                      "steer_rate_limit": plant.steer_rate_limit,
                      "accel_limit": plant.accel_limit},
            "horizon": c.horizon, "dt": c.dt, "ts": c.sensing.sample_time,
            "repeats": repeats}


def extract_package(rev: str, directory: Path) -> Path:
    """``bikepark/`` as of git ``rev``, extracted into ``directory`` (``git archive``)."""
    archive = subprocess.run(["git", "archive", rev, "bikepark"], cwd=ROOT,
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(directory)], input=archive, check=True)
    return directory


#: The last commit whose engine integrated sampled control with the adaptive Runge-Kutta
#: pairs (Tsit5 per hold segment, a step cap): the baseline of the exact propagation.
PREVIOUS_ENGINE = "279c05b"

#: The child that times one code base on the realistic workload: ``bikepark`` from its
#: PYTHONPATH, the cases from the JSON in argv[1], 2 worker processes (fork) over chunks
#: of 64, summaries only; prints JSON (wall per repeat, summed worker CPU per repeat,
#: failed cases). Each worker loads its kernels in its initializer, so no timed chunk
#: pays for loading them (two warm-up tasks alone may both land on one worker), and one
#: untimed pass over the workload comes first: the first pass after the workers start
#: runs longer in wall time (not in CPU time) with either engine
#: (``benchmarks/RESULTS.md``), and with 2 timings a round that start-up would be half
#: the samples.
#: The start of a child that rebuilds the realistic workload from :func:`realistic_spec`
#: (JSON in argv[1]) with the API both engines share: ``SPEC`` and ``CASES``.
CASES_FROM_SPEC = textwrap.dedent("""
    import json, sys
    from bikepark.controllers import PolarBicycle
    from bikepark.plant import Plant
    from bikepark.sim import engines
    from bikepark.sim.case import Case, Sensing

    SPEC = json.loads(sys.argv[1])
    CASES = [Case(*start, PolarBicycle(*SPEC["gains"]), Plant(**SPEC["plant"]),
                  horizon=SPEC["horizon"], dt=SPEC["dt"], sensing=Sensing(SPEC["ts"]))
             for start in SPEC["starts"]]
""")

_ENGINE_CHILD = CASES_FROM_SPEC + textwrap.dedent("""
    import multiprocessing, time
    from concurrent.futures import ProcessPoolExecutor

    def run(bounds):
        c0 = time.process_time()
        chunk = CASES[bounds[0]:bounds[1]]
        result = engines.simulate_chunk(chunk, "numba")
        engines.summarize_chunk(result, chunk, "numba")
        return time.process_time() - c0, result.status.count("failed")

    def warm():  # each worker loads its kernels before any timed chunk
        run((0, 2))

    bounds = [(lo, min(lo + 64, len(CASES))) for lo in range(0, len(CASES), 64)]
    walls, cpus = [], []
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork"),
                             initializer=warm) as pool:
        list(pool.map(run, [(0, 2), (2, 4)]))  # both workers started
        list(pool.map(run, bounds))  # the untimed pass
        for _ in range(SPEC["repeats"]):
            t0 = time.perf_counter()
            res = list(pool.map(run, bounds))
            walls.append(time.perf_counter() - t0)
            cpus.append(sum(r[0] for r in res))
    print(json.dumps({"walls": walls, "cpus": cpus, "failed": sum(r[1] for r in res)}))
""")


def _time_engine(tree: Path, spec: dict, env_extra: dict | None = None) -> dict:
    """:data:`_ENGINE_CHILD` with ``bikepark`` imported from ``tree``."""
    import json

    env = dict(os.environ, PYTHONPATH=str(tree), **(env_extra or {}))
    res = subprocess.run([sys.executable, "-c", _ENGINE_CHILD, json.dumps(spec)], env=env,
                         capture_output=True, text=True, cwd=tree, timeout=3600)
    if res.returncode != 0:
        raise RuntimeError(res.stderr.strip().splitlines()[-1] if res.stderr else "failed")
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_previous_engine(rounds: int, repeats: int = 2):
    """The realistic workload on 2 processes, summaries only, with this engine and with
    the previous one (:data:`PREVIOUS_ENGINE`, extracted by ``git archive`` into a
    temporary directory, removed afterwards), alternating ``rounds`` times, ``repeats``
    timings each. The previous engine's compile cache lives in the user cache directory
    (``~/.cache/bikepark/bench-previous``), so only the first run compiles it.

    Returns ``{"previous": ..., "current": ...}``, each with the median wall [s] of the
    whole workload, the median engine (worker CPU) time per case [s] and the failed cases.
    """
    spec = realistic_spec(repeats)
    n = len(spec["starts"])
    cache = Path(os.path.expanduser("~")) / ".cache" / "bikepark" / "bench-previous"
    runs = {"previous": [], "current": []}
    with tempfile.TemporaryDirectory(prefix="bikepark-previous-") as d:
        extract_package(PREVIOUS_ENGINE, Path(d))
        for _ in range(rounds):
            runs["previous"].append(_time_engine(Path(d), spec,
                                                 {"NUMBA_CACHE_DIR": str(cache)}))
            runs["current"].append(_time_engine(ROOT, spec))
    out = {}
    for key, rs in runs.items():
        walls = [w for r in rs for w in r["walls"]]
        cpus = [x for r in rs for x in r["cpus"]]
        out[key] = {"wall": statistics.median(walls), "low": min(walls),
                    "cpu_per_case": statistics.median(cpus) / n,
                    "failed": rs[-1]["failed"], "n": n}
    return out


def bench_realism_spec(repeats: int, workdir: Path):
    """``bikepark run experiments/realism.yaml`` end to end (fresh run directory, 2
    workers): median and min wall, and the CPU seconds of the process tree."""
    spec = ROOT / "experiments" / "realism.yaml"
    walls, cpus = [], []
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        wall, _, _ = run_end_to_end(spec, workdir / "run_realism")
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        walls.append(wall)
        cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
    from bikepark.experiment import spec as spec_mod

    return spec_mod.load_spec(spec).n_cases, statistics.median(walls), min(walls), \
        statistics.median(cpus)


# ---------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------


def bench_solve_ivp(cases, n: int):
    """Per-case ``simulate.simulate`` (scipy DOP853, numpy-scalar RHS, its defaults)."""
    idx = np.linspace(0, len(cases) - 1, n).astype(int)
    sub = [cases[i] for i in idx]
    wall, _, cpu, trajs = timed(lambda: [simulate.simulate(c) for c in sub], 1)
    return n / wall, n / cpu, idx, trajs


def control_closed_loop():
    """A minimal python-control ``nlsys``: the closed loop in (ln rho, bar_delta, bar_z, bar_v)."""
    import control

    def updfcn(t, x, u, params):
        return np.array(law.closed_loop_normalized(x[0], x[1], x[2], x[3], params["k1"],
                                                   params["k2"], params["k3"], params["k4"],
                                                   params["L"]))

    return control.nlsys(updfcn, None, states=4, inputs=0, outputs=4, name="closed_loop",
                         params={"k1": 0.6, "k2": 1.4, "k3": 1.0, "k4": 2.0, "L": 4.5})


def bench_control(cases, n: int):
    import control

    sys_cl = control_closed_loop()
    idx = np.linspace(0, len(cases) - 1, n).astype(int)
    t = cases[0].times

    def run():
        outs = []
        for i in idx:
            init = initial_state(cases[i])
            x0 = [math.log(init.rho), init.bar_delta, init.bar_z, init.bar_v]
            resp = control.input_output_response(
                sys_cl, t, 0.0, x0, solve_ivp_method="DOP853",
                solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-10})
            outs.append((cases[i], resp.states, init.theta_shift))
        return outs

    wall, _, cpu, outs = timed(run, 1)
    return n / wall, n / cpu, idx, outs


# ---------------------------------------------------------------------------
# The numba engine
# ---------------------------------------------------------------------------

_WORKLOAD: list[Case] = []


def _worker_init():
    en.simulate_chunk_numba(_WORKLOAD[:2])  # load the compiled kernels once per worker


def _worker_chunk(bounds):
    lo, hi = bounds
    c0 = time.process_time()
    out = en.simulate_chunk_numba(_WORKLOAD[lo:hi])
    return out.status.count("ok"), time.process_time() - c0


def _worker_integrate(bounds):
    lo, hi = bounds
    c0 = time.process_time()
    y0, params, _, _, kind = en.prepare(_WORKLOAD[lo:hi])
    _, code, _, _ = en.integrate_normalized(y0, params, _WORKLOAD[0].times)
    return int(np.sum(code == CODE_OK)), time.process_time() - c0


def bench_two_processes(cases, repeats: int, fn, chunk: int = 125):
    """2 worker processes over chunks of ``chunk`` cases; returns (median wall, min wall,
    median summed worker CPU time)."""
    global _WORKLOAD
    _WORKLOAD = cases
    bounds = [(lo, min(lo + chunk, len(cases))) for lo in range(0, len(cases), chunk)]
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("fork"),
                             initializer=_worker_init) as pool:
        list(pool.map(fn, bounds[:2]))  # start and warm both workers
        cpus = []

        def one():
            res = list(pool.map(fn, bounds))
            cpus.append(sum(r[1] for r in res))
            return sum(r[0] for r in res)

        wall, low, _, n_ok = timed(one, repeats)
    assert n_ok == len(cases)
    return wall, low, statistics.median(cpus)


@functools.cache
def _throughput_kernel():
    """Independent right-hand-side evaluations over the rows of ``y``, ``reps`` times,
    compiled with the engine's options (:func:`rhs_floor`, :func:`rhs_capacity`)."""
    import numba

    rhs = compiled(law.closed_loop_normalized)

    @numba.njit(error_model="numpy", fastmath={"contract"})
    def throughput(y, p, reps):
        acc = 0.0
        for _ in range(reps):
            for i in range(y.shape[0]):
                a, b, c, d = rhs(y[i, 0], y[i, 1], y[i, 2], y[i, 3],
                                 p[i, 0], p[i, 1], p[i, 2], p[i, 3], p[i, 4])
                acc += a + b + c + d
        return acc

    return throughput


def rhs_floor(y0, params):
    """ns per RHS evaluation, compiled with the engine's options: independent evaluations
    (throughput), one dependent chain (one case's stages), two interleaved chains (the
    kernel's two lanes)."""
    import numba

    rhs = compiled(law.closed_loop_normalized)
    opts = {"error_model": "numpy", "fastmath": {"contract"}}

    throughput = _throughput_kernel()

    @numba.njit(**opts)
    def chain(y, p, reps):
        # y_{k+1} = y_k + 1e-4 f(y_k): each evaluation waits for the previous one,
        # as the stages of a Runge-Kutta step do.
        acc = 0.0
        for i in range(y.shape[0]):
            s0, s1, s2, s3 = y[i, 0], y[i, 1], y[i, 2], y[i, 3]
            for _ in range(reps):
                a, b, c, d = rhs(s0, s1, s2, s3, p[i, 0], p[i, 1], p[i, 2], p[i, 3], p[i, 4])
                s0 += 1e-4 * a
                s1 += 1e-4 * b
                s2 += 1e-4 * c
                s3 += 1e-4 * d
            acc += s0 + s1 + s2 + s3
        return acc

    @numba.njit(**opts)
    def chain2(y, p, reps):
        # two such chains side by side (cases i and i + 1), as in the kernel's two lanes
        acc = 0.0
        for i in range(0, y.shape[0] - 1, 2):
            s0, s1, s2, s3 = y[i, 0], y[i, 1], y[i, 2], y[i, 3]
            q0, q1, q2, q3 = y[i + 1, 0], y[i + 1, 1], y[i + 1, 2], y[i + 1, 3]
            for _ in range(reps):
                a, b, c, d = rhs(s0, s1, s2, s3, p[i, 0], p[i, 1], p[i, 2], p[i, 3], p[i, 4])
                e, f, g, h = rhs(q0, q1, q2, q3, p[i + 1, 0], p[i + 1, 1], p[i + 1, 2],
                                 p[i + 1, 3], p[i + 1, 4])
                s0 += 1e-4 * a
                s1 += 1e-4 * b
                s2 += 1e-4 * c
                s3 += 1e-4 * d
                q0 += 1e-4 * e
                q1 += 1e-4 * f
                q2 += 1e-4 * g
                q3 += 1e-4 * h
            acc += s0 + s1 + s2 + s3 + q0 + q1 + q2 + q3
        return acc

    y0 = y0[: y0.shape[0] // 2 * 2]
    for fn in (throughput, chain, chain2):
        fn(y0[:2], params[:2], 1)
    reps = 200
    n = y0.shape[0] * reps
    return tuple(statistics.median(timed(lambda fn=fn: fn(y0, params, reps), 1)[2] / n
                                   for _ in range(7)) * 1e9
                 for fn in (throughput, chain, chain2))


_CAPACITY: dict = {}


def _capacity_job(reps: int) -> float:
    """Pool job of :func:`rhs_capacity`: wait for the other worker, then time the loop."""
    fn, y, p, barrier = (_CAPACITY[k] for k in ("fn", "y", "p", "barrier"))
    barrier.wait()
    t0 = time.perf_counter()
    fn(y, p, reps)
    return time.perf_counter() - t0


def rhs_capacity(y0, params, repeats: int = 7, reps: int = 400):
    """How many cores' worth of compiled right-hand sides this machine delivers to two
    processes at once.

    The independent-evaluation loop of :func:`rhs_floor` runs in this process alone,
    then in two forked processes started together (a barrier); the result is the
    two-process throughput over the one-process throughput (2.0: two free cores),
    each a median over ``repeats``, alternated so both see the same phases of a
    shared VM.
    """

    throughput = _throughput_kernel()
    throughput(y0[:2], params[:2], 1)
    ctx = multiprocessing.get_context("fork")
    _CAPACITY.update(fn=throughput, y=y0, p=params, barrier=ctx.Barrier(2))
    alone, together = [], []
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        list(pool.map(_capacity_job, [1, 1]))  # start both workers
        for _ in range(repeats):
            t0 = time.perf_counter()
            throughput(y0, params, reps)
            alone.append(time.perf_counter() - t0)
            together.append(max(pool.map(_capacity_job, [reps, reps])))
    return 2 * statistics.median(alone) / statistics.median(together)


def broad_sample_error():
    """Max error (x, y, theta, v) of the default engine settings on the 600 seeded cases of
    tests/test_engine.py (winding starts, reverse gains, v0 != 0, moved targets) against the
    engine's DOP853 at rtol 1e-12, atol 1e-14."""
    import importlib.util

    from bikepark.plant.bicycle import KIND_RUN

    # the test suite's own generator, loaded by file path (no sys.path change), so the
    # bench and the test measure the same 600 cases; conftest.py imports tests/helpers.py
    # by its module name (pytest puts tests/ on the path): it gets the one loaded above
    sys.modules.setdefault("helpers", helpers)
    spec = importlib.util.spec_from_file_location("_bikepark_conftest",
                                                  ROOT / "tests" / "conftest.py")
    tests = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tests)
    cases = tests.engine_sample(n=300, seed=12) + tests.engine_sample(n=300, seed=13)
    y0, params, target, shift, kind = en.prepare(cases)
    active = kind == KIND_RUN
    t = cases[0].times
    st, code, _, _ = en.integrate_normalized(y0, params, t, active, "DOP853", 1e-12, 1e-14)
    ref = state_columns(st, params, target, shift, code == CODE_OK)
    st, code, _, nfev = en.integrate_normalized(y0, params, t, active)
    got = state_columns(st, params, target, shift, code == CODE_OK)
    return len(cases), max_error(got, ref), float(nfev[active].mean())


#: The code base before the kernels' hooks became calls compiled once (the baseline of
#: :func:`bench_kernel_compile`).
PREVIOUS_COMPILE = "1863ef4"

#: The child that compiles one loop's kernel (argv[1]: normalized, continuous or sampled)
#: from an empty cache directory and prints the seconds of the first call, then the
#: least CPU time per case [s] of three passes over 240 seeded starts (chunks of 60).
_COMPILE_CHILD = textwrap.dedent("""
    import sys, time
    import numpy as np
    from bikepark.controllers import PolarBicycle
    from bikepark.plant import Plant
    from bikepark.sim import engines
    from bikepark.sim.case import Case, Sensing
    law = PolarBicycle(0.6, 1.4, 1.0, 2.0, 2.7)
    limited = Plant(wheelbase=2.7, steer_limit=0.61, accel_limit=2.0)
    real = Plant(wheelbase=2.7, steer_limit=0.61, steer_rate_limit=0.44, accel_limit=2.0)
    case = {"normalized": Case(-6.0, 1.5, 0.0, 0.0, law, horizon=5.0),
            "continuous": Case(-6.0, 1.5, 0.0, 0.0, law, plant=limited, horizon=5.0),
            "sampled": Case(-6.0, 1.5, 0.0, 0.0, law, plant=real, horizon=5.0,
                            sensing=Sensing(0.02))}[sys.argv[1]]
    t0 = time.perf_counter()
    engines.simulate_chunk([case], "numba")
    compile_s = time.perf_counter() - t0
    starts = np.random.default_rng(7).uniform(-5.0, 5.0, size=(240, 3))
    cases = [Case(x, y, th, 0.0, law, plant=case.plant, horizon=20.0, dt=0.05,
                  sensing=case.sensing) for x, y, th in starts]
    passes = []
    for _ in range(3):
        c0 = time.process_time()
        for lo in range(0, len(cases), 60):
            engines.simulate_chunk(cases[lo:lo + 60], "numba")
        passes.append((time.process_time() - c0) / len(cases))
    print(compile_s, min(passes))
""")


def bench_kernel_compile(rounds: int):
    """Cold compile (fresh ``NUMBA_CACHE_DIR``, first call of one case) of each loop's
    kernel with this code and with :data:`PREVIOUS_COMPILE` (extracted by ``git
    archive``), alternating ``rounds`` times, and the warm CPU time per case of each
    loop after it. Returns ``{loop: ((previous, current) compile, (previous, current)
    per case)}``, medians [s]."""
    loops = ("normalized", "continuous", "sampled")
    times = {loop: ([], []) for loop in loops}
    speed = {loop: ([], []) for loop in loops}
    with tempfile.TemporaryDirectory(prefix="bikepark-compile-") as d:
        extract_package(PREVIOUS_COMPILE, Path(d))
        for _ in range(rounds):
            for loop in loops:
                for which, tree in enumerate((Path(d), ROOT)):
                    with tempfile.TemporaryDirectory() as cache:
                        env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=cache)
                        res = subprocess.run([sys.executable, "-c", _COMPILE_CHILD, loop],
                                             env=env, capture_output=True, text=True,
                                             cwd=tree, check=True)
                    compile_s, per_case = (float(v) for v in res.stdout.split()[-2:])
                    times[loop][which].append(compile_s)
                    speed[loop][which].append(per_case)
    return {loop: ((statistics.median(times[loop][0]), statistics.median(times[loop][1])),
                   (statistics.median(speed[loop][0]), statistics.median(speed[loop][1])))
            for loop in loops}


def print_kernel_compile(rounds: int):
    print(f"\neach loop's kernel with the paper's law, this code against git "
          f"{PREVIOUS_COMPILE}, median of {rounds} alternating rounds: cold compile (fresh "
          "cache, first call of one case), then warm CPU time per case (240 starts, "
          "T = 20 s; least of 3 passes):")
    for loop, ((before, after), (slow, fast)) in bench_kernel_compile(rounds).items():
        line(f"{loop} loop: compile", f"{before:6.1f} s -> {after:5.1f} s  "
             f"x{before / after:.2f} faster")
        line(f"{loop} loop: per case", f"{slow * 1e3:6.3f} ms -> {fast * 1e3:.3f} ms  "
             f"x{slow / fast:.2f} faster")


def compile_times():
    """Import + first call of the engine in fresh processes with an empty cache dir."""
    code = textwrap.dedent("""
        import time
        t0 = time.perf_counter()
        from bikepark.sim.engines.numba import engine as en
        from bikepark.sim.case import paper_cases
        t1 = time.perf_counter()
        en.simulate_chunk_numba(list(paper_cases().values()))
        t2 = time.perf_counter()
        print(t1 - t0, t2 - t1)
    """)
    out = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for _ in range(3):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True)
            total = time.perf_counter() - t0
            imp, first = (float(v) for v in res.stdout.split())
            out.append((total, imp, first))
    # a trivial cached numba function: numba's own start-up floor on this machine
    triv = textwrap.dedent("""
        import time
        t0 = time.perf_counter()
        import numba, numpy as np
        @numba.njit(cache=True)
        def f(a):
            return a.sum()
        t1 = time.perf_counter()
        f(np.ones(3))
        print(time.perf_counter() - t1)
    """)
    with tempfile.TemporaryDirectory() as d:
        script = Path(d) / "triv.py"
        script.write_text(triv)
        firsts = []
        for _ in range(3):
            res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                                 check=True)
            firsts.append(float(res.stdout))
    return out, firsts[-1]


# ---------------------------------------------------------------------------
# End to end: bikepark run (hooks; the lead wires them into the report)
# ---------------------------------------------------------------------------

GRID_SPEC = """\
# bench: 10,000-case grid (50 x 25 positions over [-5, 5] m, 8 headings), forward gains
name: bench_grid
wheelbase: 4.5
target: {{x: 0.0, y: 0.0, theta: 0.0}}
horizon: 20.0
dt: {dt}
{options}cases:
  forward:
    gains: {{k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}}
    initial:
      x: {{linspace: [-5.0, 5.0, 50]}}
      y: {{linspace: [-5.0, 5.0, 25]}}
      theta: {{degrees: {{linspace: [-135.0, 180.0, 8]}}}}
      v: 0.0
"""


class _TreeRSS:
    """Peak of the summed RSS of a process and its descendants, polled from /proc."""

    def __init__(self, pid: int, period: float = 0.02):
        self.pid, self.period, self.peak, self.largest = pid, period, 0, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def _tree(self):
        children: dict[int, list[int]] = {}
        for entry in os.listdir("/proc"):
            if entry.isdigit():
                try:
                    with open(f"/proc/{entry}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    continue
                children.setdefault(ppid, []).append(int(entry))
        todo, tree = [self.pid], []
        while todo:
            p = todo.pop()
            tree.append(p)
            todo.extend(children.get(p, []))
        return tree

    def _poll(self):
        page = os.sysconf("SC_PAGE_SIZE")
        while not self._stop.is_set():
            total = 0
            for p in self._tree():
                try:
                    with open(f"/proc/{p}/statm") as f:
                        rss = int(f.read().split()[1]) * page
                except (OSError, IndexError, ValueError):
                    continue
                total += rss
                self.largest = max(self.largest, rss)
            self.peak = max(self.peak, total)
            self._stop.wait(self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def run_end_to_end(spec_path: Path, out_dir: Path, extra: tuple[str, ...] = ()):
    """One ``bikepark run SPEC --out DIR --force -q`` in a child process.

    Returns ``(wall [s], peak summed RSS of the process tree [bytes], largest single
    process RSS [bytes])``, both polled from /proc every 20 ms. The run directory is removed first
    so every case is computed.
    """
    import shutil

    shutil.rmtree(out_dir, ignore_errors=True)
    exe = Path(sys.executable).with_name("bikepark")
    cmd = [str(exe), "run", str(spec_path), "--out", str(out_dir), "--force", "-q", *extra]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    with _TreeRSS(proc.pid) as rss:
        _, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err.decode()[-500:]}")
    return wall, rss.peak, rss.largest


def bench_end_to_end(repeats: int, workdir: Path, dts=(0.05, 0.01), subset_dt=0.01):
    """End-to-end figures (10,000-case grid at each dt; the paper spec).

    Returns a list of ``(label, n_cases, median wall, min wall, peak tree RSS, largest RSS)``.
    Hook for the lead: call with the repeats wanted; needs ``bikepark run`` (runner.py).
    """
    rows = []
    runs = [(dt, "", f"10,000-case grid, dt = {dt:g} s") for dt in dts]
    if subset_dt is not None:
        runs.append((subset_dt, "options: {trajectory_columns: [x, y, theta, v]}\n",
                     f"same, dt = {subset_dt:g} s, trajectory_columns [x, y, theta, v]"))
    for k, (dt, options, label) in enumerate(runs):
        spec = workdir / f"grid_{k}.yaml"
        spec.write_text(GRID_SPEC.format(dt=dt, options=options))
        res = [run_end_to_end(spec, workdir / f"run_{k}") for _ in range(repeats)]
        rows.append((label, 10_000, res))
    paper = ROOT / "experiments" / "paper.yaml"
    res = [run_end_to_end(paper, workdir / "run_paper") for _ in range(max(repeats, 3))]
    rows.append(("experiments/paper.yaml", 4, res))
    out = []
    for label, n, res in rows:
        walls = [r[0] for r in res]
        out.append((label, n, statistics.median(walls), min(walls), max(r[1] for r in res),
                    max(r[2] for r in res)))
    return out


# ---------------------------------------------------------------------------
# Dask executor vs the local pool
# ---------------------------------------------------------------------------

DASK_SPEC = """\
# bench_dask: 2,000 cases (25 x 10 positions over [-5, 5] m, 8 headings), T = 20 s
name: bench_dask
wheelbase: 4.5
target: {{x: 0.0, y: 0.0, theta: 0.0}}
horizon: 20.0
dt: {dt}
options: {{chunk_size: {chunk_size}}}
cases:
  forward:
    gains: {{k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}}
    initial:
      x: {{linspace: [-5.0, 5.0, 25]}}
      y: {{linspace: [-5.0, 5.0, 10]}}
      theta: {{degrees: {{linspace: [-135.0, 180.0, 8]}}}}
      v: 0.0
"""


def bench_optimal(repeats: int = 3):
    """Median wall time of one ``optimal`` plan per start (needs ``bikepark[optimal]``).

    Three parking starts under L = 4.5 m, 35 deg, 25 deg/s, 2 m/s^2, 3 m/s; each plan is
    the planner's full call (two N = 40 solves and the N = 100 refinement). One warm-up
    plan first: building the NLP and its first call are paid once per process. Returns
    ``[(start, median wall [s], T [s], status)]``.
    """
    from bikepark.planning import optimal

    limits = optimal.Limits(wheelbase=4.5, steer_limit=math.radians(35.0), accel_limit=2.0,
                            steer_rate_limit=math.radians(25.0), speed_limit=3.0)
    starts = (("fwd_offset (-6, 1.5, 0)", (-6.0, 1.5, 0.0, 0.0)),
              ("parallel (0, 1, 0)", (0.0, 1.0, 0.0, 0.0)),
              ("side (5, 3, pi/2)", (5.0, 3.0, math.pi / 2, 0.0)))
    optimal.plan_optimal(starts[0][1], limits=limits)
    rows = []
    for label, start in starts:
        wall, _, _, plan = timed(lambda s=start: optimal.plan_optimal(s, limits=limits),
                                 repeats)
        rows.append((label, wall, plan.T, plan.status))
    return rows


def controller_starts():
    """The start grid of experiments/compare.yaml: x0 in {-6, -3, 4} m, y0 in {-2, 0.5, 3}
    m, theta0 in {-45, 0, 90} degrees, at rest (27 starts)."""
    return [(x, y, math.radians(th), 0.0) for x in (-6.0, -3.0, 4.0)
            for y in (-2.0, 0.5, 3.0) for th in (-45.0, 0.0, 90.0)]


def bench_controllers(repeats: int = 3):
    """Compute time per case of each controller type on the same starts, one chunk per
    type and plant, in this process (warm kernels: one untimed chunk first).

    The setting of experiments/compare.yaml: L = 2.7 m, T = 30 s, dt = 0.02 s, the start
    grid of :func:`controller_starts`, the ideal plant and the realistic one (35 deg,
    25 deg/s, 2 m/s^2, sampled at 0.02 s), default parameters (the paper's forward gains).
    ``optimal`` is skipped without CasADi. Returns ``{plant: [(type, median wall per case
    [s], median planning per case [s], parked)]}``: wall time of ``simulate_chunk`` +
    ``summarize_chunk`` (planning included) over the number of starts.
    """
    from bikepark.controllers import CONTROLLERS
    from bikepark.plant import Plant
    from bikepark.sim import engines, metrics
    from bikepark.sim.case import ParkTolerance, Sensing

    L = 2.7
    tol = ParkTolerance(0.05, math.radians(2.0), 0.05)
    plants = {"ideal": (None, Sensing()),
              "realistic": (Plant(L, steer_limit=math.radians(35.0),
                                  steer_rate_limit=math.radians(25.0), accel_limit=2.0),
                            Sensing(sample_time=0.02))}
    types = ["polar_bicycle", "aicardi", "reeds_shepp", "optimal"]
    try:
        CONTROLLERS["optimal"].check_available()
    except ImportError:
        types.remove("optimal")
    out = {}
    for pname, (plant, sensing) in plants.items():
        rows = []
        for name in types:
            kw = dict(k1=0.6, k2=1.4, k3=1.0, k4=2.0) if name == "polar_bicycle" else {}
            params = CONTROLLERS[name].make(wheelbase=L, **kw)
            cases = [Case(*st, params, plant=plant, horizon=30.0, dt=0.02, sensing=sensing,
                          park_tolerance=tol) for st in controller_starts()]

            def run(cases=cases):
                res = engines.simulate_chunk(cases, "numba")
                return engines.summarize_chunk(res, cases, "numba")[0]

            run()  # compile / load the kernels, build the NLP
            wall, _, _, summary = timed(run, repeats)
            parked = int(np.sum([metrics.OUTCOMES[int(o)] == "parked"
                                 for o in summary["outcome"]]))
            rows.append((name, wall / len(cases), float(np.median(summary["plan_time"])),
                         parked))
        out[pname] = rows
    return out


def print_controllers(repeats: int) -> None:
    """The compute time per case of each controller type, as ratios against the compiled
    paper law measured in the same process."""
    n = len(controller_starts())
    print(f"\ncontroller types: compute time per case ({n} starts of experiments/compare.yaml"
          f", T = 30 s, dt = 0.02 s, 1 process, median of {repeats}; planning in Python "
          "inside the case):")
    for plant, rows in bench_controllers(repeats).items():
        base = rows[0][1]
        for name, per_case, plan, parked in rows:
            line(f"{plant:<9} {name}",
                 f"{per_case * 1e3:8.2f} ms/case  x{per_case / base:7.1f} of polar_bicycle  "
                 f"(planning {plan * 1e3:.1f} ms; parked {parked}/{n})")


def bench_dask(repeats: int = 3, workers: int = 2, dt: float = 0.05, chunk_size: int = 64):
    """Throughput of ``bikepark run`` on the Dask executor against the local process pool.

    Same spec, same number of worker processes, in this process with fresh run
    directories (trajectories written): the local pool (``--workers N``), Dask
    with bikepark's own LocalCluster started and closed per run (``--executor
    dask --workers N``), and Dask on an already running LocalCluster (steady
    state, as with ``--scheduler``; one warm-up run first). Raises ImportError
    without dask.distributed.

    Returns
    -------
    list of (label, n_cases, median wall [s], min wall [s], cases/s, ratio to the local pool)
    """
    import logging
    import shutil

    import distributed

    from bikepark.experiment import runner
    from bikepark.experiment import spec as spec_mod
    from bikepark.experiment.executors import dask as executor_dask

    s = spec_mod.loads_spec(DASK_SPEC.format(dt=dt, chunk_size=chunk_size))
    n = s.n_cases
    work = Path(tempfile.mkdtemp(prefix="bikepark-bench-dask-"))

    def one(executor_factory):
        walls = []
        for k in range(repeats):
            out = work / f"run{k}"
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            runner.run(s, out, workers, executor=executor_factory())
            walls.append(time.perf_counter() - t0)
        return statistics.median(walls), min(walls)

    try:
        rows = [("local pool", *one(lambda: runner.make_executor(workers)))]
        rows.append(("dask, own LocalCluster per run (incl. start-up)",
                     *one(lambda: executor_dask.DaskExecutor(workers))))
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                           processes=True, host="127.0.0.1",
                                           dashboard_address=None,
                                           silence_logs=logging.ERROR)
        client = distributed.Client(cluster, set_as_default=False)
        try:
            runner.run(s, work / "warmup", workers,
                       executor=executor_dask.DaskExecutor(client=client))
            rows.append(("dask, running LocalCluster (steady state)",
                         *one(lambda: executor_dask.DaskExecutor(client=client))))
        finally:
            client.close()
            cluster.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)
    base = n / rows[0][1]
    return [(label, n, wall, low, n / wall, n / wall / base) for label, wall, low in rows]


def bench_tune_objective(repeats: int):
    """Objective evaluation of ``bikepark tune`` on the committed study's plant and
    training scenarios (in memory, summaries only, one process), against ``bikepark
    run`` of the same cases (the winner's spec format, with and without trajectories) in
    the same process. Returns rows ``(label, cases, median wall, min wall)``."""
    import shutil

    from bikepark.experiment import runner
    from bikepark.experiment import spec as spec_mod
    from bikepark.experiment import tuning as T
    from bikepark.iotools import rundir

    spec = spec_mod.load_tune_spec(ROOT / "experiments" / "tune_realistic.yaml")
    params = {"k1": 0.6, "k2": 1.4, "k3": 1.0, "k4": 2.0}
    task = T.CandidateTask(0, spec, tuple(params.items()), spec.train)
    n = len(spec.train)
    work = Path(tempfile.mkdtemp(prefix="bikepark-bench-tune-"))
    try:
        (work / "same.yaml").write_text(T.best_spec_text(spec, params, spec.train, "bench"))
        run_spec = spec_mod.load_spec(work / "same.yaml")
        T.score(spec, T.evaluate_task(task))  # warm
        w_t, l_t, _, _ = timed(lambda: T.score(spec, T.evaluate_task(task)), repeats)
        rows = [("tune objective (in memory, summaries only)", n, w_t, l_t)]
        for label, traj in (("bikepark run --no-trajectories", False),
                            ("bikepark run (trajectories)", True)):
            def one(traj=traj):
                out = work / "run"
                shutil.rmtree(out, ignore_errors=True)
                runner.run(run_spec, out, workers=1, write_trajectories=traj)
                return rundir.read_table(out / rundir.CASES).num_rows
            one()
            w, lo, _, _ = timed(one, repeats)
            rows.append((label, n, w, lo))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rows


# ---------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------


def bench_animate(workdir: Path, n_frames: int, repeats: int, size=(800, 450), fps=12.0):
    """Seconds per frame of ``bikepark animate`` on the paper's four cases at the size of
    ``make paper``'s clip: drawing a frame with the fixed artists baked (what the command
    does) against drawing the whole figure (the baseline, same process), and the whole
    command per frame (read, draw, quantize, GIF encoding) on a clip of ``n_frames``."""
    import matplotlib as mpl
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from bikepark import animate
    from bikepark.experiment import runner, spec
    from bikepark.iotools import rundir
    from bikepark.plotting.animation import REQUIRED_COLUMNS, animate_cases
    from bikepark.plotting.style import STYLE

    run_dir = workdir / "paper"
    runner.run(spec.load_spec(ROOT / "experiments" / "paper.yaml"), run_dir, workers=1)
    run = rundir.open_run(run_dir)
    traj = rundir.read_trajectories(run, run.cases["case_id"], list(REQUIRED_COLUMNS))
    frames = np.linspace(0, 20.0 * fps, n_frames).astype(int)
    rows = []
    with mpl.rc_context(STYLE):
        for label, bake in (("frame, fixed artists baked", True),
                            ("frame, whole figure (baseline)", False)):
            anim = animate_cases(run.cases, traj, fps=fps, size=size, bake=bake)
            canvas = FigureCanvasAgg(anim.fig)
            per = []
            for _ in range(repeats):
                for k in frames:
                    t0 = time.perf_counter()
                    anim.draw_frame(int(k))
                    canvas.draw()
                    per.append(time.perf_counter() - t0)
            rows.append((label, statistics.median(per)))
    speed = 20.0 / (n_frames / fps)  # the 20 s in n_frames frames
    per = []
    for i in range(repeats):
        t0 = time.perf_counter()
        res = animate.animate_run(run_dir, workdir / f"clip{i}.gif", fps=fps, speed=speed,
                                  size=size)
        per.append((time.perf_counter() - t0) / res.n_frames)
    rows.append((f"bikepark animate, whole command ({res.n_frames} frames, GIF)",
                 statistics.median(per)))
    return rows


#: A spec of 1,000,000 cases (100 x 100 x 100 starts) for the memory check of validation
#: and lazy expansion (docs/robustness.md).
MILLION_SPEC = helpers.paper_law_spec(
    "million", "{x: {linspace: [-5.0, 5.0, 100]}, y: {linspace: [-5.0, 5.0, 100]}, "
               "theta: {linspace: [-3.0, 3.0, 100]}, v: 0.0}")

#: Child process of :func:`bench_spec_memory`: load and validate a spec, stream ``n``
#: cases (``iter_cases``) and the first, middle and last chunk; print the case count,
#: the streaming rate [cases/s] and the peak RSS [KiB].
_SPEC_MEMORY_CHILD = """\
import resource, sys, time
from bikepark.experiment import spec
s = spec.load_spec(sys.argv[1])
n = min(int(sys.argv[2]), s.n_cases)
t0 = time.perf_counter()
streamed = sum(1 for _ in s.iter_cases(0, n))
rate = streamed / max(time.perf_counter() - t0, 1e-9)
for i in (0, s.n_chunks() // 2, s.n_chunks() - 1):
    s.chunk(i)
try:  # VmHWM starts afresh at exec; ru_maxrss keeps the parent's peak across it
    with open("/proc/self/status") as f:
        peak = next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(s.n_cases, rate, peak)
"""


def bench_spec_memory(workdir: Path, stream: int = 20_000):
    """Peak RSS of validating and lazily expanding :data:`MILLION_SPEC` in a fresh
    process, against the same on a 4-case spec (the baseline, same process type).

    Returns ``[(label, n_cases, peak RSS [MiB], rate [cases/s])]``.
    """
    small = MILLION_SPEC.replace("100]}", "2]}").replace("theta: {linspace: [-3.0, 3.0, 2]}",
                                                         "theta: 0.0")
    rows = []
    for label, text in (("4-case spec (baseline)", small), ("1,000,000-case spec", MILLION_SPEC)):
        path = workdir / "spec.yaml"
        path.write_text(text)
        out = helpers.run_python("-c", _SPEC_MEMORY_CHILD, path, stream, cwd=ROOT, check=True)
        n_cases, rate, rss_kib = out.stdout.split()
        rows.append((label, int(n_cases), int(rss_kib) / 1024, float(rate)))
    return rows


#: The 2,000,000-case spec of the interrupt and resume figures: a million sample times on
#: two starts (a spec of a million swept values, short cases: the cost is the spec's).
RESUME_SPEC = """\
name: resume2m
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 1.0
dt: 0.1
sensing: {sample_time: {linspace: [0.01, 0.1, 1000000]}}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
"""


def _stopped_run(tree: Path, spec_path: Path, out: Path, after: int, signum,
                 cap: float) -> tuple[float, float]:
    """``bikepark run`` (the code of ``tree``, 1 worker) until ``after`` summary parts are
    on disk, then ``signum`` to its group: (seconds from the start to the first progress
    line, from the signal to the exit); ``cap`` bounds each wait (inf: not within it)."""
    import signal

    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "bikepark", "run", str(spec_path), "--out", str(out),
         "--workers", "1"], env={**os.environ, "PYTHONPATH": str(tree)},
        cwd=out.parent,  # not the checkout's directory, which `-m` would put first
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    first = []
    threading.Thread(target=lambda: [first.append(time.monotonic()) for _ in proc.stderr],
                     daemon=True).start()
    chunks = out / ".chunks"
    try:
        while len(list(chunks.glob("summary-*.parquet"))) < after:
            if time.monotonic() - t0 > cap or proc.poll() is not None:
                return math.inf, math.inf
            time.sleep(0.005)
        t_sig = time.monotonic()
        os.killpg(proc.pid, signum)
        try:
            proc.wait(timeout=cap)
            t_exit = time.monotonic() - t_sig
        except subprocess.TimeoutExpired:
            t_exit = math.inf
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return (first[0] - t0 if first else math.inf), t_exit


def bench_resume(workdir: Path, old: str = "37a3809", cap: float = 60.0):
    """Interrupt and resume :data:`RESUME_SPEC` (2,000,000 cases, 31,250 chunks) with this
    checkout and with the commit ``old`` (before resume and interrupt cost O(chunks),
    exported with ``git archive``), and the same with a 2-case spec as the baseline: a
    fresh run interrupted with SIGINT once 2 chunks are stored (the baseline's one), then
    its resume stopped with SIGTERM once it has stored one more. Times include the
    interpreter's start and the spec's validation.

    Returns ``[(label, first line of the fresh run, its exit after SIGINT, first line of
    the resume, its exit after SIGTERM)]`` [s] (inf: not within ``cap``; None: no resume
    of the baseline).
    """
    import signal

    trees = [("this checkout", ROOT)]
    old_tree = workdir / "old"
    try:
        old_tree.mkdir()
        extract_package(old, old_tree)
        trees.append((f"commit {old}", old_tree))
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"  (commit {old} not available: {exc})")
    small = RESUME_SPEC.replace("1000000]", "1]")
    rows = []
    for name, text in (("2 cases", small), ("2,000,000 cases", RESUME_SPEC)):
        spec_path = workdir / f"{len(rows)}.yaml"
        spec_path.write_text(text)
        for label, tree in trees:
            out = workdir / f"run-{len(rows)}"
            after = 1 if name == "2 cases" else 2
            fresh, stop = _stopped_run(tree, spec_path, out, after, signal.SIGINT, cap)
            resumed, stop2 = ((None, None) if name == "2 cases" else
                              _stopped_run(tree, spec_path, out, after + 1, signal.SIGTERM,
                                           cap))
            rows.append((f"{name}, {label}", fresh, stop, resumed, stop2))
    return rows


def print_resume() -> None:
    print("\ninterrupt and resume (bikepark run, 1 worker; seconds from the start to the "
          "first progress line, and from the signal to the exit):")
    with tempfile.TemporaryDirectory(prefix="bikepark-bench-") as d:
        rows = bench_resume(Path(d))

    def sec(x):
        return "  > 60 s" if math.isinf(x) else f"{x:6.2f} s"

    for label, fresh, stop, resumed, stop2 in rows:
        resume = ("" if resumed is None else
                  f"; resume: first line {sec(resumed)}, exit {sec(stop2)} after SIGTERM")
        line(label, f"first line {sec(fresh)}, exit {sec(stop)} after SIGINT{resume}")


def realistic_section(args, repeats: int) -> None:
    """The realistic workload's lines and, unless ``--no-e2e``, experiments/realism.yaml
    end to end."""
    print(f"\nrealistic workload ({len(realistic_workload())} starts, Ts = "
          f"{REAL_SAMPLE_TIME:g} s, |phi| <= 35 deg, |dphi/dt| <= 25 deg/s, |a| <= 2 m/s^2, "
          f"T = {REAL_HORIZON:g} s, summaries only), median of {repeats}:")
    r = bench_realistic(repeats, 6 if args.quick else 20)
    line(f"scipy engine, one case at a time ({r['n_scipy']} cases)",
         f"{r['scipy_rate']:8.1f} cases/s  [cpu {r['scipy_cpu']:.1f}/s]; same outcome as "
         f"numba on {r['same_outcome']} of {r['n_scipy']}")
    nr = r["n"]
    line("numba, 1 core", f"{nr / r['wall1']:8.0f} cases/s  [min-wall {nr / r['low1']:.0f}/s,"
                          f" cpu {nr / r['cpu1']:.0f}/s]  x{nr / r['wall1'] / r['scipy_rate']:.0f}")
    line("numba, 2 processes", f"{nr / r['w2']:8.0f} cases/s  [min-wall {nr / r['l2']:.0f}/s, "
                               f"2 free cores {2 * nr / r['c2']:.0f}/s]  "
                               f"x{nr / r['w2'] / r['scipy_rate']:.0f}  (goal 5,000/s)")
    names = dict(enumerate(OUTCOMES))
    line("outcomes (numba)", ", ".join(f"{names.get(k, k)} {v}" for k, v in
                                       sorted(r["outcomes"].items()))
         + f", failed {r['failed']}")

    try:
        prev = bench_previous_engine(3 if args.quick else 5)
        p, q = prev["previous"], prev["current"]
        print(f"\n  against the previous engine (git {PREVIOUS_ENGINE}: Tsit5 per hold segment), "
              f"same workload, 2 processes, summaries only, alternating, medians:")
        for label, r in (("previous engine", p), ("this engine (exact propagation)", q)):
            line(label, f"{r['n'] / r['wall']:8.0f} cases/s  [best {r['n'] / r['low']:.0f}/s]"
                        f"  wall {r['wall']:.2f} s, engine time "
                        f"{1e3 * r['cpu_per_case']:.3f} ms/case, failed {r['failed']}")
        line("ratio, this / previous", f"x{p['wall'] / q['wall']:.2f} cases/s [best "
                                       f"x{p['low'] / q['low']:.2f}], "
                                       f"x{p['cpu_per_case'] / q['cpu_per_case']:.2f} engine "
                                       "time  (goal 3, floor 2)")
    except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:
        print(f"  previous engine: not available: {exc}")

    if args.no_e2e:
        return
    with tempfile.TemporaryDirectory(prefix="bikepark-bench-") as d:
        try:
            n_real, wall, low, cpu = bench_realism_spec(2 if args.quick else 3, Path(d))
            line(f"bikepark run experiments/realism.yaml ({n_real} cases)",
                 f"{wall:6.2f} s (min {low:.2f})  process tree cpu {cpu:.1f} s = "
                 f"{cpu / 2:.1f} s on 2 free cores  (goal < 60 s)")
        except (RuntimeError, OSError) as exc:
            print(f"  experiments/realism.yaml: not available: {exc}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats and smaller subsets")
    ap.add_argument("--scipy-reference", action="store_true",
                    help="reference from scipy on every case (slow: ~2 min on 2 cores)")
    ap.add_argument("--no-e2e", action="store_true", help="skip the bikepark run figures")
    ap.add_argument("--tune-only", action="store_true",
                    help="only the tune objective against bikepark run")
    ap.add_argument("--realistic", action="store_true",
                    help="only the realistic workload and experiments/realism.yaml")
    ap.add_argument("--controllers-only", action="store_true",
                    help="only the compute time per case of each controller type")
    ap.add_argument("--resume-only", action="store_true",
                    help="only the interrupt and resume times of a 2,000,000-case spec")
    ap.add_argument("--compile-only", action="store_true",
                    help="only each loop's cold compile time and warm time per case "
                         "against the code before")
    args = ap.parse_args(argv)
    if args.compile_only:
        print_kernel_compile(2 if args.quick else 3)
        return 0
    if args.resume_only:
        print_resume()
        return 0
    if args.tune_only:
        print_tune(3 if args.quick else 7)
        return 0
    if args.controllers_only:
        print_controllers(3 if args.quick else 5)
        return 0
    repeats = 3 if args.quick else 7
    if args.realistic:
        print(f"bikepark bench: {os.cpu_count()} CPUs (shared with other jobs: medians over "
              "repeats)")
        print(f"  load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        realistic_section(args, repeats)
        print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return 0
    n_ivp, n_ctl = (6, 3) if args.quick else (24, 8)

    import numba

    cases = workload()
    n = len(cases)
    print(f"bikepark bench: workload of {n} cases, T = 20 s, {cases[0].n_samples} samples;"
          f" {os.cpu_count()} CPUs (shared with other jobs: medians over repeats)")
    print(f"  load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"  numpy {np.__version__}, numba {numba.__version__}, python "
          f"{sys.version.split()[0]}; engine default {en.DEFAULT_METHOD} rtol=atol="
          f"{en.DEFAULT_TOLERANCES[en.DEFAULT_METHOD][0]:g}")

    print("\ncompile cache (fresh NUMBA_CACHE_DIR; import + first call on the paper cases):")
    comp, triv = compile_times()
    for label, (total, imp, first) in zip(("cold", "warm", "warm"), comp, strict=True):
        line(f"{label}: process wall / import / first call",
             f"{total:6.2f} s / {imp:.2f} s / {first:.2f} s")
    line("numba start-up floor (trivial cached function, first call)", f"{triv:.2f} s")

    en.simulate_chunk_numba(cases[:2])  # warm kernels in this process
    en.simulate_chunk_numba(cases[:2], parallel=True)

    print("\nreference (DOP853, rtol 1e-12, atol 1e-14):")
    ref, ref_diff, n_ref = reference(cases, args.scipy_reference, 6 if args.quick else 12)
    line(f"numba DOP853 tight vs scipy simulate() tight ({n_ref} cases)", f"{ref_diff:.1e}")

    print("\nbaselines:")
    ivp_rate, ivp_cpu, ivp_idx, ivp_trajs = bench_solve_ivp(cases, n_ivp)
    err_ivp = max(float(np.max(np.abs(tr[c] - ref[c][i]))) for tr, i in zip(ivp_trajs, ivp_idx,
                                                                          strict=True)
                  for c in STATE)
    line(f"per-case solve_ivp, simulate.simulate ({n_ivp} cases)",
         f"{ivp_rate:8.1f} cases/s  [cpu {ivp_cpu:.1f}/s]  -> {n / ivp_rate:.0f} s for {n}; "
         f"err {err_ivp:.1e}")
    ctl_rate, ctl_cpu, ctl_idx, ctl_outs = bench_control(cases, n_ctl)
    err_ctl = 0.0
    for (case, states, shift), i in zip(ctl_outs, ctl_idx, strict=True):
        tr = simulate.outputs_from_normalized(case, case.times, *states, theta_shift=shift)
        err_ctl = max(err_ctl, max(float(np.max(np.abs(tr[c] - ref[c][i]))) for c in STATE))
    line(f"python-control input_output_response ({n_ctl} cases)",
         f"{ctl_rate:8.1f} cases/s  [cpu {ctl_cpu:.1f}/s]  ratio {ctl_rate / ivp_rate:.2f}; "
         f"err {err_ctl:.1e}")

    print(f"\nnumba engine ({en.DEFAULT_METHOD}), {n} cases, median of {repeats}:")
    y0, params, target, shift, _ = en.prepare(cases)
    t = cases[0].times

    def integrate():
        return en.integrate_normalized(y0, params, t)

    wall_i, low_i, cpu_i, (states, code, _, nfev) = timed(integrate, repeats)
    ok = code == CODE_OK
    err_i = max_error(state_columns(states, params, target, shift, ok), ref)
    wall_c, low_c, cpu_c, chunk = timed(lambda: en.simulate_chunk_numba(cases), repeats)
    err_c = max_error(chunk.columns, ref)
    assert chunk.status == ["ok"] * n
    line("1 core, integrate only (states at the 2,001 samples)",
         f"{n / wall_i:8.0f} cases/s  [min-wall {n / low_i:.0f}/s, cpu {n / cpu_i:.0f}/s]  "
         f"x{n / wall_i / ivp_rate:.0f}")
    line("1 core, simulate_chunk (ChunkResult, all 12 columns)",
         f"{n / wall_c:8.0f} cases/s  [min-wall {n / low_c:.0f}/s, cpu {n / cpu_c:.0f}/s]  "
         f"x{n / wall_c / ivp_rate:.0f}")
    w2i, l2i, c2i = bench_two_processes(cases, repeats, _worker_integrate)
    w2c, l2c, c2c = bench_two_processes(cases, repeats, _worker_chunk)
    numba.set_num_threads(2)
    w2p, l2p, c2p, _ = timed(lambda: en.integrate_normalized(y0, params, t, parallel=True),
                             repeats)
    w2pc, l2pc, c2pc, _ = timed(lambda: en.simulate_chunk_numba(cases, parallel=True),
                                repeats)
    # "2 free cores" = n / (CPU seconds / 2): what two uncontended cores would deliver
    for label, w, lo, c in (("2 processes, integrate only", w2i, l2i, c2i),
                            ("2 processes, simulate_chunk (all columns)", w2c, l2c, c2c),
                            ("2 prange threads, integrate only", w2p, l2p, c2p),
                            ("2 prange threads, simulate_chunk (all columns)", w2pc, l2pc,
                             c2pc)):
        line(label, f"{n / w:8.0f} cases/s  [min-wall {n / lo:.0f}/s, 2 free cores "
                    f"{2 * n / c:.0f}/s]  x{n / w / ivp_rate:.0f}")
    line("max error vs reference, x y theta v (integrate / chunk)",
         f"{err_i:.1e} / {err_c:.1e}  (bar {BAR:g}: "
         f"{'met' if max(err_i, err_c) <= BAR else 'MISSED'})")

    n_broad, err_broad, nfev_broad = broad_sample_error()
    line(f"max error, default settings, broad sample ({n_broad} cases)",
         f"{err_broad:.1e}  (nfev {nfev_broad:.0f}; bar {BAR:g}: "
         f"{'met' if err_broad <= BAR else 'MISSED'})")

    print("\nright-hand-side floor:")
    thr, lat, lat2 = rhs_floor(y0, params)
    mean_nfev = float(nfev.mean())
    floor_thr = 1e9 / (mean_nfev * thr)
    _, _, _, (_, _, _, nfev_rk45) = timed(
        lambda: en.integrate_normalized(y0, params, t, method="RK45"), 1)
    floor_rk45 = 2e9 / (float(nfev_rk45.mean()) * thr)
    line(f"RHS evaluations per case, {en.DEFAULT_METHOD} (mean / max)",
         f"{mean_nfev:.0f} / {nfev.max()}")
    line("one RHS, compiled: independent / 1 chain / 2 chains",
         f"{thr:.1f} ns / {lat:.1f} ns / {lat2:.1f} ns")
    line(f"floor per core at {en.DEFAULT_METHOD}'s evaluations (independent)",
         f"{floor_thr:.0f} cases/s")
    line("1-core integrate cpu time / that floor", f"{cpu_i / n * floor_thr:.2f}")
    line(f"floor: 2 cores at RK45's {nfev_rk45.mean():.0f} evaluations",
         f"{floor_rk45:.0f} cases/s = {floor_rk45 * w2i / n:.2f} x the 2-process rate "
         "(goal <= 1.4)")
    cores = rhs_capacity(y0, params, repeats)
    line("cores delivered: 2 processes' RHS throughput / 1 process's",
         f"{cores:.2f} (2.00 = two free cores)")
    line("same floor on the cores delivered / 2-process rate",
         f"{floor_rk45 * cores / 2:.0f} cases/s = {floor_rk45 * cores / 2 * w2i / n:.2f} x")

    print("\nmethod choice (integrate only, 1 core; first step capped at 1 ms unless 'auto'):")
    fs = en.DEFAULT_FIRST_STEP
    variants = (("Tsit5", None, fs), ("Tsit5", None, None), ("Tsit5", 5e-9, fs),
                ("Tsit5", 1.5e-8, fs), ("RK45", None, fs), ("RK45", None, None),
                ("RK45", 1e-8, fs), ("DOP853", None, fs), ("DOP853", 1e-10, fs))
    for method, tol, first in variants:
        w, _, c, (st, cd, _, nf) = timed(
            lambda m=method, tl=tol, fs=first: en.integrate_normalized(
                y0, params, t, method=m, rtol=tl, atol=tl, first_step=fs), 3)
        e = max_error(state_columns(st, params, target, shift, cd == CODE_OK), ref)
        tl = en.DEFAULT_TOLERANCES[method][0] if tol is None else tol
        label = f"{method} rtol=atol={tl:g}, first step {'auto' if first is None else first}"
        line(label, f"nfev {nf.mean():5.0f}  {n / c:6.0f} cases/s cpu  err {e:.1e}")

    print("\noutput columns from normalized states (1,000 x 2,001 samples):")
    ok = code == CODE_OK
    w_jit, _, _, _ = timed(lambda: en.outputs(states, params, target, shift, ok), repeats)
    import types

    proxy = types.SimpleNamespace(
        controller=types.SimpleNamespace(as_array=lambda: tuple(params[:, k:k + 1]
                                                                for k in range(5))),
        target=tuple(target[:, k:k + 1] for k in range(3)))
    w_np, _, _, _ = timed(lambda: simulate.outputs_from_normalized(
        proxy, t, *states, theta_shift=shift[:, None]), 2)
    line("jitted (engine) / numpy simulate.outputs_from_normalized",
         f"{w_jit:.3f} s / {w_np:.3f} s")

    realistic_section(args, repeats)

    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak RSS of this process: {rss_self:.0f} MiB")

    print("\nspec validation and lazy expansion (fresh process: load + validate, stream "
          "the first 20,000 cases, build 3 chunks):")
    with tempfile.TemporaryDirectory(prefix="bikepark-bench-") as d:
        rows = bench_spec_memory(Path(d))
    base_rss = rows[0][2]
    for label, n_cases, rss, rate in rows:
        line(f"{label}: {n_cases} cases", f"peak RSS {rss:6.0f} MiB  x{rss / base_rss:.2f} of "
             f"the baseline;  expansion {rate:7.0f} cases/s")

    if not args.no_e2e:
        print("\nend to end: bikepark run (fresh run directory, warm compile cache, "
              "2 workers):")
        with tempfile.TemporaryDirectory(prefix="bikepark-bench-") as d:
            try:
                rows = bench_end_to_end(2 if args.quick else 3, Path(d))
            except (RuntimeError, OSError) as exc:
                print(f"  not available: {exc}")
                rows = []
            for label, nc, wall, low, tree, largest in rows:
                line(label, f"{wall:6.2f} s (min {low:.2f})  {nc / wall:7.0f} cases/s  "
                     f"x{nc / wall / ivp_rate:.0f}  peak RSS tree {tree / 2**20:.0f} MiB, "
                     f"largest process {largest / 2**20:.0f} MiB")
    try:  # needs the optional extra bikepark[optimal]
        rows = bench_optimal(2 if args.quick else 3)
        print("\noptimal planner (CasADi + IPOPT), one plan per start, median wall:")
        for label, wall, T, status in rows:
            line(label, f"{wall:6.3f} s  = {wall * ivp_rate:.0f} x one solve_ivp case  "
                        f"(T = {T:.3f} s, {status})")
    except ImportError as exc:
        print(f"\noptimal planner: not available ({exc})")
    try:  # needs the optional extra bikepark[dask]
        rows = bench_dask(2 if args.quick else 3)
        print(f"\ndask executor vs local pool ({rows[0][1]} cases, T = 20 s, dt = 0.05 s, "
              "2 workers, fresh run directories):")
        for label, _, wall, low, rate, ratio in rows:
            line(label, f"{wall:6.2f} s (min {low:.2f})  {rate:7.0f} cases/s  x{ratio:.2f}")
    except ImportError as exc:
        print(f"\ndask executor: not available ({exc})")
    n_frames = 24 if args.quick else 60
    print(f"\nbikepark animate: the paper's 4 cases, 800x450 px, seconds per frame "
          f"(median over {n_frames} frames x 3):")
    with tempfile.TemporaryDirectory(prefix="bikepark-bench-") as d:
        rows = bench_animate(Path(d), n_frames, 3)
    base = rows[1][1]
    for label, sec in rows:
        line(label, f"{sec * 1e3:7.1f} ms/frame  x{base / sec:.2f} vs whole figure")
    print_tune(repeats)
    print_controllers(3 if args.quick else 5)
    print_resume()
    print_kernel_compile(2 if args.quick else 3)
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


def print_tune(repeats: int) -> None:
    rows = bench_tune_objective(repeats)
    print(f"\ntune objective vs bikepark run (experiments/tune_realistic.yaml training "
          f"scenarios, paper's forward gains, 1 process, median of {repeats}):")
    base = rows[0][1] / rows[0][2]
    for label, nc, wall, low in rows:
        rate = nc / wall
        line(label, f"{wall:6.3f} s (min {low:.3f})  {rate:7.1f} cases/s  "
             f"tune / this x{base / rate:.2f}")


if __name__ == "__main__":
    sys.exit(main())
