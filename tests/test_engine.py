"""The numba engine against the numpy law, the scipy engine and a tight reference.

No timings here (speed is measured by ``benchmarks/bench.py``).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from bikepark import engine_numba as en
from bikepark import engines, law, simulate
from bikepark.simulate import Case

FORWARD = law.Gains(0.6, 1.4, 1.0, 2.0)
REVERSE = law.Gains(1.2, 1.5, 0.4, 0.8)
STATE_COLUMNS = ("x", "y", "theta", "v")
BAR = 1e-6  # issue 6: max error in x, y, theta, v over all samples


def sample_cases(n: int = 16, seed: int = 6, horizon: float = 20.0, dt: float = 0.01):
    """Seeded sample: winding starts (theta0 = +-pi), targets behind the car, v0 != 0,
    forward and reverse gains, a non-zero target pose."""
    rng = np.random.default_rng(seed)
    cases = []
    for i in range(n):
        gains = FORWARD if i % 2 == 0 else REVERSE
        theta0 = (math.pi, -math.pi, 0.0, rng.uniform(-math.pi, math.pi))[i % 4]
        x0 = rng.uniform(0.5, 5.0) if i % 3 == 0 else rng.uniform(-5.0, 5.0)  # behind: x0 > 0
        y0 = rng.uniform(-5.0, 5.0)
        v0 = 0.0 if i % 4 == 1 else rng.uniform(-3.0, 3.0)
        target = (0.0, 0.0, 0.0) if i % 5 else (0.5, -0.3, 0.4)
        cases.append(Case(x0, y0, theta0, v0, gains, 4.5, target, horizon, dt))
    return cases


@pytest.fixture(scope="module")
def sample():
    return sample_cases()


@pytest.fixture(scope="module")
def numba_result(sample):
    return engines.simulate_chunk(sample, engine="numba")


# ---------------------------------------------------------------------------
# The law is compiled from its own source and equals the numpy law
# ---------------------------------------------------------------------------


def test_jitted_law_is_compiled_from_the_law_bytecode():
    for name in en.LAW_FUNCTIONS:
        assert getattr(en.JIT, name).py_func.__code__ is getattr(law, name).__code__


@numba.njit
def _eval_rhs(s, p):
    out = np.empty_like(s)
    for i in range(s.shape[0]):
        a, b, c, d = en._closed_loop(s[i, 0], s[i, 1], s[i, 2], s[i, 3],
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


def test_output_kernel_equals_outputs_from_normalized(numba_result, sample):
    case = sample[3]
    y0, params, target, shift, _, _ = en.prepare([case])
    states, code, _, _ = en.integrate_normalized(y0, params, case.times)
    cols = en.outputs(states, params, target, shift, code == en.CODE_OK)
    ref = simulate.outputs_from_normalized(case, case.times, *states[:, 0],
                                           theta_shift=shift[0])
    for k, name in enumerate(en.OUTPUT_COLUMNS):
        np.testing.assert_allclose(cols[k, 0], ref[name], rtol=1e-12, atol=1e-12)


def test_compiled_prepare_equals_initial_state():
    """prepare() runs model.initial_polar and law.polar_to_normalized compiled; it must
    agree with simulate.initial_state (numpy) case by case, statuses and messages too."""
    rng = np.random.default_rng(3)
    cases = sample_cases(40, seed=3)
    cases += [Case(0.0, 0.0, 0.0, 0.0, FORWARD, 4.5, (0.0, 0.0, 0.0), 2.0, 0.1),  # parked
              Case(0.5, -0.3, 0.4 + 2 * math.pi, 0.0, FORWARD, 4.5, (0.5, -0.3, 0.4), 2.0,
                   0.1),  # parked, heading one turn off
              Case(0.0, 0.0, 1.0, 0.0, FORWARD, 4.5, (0.0, 0.0, 0.0), 2.0, 0.1),  # excluded
              Case(0.0, 0.0, 0.0, 0.5, REVERSE, 4.5, (0.0, 0.0, 0.0), 2.0, 0.1),  # excluded
              Case(-2.0, 0.0, math.pi, 0.0, FORWARD, 4.5, (0.0, 0.0, 0.0), 2.0, 0.1)]
    cases += [Case(*rng.uniform(-9, 9, 2), rng.uniform(-12, 12), rng.uniform(-5, 5), FORWARD,
                   4.5, (0.0, 0.0, 0.0), 2.0, 0.1) for _ in range(200)]
    y0, _, _, shift, kind, message = en.prepare(cases)
    for i, case in enumerate(cases):
        try:
            init = simulate.initial_state(case)
        except simulate.ExcludedSetError as exc:
            assert (kind[i], message[i], shift[i]) == ("skipped", str(exc), 0.0)
            assert np.all(np.isnan(y0[i]))
            continue
        assert shift[i] == init.theta_shift
        if init.parked:
            assert kind[i] == "parked" and np.all(np.isnan(y0[i]))
            continue
        assert kind[i] == "run"
        want = (math.log(init.rho), init.bar_delta, init.bar_z, init.bar_v)
        np.testing.assert_allclose(y0[i], want, rtol=1e-14, atol=1e-15)
    assert kind.count("parked") == 2 and kind.count("skipped") == 2


def test_cache_stamp_covers_law_model_and_engine(tmp_path, monkeypatch):
    assert en.JIT.psi._cache._impl.locator.get_source_stamp() == en._SOURCE_STAMP
    assert en._KERNELS["RK45"]["serial"]._cache._impl.locator.get_source_stamp() == \
        en._SOURCE_STAMP
    copies = []
    for path in en._SOURCES:
        copy = tmp_path / path.name
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    monkeypatch.setattr(en, "_SOURCES", tuple(copies))
    assert en._source_stamp() == en._SOURCE_STAMP
    copies[0].write_text(copies[0].read_text() + "\n# an edit of law.py\n")
    assert en._source_stamp() != en._SOURCE_STAMP


# ---------------------------------------------------------------------------
# Accuracy: the 1e-6 bar, and agreement with the scipy engine
# ---------------------------------------------------------------------------


def test_sample_has_winding_cases(numba_result):
    delta = numba_result.columns["delta"]
    assert np.any(np.nanmax(np.abs(delta), axis=1) > math.pi)


def test_default_tolerances_meet_the_bar_against_tight_reference(numba_result, sample):
    assert numba_result.status == ["ok"] * len(sample)
    worst = 0.0
    for i, case in enumerate(sample):
        ref = simulate.simulate(case, rtol=1e-12, atol=1e-14)
        for name in STATE_COLUMNS:
            worst = max(worst, float(np.max(np.abs(numba_result.columns[name][i] - ref[name]))))
    assert worst <= BAR


def test_numba_and_scipy_engines_agree(numba_result, sample):
    ref = engines.simulate_chunk(sample, engine="scipy")
    assert ref.status == numba_result.status
    assert sorted(ref.columns) == sorted(numba_result.columns)
    np.testing.assert_array_equal(ref.t, numba_result.t)
    for name in ref.columns:
        assert ref.columns[name].shape == numba_result.columns[name].shape
    for name in STATE_COLUMNS + ("rho", "delta", "gamma"):
        assert np.max(np.abs(ref.columns[name] - numba_result.columns[name])) <= BAR, name


def test_dop853_option_meets_the_bar(sample):
    out = en.simulate_chunk_numba(sample[:4], method="DOP853")
    for i, case in enumerate(sample[:4]):
        ref = simulate.simulate(case, rtol=1e-12, atol=1e-14)
        for name in STATE_COLUMNS:
            assert np.max(np.abs(out.columns[name][i] - ref[name])) <= BAR


def test_default_tolerances_meet_the_bar_on_a_broad_sample():
    """600 seeded cases (winding starts, reverse gains, v0 != 0, moved targets) against
    the engine's DOP853 at rtol 1e-12, atol 1e-14, itself checked against scipy on a few."""
    cases = sample_cases(n=300, seed=12) + sample_cases(n=300, seed=13)
    y0, params, target, shift, kind, _ = en.prepare(cases)
    active = np.array([k == "run" for k in kind])
    t = cases[0].times
    ref_states, ref_code, _, _ = en.integrate_normalized(y0, params, t, active, "DOP853",
                                                         1e-12, 1e-14)
    assert np.all(ref_code[active] == en.CODE_OK)
    ref = en.outputs(ref_states, params, target, shift, ref_code == en.CODE_OK)
    for i in (0, 55, 271, 313):  # the reference itself, against scipy's solve_ivp
        traj = simulate.simulate(cases[i], rtol=1e-12, atol=1e-14)
        for name in STATE_COLUMNS:
            assert np.max(np.abs(ref[en.OUTPUT_COLUMNS.index(name), i] - traj[name])) < 1e-8
    states, code, _, _ = en.integrate_normalized(y0, params, t, active)
    assert np.all(code[active] == en.CODE_OK)
    got = en.outputs(states, params, target, shift, code == en.CODE_OK)
    rows = [en.OUTPUT_COLUMNS.index(name) for name in STATE_COLUMNS]
    assert np.nanmax(np.abs(got[rows] - ref[rows])) <= BAR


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
    _, order, s, A, B, C, E, _, P = en._tableau(method)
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


@pytest.mark.parametrize("method", list(en.METHOD_CODES))
def test_results_do_not_depend_on_lanes_or_partners(sample, method):
    """Cases share the kernel's lanes (en.N_LANES at a time, stages interleaved): alone,
    in order, reversed or threaded, every case gets bit-identical states and nfev."""
    cases = sample[:7]
    y0, params, _, _, kind, _ = en.prepare(cases)
    active = np.array([k == "run" for k in kind])
    t = cases[0].times

    def run(order, parallel=False):
        st, code, t_end, nfev = en.integrate_normalized(y0[order], params[order], t,
                                                        active[order], method,
                                                        parallel=parallel)
        back = np.argsort(order)
        return st[:, back], code[back], t_end[back], nfev[back]

    together = run(np.arange(len(cases)))
    alone = [run(np.array([i])) for i in range(len(cases))]
    one_by_one = (np.concatenate([r[0] for r in alone], axis=1),
                  *(np.concatenate([r[k] for r in alone]) for k in (1, 2, 3)))
    for other in (run(np.arange(len(cases))[::-1]), run(np.arange(len(cases)), True),
                  one_by_one):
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
# Statuses: skipped, parked, failed
# ---------------------------------------------------------------------------


def _grid(*cases):
    return [Case(*c, horizon=2.0, dt=0.05) for c in cases]


def test_excluded_parked_and_ok_in_one_chunk():
    cases = _grid(
        (0.0, 0.0, 0.3, 0.0, FORWARD),   # on the target, misaligned: excluded
        (0.0, 0.0, 0.0, 0.0, FORWARD),   # parked
        (0.0, 0.0, 0.0, 1.0, FORWARD),   # on the target, moving: excluded
        (1.0, 2.0, 0.0, 0.0, FORWARD),   # ordinary
    )
    out = engines.simulate_chunk(cases, engine="numba")
    ref = engines.simulate_chunk(cases, engine="scipy")
    assert out.status == ["skipped", "ok", "skipped", "ok"] == ref.status
    for i in (0, 2):
        with pytest.raises(simulate.ExcludedSetError) as exc:
            simulate.initial_state(cases[i])
        assert out.message[i] == str(exc.value) == ref.message[i]
        assert all(np.all(np.isnan(col[i])) for col in out.columns.values())
    parked = simulate.parked_trajectory(cases[1])
    for name, col in out.columns.items():
        np.testing.assert_array_equal(col[1], parked[name])
    assert out.message[1] == out.message[3] == ""


def test_failures_are_reported_per_case_with_a_reason():
    cases = _grid((1.0, 2.0, 0.0, 0.0, FORWARD), (1.0, 2.0, 0.0, 1e300, FORWARD))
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
    cases = _grid((1.0, 2.0, 0.0, 0.0, FORWARD))
    with pytest.raises(law.ParameterError, match="rtol"):
        en.simulate_chunk_numba(cases, rtol=-1.0)
    with pytest.raises(law.ParameterError, match="method"):
        en.simulate_chunk_numba(cases, method="Euler")


def test_registered_as_default_engine():
    assert "numba" in engines.ENGINES
    assert engines.DEFAULT_ENGINE == "numba"


def test_warm_up_loads_the_engine_and_rejects_unknown_names():
    from bikepark import engines
    from bikepark.errors import ParameterError

    engines.warm_up("numba")
    engines.warm_up("scipy")
    with pytest.raises(ParameterError, match="engine"):
        engines.warm_up("euler")


# ---------------------------------------------------------------------------
# Compiled summary metrics equal the numpy reference (bikepark.metrics)
# ---------------------------------------------------------------------------


def _compare_summaries(result, rate, theta_target):
    """The compiled summaries of ``result`` against metrics.summarize on its ok rows."""
    from bikepark import metrics

    rows = np.array([s == "ok" for s in result.status])
    got, finite = en.summarize(result.t, result.columns, rate, theta_target, rows)
    np.testing.assert_array_equal(finite, rows)
    want = metrics.summarize(result.t, {c: a[rows] for c, a in result.columns.items()},
                             np.asarray(rate)[rows], np.asarray(theta_target)[rows])
    for c in metrics.SUMMARY_COLUMNS:
        assert np.all(np.isnan(got[c][~rows])), c
        np.testing.assert_allclose(got[c][rows], want[c], rtol=1e-12, atol=0, err_msg=c)
        np.testing.assert_array_equal(np.isnan(got[c][rows]), np.isnan(want[c]), err_msg=c)
    return got


def test_compiled_summaries_equal_numpy_metrics(numba_result, sample):
    rate = [c.gains.rate for c in sample]
    got = _compare_summaries(numba_result, rate, [c.target[2] for c in sample])
    # the sample exercises the branches: reversals, parked and not-yet-parked ends
    assert np.nanmax(got["cusps"]) >= 1
    assert np.isfinite(got["t_park"]).any()
    short = sample_cases(horizon=2.0, dt=0.05)
    mixed = short + _grid((0.0, 0.0, 0.0, 0.0, FORWARD), (0.0, 0.0, 0.3, 0.0, FORWARD),
                          (1.0, 2.0, 0.0, 1e300, FORWARD))
    res = engines.simulate_chunk(mixed, engine="numba")
    assert res.status[-3:] == ["ok", "skipped", "failed"]
    got = _compare_summaries(res, [c.gains.rate for c in mixed], [c.target[2] for c in mixed])
    assert np.isnan(got["t_park"][: len(short)]).any()
    assert np.isnan(got["bound_ratio"][len(short)])  # parked start: V(0) = 0


def _synthetic(m=6):
    t = np.linspace(0.0, 0.5, m)
    cols = {c: np.zeros((1, m)) for c in en.OUTPUT_COLUMNS}
    cols["rho"][:] = 1.0
    cols["V"][:] = 1.0
    return t, cols


def test_compiled_summaries_hand_cases():
    from bikepark import metrics

    # hysteresis: +0.5 -> +-0.5 mm/s (inside the band, ignored) -> -0.5 -> 0 -> +0.5: 2 cusps
    t, cols = _synthetic()
    cols["v"][0] = [0.5, 0.0005, -0.0005, -0.5, 0.0, 0.5]
    got, finite = en.summarize(t, cols, [1.0], [0.0])
    assert finite[0] and got["cusps"][0] == 2 == metrics.count_cusps(cols["v"])[0]
    # path: trapezoid of |v| by hand, dt = 0.1
    speeds = np.abs(cols["v"][0])
    assert got["path_length"][0] == pytest.approx(0.1 * (speeds[1:] + speeds[:-1]).sum() / 2,
                                                  rel=1e-15)

    # parked from the 4th sample on, with theta = 2 pi + 0.001 against theta* = 0 (wrapped)
    t, cols = _synthetic()
    cols["rho"][0] = [1.0, 1.0, 0.5, 0.005, 0.001, 0.0]
    cols["theta"][0] = 2 * math.pi + 0.001
    cols["v"][0, :3] = 1.0
    got, _ = en.summarize(t, cols, [1.0], [0.0])
    assert got["t_park"][0] == t[3] == got["t_rho_1cm"][0]
    cols["rho"][0, -1] = 0.02  # not parked at the end: NaN
    got, _ = en.summarize(t, cols, [1.0], [0.0])
    assert np.isnan(got["t_park"][0]) and np.isnan(got["t_rho_1cm"][0])

    # bound ratio of V = exp(-t): max_t exp((2 lambda - 1) t), at t = 0 for lambda = 0.25
    # (ratio 1) and at t = T = 0.5 for lambda = 1 (ratio e^0.5, a violated bound)
    t, cols = _synthetic()
    cols["V"][0] = np.exp(-t)
    got, _ = en.summarize(t, cols, [0.25], [0.0])
    assert got["bound_ratio"][0] == 1.0
    got, _ = en.summarize(t, cols, [1.0], [0.0])
    assert got["bound_ratio"][0] == pytest.approx(np.exp(0.5), rel=1e-14)
    cols["V"][0] = 0.0
    got, _ = en.summarize(t, cols, [0.25], [0.0])
    assert np.isnan(got["bound_ratio"][0]) and got["V0"][0] == 0.0


@pytest.mark.parametrize("column", en.OUTPUT_COLUMNS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_compiled_summaries_flag_any_non_finite_value(column, bad):
    t, cols = _synthetic()
    cols[column][0, 4] = bad
    got, finite = en.summarize(t, cols, [1.0], [0.0])
    assert not finite[0]
    assert all(np.isnan(v[0]) for v in got.values())
    _, finite = en.summarize(t, cols, [1.0], [0.0], rows=[False])
    assert not finite[0]
