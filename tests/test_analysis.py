"""``bikepark analyze``: python-control systems, linearization, rates, controllability.

Independent truths: the hand-derived Jacobian (docs/linearization.md) against
``control.linearize`` of the law's own right-hand side; Theorem 1's dV/dt for the
symmetric part of the linearization; the hand-linearized Cartesian plant for the
controllability ranks; bikepark's simulator against python-control's
``input_output_response``; exact exponentials for the rate fit.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import invoke, one_error_line
from helpers import ROOT

from bikepark import analysis
from bikepark import analyze as analysis_io
from bikepark.controllers import PolarBicycle
from bikepark.controllers import polar_bicycle as law
from bikepark.errors import ParameterError
from bikepark.sim.case import paper_cases

pytest.importorskip("control")


def _random_gains(seed: int, n: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        k1, k3, k4 = rng.uniform(0.05, 4.0, size=3)
        k2 = 1.0 + rng.uniform(0.01, 3.0)
        out.append(PolarBicycle(k1, k2, k3, k4, float(rng.uniform(0.5, 8.0))))
    return out


RANDOM = _random_gains(20240605, 12)
PAPER = {"forward": PolarBicycle(0.6, 1.4, 1.0, 2.0, 4.5),
         "reverse": PolarBicycle(1.2, 1.5, 0.4, 0.8, 4.5)}


# ---------------------------------------------------------------------------
# Linearization
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("gains", RANDOM)
def test_hand_jacobian_matches_control_linearize(gains):
    A_lin = np.asarray(analysis.linearize_normalized(gains).A)
    A_hand = analysis.normalized_jacobian(gains)
    np.testing.assert_allclose(A_lin, A_hand, rtol=0, atol=1e-6)


@pytest.mark.parametrize("gains", RANDOM[:4])
def test_symmetric_part_is_theorem_1s_dV_dt(gains):
    """dV/dt = -k1 rho^2 - k1(k2-1) bar_delta^2 - k3 bar_z^2 - k4 bar_v^2 (eq. dot_V_exp_sing)
    is quadratic, so x^T A x must equal it: sym(A) = -diag(k1, k1(k2-1), k3, k4). Checked
    on python-control's matrix, independently of the hand derivation."""
    A = np.asarray(analysis.linearize_normalized(gains).A)
    k1, k2, k3, k4 = gains.gains()
    np.testing.assert_allclose(0.5 * (A + A.T), -np.diag([k1, k1 * (k2 - 1), k3, k4]),
                               atol=1e-6)


def test_wheelbase_does_not_enter_the_linearization():
    g = PAPER["reverse"]
    A1 = np.asarray(analysis.linearize_normalized(PolarBicycle(*g.gains(), 0.7)).A)
    A2 = np.asarray(analysis.linearize_normalized(PolarBicycle(*g.gains(), 12.0)).A)
    np.testing.assert_allclose(A1, A2, atol=1e-6)


def test_extension_to_negative_rho_is_smooth():
    """Central differences straddle rho = 0 (using the S-equivariant extension) and must
    agree with the hand Jacobian far better than forward differences could."""
    gains = RANDOM[0]
    params = {"k1": gains.k1, "k2": gains.k2, "k3": gains.k3, "k4": gains.k4,
              "wheelbase": gains.wheelbase}
    h = 1e-5
    J = np.empty((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = h
        J[:, i] = (analysis.normalized_rhs(0, e, [], params)
                   - analysis.normalized_rhs(0, -e, [], params)) / (2 * h)
    np.testing.assert_allclose(J, analysis.normalized_jacobian(gains), atol=1e-8)


def test_law_parity_behind_the_extension():
    """f(S x) = S f(x) rests on: tilde_varphi, varphi odd and hat_a even under
    (rho, bar_delta, bar_z, bar_v) -> (-rho, -bar_delta, -bar_z, bar_v)."""
    rng = np.random.default_rng(3)
    rho, bd, bz, bv = rng.normal(size=(4, 50))
    gains = RANDOM[1]
    k, L = gains.gains(), gains.wheelbase
    tv, vp, ha = law.feedback_normalized(rho, bd, bz, bv, *k, L)
    tv_s, vp_s, ha_s = law.feedback_normalized(-rho, -bd, -bz, bv, *k, L)
    np.testing.assert_allclose(tv_s, -tv, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(vp_s, -vp, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ha_s, ha, rtol=1e-12, atol=1e-12)
    # and normalized_rhs agrees with law.closed_loop_normalized for rho > 0
    x = np.array([0.7, 0.3, -0.4, 0.2])
    params = dict(zip(("k1", "k2", "k3", "k4"), k, strict=True), wheelbase=L)
    ref = law.closed_loop_normalized(np.log(x[0]), *x[1:], *k, L)
    got = analysis.normalized_rhs(0, x, [], params)
    np.testing.assert_allclose(got, [x[0] * ref[0], *ref[1:]], rtol=1e-14)


def test_varphi_is_first_order_as_derived():
    """docs/linearization.md: varphi/L = (2 + k2 + k3/k1) bar_z + (1 - k2 - k2^2) bar_delta
    + O(e^2)."""
    gains = RANDOM[2]
    k1, k2, k3, k4 = gains.gains()
    L = gains.wheelbase
    d = np.array([0.3, -0.5, 0.8, 0.4])
    for e in (1e-3, 1e-4):
        rho, bd, bz, bv = e * d
        _, vp, _ = law.feedback_normalized(rho, bd, bz, bv, k1, k2, k3, k4, L)
        linear = (2 + k2 + k3 / k1) * bz + (1 - k2 - k2 * k2) * bd
        assert abs(vp / L - linear) < 50 * e * e * (1 + k2 * k2 + k3 / k1)


@pytest.mark.parametrize("gains", RANDOM)
def test_eigenvalues_closed_form_and_above_guarantee(gains):
    k1, k2, k3, k4 = gains.gains()
    a = k1 * (k2 - 1)
    disc = complex(((a - k3) / 2) ** 2 - k1 * k1) ** 0.5
    expected = [-k1, -k4, -(a + k3) / 2 + disc, -(a + k3) / 2 - disc]
    got = analysis.sorted_eigenvalues(analysis.normalized_jacobian(gains))
    np.testing.assert_allclose(got, sorted(expected, key=lambda s: (s.real, s.imag)),
                               atol=1e-12)
    sigma = -max(got.real)
    assert sigma >= gains.lam - 1e-12
    if gains.lam in (k1, k4):
        assert sigma == pytest.approx(gains.lam, rel=1e-12)


def test_damp_matches_pole_geometry():
    A = analysis.normalized_jacobian(PAPER["reverse"])
    wn, zeta, poles = analysis.damp(A)
    np.testing.assert_allclose(poles, analysis.sorted_eigenvalues(A), atol=1e-12)
    np.testing.assert_allclose(wn, np.abs(poles), rtol=1e-12)
    np.testing.assert_allclose(zeta, -poles.real / np.abs(poles), rtol=1e-12)
    assert np.any(zeta < 1)  # the reverse gains have an oscillatory pair


# ---------------------------------------------------------------------------
# Rates
# ---------------------------------------------------------------------------


def test_fit_decay_rate_recovers_an_exact_exponential():
    t = np.linspace(0, 40, 4001)
    norm = 3.0 * np.exp(-0.37 * t) + 1e-300
    rate, t0, t1, n, rms = analysis.fit_decay_rate(t, norm, floor=1e-12)
    assert rate == pytest.approx(0.37, rel=1e-10)
    assert t0 == pytest.approx(20.0) and t1 == pytest.approx(40.0) and rms < 1e-9
    # the floor cuts the rounding-level tail off
    rate, _, t1, _, _ = analysis.fit_decay_rate(t, norm, floor=1e-5)
    assert t1 == pytest.approx(np.log(3e5) / 0.37, abs=0.01)
    assert rate == pytest.approx(0.37, rel=1e-10)
    with pytest.raises(ParameterError):
        analysis.fit_decay_rate(t, norm, floor=10.0)


def test_below_guarantee_flag():
    assert analysis.below_guarantee(0.2, 0.24)
    assert not analysis.below_guarantee(0.6, 0.24)
    assert not analysis.below_guarantee(0.2399, 0.24)  # within the fitting margin


@pytest.mark.parametrize("name", ["forward", "reverse"])
def test_rates_of_the_paper_gains(name):
    g = PAPER[name]
    r = analysis.rates(g)
    assert r.lam == pytest.approx(g.lam)
    assert r.slowest_eigenvalue == pytest.approx({"forward": 0.6, "reverse": 0.5}[name])
    # the nonlinear tail decays at the linearization's slowest rate (a few % of fitting
    # error from the oscillatory pair), well above the guarantee
    assert r.fitted == pytest.approx(r.slowest_eigenvalue, rel=0.05)
    assert not r.below_guarantee and r.fitted > r.lam
    assert r.fit_points > 100


def _dop853_stability_polynomial():
    """``R(z) = 1 + sum_j b^T A^(j-1) 1 z^j`` from the tableau of scipy's DOP853 (explicit,
    so ``A`` is nilpotent and the sum ends at the 12th stage)."""
    from scipy.integrate import DOP853

    s = DOP853.n_stages
    a, b = np.asarray(DOP853.A, dtype=float), np.asarray(DOP853.B, dtype=float)
    assert a.shape == (s, s) and b.shape == (s,)
    coef, v = [1.0], np.ones(s)
    for _ in range(s):
        coef.append(float(b @ v))
        v = a @ v
    return np.polynomial.Polynomial(coef)


def test_dop853_stability_radius_is_its_tableaus():
    """The radius of DOP853's stability region over the left half-plane, searched on
    rays out to where ``|c_12| r^12 - sum_j<12 |c_j| r^j = 1`` (beyond that radius
    ``|R(z)| > 1`` everywhere)."""
    import math

    R = _dop853_stability_polynomial()
    # an 8th-order method: R(z) = exp(z) + O(z^9)
    assert np.allclose([c * math.factorial(j) for j, c in enumerate(R.coef[:9])], 1.0)
    c = np.abs(R.coef)
    roots = np.polynomial.Polynomial(np.r_[-c[0] - 1.0, -c[1:-1], c[-1]]).roots()
    beyond = max(r.real for r in roots if abs(r.imag) < 1e-9 and r.real > 0)
    assert 10 < beyond < 100
    radii = np.arange(0.0, beyond, 4e-3)
    widest = max(radii[np.abs(R(radii * np.exp(1j * angle))) <= 1.0].max()
                 for angle in np.linspace(np.pi / 2, np.pi, 181))
    assert widest <= analysis.DOP853_STABILITY_RADIUS < widest + 0.01


@pytest.mark.parametrize("angle", [np.pi, 2.03, 1.75])
def test_dop853_takes_at_least_the_bounds_steps_on_a_stiff_mode(angle):
    """scipy's DOP853 on y' = lambda y with |lambda| = 5e3 1/s over 1 s: whatever the
    tolerances, it takes no fewer than |lambda| T / radius steps (12 evaluations each)."""
    from scipy.integrate import solve_ivp

    lam = 5e3 * np.exp(1j * angle)
    sol = solve_ivp(lambda t, y: lam * y, (0.0, 1.0), [1.0 + 0j], method="DOP853",
                    rtol=1e-3, atol=1e-3)
    assert sol.success
    steps = sol.nfev / 12
    bound = abs(lam) * 1.0 / analysis.DOP853_STABILITY_RADIUS
    assert bound <= steps < 2 * bound, steps / bound


def test_rate_fit_min_steps_by_hand():
    """k1 = 1e20: the horizon ceil(10 * 450 / k1) / 10 = 0.1 s, its fitted half 0.05 s; the
    fastest eigenvalues are the pair of the (bar_delta, bar_z) block, |lambda|^2 = det =
    k1^2 + k1 (k2 - 1) k3."""
    g = PolarBicycle(1e20, 1.4, 1.0, 2.0, 4.5)
    steps, window, fastest = analysis.rate_fit_min_steps(g)
    assert window == pytest.approx(0.05, rel=1e-12)
    assert fastest == pytest.approx(np.sqrt(1e40 + 1e20 * 0.4), rel=1e-9)
    assert steps == pytest.approx(0.05 * 1e20 / analysis.DOP853_STABILITY_RADIUS, rel=1e-9)
    # the paper's gains are far from the limit
    assert all(analysis.rate_fit_min_steps(p)[0] < 100 for p in PAPER.values())
    with pytest.raises(ParameterError, match="at least 7.35e[+]17 steps, more than the "
                                             "200000 allowed"):
        analysis.analyze_gain_set("g", g)


# ---------------------------------------------------------------------------
# Controllability (Brockett)
# ---------------------------------------------------------------------------


def _hand_plant_linearization(state, inputs, L):
    _, _, th, v = state
    _, phi = inputs
    A = np.array([[0, 0, -v * np.sin(th), np.cos(th)],
                  [0, 0, v * np.cos(th), np.sin(th)],
                  [0, 0, 0, np.tan(phi) / L],
                  [0, 0, 0, 0]])
    B = np.array([[0, 0], [0, 0], [0, v / (L * np.cos(phi) ** 2)], [1, 0]])
    return A, B


@pytest.mark.parametrize("wheelbase", [1.0, 4.5, 9.0])
def test_controllability_ranks(wheelbase):
    rest = analysis.controllability(wheelbase, "rest")
    moving = analysis.controllability(wheelbase, "moving")
    assert rest.rank == 2 and not rest.controllable
    assert moving.rank == 4 and moving.controllable
    for c in (rest, moving):
        A, B = _hand_plant_linearization(c.state, c.inputs, wheelbase)
        np.testing.assert_allclose(c.A, A, atol=1e-6)
        np.testing.assert_allclose(c.B, B, atol=1e-6)
        assert np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(A, i) @ B
                                                for i in range(4)])) == c.rank
    assert moving.singular_values[-1] == pytest.approx(1 / wheelbase, rel=1e-6)


def test_controllability_unknown_operating_point():
    with pytest.raises(ParameterError, match="operating_point"):
        analysis.controllability(4.5, "flying")


# ---------------------------------------------------------------------------
# python-control closed loop against bikepark's simulator
# ---------------------------------------------------------------------------


def test_interconnection_signals_are_named():
    sys_ = analysis.closed_loop_cartesian(PAPER["forward"], 4.5)
    assert sys_.state_labels == ["bicycle_x", "bicycle_y", "bicycle_theta", "bicycle_v",
                                 "law_delta", "law_theta_shift"]
    assert sys_.ninputs == 0 and sys_.noutputs == 6


@pytest.fixture(scope="module")
def paper_checks():
    return analysis.cross_check_paper_cases()


def test_input_output_response_agrees_on_the_paper_cases(paper_checks):
    assert [c.label for c in paper_checks] == list(paper_cases())
    for c in paper_checks:
        assert c.worst < 1e-5, c


ERRORS = ("x", "y", "theta", "v", "worst")


def test_crosscheck_page_shows_rounding_level_errors_as_their_bound(paper_checks):
    """Below the resolution a state difference is the two integrations' own error: the
    report prints the bound, whatever its digits; a real disagreement prints as itself and,
    past the tolerance, fails the row."""
    import pandas as pd

    from bikepark.report.pages import analysis_cells

    def cells(checks):
        return analysis_cells(pd.DataFrame(analysis_io.crosscheck_rows(checks),
                                           columns=analysis_io.CROSSCHECK_COLUMNS))

    bound = f"< {analysis.CROSS_CHECK_RESOLUTION:g}"
    page = cells(paper_checks)
    assert set(page[list(ERRORS)].to_numpy().ravel()) == {bound}
    assert list(page["ok"]) == ["True"] * 4
    # digits that move from machine to machine do not reach the page
    moved = [analysis.CrossCheck(c.label, {k: v * 1.37 for k, v in c.max_error.items()})
             for c in paper_checks]
    assert cells(moved).equals(page)
    real = analysis.CrossCheck("bad", {"x": 3.21e-6, "y": 0.0, "theta": 2.5e-5, "v": 1e-9})
    row = cells([real]).iloc[0]
    assert [row[k] for k in (*ERRORS, "ok")] == ["3.2e-06", bound, "2.5e-05", bound,
                                                  "2.5e-05", "False"]
    assert analysis.bounded(float("nan")) == "nan"


# ---------------------------------------------------------------------------
# Output files and the CLI
# ---------------------------------------------------------------------------

#: The paper's benchmark spec: its two gain sets at L = 4.5 m are all analyze reads.
SPEC = (ROOT / "experiments" / "paper.yaml").read_text()


def _read(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


@pytest.fixture(scope="module")
def written(tmp_path_factory, paper_checks):
    result = analysis.analyze("tiny", [("forward", PAPER["forward"]),
                                       ("reverse", PAPER["reverse"]),
                                       ("forward", PAPER["forward"])])
    out1 = tmp_path_factory.mktemp("a1")
    out2 = tmp_path_factory.mktemp("a2")
    analysis_io.write_analysis(result, out1, paper_checks)
    analysis_io.write_analysis(result, out2, paper_checks)
    return out1, out2


def test_csv_schema(written):
    out, _ = written
    header, rows = _read(out / "eigenvalues.csv")
    assert tuple(header) == analysis_io.EIGENVALUE_COLUMNS
    assert {"group", "k1", "k2", "k3", "k4", "real", "imag", "source"} <= set(header)
    assert len(rows) == 2 * 2 * 4  # duplicate gain set analyzed once; 4 eigenvalues x 2
    col = {h: i for i, h in enumerate(header)}
    assert {r[col["source"]] for r in rows} == {"linearize", "analytic"}
    lin = list(complex(float(r[col["real"]]), float(r[col["imag"]])) for r in rows
                 if r[col["source"]] == "linearize" and r[col["group"]] == "reverse")
    np.testing.assert_allclose(
        sorted(lin, key=lambda s: (s.real, s.imag)),
        [-1.2, -0.8, -0.5 - 1.1958260743101394j, -0.5 + 1.1958260743101394j], atol=1e-6)
    for name, columns, n in (("rates.csv", analysis_io.RATE_COLUMNS, 2),
                             ("controllability.csv", analysis_io.CONTROLLABILITY_COLUMNS, 4),
                             ("crosscheck.csv", analysis_io.CROSSCHECK_COLUMNS, 4)):
        header, rows = _read(out / name)
        assert tuple(header) == columns and len(rows) == n, name
    header, rows = _read(out / "controllability.csv")
    col = {h: i for i, h in enumerate(header)}
    assert {(r[col["operating_point"]], r[col["rank"]]) for r in rows} == {("rest", "2"),
                                                                           ("moving", "4")}
    header, rows = _read(out / "rates.csv")
    col = {h: i for i, h in enumerate(header)}
    assert all(r[col["below_guarantee"]] == "false" for r in rows)
    assert all(float(r[col["jacobian_error"]]) < 1e-6 for r in rows)


def test_outputs_are_deterministic(written):
    out1, out2 = written
    for name in analysis_io.FILES:
        assert (out1 / name).read_bytes() == (out2 / name).read_bytes(), name
    assert (out1 / "pole_map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out1 / "analysis.md").read_text()
    assert "0 of 2 gain sets" in md and "2 of 4" in md and "4 of 4" in md


def test_pole_map_draws_into_given_axes(written):
    import pandas as pd
    from matplotlib.figure import Figure

    from bikepark.plotting.poles import plot_pole_map

    out, _ = written
    fig = Figure()
    ax = fig.add_subplot()
    got = plot_pole_map(pd.read_csv(out / "eigenvalues.csv"), pd.read_csv(out / "rates.csv"),
                        ax=ax)
    assert got is fig
    # one dashed guarantee line per gain set at Re s = -lambda
    xs = sorted(round(line.get_xdata()[0], 9) for line in ax.lines
                if line.get_linestyle() == "--")
    assert xs == [-0.4, -0.24]


def test_importing_analysis_is_light():
    code = ("import json, sys; import bikepark.analysis, bikepark.analyze; "
            "print(json.dumps(sorted({k.split('.')[0] for k in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True).stdout
    assert not set(json.loads(out)) & {"control", "matplotlib", "click"}


def test_cli_analyze(tmp_path, monkeypatch, paper_checks):
    from bikepark.cli import main

    monkeypatch.setattr(analysis, "cross_check_paper_cases", lambda: paper_checks)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper.yaml").write_text(SPEC)
    result = CliRunner().invoke(main, ["analyze", "paper.yaml"])
    assert result.exit_code == 0, result.output
    assert "analyzed 2 gain set(s)" in result.output
    out = tmp_path / "runs" / "paper" / "analysis"
    for name in ("eigenvalues.csv", "rates.csv", "controllability.csv", "analysis.md",
                 "pole_map.png"):
        assert (out / name).is_file(), name


def test_cli_analyze_bad_gains(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SPEC.replace("k2: 1.4", "k2: 0.9"))
    one_error_line(invoke("analyze", bad, "--out", tmp_path / "o"), f"Error: {bad}: ", "k2",
                   "0.9", "k2 > 1")
    assert not (tmp_path / "o").exists()
