"""Theorem 1's certificate and the engines at the edges of the state space.

Independent truths used here:

* for equal-rate gains ``k1 = k1 (k2 - 1) = k3 = k4`` the proof of Theorem 1 gives
  ``dV/dt = -2 lam V`` exactly, so ``V(t) / (V(0) exp(-2 lam t))`` is 1 at every t
  (``docs/numerics.md``, "Theorem 1's certificate");
* a law with one term's sign flipped is not the paper's law, and Theorem 1 says nothing
  for it: its V leaves the bound;
* the theorem says every start off the excluded set parks, so far starts must park and
  near starts must not fail at t = 0;
* the scipy engine (DOP853 in other coordinates) is the second integration path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import FORWARD, REVERSE, case

from bikepark.errors import SimulationError
from bikepark.plant.bicycle import KIND_RUN
from bikepark.sim import metrics, reference
from bikepark.sim.engines import scipy as scipy_engine
from bikepark.sim.engines.numba import engine as en
from bikepark.sim.engines.numba import integrator

ENGINES = {
    "numba": (en.simulate_chunk_numba, en.summarize),
    "scipy": (scipy_engine.simulate_chunk_scipy, scipy_engine.summarize),
}
#: k1 = k1 (k2 - 1) = k3 = k4 = 1: every term of dV/dt decays at the rate 2 lam.
EQUAL_RATE = (1.0, 2.0, 1.0, 1.0)


def _summary(engine, cases):
    simulate, summarize = ENGINES[engine]
    result = simulate(cases)
    summary, _ = summarize(result, cases)
    return result, summary


@pytest.mark.parametrize("engine", sorted(ENGINES))
def test_equal_rate_gains_keep_the_ratio_at_one_and_are_certified(engine):
    """The ratio is identically 1 in exact arithmetic; over 60 s the computed one stays
    within the flag tolerance (the whole horizon used to flag ratios of 1e60), and the
    certificate reaches V <= 1e-12 V(0)."""
    cases = [case(0.0, 1.0, 0.0, 0.0, EQUAL_RATE, wheelbase=2.7, horizon=60.0, dt=0.01),
             case(-3.0, 2.0, 1.0, 0.5, EQUAL_RATE, wheelbase=2.7, horizon=60.0, dt=0.01)]
    result, s = _summary(engine, cases)
    assert result.status == ["ok", "ok"]
    assert np.all(np.abs(s["bound_ratio"] - 1.0) < metrics.BOUND_TOLERANCE)
    t = result.t
    for i in range(len(cases)):
        until = s["certified_until"][i]
        j = int(np.searchsorted(t, until))
        V = result.columns["V"][i]
        assert V[j] <= metrics.CERTIFIED_V_RATIO * V[0]
        assert until < 60.0  # V falls below the level well inside the horizon


@pytest.mark.parametrize("engine", sorted(ENGINES))
def test_paper_benchmark_over_100_s_is_not_flagged(engine):
    """The paper's cases at horizon 100 s, dt 0.05 s (all four used to be flagged, with
    ratios up to 1e17): the bound holds on the certified interval, which ends where V
    reaches 1e-12 V(0)."""
    from bikepark.sim.case import paper_cases

    cases = list(paper_cases(horizon=100.0, dt=0.05).values())
    result, s = _summary(engine, cases)
    assert result.status == ["ok"] * 4
    assert np.all(s["bound_ratio"] <= 1.0 + metrics.BOUND_TOLERANCE)
    assert np.all((s["certified_until"] > 10.0) & (s["certified_until"] < 100.0))


def test_a_sign_flipped_law_fails_the_certificate(monkeypatch):
    """Flip the sign of the k3 bar_z term of varphi (eq. varphi_thm) in the scipy path:
    V leaves Theorem 1's bound, and the certificate says so."""
    true_loop = reference.closed_loop_normalized

    def flipped(log_rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase):
        return true_loop(log_rho, bar_delta, bar_z, bar_v, k1, k2, -k3, k4, wheelbase)

    cases = [case(0.0, 1.0, 0.0, 0.0, FORWARD, horizon=20.0, dt=0.01),
             case(0.0, -1.0, 0.0, -1.6, REVERSE, horizon=20.0, dt=0.01)]
    _, honest = _summary("scipy", cases)
    assert np.all(honest["bound_ratio"] <= 1.0 + metrics.BOUND_TOLERANCE)
    monkeypatch.setattr(reference, "closed_loop_normalized", flipped)
    result, s = _summary("scipy", cases)
    ok = np.array(result.status) == "ok"
    # a perturbed loop may also fail to integrate; every case that runs is flagged
    assert ok.any()
    assert np.all(s["bound_ratio"][ok] > 1.0 + metrics.BOUND_TOLERANCE)


@pytest.mark.parametrize("x0", [40.0, 90.0])
def test_far_starts_are_stopped_as_stiff_and_parked_by_the_fallback(x0):
    """From 40 m and 90 m the explicit pairs needed 3M and 81M evaluations (stability-
    limited steps); the kernel now stops them as stiff and LSODA parks them, with
    Theorem 1's bound holding."""
    c = case(x0, 1.0, 0.0, 0.0, FORWARD, horizon=60.0, dt=0.01)
    y0, params, _, _, _ = en.prepare([c])
    t = c.times
    _, code, t_reached, nfev = en.integrate_normalized(y0, params, t, stiff_fallback=False)
    assert code[0] == integrator.CODE_STIFF
    assert t_reached[0] < 0.1 and nfev[0] < 20_000
    result, s = _summary("numba", [c])
    assert result.status == ["ok"], result.message
    assert s["rho_final"][0] < 1e-6
    assert s["bound_ratio"][0] <= 1.0 + metrics.BOUND_TOLERANCE


def test_ordinary_cases_are_not_stopped_as_stiff():
    """The stiffness test must not fire on the benchmark or on a seeded sample."""
    from conftest import winding_sample

    from bikepark.sim.case import paper_cases

    cases = list(paper_cases().values()) + winding_sample(n=12)
    y0, params, _, _, kind = en.prepare(cases)
    run = kind == KIND_RUN
    _, code, _, _ = en.integrate_normalized(y0, params, cases[0].times, active=run,
                                            stiff_fallback=False)
    assert run.sum() == len(cases)
    assert np.all(code == integrator.CODE_OK)


#: Starts 4 mm from the target, forward gains, L = 4.5 m, whose capped first trial step
#: overflowed at t = 0 ("non-finite state or right-hand side"): found by a scan of 768
#: such starts, of which 52 failed so.
NEAR_STARTS = [
    (-0.0016645873461885697, 0.003637189707302727, math.pi / 4, 1.0),
    (0.004, 0.0, 5 * math.pi / 12, -1.6),
]


def test_near_starts_whose_first_trial_step_overflows_run_and_agree_with_scipy():
    """A non-finite trial stage is a rejected step, and a non-finite first-step probe is
    retried closer: these starts run, and both engines agree to 1e-6 relative to the
    size of each column (their transients reach tens of km/s, far past the absolute bar's
    range of validity: ``docs/numerics.md``, "violent transients")."""
    cases = [case(*s, FORWARD, horizon=0.01, dt=0.001) for s in NEAR_STARTS]
    rn, _ = _summary("numba", cases)
    rs, _ = _summary("scipy", cases)
    assert rn.status == ["ok"] * len(cases), rn.message
    assert rs.status == ["ok"] * len(cases), rs.message
    for name in ("x", "y", "theta", "v"):
        for i in range(len(cases)):
            scale = max(1.0, np.max(np.abs(rs.columns[name][i])))
            err = np.max(np.abs(rn.columns[name][i] - rs.columns[name][i]))
            assert err < 1e-6 * scale, (name, i, err, scale)


def test_scipy_engine_has_an_evaluation_cap(monkeypatch):
    """solve_ivp has no step cap; the scipy engine counts evaluations and fails a case
    past the cap with one message naming it (it used to run unbounded)."""
    monkeypatch.setattr(reference, "MAX_EVALUATIONS", 500)
    c = case(10.0, 1.0, 0.0, 0.0, FORWARD, horizon=20.0, dt=0.01)
    with pytest.raises(SimulationError, match=r"maximum number of right-hand-side "
                                              r"evaluations \(500\) exceeded"):
        reference.simulate(c)


def test_scipy_engine_fails_at_once_on_a_non_finite_initial_right_hand_side():
    """At rho0 = 1e-200 off-axis bar_delta overflows; without the check solve_ivp's
    initial step is NaN and it loops forever."""
    c = case(1e-200, 0.0, 2.0, 0.0, FORWARD, horizon=1.0, dt=0.05)
    with pytest.raises(SimulationError, match="non-finite right-hand side at the initial"):
        reference.simulate(c)
