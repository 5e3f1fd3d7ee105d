"""The numba engine against the numpy law, the scipy engine and a tight reference.

No timings here (speed is measured by ``benchmarks/bench.py``).
"""

from __future__ import annotations

import json
import math
import shutil

import numba
import numpy as np
import pytest
from conftest import REVERSE, STATE, case, engine_sample, run_python

from bikepark.controllers import polar_bicycle as law
from bikepark.errors import ExcludedSetError, ParameterError
from bikepark.plant.bicycle import KIND_EXCLUDED, KIND_PARKED, KIND_RUN
from bikepark.sim import engines, metrics, reference
from bikepark.sim.case import initial_state
from bikepark.sim.engines.numba import cache, integrator, models, tableaus
from bikepark.sim.engines.numba import engine as en
from bikepark.sim.engines.numba.compiler import compiled
from bikepark.sim.trajectory import OUTPUT_COLUMNS

BAR = 1e-6  # max error in x, y, theta, v over all samples


@pytest.fixture(scope="module")
def sample():
    return engine_sample()


@pytest.fixture(scope="module")
def numba_result(sample):
    return engines.simulate_chunk(sample, engine="numba")


# ---------------------------------------------------------------------------
# The law is compiled from its own source and equals the numpy law
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["psi", "feedback_normalized", "closed_loop_normalized",
                                  "output", "lyapunov"])
def test_compiled_law_runs_the_law_bytecode(name):
    func = getattr(law, name)
    assert compiled(func).py_func.__code__ is func.__code__


#: A global the compiler cannot take from one source (a mapping).
TABLE = {"k1": 0.6}


def test_a_global_that_is_not_one_source_is_refused():
    from bikepark.sim.engines.numba import compiler

    def uses_a_mapping():
        return TABLE["k1"]

    with pytest.raises(RuntimeError, match="uses the global 'TABLE' .dict., which cannot "
                                           "be compiled from one source"):
        compiler.compiled(uses_a_mapping)


def test_a_module_global_is_a_namespace_of_compiled_functions():
    """``law.N(s)``: the module's function compiled from its own bytecode, equal to it."""
    def uses_a_module(s):
        return law.N(s) + law.sinc(s)

    assert compiled(uses_a_module, inline=False)(0.7) == uses_a_module(0.7)


_closed_loop = compiled(law.closed_loop_normalized)


@numba.njit
def _eval_rhs(s, p):
    out = np.empty_like(s)
    for i in range(s.shape[0]):
        a, b, c, d = _closed_loop(s[i, 0], s[i, 1], s[i, 2], s[i, 3],
                                  p[i, 0], p[i, 1], p[i, 2], p[i, 3], p[i, 4])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a, b, c, d
    return out


def test_jitted_rhs_equals_numpy_law():
    rng = np.random.default_rng(0)
    n = 5000
    log_rho = rng.uniform(-20.0, 3.0, n)
    s = np.column_stack([
        log_rho,
        rng.normal(0, 3, n) * np.exp(-log_rho * rng.uniform(0, 1, n)),  # delta up to ~pi
        rng.normal(0, 3, n), rng.normal(0, 10, n),
    ])
    p = np.column_stack([rng.uniform(0.1, 2, n), rng.uniform(1.01, 3, n),
                         rng.uniform(0.1, 3, n), rng.uniform(0.1, 3, n), rng.uniform(1, 6, n)])
    ref = np.column_stack(law.closed_loop_normalized(*s.T, *p.T))
    got = _eval_rhs(s, p)
    # relative to the size of the derivative vector (single components can cancel)
    normwise = np.max(np.abs(got - ref), axis=1) / np.max(np.abs(ref), axis=1)
    assert normwise.max() < 1e-13
    assert np.median(np.abs(got - ref) / np.abs(ref)) < 1e-15


def test_output_kernel_equals_outputs_from_normalized(sample):
    c = sample[3]
    y0, params, target, shift, _ = en.prepare([c])
    states, code, _, _ = en.integrate_normalized(y0, params, c.times)
    cols = en.outputs(states, params, target, shift, code == integrator.CODE_OK)
    ref = reference.outputs_from_normalized(c, c.times, *states[:, 0], theta_shift=shift[0])
    for k, name in enumerate(en.NORMALIZED_OUTPUTS):
        np.testing.assert_allclose(cols[k, 0], ref[name], rtol=1e-12, atol=1e-12)


def test_compiled_prepare_equals_initial_state():
    """prepare() runs initial_polar and polar_to_normalized compiled; it must agree with
    bikepark.sim.case.initial_state (numpy) case by case."""
    rng = np.random.default_rng(3)
    cases = engine_sample(40, seed=3, horizon=2.0, dt=0.1)
    cases += [case(0.0, 0.0, 0.0, 0.0, horizon=2.0, dt=0.1),  # parked
              case(0.5, -0.3, 0.4 + 2 * math.pi, 0.0, target=(0.5, -0.3, 0.4), horizon=2.0,
                   dt=0.1),  # parked, heading one turn off
              case(0.0, 0.0, 1.0, 0.0, horizon=2.0, dt=0.1),  # excluded
              case(0.0, 0.0, 0.0, 0.5, REVERSE, horizon=2.0, dt=0.1),  # excluded
              case(-2.0, 0.0, math.pi, 0.0, horizon=2.0, dt=0.1)]
    cases += [case(*rng.uniform(-9, 9, 2), rng.uniform(-12, 12), rng.uniform(-5, 5),
                   horizon=2.0, dt=0.1) for _ in range(200)]
    y0, _, _, shift, kind = en.prepare(cases)
    for i, c in enumerate(cases):
        try:
            init = initial_state(c)
        except ExcludedSetError:
            assert kind[i] == KIND_EXCLUDED and np.all(np.isnan(y0[i]))
            continue
        assert shift[i] == init.theta_shift
        if init.parked:
            assert kind[i] == KIND_PARKED and np.all(np.isnan(y0[i]))
            continue
        assert kind[i] == KIND_RUN
        want = (math.log(init.rho), init.bar_delta, init.bar_z, init.bar_v)
        np.testing.assert_allclose(y0[i], want, rtol=1e-14, atol=1e-15)
    assert list(kind).count(KIND_PARKED) == 2 and list(kind).count(KIND_EXCLUDED) == 2


def test_cache_stamp_covers_the_numerical_core(tmp_path):
    kernel = en.kernel_for(models.normalized_model(), "Tsit5", False)
    stamp = cache.source_stamp()
    assert kernel._cache._impl.locator.get_source_stamp() == stamp
    assert compiled(law.psi)._cache._impl.locator.get_source_stamp() == stamp
    copy = tmp_path / "bikepark"
    for d in cache.CORE_DIRS:
        shutil.copytree(cache.PACKAGE / d, copy / d)
    assert cache.source_stamp(copy) == stamp  # same files, same stamp
    for rel in ("controllers/polar_bicycle.py", "plant/actuators.py", "sim/metrics.py"):
        target = copy / rel
        original = target.read_bytes()
        target.write_bytes(original + b"\n# an edit\n")
        assert cache.source_stamp(copy) != stamp, rel
        target.write_bytes(original)
        assert cache.source_stamp(copy) == stamp, rel


# ---------------------------------------------------------------------------
# Accuracy: the 1e-6 bar, and agreement with the scipy engine
# ---------------------------------------------------------------------------


def test_sample_has_winding_cases(numba_result):
    delta = numba_result.columns["delta"]
    assert np.any(np.nanmax(np.abs(delta), axis=1) > math.pi)


def _tight_reference(cases, checked):
    """x, y, theta, v of ``cases`` (rows: ``STATE``) by the engine's DOP853 at rtol 1e-12,
    atol 1e-14, itself checked against scipy's solve_ivp at the same tolerances on the
    cases ``checked`` (a second integration path; a few, as scipy's cost is per case in
    Python)."""
    y0, params, target, shift, kind = en.prepare(cases)
    active = kind == KIND_RUN
    states, code, _, _ = en.integrate_normalized(y0, params, cases[0].times, active,
                                                 "DOP853", 1e-12, 1e-14)
    assert np.all(code[active] == integrator.CODE_OK)
    out = en.outputs(states, params, target, shift, code == integrator.CODE_OK)
    ref = out[[en.NORMALIZED_OUTPUTS.index(name) for name in STATE]]
    for i in checked:
        traj = reference.simulate(cases[i], rtol=1e-12, atol=1e-14)
        for k, name in enumerate(STATE):
            assert np.max(np.abs(ref[k, i] - traj[name])) < 1e-8, (i, name)
    return ref


def test_default_tolerances_meet_the_bar_against_tight_reference(numba_result, sample):
    """All 16 cases against the tight reference; scipy's own tight solution checks it on
    a forward winding start and a reverse one, both to moved targets, and a reverse start
    at a random heading (the engines at default tolerances agree case by case:
    test_numba_and_scipy_engines_agree)."""
    assert numba_result.status == ["ok"] * len(sample)
    ref = _tight_reference(sample, checked=(0, 5, 7))
    got = np.stack([numba_result.columns[name] for name in STATE])
    assert np.max(np.abs(got - ref)) <= BAR


def test_numba_and_scipy_engines_agree(numba_result, sample):
    ref = engines.simulate_chunk(sample, engine="scipy")
    assert ref.status == numba_result.status
    assert sorted(ref.columns) == sorted(numba_result.columns)
    np.testing.assert_array_equal(ref.t, numba_result.t)
    np.testing.assert_array_equal(ref.n_valid, numba_result.n_valid)
    for name in ref.columns:
        assert ref.columns[name].shape == numba_result.columns[name].shape
    for name in STATE + ("rho", "delta", "gamma"):
        assert np.max(np.abs(ref.columns[name] - numba_result.columns[name])) <= BAR, name


def test_dop853_option_meets_the_bar():
    """Three winding starts over 8 s (the start-up transient, where the pairs differ, is in
    the first seconds)."""
    cases = engine_sample(n=3, horizon=8.0)
    out = en.simulate_chunk_numba(cases, method="DOP853")
    for i, c in enumerate(cases):
        ref = reference.simulate(c, rtol=1e-12, atol=1e-14)
        for name in STATE:
            assert np.max(np.abs(out.columns[name][i] - ref[name])) <= BAR


def test_default_tolerances_meet_the_bar_on_a_broad_sample():
    """600 seeded cases (winding starts, reverse gains, v0 != 0, moved targets) against
    the engine's DOP853 at rtol 1e-12, atol 1e-14, itself checked against scipy on a few."""
    cases = engine_sample(n=300, seed=12) + engine_sample(n=300, seed=13)
    ref = _tight_reference(cases, checked=(0, 55, 271, 313))
    y0, params, target, shift, kind = en.prepare(cases)
    active = kind == KIND_RUN
    states, code, _, _ = en.integrate_normalized(y0, params, cases[0].times, active)
    assert np.all(code[active] == integrator.CODE_OK)
    got = en.outputs(states, params, target, shift, code == integrator.CODE_OK)
    rows = [en.NORMALIZED_OUTPUTS.index(name) for name in STATE]
    assert np.nanmax(np.abs(got[rows] - ref)) <= BAR


def _order_conditions(A, b, c, order):
    """Residuals of the Runge-Kutta order conditions up to ``order`` (<= 5) for the
    weights ``b`` (Butcher 1987; the trees as nested products of A, c)."""
    Ac = A @ c
    conds = [(b.sum(), 1.0), (b @ c, 1 / 2)]
    if order >= 3:
        conds += [(b @ c**2, 1 / 3), (b @ Ac, 1 / 6)]
    if order >= 4:
        conds += [(b @ c**3, 1 / 4), (b @ (c * Ac), 1 / 8), (b @ (A @ c**2), 1 / 12),
                  (b @ (A @ Ac), 1 / 24)]
    if order >= 5:
        conds += [(b @ c**4, 1 / 5), (b @ (c**2 * Ac), 1 / 10), (b @ (c * (A @ c**2)), 1 / 15),
                  (b @ (c * (A @ Ac)), 1 / 30), (b @ Ac**2, 1 / 20), (b @ (A @ c**3), 1 / 20),
                  (b @ (A @ (c * Ac)), 1 / 40), (b @ (A @ (A @ c**2)), 1 / 60),
                  (b @ (A @ (A @ Ac)), 1 / 120)]
    return np.array([got - want for got, want in conds])


@pytest.mark.parametrize("method", ["Tsit5", "RK45"])
def test_tableau_satisfies_the_order_conditions(method):
    _, order, s, A, B, C, E, _, P = tableaus.TABLEAUS[method]
    # stages 0..s-1, plus the first-same-as-last stage s evaluated at the new solution
    full = np.zeros((s + 1, s + 1))
    full[:s, :s] = A[:s, :s]
    full[s, :s] = B
    c = full.sum(axis=1)  # row-sum condition
    np.testing.assert_allclose(c[:s], C[:s], rtol=0, atol=1e-15)  # the tabulated nodes
    b = np.append(B, 0.0)
    # float64 coefficients of magnitude up to 13 leave residuals of about 1e-14; any
    # single coefficient off by 2e-11 or more fails (checked by perturbing each in turn)
    assert np.max(np.abs(_order_conditions(full, b, c, 5))) < 1e-13
    # the embedded pair: b_hat = b + E (up to the sign convention of E) is of order 4,
    # and not of order 5 (else the error estimate would be zero)
    b_hat = b + E if abs((b + E).sum() - 1) < 1e-13 else b - E
    assert np.max(np.abs(_order_conditions(full, b_hat, c, order))) < 1e-13
    assert np.max(np.abs(_order_conditions(full, b_hat, c, 5))) > 1e-6
    # dense output: b_i(x) = sum_r P[i, r] x^(r+1) reproduces b at x = 1 and is a
    # continuous extension of order 4: sum_i b_i(x) phi_i = x^k / gamma(tree) per tree
    powers = np.arange(1, P.shape[1] + 1)
    np.testing.assert_allclose(P.sum(axis=1), b, rtol=0, atol=1e-13)
    for x in (0.1, 0.37, 0.5, 0.9):
        bx = P @ x**powers
        want = np.array([x, x**2 / 2, x**3 / 3, x**3 / 6, x**4 / 4, x**4 / 8, x**4 / 12,
                         x**4 / 24])
        got = _order_conditions(full, bx, c, 4) + np.array([1.0, 1 / 2, 1 / 3, 1 / 6, 1 / 4,
                                                             1 / 8, 1 / 12, 1 / 24])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


@pytest.mark.parametrize("method", list(tableaus.METHOD_CODES))
def test_results_do_not_depend_on_lanes_or_partners(method):
    """Cases share the kernel's lanes (N_LANES at a time, stages interleaved): alone, in
    order or reversed, every case gets bit-identical states and nfev (the threaded kernel:
    test_parallel_kernel_gives_identical_results)."""
    cases = engine_sample(n=5, horizon=5.0)
    y0, params, _, _, kind = en.prepare(cases)
    active = kind == KIND_RUN
    t = cases[0].times

    def run(order):
        st, code, t_end, nfev = en.integrate_normalized(y0[order], params[order], t,
                                                        active[order], method)
        back = np.argsort(order)
        return st[:, back], code[back], t_end[back], nfev[back]

    together = run(np.arange(len(cases)))
    alone = [run(np.array([i])) for i in range(len(cases))]
    one_by_one = (np.concatenate([r[0] for r in alone], axis=1),
                  *(np.concatenate([r[k] for r in alone]) for k in (1, 2, 3)))
    for other in (run(np.arange(len(cases))[::-1]), one_by_one):
        for a, b in zip(together, other, strict=True):
            np.testing.assert_array_equal(a, b)


def test_parallel_kernel_gives_identical_results(sample):
    cases = sample[:6]
    serial = en.simulate_chunk_numba(cases)
    threaded = en.simulate_chunk_numba(cases, parallel=True)
    for name in serial.columns:
        np.testing.assert_array_equal(serial.columns[name], threaded.columns[name])


def test_chunk_order_does_not_change_results(sample):
    cases = sample[:5]
    forward = en.simulate_chunk_numba(cases)
    backward = en.simulate_chunk_numba(cases[::-1])
    for name in forward.columns:
        np.testing.assert_array_equal(forward.columns[name], backward.columns[name][::-1])


# ---------------------------------------------------------------------------
# Statuses: excluded, parked, failed
# ---------------------------------------------------------------------------


def _grid(*starts):
    return [case(*s, horizon=2.0, dt=0.05) for s in starts]


def test_excluded_parked_and_ok_in_one_chunk():
    cases = _grid(
        (0.0, 0.0, 0.3, 0.0),   # on the target, misaligned: excluded
        (0.0, 0.0, 0.0, 0.0),   # parked
        (0.0, 0.0, 0.0, 1.0),   # on the target, moving: excluded
        (1.0, 2.0, 0.0, 0.0),   # ordinary
    )
    out = engines.simulate_chunk(cases, engine="numba")
    ref = engines.simulate_chunk(cases, engine="scipy")
    assert out.status == ["excluded", "ok", "excluded", "ok"] == ref.status
    for i in (0, 2):
        with pytest.raises(ExcludedSetError) as exc:
            initial_state(cases[i])
        assert out.message[i] == str(exc.value) == ref.message[i]
        assert all(np.all(np.isnan(col[i])) for col in out.columns.values())
    parked = reference.parked_trajectory(cases[1])
    for name, col in out.columns.items():
        np.testing.assert_array_equal(col[1], parked[name])
    assert out.message[1] == out.message[3] == ""


def test_failures_are_reported_per_case_with_a_reason():
    cases = _grid((1.0, 2.0, 0.0, 0.0), (1.0, 2.0, 0.0, 1e300))
    out = en.simulate_chunk_numba(cases)
    assert out.status == ["ok", "failed"]
    assert "non-finite" in out.message[1]
    assert all(np.all(np.isnan(col[1])) for col in out.columns.values())
    assert engines.simulate_chunk(cases, engine="scipy").status == ["ok", "failed"]

    capped = en.simulate_chunk_numba(cases[:1], max_steps=3)
    assert capped.status == ["failed"]
    assert "maximum number of steps (3) exceeded" in capped.message[0]
    assert all(np.all(np.isnan(col[0])) for col in capped.columns.values())


def test_bad_tolerance_and_method_are_parameter_errors():
    cases = _grid((1.0, 2.0, 0.0, 0.0))
    with pytest.raises(ParameterError, match="rtol"):
        en.simulate_chunk_numba(cases, rtol=-1.0)
    with pytest.raises(ParameterError, match="method"):
        en.simulate_chunk_numba(cases, method="Euler")


#: A fresh interpreter warming up the scipy, then the numba engine: whether numba is
#: imported after the first, and which kernels are loaded before and after the second.
_WARM_UP = """\
import json, sys
from bikepark.sim import engines
engines.warm_up("scipy")
after_scipy = "numba" in sys.modules
from bikepark.sim.engines.numba import engine as en
before = en.loaded_kernels()
engines.warm_up("numba")
print(json.dumps([after_scipy, before, en.loaded_kernels()]))
"""


def test_warm_up_loads_the_default_kernels_and_rejects_unknown_names():
    """What a pool worker's warm-up must leave: the paper's loop with the default method
    loaded (from the compile cache, or compiled), and for the scipy engine nothing (not
    even numba imported)."""
    r = run_python("-c", _WARM_UP)
    assert r.returncode == 0, r.stderr
    after_scipy, before, after = json.loads(r.stdout)
    assert after_scipy is False
    assert before == []
    assert after == [["normalized", en.DEFAULT_METHOD, False]]
    with pytest.raises(ParameterError, match="engine"):
        engines.warm_up("euler")


# ---------------------------------------------------------------------------
# Summaries: hand cases, and the compiled kernel against the same source interpreted
# ---------------------------------------------------------------------------


ONE_DEGREE = math.radians(1.0)


def _summarize(t, cols, lam=np.nan, tol=(0.01, ONE_DEGREE, 0.01), limits=(np.inf,) * 2,
               n_valid=None, diverged=False, compiled_kernel=True):
    """Run the summary kernel (compiled or interpreted) on one synthetic trajectory."""
    m = len(t)
    stacked = [cols[c][None, :] for c in OUTPUT_COLUMNS]
    out = np.empty((metrics.N_METRICS, 1))
    finite = np.zeros(1, dtype=np.bool_)
    kernel = compiled(metrics.summarize_rows, inline=False) if compiled_kernel \
        else metrics.summarize_rows
    kernel(t, np.array([m if n_valid is None else n_valid]), *stacked, np.array([lam]),
           np.zeros(1), np.array([tol], dtype=float), np.array([limits], dtype=float),
           np.array([diverged]), np.ones(1, dtype=np.bool_), out, finite)
    return {name: out[k, 0] for k, name in enumerate(metrics.SUMMARY_COLUMNS)}, finite[0]


def _synthetic(m=6):
    t = np.linspace(0.0, 0.5, m)
    cols = {c: np.zeros(m) for c in OUTPUT_COLUMNS}
    cols["rho"][:] = 1.0
    cols["V"][:] = 1.0
    return t, cols


@pytest.mark.parametrize("compiled_kernel", [True, False])
def test_summaries_hand_cases(compiled_kernel):
    kw = {"compiled_kernel": compiled_kernel}
    # hysteresis: +0.5 -> +-0.5 mm/s (inside the band, ignored) -> -0.5 -> 0 -> +0.5: 2 cusps
    t, cols = _synthetic()
    cols["v"][:] = [0.5, 0.0005, -0.0005, -0.5, 0.0, 0.5]
    got, finite = _summarize(t, cols, **kw)
    assert finite and got["cusps"] == 2
    # path: trapezoid of |v| by hand, dt = 0.1
    speeds = np.abs(cols["v"])
    assert got["path_length"] == pytest.approx(0.1 * (speeds[1:] + speeds[:-1]).sum() / 2,
                                               rel=1e-15)
    # rates by finite differences: steer 0, 0, 0.2, 0.2, ... -> 0.2 / 0.1 = 2 rad/s
    t, cols = _synthetic()
    cols["steer"][2:] = 0.2
    cols["accel_cmd"][:] = [0.0, 1.0, -1.0, 0.0, 0.0, 0.0]
    got, _ = _summarize(t, cols, limits=(0.1, 0.5), **kw)
    assert got["peak_abs_steer_rate"] == pytest.approx(2.0, rel=1e-14)
    assert got["peak_abs_jerk_cmd"] == pytest.approx(20.0, rel=1e-14)
    assert got["peak_abs_accel_cmd"] == 1.0 and got["peak_abs_accel"] == 0.0
    # saturated fractions: steer_cmd is 0 (never above 0.1); accel_cmd above 0.5 twice in 6
    assert got["steer_saturated"] == 0.0 and got["accel_saturated"] == pytest.approx(2 / 6)

    # parked from the 4th sample on, with theta = 2 pi + 0.001 against theta* = 0 (wrapped)
    t, cols = _synthetic()
    cols["rho"][:] = [1.0, 1.0, 0.5, 0.005, 0.001, 0.0]
    cols["theta"][:] = 2 * math.pi + 0.001
    cols["v"][:3] = 1.0
    got, _ = _summarize(t, cols, **kw)
    assert got["t_park"] == t[3] == got["t_rho"]
    assert got["outcome"] == metrics.OUTCOME_PARKED
    assert got["heading_error_final"] == pytest.approx(0.001, rel=1e-9)
    got, _ = _summarize(t, cols, tol=(0.004, math.radians(1.0), 0.01), **kw)  # a tighter rho
    assert got["t_park"] == t[4]
    cols["rho"][-1] = 0.02  # not parked at the end: NaN
    got, _ = _summarize(t, cols, **kw)
    assert np.isnan(got["t_park"]) and np.isnan(got["t_rho"])
    assert got["outcome"] == metrics.OUTCOME_NOT_PARKED
    # a case that stopped early: metrics over its valid samples, outcome diverged
    got, _ = _summarize(t, cols, n_valid=3, diverged=True, **kw)
    assert got["t_end"] == t[2] and got["rho_final"] == 0.5
    assert got["outcome"] == metrics.OUTCOME_DIVERGED and np.isnan(got["t_park"])

    # bound ratio of V = exp(-t): max_t exp((2 lambda - 1) t), at t = 0 for lambda = 0.25
    # (ratio 1) and at t = T = 0.5 for lambda = 1 (ratio e^0.5, a violated bound)
    t, cols = _synthetic()
    cols["V"][:] = np.exp(-t)
    got, _ = _summarize(t, cols, lam=0.25, **kw)
    assert got["bound_ratio"] == 1.0
    got, _ = _summarize(t, cols, lam=1.0, **kw)
    assert got["bound_ratio"] == pytest.approx(np.exp(0.5), rel=1e-14)
    got, _ = _summarize(t, cols, **kw)  # Theorem 1 does not apply: no columns
    assert np.isnan(got["bound_ratio"]) and np.isnan(got["V0"])
    cols["V"][:] = 0.0
    got, _ = _summarize(t, cols, lam=0.25, **kw)
    assert np.isnan(got["bound_ratio"]) and got["V0"] == 0.0


@pytest.mark.parametrize("column", [c for c in OUTPUT_COLUMNS if c != "V"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_summaries_flag_any_non_finite_value(column, bad):
    t, cols = _synthetic()
    cols[column][4] = bad
    got, finite = _summarize(t, cols)
    assert not finite
    assert all(np.isnan(v) for v in got.values())


def test_compiled_summaries_equal_the_interpreted_source(numba_result, sample):
    """The same source run by numba and by Python, on the sample and on a chunk holding
    parked, excluded and failed cases: equal to 1e-12 with the same NaN pattern."""
    short = engine_sample(horizon=2.0, dt=0.05)
    mixed = short + _grid((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.3, 0.0), (1.0, 2.0, 0.0, 1e300))
    res = engines.simulate_chunk(mixed, engine="numba")
    assert res.status[-3:] == ["ok", "excluded", "failed"]
    for result, cases in ((numba_result, sample), (res, mixed)):
        got, fin_got = en.summarize(result, cases)
        want, fin_want = engines.base.summarize_with(metrics.summarize_rows, result, cases)
        np.testing.assert_array_equal(fin_got, fin_want)
        for c in metrics.SUMMARY_COLUMNS:
            np.testing.assert_allclose(got[c], want[c], rtol=1e-12, atol=0, err_msg=c)
    got, _ = en.summarize(numba_result, sample)
    assert np.nanmax(got["cusps"]) >= 1 and np.isfinite(got["t_park"]).any()
    got, _ = en.summarize(res, mixed)
    assert np.isnan(got["bound_ratio"][len(short)])  # parked start: V(0) = 0
