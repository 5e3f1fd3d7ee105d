"""The realism layer (docs/realism.md): the Cartesian loop with actuators, sampled-data
control, dead time, noise and a wrong wheelbase, on both engines, against analytic cases,
the paper's loop and a tight reference of the same semantics."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from conftest import FORWARD, REVERSE, STATE, law

from bikepark.experiment import runner, spec
from bikepark.iotools import rundir
from bikepark.plant import Plant
from bikepark.plant.actuators import hold_corner, hold_response
from bikepark.sim import engines
from bikepark.sim.case import Case, Sensing, measurement_noise
from bikepark.sim.engines.numba import engine as en
from bikepark.sim.reference import simulate

BAR = 1e-6
DEG = math.pi / 180


def real_case(x0=0.0, y0=1.0, theta0=0.0, v0=0.0, gains=FORWARD, L=2.7, plant=None,
              sensing=None, horizon=10.0, dt=0.01):
    return Case(x0, y0, theta0, v0, law(gains, L), plant or Plant(L),
                horizon=horizon, dt=dt, sensing=sensing or Sensing())


def both(cases, **kw):
    return (engines.simulate_chunk(cases, "numba", **kw),
            engines.simulate_chunk(cases, "scipy", **kw))


# ---------------------------------------------------------------------------
# The actuator's closed form
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("u0,target,lag,rate", [
    (0.0, 0.5, 0.1, math.inf), (0.0, 0.5, 0.1, 0.4), (0.2, 0.21, 0.5, 0.4),
    (0.0, -1.0, 0.2, 2.0), (0.3, -0.4, 0.05, 1.0),
])
def test_hold_response_solves_the_lag_ode(u0, target, lag, rate):
    """The closed form against solve_ivp on u' = clip((u_s - u) / tau, -rate, rate)."""
    from scipy.integrate import solve_ivp

    def rhs(t, u):
        return [float(np.clip((target - u[0]) / lag, -rate, rate))]

    s = np.linspace(0.0, 3.0, 61)
    sol = solve_ivp(rhs, (0, 3.0), [u0], t_eval=s, rtol=1e-11, atol=1e-13)
    got = np.array([hold_response(u0, target, lag, rate, si)[0] for si in s])
    np.testing.assert_allclose(got, sol.y[0], atol=1e-8)
    corner = hold_corner(u0, target, lag, rate)
    if math.isfinite(corner):  # a ramp at exactly the rate limit up to the corner
        assert corner > 0
        assert hold_response(u0, target, lag, rate, 0.999 * corner)[1] == pytest.approx(
            math.copysign(rate, target - u0))
    else:
        assert abs(target - u0) / lag <= rate


@pytest.mark.parametrize("u0,target,rate", [(0.0, 0.5, 0.2), (0.3, -0.4, 1.0),
                                            (0.1, 0.1, 3.0)])
def test_hold_response_without_lag_is_the_ramp_at_the_rate_limit(u0, target, rate):
    """No lag: u(s) = u0 + sign(d) min(rate s, |d|), d = u_s - u0 (by hand); the corner is
    where the ramp reaches u_s."""
    d = target - u0
    for s in np.linspace(0.0, 2.0, 41):
        want = u0 + math.copysign(min(rate * s, abs(d)), d)
        assert hold_response(u0, target, 0.0, rate, s)[0] == pytest.approx(want, abs=1e-15)
    assert hold_corner(u0, target, 0.0, rate) == pytest.approx(abs(d) / rate)
    assert hold_response(u0, target, 0.0, math.inf, 0.0)[0] == target  # no limit: at once


# ---------------------------------------------------------------------------
# The ideal plant: the Cartesian loop reproduces the paper's loop
# ---------------------------------------------------------------------------


def test_ideal_plant_on_the_cartesian_loop_reproduces_the_papers_engine():
    """No limits, continuous control, equal wheelbases: the compiled Cartesian loop and the
    compiled paper's loop (range-normalized) agree to 1e-6 in x, y, theta, v."""
    cases = [real_case(0.0, 1.0, 0.0, 0.0, FORWARD, 4.5, horizon=20.0),
             real_case(0.0, -1.0, 0.0, -1.6, REVERSE, 4.5, horizon=20.0),
             real_case(2.0, -3.0, 2.0, 0.5, FORWARD, 2.7, horizon=20.0)]
    assert all(c.loop == "normalized" for c in cases)
    paper = en.simulate_chunk_numba(cases)
    cart = en.simulate_chunk_numba(cases, force_cartesian=True)
    assert paper.status == cart.status == ["ok"] * 3
    for name in STATE:
        assert np.max(np.abs(paper.columns[name] - cart.columns[name])) < BAR, name
    np.testing.assert_array_equal(cart.columns["accel"], cart.columns["accel_cmd"])


# ---------------------------------------------------------------------------
# Sampled-data control, rate limits, saturation
# ---------------------------------------------------------------------------


def test_zero_order_hold_converges_to_continuous_control_at_first_order():
    base = real_case(0.0, 1.0, 0.0, 0.0, FORWARD, 4.5, horizon=4.0, dt=0.02)
    cont = simulate(base)
    errors = []
    for ts in (0.004, 0.002, 0.001):
        c = real_case(0.0, 1.0, 0.0, 0.0, FORWARD, 4.5, horizon=4.0, dt=0.02,
                      sensing=Sensing(ts))
        tr = engines.simulate_chunk([c], "numba")
        errors.append(max(np.max(np.abs(tr.columns[n][0] - cont[n])) for n in ("x", "y")))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(1.6 < r < 2.5 for r in ratios), (errors, ratios)
    assert errors[-1] < 1e-2


def test_a_binding_rate_limit_follows_the_analytic_ramp():
    """Steering rate-limited at 10 deg/s, no lag: after the first command the applied
    steering ramps at exactly the limit, phi(t) = -10 deg/s * t, until the commanded angle
    (about -86 deg) or the next sample changes direction."""
    rate = 10 * DEG
    c = real_case(plant=Plant(2.7, steer_rate_limit=rate), sensing=Sensing(0.5),
                  horizon=1.0, dt=0.01)
    for res in both([c]):
        steer = res.columns["steer"][0]
        t = res.t
        ramp = t <= 0.5
        np.testing.assert_allclose(steer[ramp], -rate * t[ramp], rtol=0, atol=1e-12)
        assert np.all(np.abs(np.diff(steer)) <= rate * 0.01 * (1 + 1e-9))


def test_saturated_inputs_never_exceed_their_limits():
    plant = Plant(2.7, steer_limit=35 * DEG, steer_rate_limit=25 * DEG, steer_lag=0.05,
                  accel_limit=2.0, accel_rate_limit=5.0, delay=0.04)
    cases = [real_case(x0, y0, th, 0.0, g, plant=plant, sensing=Sensing(0.02), horizon=15.0)
             for x0, y0, th, g in ((0.0, 1.0, 0.0, FORWARD), (3.0, -2.0, 1.0, REVERSE),
                                   (-4.0, 1.5, -0.5, FORWARD))]
    for res in both(cases):
        assert res.status == ["ok"] * 3
        steer, accel = res.columns["steer"], res.columns["accel"]
        assert np.nanmax(np.abs(steer)) <= 35 * DEG * (1 + 1e-12)
        assert np.nanmax(np.abs(accel)) <= 2.0 * (1 + 1e-12)
        assert np.nanmax(np.abs(np.diff(steer, axis=1))) <= 25 * DEG * 0.01 * (1 + 1e-9)
        assert np.nanmax(np.abs(res.columns["steer_cmd"])) > 35 * DEG  # the limit binds


def test_delay_shifts_the_applied_inputs_by_the_dead_time():
    """With a dead time of 3 samples and no actuator dynamics, the applied steering at t is
    the command computed at t - delay (the held value), and zero before the first arrives."""
    ts, delay = 0.02, 0.06
    c = real_case(plant=Plant(2.7, delay=delay), sensing=Sensing(ts), horizon=2.0, dt=0.02)
    res = engines.simulate_chunk([c], "numba")
    cmd, steer = res.columns["steer_cmd"][0], res.columns["steer"][0]
    assert np.all(steer[:3] == 0.0)
    np.testing.assert_array_equal(steer[3:], cmd[:-3])


# ---------------------------------------------------------------------------
# Accuracy against a tight reference of the same semantics
# ---------------------------------------------------------------------------


def test_compiled_continuous_loop_meets_the_bar_against_a_tight_reference():
    """Continuous control with lagging actuators (the adaptive path; sampled control is
    propagated exactly: tests/test_exact.py): 1e-6 in x, y, theta, v against the scipy
    engine at tight tolerances, on a case whose reference does not move with its own
    tolerance."""
    cases = [real_case(-2.0, 1.0, -0.2, 0.5, FORWARD, 2.7,
                       plant=Plant(2.7, steer_limit=50 * DEG, steer_lag=0.1, accel_limit=3.0,
                                   accel_lag=0.2),
                       horizon=8.0)]
    got = engines.simulate_chunk(cases, "numba")
    tight = engines.simulate_chunk(cases, "scipy", rtol=1e-12, atol=1e-14)
    tighter = engines.simulate_chunk(cases, "scipy", rtol=1e-13, atol=1e-15)
    assert got.status == tight.status == ["ok"] * len(cases)
    np.testing.assert_array_equal(got.n_valid, tight.n_valid)
    assert not got.diverged.any()
    for name in STATE:
        # the reference is insensitive to its own tolerance: not a chaotic case
        assert np.max(np.abs(tight.columns[name] - tighter.columns[name])) < 1e-8, name
        assert np.max(np.abs(got.columns[name] - tight.columns[name])) < BAR, name


# ---------------------------------------------------------------------------
# Outcomes
# ---------------------------------------------------------------------------


def test_a_diverging_case_is_an_outcome_and_does_not_abort_the_batch(tmp_path):
    """The paper's benchmark with the steering clipped at 35 degrees circles away and
    speeds up past 50 m/s; the parked case beside it is unaffected."""
    text = """\
name: div
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 30.0
dt: 0.05
cases:
  clipped:
    plant: {steer_limit: {degrees: 35}}
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: 1.0, theta: 0.0, v: 0.0}
  ideal:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: 1.0, theta: 0.0, v: 0.0}
"""
    for engine in ("numba", "scipy"):
        s = spec.loads_spec(text + f"options: {{engine: {engine}}}\n")
        out = tmp_path / engine
        result = runner.run(s, out, workers=1)
        cases = pd.read_parquet(out / rundir.CASES).set_index("group")
        assert result.outcomes == {"parked": 1, "not_parked": 0, "diverged": 1}
        clipped = cases.loc["clipped"]
        assert clipped.status == "ok" and clipped.outcome == "diverged"
        assert clipped.t_end < 30.0 and abs(clipped.v_final) > 50.0
        assert pd.isna(clipped.bound_ratio) and pd.isna(clipped.lam)  # no Theorem 1 here
        assert clipped.peak_abs_steer <= 35 * DEG * (1 + 1e-12) < clipped.peak_abs_steer_cmd
        assert cases.loc["ideal"].outcome == "parked" and cases.loc["ideal"].loop == "normalized"
        traj = pd.read_parquet(out / rundir.TRAJECTORIES)
        rows = traj[traj.case_id == clipped.case_id]
        assert rows.t.max() == pytest.approx(clipped.t_end)
        assert {"steer_cmd", "accel_cmd"} <= set(traj.columns)


# ---------------------------------------------------------------------------
# Noise: reproducible per case, independent of workers
# ---------------------------------------------------------------------------

NOISY = """\
name: noisy
wheelbase: 2.7
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 6.0
dt: 0.05
options: {chunk_size: 2}
sensing: {sample_time: 0.05, noise: {x: 0.01, y: 0.01, theta: {degrees: 0.2}, v: 0.01},
          seed: [1, 2]}
plant: {steer_limit: {degrees: 60}}
cases:
  g:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: [0.0, 2.0], y: 1.0, theta: 0.0, v: 0.0}
"""


def test_noise_is_reproducible_and_independent_of_the_workers(tmp_path):
    s = spec.loads_spec(NOISY)
    a = runner.run(s, tmp_path / "w1", workers=1)
    b = runner.run(s, tmp_path / "w2", workers=2)
    assert a.n_ok == b.n_ok == 4
    for name in (rundir.CASES, rundir.TRAJECTORIES):
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "w1" / name),
                                      pd.read_parquet(tmp_path / "w2" / name))
    cases = spec.expand(s)
    draws = [measurement_noise(c.case, int(c.case_id, 16) >> 1) for c in cases]
    assert all(not np.array_equal(draws[0], d) for d in draws[1:])  # every case its own
    # the noise is what the spec says: std 1 cm on x over 121 samples per case
    assert np.std(np.concatenate([d[:, 0] for d in draws])) == pytest.approx(0.01, rel=0.15)


def test_noise_off_is_bit_identical_to_no_noise(tmp_path):
    off = NOISY.replace("noise: {x: 0.01, y: 0.01, theta: {degrees: 0.2}, v: 0.01},",
                        "noise: {x: 0.0, y: 0.0, theta: 0.0, v: 0.0},")
    none = NOISY.replace("noise: {x: 0.01, y: 0.01, theta: {degrees: 0.2}, v: 0.01},", "")
    assert off != NOISY and none != NOISY
    runner.run(spec.loads_spec(off), tmp_path / "off", workers=1)
    runner.run(spec.loads_spec(none), tmp_path / "none", workers=1)
    for name in (rundir.CASES, rundir.TRAJECTORIES):
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "off" / name),
                                      pd.read_parquet(tmp_path / "none" / name))


def test_noisy_cases_agree_across_engines():
    s = spec.loads_spec(NOISY)
    cases = spec.expand(s)[:2]
    keys = runner.noise_keys(cases)
    got = engines.simulate_chunk([c.case for c in cases], "numba", keys=keys)
    ref = engines.simulate_chunk([c.case for c in cases], "scipy", keys=keys)
    np.testing.assert_array_equal(got.n_valid, ref.n_valid)
    early = got.t <= 1.0  # before the saturated car speeds off (chaotic afterwards)
    for name in STATE:
        assert np.nanmax(np.abs(got.columns[name] - ref.columns[name])[:, early]) < 1e-6, \
            name


# ---------------------------------------------------------------------------
# Model mismatch
# ---------------------------------------------------------------------------


def test_a_wrong_wheelbase_changes_the_path_but_not_the_law():
    """The law believes L = 2.7 m, the car has 3.0 m: theta' = v tan(phi) / 3.0 with the
    law's phi (checked by finite differences of the stored columns)."""
    c = real_case(plant=Plant(3.0), horizon=6.0, dt=0.005)
    assert c.loop == "cartesian"
    res = engines.simulate_chunk([c], "numba")
    t, v, theta, steer = (res.t,) + tuple(res.columns[n][0] for n in ("v", "theta", "steer"))
    dtheta = (theta[2:] - theta[:-2]) / (t[2:] - t[:-2])
    pred = v[1:-1] * np.tan(steer[1:-1]) / 3.0
    smooth = t[1:-1] > 0.5  # after the start-up transient, where differences resolve theta'
    right = np.max(np.abs(dtheta - pred)[smooth])
    assert right < 1e-3 * np.max(np.abs(pred))
    wrong = v[1:-1] * np.tan(steer[1:-1]) / 2.7  # what the law assumes
    assert np.max(np.abs(dtheta - wrong)[smooth]) > 10 * right
