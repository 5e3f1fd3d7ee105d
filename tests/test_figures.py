"""Tests of bikepark.plotting.figures: each plot returns a Figure and draws the expected artists
(one trajectory line per case, heading arrows, car outlines, unit-bearing labels)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from conftest import case
from matplotlib.figure import Figure

from bikepark.iotools.schema import case_columns
from bikepark.plotting import car, data, figures, labels, maps, text
from bikepark.sim.case import ParkTolerance, paper_cases
from bikepark.sim.reference import simulate


def _frames(named_cases):
    rows, trajs = [], []
    for i, (group, c) in enumerate(named_cases):
        cid = f"c{i:02d}"
        tr = simulate(c).to_pandas()
        rows.append({"case_id": cid, "group": group, **case_columns(c),
                     "status": "ok", "message": "", "V0": tr["V"].iloc[0],
                     "t_park": 1.0, "peak_abs_steer": 0.5, "peak_abs_accel": 2.0,
                     "path_length": 3.0, "cusps": 1})
        trajs.append(tr.assign(case_id=cid))
    return pd.DataFrame(rows), pd.concat(trajs, ignore_index=True)


@pytest.fixture(scope="module")
def paper():
    return _frames([("paper", c) for c in paper_cases(horizon=8.0, dt=0.05).values()])


def _gids(ax, prefix):
    artists = list(ax.get_lines()) + list(ax.patches)
    return [a.get_gid() for a in artists if (a.get_gid() or "").startswith(prefix)]


def test_trajectories_one_line_per_case_arrows_and_outlines(paper):
    cases, traj = paper
    fig = figures.plot_trajectories(cases, traj, outline_instants=3)
    assert isinstance(fig, Figure)
    main = fig.axes[0]
    assert len(_gids(main, "traj:")) == len(cases) == 4
    assert len(_gids(main, "arrow:initial:")) == 4
    assert len(_gids(main, "arrow:target:")) == 1
    # the drawn path is the stored trajectory
    line = next(ln for ln in main.get_lines() if ln.get_gid() == "traj:c00")
    d = traj[traj.case_id == "c00"]
    np.testing.assert_array_equal(line.get_xydata(), d[["x", "y"]].to_numpy())
    # one strip per case with 3 outlines of wheelbase L each
    strips = fig.axes[1:]
    assert len(strips) == 4
    for ax in strips:
        outlines = [p for p in ax.patches if (p.get_gid() or "").startswith("car:")]
        assert len(outlines) == 3
        xy = outlines[0].get_xy()[:4]
        length = np.hypot(*(xy[1] - xy[0]))  # body length = (1 + overhangs) L
        assert length == pytest.approx(4.5 * 1.4)
    assert main.get_aspect() == 1.0
    assert "[m]" in main.get_xlabel() and "[m]" in main.get_ylabel()
    assert "Fig. 2" in main.get_title()
    labels = [t.get_text() for t in main.get_legend().get_texts()]
    assert any("forward" in s and "k = (0.6, 1.4, 1, 2)" in s for s in labels)
    assert any("reverse" in s and "k = (1.2, 1.5, 0.4, 0.8)" in s for s in labels)


def test_initial_arrow_points_along_initial_heading():
    c = case(2.0, 1.0, math.pi / 3, 0.0, horizon=4.0, dt=0.1)
    cases, traj = _frames([("g", c)])
    fig = figures.plot_trajectories(cases, traj, outline_instants=0)
    arrow = next(p for p in fig.axes[0].patches if p.get_gid() == "arrow:initial:c00")
    (xa, ya), (xb, yb) = arrow._posA_posB
    assert (xa, ya) == (2.0, 1.0)
    assert math.atan2(yb - ya, xb - xa) == pytest.approx(math.pi / 3)


def test_car_outline_geometry():
    body, wheels = car.car_outline(1.0, 2.0, math.pi / 2, 0.3, 2.0)
    # heading +y: the body extends from y = 2 - 0.2 L to y = 2 + 1.2 L, width 0.42 L
    assert body[:, 1].min() == pytest.approx(2.0 - 0.4)
    assert body[:, 1].max() == pytest.approx(2.0 + 2.4)
    assert np.ptp(body[:, 0]) == pytest.approx(0.84)
    front = wheels[2]
    ang = math.atan2(*(front[1] - front[0])[::-1])
    assert ang == pytest.approx(math.pi / 2 + 0.3)


@pytest.mark.parametrize("plot, cols, units", [
    (figures.plot_theta_v, ("theta", "v"), ("[rad]", "[m/s]")),
    (figures.plot_inputs, ("accel", "steer"), ("[m/s²]", "[deg]")),
])
def test_time_series(paper, plot, cols, units):
    cases, traj = paper
    fig = plot(cases, traj)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    for ax, col, unit in zip(fig.axes, cols, units, strict=True):
        assert len(_gids(ax, f"{col}:")) == 4
        assert unit in ax.get_ylabel()
    assert fig.axes[-1].get_xlabel() == "time t [s]"
    # phi is drawn in degrees
    if "steer" in cols:
        line = next(ln for ln in fig.axes[1].get_lines() if ln.get_gid() == "steer:c01")
        d = traj[traj.case_id == "c01"]
        np.testing.assert_allclose(line.get_ydata(), np.degrees(d["steer"]))


def test_clf_draws_case_and_bound(paper):
    cases, traj = paper
    fig = figures.plot_clf(cases, traj)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert len(_gids(ax, "V:")) == 4 and len(_gids(ax, "bound:")) == 4
    row = cases.iloc[2]
    bound = next(ln for ln in ax.get_lines() if ln.get_gid() == f"bound:{row.case_id}")
    t = bound.get_xdata()
    np.testing.assert_allclose(bound.get_ydata(), row.V0 * np.exp(-2 * row.lam * t))
    # Theorem 1: the case lies below its bound
    V = next(ln for ln in ax.get_lines() if ln.get_gid() == f"V:{row.case_id}").get_ydata()
    assert np.all(V <= bound.get_ydata() * (1 + 1e-6))
    fig = figures.plot_rho(cases, traj)
    assert fig.axes[0].get_yscale() == "log" and len(_gids(fig.axes[0], "rho:")) == 4
    # the paper's cases park within the default 1 cm
    line = next(ln for ln in fig.axes[0].get_lines() if ln.get_gid() == "park_tolerance:0.01")
    assert list(line.get_ydata()) == [0.01, 0.01]
    assert line.get_label() == "1 cm (parking threshold)"


def _tolerance_lines(ax):
    return {ln.get_gid(): ln for ln in ax.get_lines()
            if (ln.get_gid() or "").startswith("park_tolerance:")}


def test_rho_draws_the_cases_own_park_tolerance():
    """The threshold drawn is the cases' park_tolerance.rho: one line, or one per group
    tolerance with the group named."""
    near = case(0.0, 1.0, 0.0, 0.0, horizon=3.0, dt=0.1, park_tolerance=ParkTolerance(0.05))
    far = case(0.0, -1.0, 0.0, 0.0, horizon=3.0, dt=0.1, park_tolerance=ParkTolerance(0.2))
    cases, traj = _frames([("near", near)])
    lines = _tolerance_lines(figures.plot_rho(cases, traj).axes[0])
    assert list(lines) == ["park_tolerance:0.05"]
    assert lines["park_tolerance:0.05"].get_label() == "5 cm (parking threshold)"
    cases, traj = _frames([("near", near), ("far", far), ("also near", near)])
    lines = _tolerance_lines(figures.plot_rho(cases, traj).axes[0])
    assert {g: list(ln.get_ydata()) for g, ln in lines.items()} == {
        "park_tolerance:0.05": [0.05, 0.05], "park_tolerance:0.2": [0.2, 0.2]}
    assert lines["park_tolerance:0.05"].get_label() == \
        "5 cm: parking threshold of near, also near"
    assert lines["park_tolerance:0.2"].get_label() == "20 cm: parking threshold of far"


def test_rho_band_draws_the_tolerances_it_is_given():
    t = np.linspace(0.0, 2.0, 5)
    band = pd.DataFrame({"quantity": "rho", "set": "s", "n": 3, "t": t,
                         **{q: -t for q in ("q0", "q05", "q25", "q50", "q75", "q95", "q100")}})
    ax = figures.plot_rho_band(band).axes[0]
    assert _tolerance_lines(ax) == {}  # none given: none drawn
    many = {0.01 * k: [f"g{k}"] for k in range(1, 7)}
    lines = _tolerance_lines(figures.plot_rho_band(band, tolerances=many).axes[0])
    assert sorted(float(ln.get_ydata()[0]) for ln in lines.values()) == [0.01, 0.06]
    assert [ln.get_label() for ln in lines.values()] == [
        "1 cm: smallest of 6 parking thresholds", "6 cm: largest parking threshold"]


def test_failed_case_is_listed_not_drawn(paper):
    cases, traj = paper
    cases = cases.copy()
    cases.loc[1, "status"] = "failed"
    fig = figures.plot_trajectories(cases, traj)
    assert len(_gids(fig.axes[0], "traj:")) == 3
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any("[failed]" in s for s in labels)


def test_map_marks_failed_and_excluded():
    rows = []
    for i, (x0, y0) in enumerate((x, y) for x in (-1.0, 0.0, 1.0) for y in (-1.0, 0.0, 1.0)):
        rows.append({"case_id": f"c{i}", "group": "g", "x0": x0, "y0": y0, "theta0": 0.0,
                     "k1": 1.0, "k2": 2.0, "k3": 1.0, "k4": 1.0, "target_x": 0.0,
                     "target_y": 0.0, "target_theta": 0.0,
                     "status": "ok", "t_park": float(i)})
    cases = pd.DataFrame(rows)
    cases.loc[4, "status"] = "excluded"
    cases.loc[4, "t_park"] = np.nan
    cases.loc[0, "status"] = "failed"
    fig = maps.plot_map(cases, "t_park")
    ax = fig.axes[0]
    mesh = next(c for c in ax.collections if (c.get_gid() or "").startswith("map:t_park"))
    arr = np.ma.filled(mesh.get_array().astype(float), np.nan).reshape(3, 3)
    # row = y0 index, column = x0 index; case i has x0 = i // 3, y0 = i % 3
    assert arr[2, 1] == 5.0 and np.isnan(arr[1, 1]) and np.isnan(arr[0, 0])
    assert [ln.get_gid() for ln in ax.get_lines()] == ["failed", "excluded"]
    assert "[s]" in fig.axes[-1].get_ylabel()  # colour bar with unit


def test_text_page_and_table():
    fig = text.plot_text_page("T", [("a", "line 1\nline 2"),
                                       ("b", pd.DataFrame({"x [m]": ["1", "2"]}))])
    assert isinstance(fig, Figure)
    assert any(t.get_text() == "line 1\nline 2" for t in fig.texts)
    assert len(fig.axes) == 1 and fig.axes[0].tables


def test_park_tolerances_and_length_text_by_hand():
    cases = pd.DataFrame({"group": ["a", "b", "a", "c", "d"],
                          "park_tolerance_rho": [0.05, 0.01, 0.05, 0.05, np.nan]})
    assert data.park_tolerances(cases) == {0.01: ["b"], 0.05: ["a", "c"]}
    assert data.park_tolerances(cases.drop(columns="park_tolerance_rho")) == {}
    assert [labels.length_text(v) for v in (0.01, 0.05, 0.1, 0.005, 2.0)] == [
        "1 cm", "5 cm", "10 cm", "0.5 cm", "2 m"]


def test_data_and_reductions_load_no_matplotlib():
    """The reductions the report and the figures share are pure pandas/numpy: importing
    them (and the report's reductions, metrics and tables) loads no matplotlib, while
    importing a plot module does (so the probe can fail)."""
    import json
    import subprocess
    import sys

    def loaded(modules):
        code = (f"import json, sys\nfor m in {modules!r}: __import__(m)\n"
                "print(json.dumps('matplotlib' in sys.modules))")
        out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                             text=True).stdout
        return json.loads(out)

    assert not loaded(["bikepark.plotting.data", "bikepark.plotting.labels",
                       "bikepark.plotting.car", "bikepark.report.reduce",
                       "bikepark.report.metrics", "bikepark.report.tables"])
    assert loaded(["bikepark.plotting.figures"])


def test_an_overlay_without_a_scene_crops_to_what_does_not_diverge():
    """A diverging path's circles (tens of metres away) must not set the panel's limits:
    the panel holds the start, the target and the paths that park or stop, 1 m around,
    and the diverging path is still drawn (it runs off the panel)."""
    import matplotlib.pyplot as plt

    from bikepark.plotting.comparison import CROP_MARGIN, plot_overlaid_trajectories

    start = (-3.0, 1.0, 0.0, 0.0)
    cases = pd.DataFrame({
        "case_id": ["p", "d"], "controller": ["optimal", "polar_bicycle"],
        "x0": [-3.0, -3.0], "y0": [1.0, 1.0], "theta0": [0.0, 0.0], "v0": [0.0, 0.0],
        "target_x": [0.0, 0.0], "target_y": [0.0, 0.0],
        "outcome": ["parked", "diverged"], "status": ["ok", "ok"]})
    s = np.linspace(0.0, 1.0, 50)
    traj = {"p": pd.DataFrame({"t": s, "x": -3.0 + 3.0 * s,
                               "y": 1.0 - s - 0.5 * np.sin(np.pi * s)}),
            "d": pd.DataFrame({"t": s, "x": -3.0 - 40.0 * s, "y": 1.0 + 30.0 * s})}
    fig = plot_overlaid_trajectories(cases, traj, [start])
    ax = fig.axes[0]
    (x_lo, x_hi), (y_lo, y_hi) = ax.get_xlim(), ax.get_ylim()
    assert x_lo <= -3.0 - CROP_MARGIN + 1e-9 and x_hi >= CROP_MARGIN - 1e-9
    lowest = float(traj["p"]["y"].min())
    assert y_lo <= lowest - CROP_MARGIN + 1e-9 and y_hi >= 1.0 + CROP_MARGIN - 1e-9
    assert x_lo > -20.0 and y_hi < 15.0  # the diverging path (to x = -43, y = 31) is not
    gids = {ln.get_gid() for ln in ax.get_lines()}
    assert {"overlay:p", "overlay:d"} <= gids
    plt.close(fig)
