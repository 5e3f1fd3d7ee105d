"""Sampled control, propagated exactly (``docs/realism.md``, ``docs/numerics.md``: "exact
sampled-data propagation"): the arcs against hand cases, the Gauss-Legendre collocation
against mpmath, the a-priori node count, and the sampled loop on both engines: no
failures on random realistic cases, agreement with the scipy engine's independent
propagation on well-conditioned ones, the applied-input convention, and tolerances and
step caps having no say."""

from __future__ import annotations

import dataclasses
import math

import mpmath
import numpy as np
import pandas as pd
import pytest

from bikepark.controllers import PolarBicycle
from bikepark.experiment import runner, spec
from bikepark.iotools import rundir
from bikepark.plant import Plant
from bikepark.sim import engines, reference
from bikepark.sim.case import Case, Sensing
from bikepark.sim.engines.numba import engine as en
from bikepark.sim.engines.numba import exact

DEG = math.pi / 180
STATE = ("x", "y", "theta", "v")
FORWARD = (0.6, 1.4, 1.0, 2.0)
REVERSE = (1.2, 1.5, 0.4, 0.8)
EPS = np.finfo(float).eps


# ---------------------------------------------------------------------------
# Arcs: steering constant over a piece
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("turn", [math.pi / 2, -math.pi / 2, 5.0])
def test_arc_is_the_circle_of_radius_L_over_tan_phi(turn):
    """By hand: the centre sits R to the left of the car, R = 1 / kappa; after turning by
    ``turn`` the car is on the circle at heading theta0 + turn (turn < 0: reversing)."""
    x0, y0, theta0, radius = 1.0, -2.0, 0.3, 5.0
    cx, cy = x0 - radius * math.sin(theta0), y0 + radius * math.cos(theta0)
    x, y, theta = exact.arc(x0, y0, theta0, radius * turn, 1.0 / radius)
    assert theta == pytest.approx(theta0 + turn, abs=4 * EPS)
    assert x == pytest.approx(cx + radius * math.sin(theta0 + turn), abs=1e-14)
    assert y == pytest.approx(cy - radius * math.cos(theta0 + turn), abs=1e-14)


def test_arc_at_zero_curvature_is_the_straight_line():
    for kappa in (0.0, 1e-300, -1e-20):
        x, y, theta = exact.arc(1.0, 2.0, 0.7, 3.0, kappa)
        assert theta == pytest.approx(0.7, abs=EPS)
        assert x == pytest.approx(1.0 + 3.0 * math.cos(0.7), abs=4 * EPS)
        assert y == pytest.approx(2.0 + 3.0 * math.sin(0.7), abs=4 * EPS)


@pytest.mark.parametrize("turn", [1e-7, 1e-3, 0.5, 3.0, 40.0])
def test_arc_at_89_9_degrees_against_mpmath(turn):
    """Wheels at 89.9 degrees: kappa = tan(phi) / L = 212 /m; the chord form has no
    cancellation and no step, whatever the turn (40 rad: six turns on the spot)."""
    kappa = math.tan(89.9 * DEG) / 2.7
    distance = turn / kappa
    x0, y0, theta0 = 0.4, -1.0, 2.0
    x, y, theta = exact.arc(x0, y0, theta0, distance, kappa)
    with mpmath.workdps(50):
        k, s, t0 = mpmath.mpf(kappa), mpmath.mpf(distance), mpmath.mpf(theta0)
        t1 = t0 + k * s
        want = (x0 + (mpmath.sin(t1) - mpmath.sin(t0)) / k,
                y0 - (mpmath.cos(t1) - mpmath.cos(t0)) / k, t1)
    # within a few roundings of theta (the radius 1/kappa is 4.7 mm) and of x0, y0
    assert abs(x - float(want[0])) <= 4 * EPS * (1 + abs(turn)) / kappa + EPS * abs(x0)
    assert abs(y - float(want[1])) <= 4 * EPS * (1 + abs(turn)) / kappa + EPS * abs(y0)
    assert abs(theta - float(want[2])) <= 2 * EPS * abs(theta0 + turn)


def _propagated(h, state, accel, steer, wheelbase=2.7):
    """:func:`exact.propagate` on one state (the kernel's call, in Python)."""
    y = np.array([state], dtype=float)
    count, _ = exact.propagate(h, y, 0, accel, steer, wheelbase, np.empty((2, exact.MAX_NODES)),
                               exact.START_HINT)
    return y[0], count


def test_speed_changing_sign_within_a_piece():
    """v0 = 1 m/s, a = -2 m/s^2 for 1 s at constant steering: v ends at -1 and the signed
    distance v0 h + a h^2 / 2 is 0, so the car is back where it started (by hand); half
    way it has driven 1/4 m along the arc."""
    start = (1.0, 2.0, 0.3, 1.0)
    accel = (-2.0, 0.0, 0.0, 0.0)
    steer = (0.4, 0.0, 0.0, 0.0)
    end, count = _propagated(1.0, start, accel, steer)
    assert count == 1
    np.testing.assert_allclose(end[:3], start[:3], rtol=0, atol=4 * EPS * 4)
    assert end[3] == -1.0
    half, _ = _propagated(0.5, start, accel, steer)
    want = exact.arc(1.0, 2.0, 0.3, 0.25, math.tan(0.4) / 2.7)
    np.testing.assert_allclose(half[:3], want, rtol=0, atol=1e-15)
    assert half[3] == 0.0


# ---------------------------------------------------------------------------
# Moving steering: Gauss-Legendre collocation
# ---------------------------------------------------------------------------


def _mpmath_piece(h, state, accel, steer, wheelbase):
    """theta, x, y after the piece, by mpmath's Taylor-series ODE solver at 20 digits on
    theta' = v tan(phi) / L, x' = v cos theta, y' = v sin theta, with v and phi written
    here from the shapes ``base + slope s + gap e^(-s/lag)`` (independently of the code)."""
    with mpmath.workdps(20):
        a_base, a_slope, a_gap, a_lag = (mpmath.mpf(c) for c in accel)
        p_base, p_slope, p_gap, p_lag = (mpmath.mpf(c) for c in steer)
        v0 = mpmath.mpf(state[3])

        def speed(s):
            v = v0 + a_base * s + a_slope * s ** 2 / 2
            if a_gap:
                v += a_gap * a_lag * (1 - mpmath.exp(-s / a_lag))
            return v

        def phi(s):
            u = p_base + p_slope * s
            if p_gap:
                u += p_gap * mpmath.exp(-s / p_lag)
            return u

        def rhs(s, z):
            v = speed(s)
            return [v * mpmath.tan(phi(s)) / wheelbase, v * mpmath.cos(z[0]),
                    v * mpmath.sin(z[0])]

        sol = mpmath.odefun(rhs, 0, [mpmath.mpf(state[2]), mpmath.mpf(state[0]),
                                     mpmath.mpf(state[1])])
        theta, x, y = sol(mpmath.mpf(h))
        return float(x), float(y), float(theta), float(speed(mpmath.mpf(h)))


def _dop853_piece(h, state, accel, steer, wheelbase):
    """The same at rtol 1e-13 with scipy's DOP853 on the increments of theta, x, y."""
    from scipy.integrate import solve_ivp

    def shape(c, s):
        return c[0] + c[1] * s + (c[2] * math.exp(-s / c[3]) if c[2] else 0.0)

    def rhs(s, z):
        a_first = accel[0] * s + accel[1] * s * s / 2
        if accel[2]:
            a_first += accel[2] * accel[3] * (1 - math.exp(-s / accel[3]))
        v = state[3] + a_first
        return [v * math.tan(shape(steer, s)) / wheelbase,
                v * math.cos(state[2] + z[0]), v * math.sin(state[2] + z[0])]

    sol = solve_ivp(rhs, (0.0, h), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-13,
                    atol=1e-18)
    d_theta, dx, dy = sol.y[:, -1]
    return state[0] + dx, state[1] + dy, state[2] + d_theta


PIECES = {
    # the nominal car: 25 deg/s at 0.3 rad, speeding up
    "ramp": (0.02, (0.5, -1.0, 2.0, 3.0), (2.0, 0.0, 0.0, 0.0), (0.3, 25 * DEG, 0.0, 0.0)),
    # the speed changes sign inside the piece while the wheels turn
    "v sign": (0.05, (0.0, 0.0, 1.0, 0.02), (-2.0, 0.0, 0.0, 0.0),
               (-0.5, -0.436, 0.0, 0.0)),
    # the lag's exponential towards 80 deg, the acceleration lagging too
    "lag": (0.02, (0.0, 0.0, -0.4, 5.0), (1.5, 0.0, -1.5, 0.2),
            (80 * DEG, 0.0, -5 * DEG, 0.05)),
    # a ramp into 89.8 deg: the pole at 90 deg 8 ms after the piece, which is halved
    "near 90": (0.02, (1.0, 1.0, 0.5, 5.0), (0.0, 0.0, 0.0, 0.0),
                (89.3 * DEG, 25 * DEG, 0.0, 0.0)),
}


@pytest.mark.parametrize("name", ["ramp", "v sign"])
def test_moving_steering_pieces_against_mpmath(name):
    """To a few units of roundoff of the increments."""
    h, state, accel, steer = PIECES[name]
    end, count = _propagated(h, state, accel, steer)
    want = _mpmath_piece(h, state, accel, steer, 2.7)
    distance = abs(state[3]) * h + abs(accel[0]) * h * h
    for k, scale in ((0, distance), (1, distance), (3, distance / h)):
        assert abs(end[k] - want[k]) <= 4 * EPS * (scale + abs(state[k])), (k, end, want)
    assert abs(end[2] - want[2]) <= 4 * EPS * (1 + abs(want[2])), (end, want)
    assert count == 1


@pytest.mark.parametrize("name", ["lag", "near 90"])
def test_moving_steering_pieces_against_dop853(name):
    """To 1e-12 of the increments (DOP853 at rtol 1e-13); near the pole the piece is
    halved (more than one sub-piece), elsewhere not."""
    h, state, accel, steer = PIECES[name]
    end, count = _propagated(h, state, accel, steer)
    want = _dop853_piece(h, state, accel, steer, 2.7)
    distance = abs(state[3]) * h + abs(accel[0]) * h * h
    assert abs(end[0] - want[0]) <= 1e-12 * distance + EPS * abs(state[0])
    assert abs(end[1] - want[1]) <= 1e-12 * distance + EPS * abs(state[1])
    assert abs(end[2] - want[2]) <= 1e-12 * abs(want[2] - state[2]) + 4 * EPS
    assert count > 1 if name == "near 90" else count == 1


def test_node_count_reaches_rounding_from_any_starting_point_of_its_search():
    """Every ellipse below the pole gives a valid count (the bound is a bound): searched
    from any grid point, the count integrates 150 random ramp pieces (speeds to 30 m/s,
    wheels to 86 degrees, rates to 3 rad/s) to the converged 20-node value within a few
    units of roundoff."""
    rng = np.random.default_rng(4)
    work = np.empty((2, exact.MAX_NODES))
    checked = 0
    for _ in range(150):
        v0 = float(rng.uniform(-30, 30) * rng.choice([1.0, 0.01]))
        a = float(rng.choice([-2.0, 0.0, 2.0, 6.0]))
        phi0 = float(rng.uniform(-1.5, 1.5))
        rate = float(rng.choice([-1, 1]) * rng.choice([0.2, 0.436, 1.0, 3.0]))
        h = float(rng.choice([0.002, 0.01, 0.02, 0.05]))
        if abs(phi0 + rate * h) >= 1.5:
            continue
        theta0 = float(rng.uniform(-3, 3))
        args = (v0, a, 0.0, 0.0, 0.0, phi0, rate, 0.0, 0.0, 2.7)
        t0 = math.tan(phi0)
        best = exact.spectral_piece(20, h, 0.0, 0.0, theta0, *args, t0, work)
        for hint in range(len(exact.RHO_GRID)):
            n, _ = exact.nodes_needed(h, *args, t0, hint)
            if n == 0:
                continue
            got = exact.spectral_piece(n, h, 0.0, 0.0, theta0, *args, t0, work)
            size = abs(v0) * h + abs(a) * h * h
            assert max(abs(got[0] - best[0]), abs(got[1] - best[1])) <= 8 * EPS * size
            assert abs(got[2] - best[2]) <= 8 * EPS * (abs(theta0) + size)
            checked += 1
    assert checked > 1000


def test_node_count_grows_as_the_pole_nears_and_halves_the_piece_at_last():
    """A ramp at 25 deg/s over 20 ms at 10 m/s: more nodes as phi0 nears 90 degrees, then
    0 (halve the piece) once the pole is too close for MAX_NODES."""
    counts = []
    for deg in (0.0, 60.0, 80.0, 85.0, 88.0, 88.5, 89.4):
        phi0 = deg * DEG
        n, _ = exact.nodes_needed(0.02, 10.0, 0.0, 0.0, 0.0, 0.0, phi0, 25 * DEG, 0.0, 0.0,
                                  2.7, math.tan(phi0), exact.START_HINT)
        counts.append(n)
    assert counts[-1] == 0
    moving = counts[:-1]
    assert all(exact.MIN_NODES <= n <= exact.MAX_NODES for n in moving), counts
    assert moving == sorted(moving) and moving[-1] > moving[0], counts


def test_a_ramp_onto_the_float_nearest_90_degrees_ends():
    """A ramp whose end is the float nearest pi/2 has tan(phi) at 1.6e16 there and the
    pole a rounding away: the piece ends all the same (at most MAX_SUBPIECES sub-pieces,
    the last near the pole with MAX_NODES nodes), finite, having turned the car by the
    integral of tan, about (v / L) ln(1 / cos(phi_end)) / rate (by hand: -ln cos)."""
    rate, h = 0.5, 0.02
    start = math.pi / 2 - rate * h
    assert start + rate * h == math.pi / 2
    end, count = _propagated(h, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 0.0),
                             (start, rate, 0.0, 0.0))
    assert np.all(np.isfinite(end)) and 1 < count <= exact.MAX_SUBPIECES
    by_hand = (math.log(math.cos(start)) - math.log(math.cos(math.pi / 2))) / rate / 2.7
    assert end[2] == pytest.approx(by_hand, rel=0.05)


# ---------------------------------------------------------------------------
# The sampled loop: random realistic cases
# ---------------------------------------------------------------------------

FACTORS = ("steer_limit", "accel_limit", "steer_rate_lag", "delay", "accel_lag", "jerk")


def realistic_sample(n: int, seed: int, horizon: float = 20.0, dt: float = 0.05):
    """Seeded realistic cases: starts within 5 m, the law at L = 2.7 m on a car of
    2.4-3.0 m, Ts of 0.01, 0.02 or 0.05 s, and one or two of: a steering limit, an
    acceleration limit, a steering-rate limit with a lag, dead time, an acceleration lag,
    a jerk limit."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        r, ang = 5.0 * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
        gains, v0 = (FORWARD, 0.0) if i % 2 == 0 else (REVERSE, -1.6)
        kw = {}
        for f in rng.choice(FACTORS, size=int(rng.integers(1, 3)), replace=False):
            if f == "steer_limit":
                kw["steer_limit"] = rng.uniform(30, 89) * DEG
            elif f == "accel_limit":
                kw["accel_limit"] = rng.uniform(1.0, 4.0)
            elif f == "steer_rate_lag":
                kw["steer_rate_limit"] = rng.uniform(0.2, 1.0)
                kw["steer_lag"] = rng.uniform(0.02, 0.2)
            elif f == "delay":
                kw["delay"] = rng.uniform(0.01, 0.2)
            elif f == "accel_lag":
                kw["accel_lag"] = rng.uniform(0.05, 0.5)
            else:
                kw["accel_rate_limit"] = rng.uniform(1.0, 10.0)
        out.append(Case(r * math.cos(ang), r * math.sin(ang), rng.uniform(-math.pi, math.pi),
                        v0, PolarBicycle(*gains, 2.7), Plant(rng.uniform(2.4, 3.0), **kw),
                        horizon=horizon, dt=dt,
                        sensing=Sensing(float(rng.choice([0.01, 0.02, 0.05])))))
    return out


def test_no_failures_on_200_random_realistic_cases():
    """Wheels near 90 degrees (no steering limit: the car turns on the spot) used to spend
    the step cap (this seed: 63 of 200 failed); each piece is now a closed form or a
    bounded number of nodes. Three cases here pass a bound and blow up between two output
    samples: diverged, not failed."""
    cases = realistic_sample(200, 3)
    result = engines.simulate_chunk(cases, "numba")
    assert result.status == ["ok"] * len(cases), [m for m in result.message if m][:3]
    assert 0 < result.diverged.sum() < len(cases)  # both outcomes occur: not a trivial set


def test_a_blow_up_past_a_bound_is_diverged_on_both_engines():
    """Unlimited acceleration with a lag: the law's commands reach 1e9 m/s^2 once the car
    is past 50 m/s, and overflow before the next output sample. Both engines stop the
    case there as diverged, its trajectory ending at the last output sample."""
    case = realistic_sample(200, 3)[74]
    assert case.plant.accel_limit is None
    for engine in ("numba", "scipy"):
        res = engines.simulate_chunk([case], engine)
        assert res.status == ["ok"] and res.diverged[0], (engine, res.message)
        assert res.n_valid[0] == 17, engine
        v = res.columns["v"][0, :17]
        assert np.all(np.isfinite(v)) and abs(v[-1]) <= 50.0


def test_agrees_with_the_independent_reference_on_well_conditioned_cases():
    """Against the scipy engine's sampled path at rtol 1e-13 (its own code: closed forms
    and DOP853 on the moving pieces): within 1e-9 in x, y, theta, v on every
    well-conditioned case that stays within bounds, 1e-6 up to the bound on those that
    diverge. Well-conditioned: a 1e-9 change of x0 moves the reference by less than
    1e-7 (many limited cases are chaotic and are not)."""
    cases = realistic_sample(24, 80, horizon=3.0)
    got = engines.simulate_chunk(cases, "numba")
    worst = {False: 0.0, True: 0.0}
    counted = {False: 0, True: 0}
    for i, c in enumerate(cases):
        ref = reference.simulate(c, rtol=1e-13, atol=1e-15)
        moved = reference.simulate(dataclasses.replace(c, x0=c.x0 + 1e-9), rtol=1e-13,
                                   atol=1e-15)
        m = min(len(ref), len(moved))
        if max(np.max(np.abs(ref[k][:m] - moved[k][:m])) for k in STATE) >= 1e-7:
            continue
        assert got.n_valid[i] == len(ref) and got.diverged[i] == ref.diverged
        err = max(np.max(np.abs(got.columns[k][i, :len(ref)] - ref[k])) for k in STATE)
        worst[ref.diverged] = max(worst[ref.diverged], err)
        counted[ref.diverged] += 1
    assert counted[False] >= 5 and counted[True] >= 4, counted  # 6 and 5 of the 24
    assert worst[False] <= 1e-9 and worst[True] <= 1e-6, worst


# ---------------------------------------------------------------------------
# Conventions and options
# ---------------------------------------------------------------------------


def _plain_case(dt, ts, **plant):
    return Case(0.0, 1.0, 0.0, 0.0, PolarBicycle(*FORWARD, 2.7), Plant(2.7, **plant),
                horizon=1.0, dt=dt, sensing=Sensing(ts))


@pytest.mark.parametrize("engine", ["numba", "scipy"])
def test_applied_inputs_at_a_sampling_instant_are_the_new_commands(engine):
    """docs/data.md: at an output time that is also a sampling instant, ``accel`` and
    ``steer`` are the values after the new command took effect. Saturated steering, no
    dynamics, no dead time: the applied steering there is the saturated command computed
    at that instant, and it is held to the next one."""
    limit = 20 * DEG
    res = engines.simulate_chunk([_plain_case(0.01, 0.05, steer_limit=limit,
                                              accel_limit=1.0)], engine)
    t = res.t
    steer, cmd = res.columns["steer"][0], res.columns["steer_cmd"][0]
    accel, acmd = res.columns["accel"][0], res.columns["accel_cmd"][0]
    at_sample = np.isclose(t / 0.05, np.round(t / 0.05))
    assert at_sample.sum() == 21
    np.testing.assert_array_equal(steer[at_sample], np.clip(cmd[at_sample], -limit, limit))
    np.testing.assert_array_equal(accel[at_sample], np.clip(acmd[at_sample], -1.0, 1.0))
    assert steer[0] != 0.0  # at t = 0 too: not the actuators' initial straight wheels
    held = np.repeat(steer[at_sample][:-1], 5)
    np.testing.assert_array_equal(steer[:-1], held)


def test_tolerances_methods_and_step_caps_do_not_apply_to_the_sampled_path(monkeypatch):
    """The exact path has no steps: rtol, atol, the method and max_steps change nothing
    (bit for bit) on the compiled engine; the scipy engine's sampled path has no
    evaluation cap either (it is kept for continuous control)."""
    cases = [_plain_case(0.05, 0.02, steer_rate_limit=0.5, steer_lag=0.05, accel_limit=2.0),
             _plain_case(0.05, 0.05)]
    default = en.simulate_chunk_numba(cases)
    other = en.simulate_chunk_numba(cases, rtol=1e-3, atol=1e-2, method="DOP853", max_steps=3)
    assert default.status == other.status == ["ok", "ok"]
    for name in default.columns:
        np.testing.assert_array_equal(default.columns[name], other.columns[name])
    monkeypatch.setattr(reference, "MAX_EVALUATIONS", 50)
    assert len(reference.simulate(cases[0])) == len(cases[0].times)


SPEC = """\
name: opts
target: {x: 0.0, y: 0.0, theta: 0.0}
wheelbase: 2.7
horizon: 4.0
dt: 0.05
plant: {steer_limit: {degrees: 35}, steer_rate_limit: {degrees: 25}, accel_limit: 2.0}
sensing: {sample_time: 0.02}
cases:
  car:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: [0.0, 2.0], y: 1.0, theta: 0.0, v: 0.0}
"""


def test_a_spec_with_rtol_and_atol_still_runs_sampled_cases(tmp_path):
    """``options: {rtol, atol}`` stay valid in a spec with sampled cases (docs/realism.md:
    they do not apply to the exact path): the run's trajectories are the engine's default
    ones."""
    s = spec.loads_spec(SPEC + "options: {rtol: 1.0e-6, atol: 1.0e-6}\n")
    result = runner.run(s, tmp_path / "run", workers=1, progress=None)
    assert result.n_ok == 2
    traj = pd.read_parquet(tmp_path / "run" / rundir.TRAJECTORIES)
    cases = [c.case for c in spec.expand(s)]
    default = engines.simulate_chunk(cases, "numba")
    for i, c in enumerate(spec.expand(s)):
        rows = traj[traj.case_id == c.case_id].sort_values("t")
        np.testing.assert_array_equal(rows.x.to_numpy(), default.columns["x"][i])


def test_sampled_results_do_not_depend_on_the_chunk():
    """Each case alone, in a chunk, or in reverse order: bit-identical columns (the node
    search's warm start is per case)."""
    cases = realistic_sample(6, 5, horizon=2.0)
    together = en.simulate_chunk_numba(cases)
    backward = en.simulate_chunk_numba(cases[::-1])
    for i, c in enumerate(cases):
        alone = en.simulate_chunk_numba([c])
        for name in together.columns:
            np.testing.assert_array_equal(together.columns[name][i], alone.columns[name][0])
            np.testing.assert_array_equal(together.columns[name][i],
                                          backward.columns[name][len(cases) - 1 - i])
