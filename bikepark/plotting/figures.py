"""Plot functions for the paper's figures and the trajectory pages of the run report
(matplotlib, no pyplot).

Every function takes pandas DataFrames in the run-directory columns (see the data
contract: ``cases.parquet`` rows and long-format trajectory rows ``case_id, t, x, y,
theta, v, accel, steer, rho, delta, gamma, V``) and an optional ``ax``/``axes`` to draw
into, and returns the :class:`matplotlib.figure.Figure`. Figures are built with
:class:`matplotlib.figure.Figure` directly (never through ``pyplot``), so no global
backend or figure registry is touched; styling is applied through
:data:`~bikepark.plotting.style.STYLE` inside :func:`matplotlib.rc_context`, which
:mod:`bikepark.report` also wraps around saving so the output is byte-reproducible.

Paper figures reproduced (Todorovski, Kim, Astolfi, Krstic, Sec. V):

* Fig. 2 (``fig:cartesian_pp_trajectories``): :func:`plot_trajectories`;
* Fig. 3 (``fig:v_theta_trajectories``): :func:`plot_theta_v`;
* Fig. 4 (``fig:inputs``): :func:`plot_inputs`, ``phi = arctan(varphi)`` (eq. steering_1).

Maps over the start position are in :mod:`.maps`, text pages in :mod:`.text`.
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .car import car_outline
from .data import case_scene, has_scene, park_tolerances
from .labels import case_label, length_text, plain_text
from .scene import draw_footprints, draw_scene, mark_contact
from .style import STYLE, arrow, case_color, new_figure, one_axes

#: Park tolerances drawn one line each on a rho page, at most; more are drawn as their
#: smallest and largest.
MAX_TOLERANCE_LINES = 4


def _by_case(traj):
    """Dict ``case_id -> DataFrame`` of a long-format trajectory frame, sorted by t."""
    return {cid: d.sort_values("t") for cid, d in traj.groupby("case_id", sort=False)}


def _ok(row) -> bool:
    return str(row.status) == "ok"


def _status_suffix(row) -> str:
    return "" if _ok(row) else f" [{row.status}]"


def _outline_indices(d, instants: int) -> list[int]:
    """Sample indices at equal fractions of the path length (first and last included)."""
    if instants <= 0:
        return []
    x, y = d["x"].to_numpy(), d["y"].to_numpy()
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    if instants == 1 or s[-1] == 0:
        return [0]
    fractions = np.linspace(0.0, 1.0, instants)
    idx = np.searchsorted(s, fractions * s[-1])
    return sorted({int(min(i, len(s) - 1)) for i in idx})


def _draw_outlines(ax, row, d, color, instants):
    """Car outlines of one case at ``instants`` path-length fractions; returns the
    outline corner points and the times drawn."""
    idx = _outline_indices(d, instants)
    points, times = [], []
    for j, k in enumerate(idx):
        r = d.iloc[k]
        body, wheels = car_outline(r["x"], r["y"], r["theta"], r["steer"], row.plant_wheelbase)
        alpha = 0.35 + 0.55 * (j / max(1, len(idx) - 1))
        poly = Polygon(body, closed=True, fill=False, ec=color, lw=1.0, alpha=alpha,
                       zorder=2)
        poly.set_gid(f"car:{row.case_id}:{k}")
        ax.add_patch(poly)
        for w in wheels:
            ax.plot(w[:, 0], w[:, 1], color="black", lw=1.4, alpha=alpha, zorder=3,
                    solid_capstyle="butt")
        points.append(body)
        times.append(float(r["t"]))
    return points, times


def _draw_case_scene(ax, row, d, color) -> None:
    """A case's scene, its body along the path and its contact point (a collided case),
    where it has a scene (:mod:`.scene`)."""
    body, scene = case_scene(row)
    if scene is None:
        return
    draw_scene(ax, scene, gid=f"scene:{row.case_id}")
    draw_footprints(ax, body, d, color, gid=row.case_id)
    if str(getattr(row, "outcome", "")) == "collided":
        mark_contact(ax, body, scene, d, row.case_id)


def plot_trajectories(cases, traj, ax=None, outline_instants=4, title=None):
    """x-y paths with initial and target headings (cf. paper Fig. 2), and below them
    one small panel per case with the car outline at a few instants; where the cases
    have a scene, it is drawn too, and in each case's panel its body along the path and
    its contact point (:mod:`.scene`).

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows of the cases to draw (all are drawn, in order).
    traj : DataFrame
        Long-format trajectories of those cases (``case_id, t, x, y, theta, steer``).
    ax : Axes, optional
        Axes for the path panel; if given, only that panel is drawn (no outlines).
    outline_instants : int
        Car outlines (wheelbase L, rear axle on the path, front wheels at the
        steering angle) per case, at equal fractions of the path length, start and
        end included; 0 for none. Drawn for at most 8 cases.
    title : str, optional
        Title of the path panel; by default names the paper figure reproduced.

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        n = len(cases)
        strips = []
        if ax is not None:
            fig = ax.figure
        else:
            n_strip = n if (outline_instants > 0 and 0 < n <= 8) else 0
            ncols = min(max(n_strip, 1), 4)
            rows = math.ceil(n_strip / ncols) if n_strip else 0
            fig = Figure(figsize=(10.0, 5.4 + 2.0 * rows), layout="constrained")
            gs = fig.add_gridspec(1 + rows, ncols, height_ratios=[5.4] + [2.0] * rows)
            ax = fig.add_subplot(gs[0, :])
            strips = [fig.add_subplot(gs[1 + i // ncols, i % ncols]) for i in range(n_strip)]
        data = _by_case(traj)
        span = 1.0
        if len(traj) and traj["x"].notna().any():
            span = max(np.ptp(traj["x"].dropna()), np.ptp(traj["y"].dropna()), 0.5)
        seen_starts: dict[tuple, int] = {}
        strip_points = []
        for i, row in enumerate(cases.itertuples()):
            color = case_color(i)
            d = data.get(row.case_id)
            drawn = d is not None and _ok(row) and d["x"].notna().all()
            if drawn:
                line, = ax.plot(d["x"], d["y"], color=color, lw=1.8,
                                label=case_label(row), zorder=4)
                line.set_gid(f"traj:{row.case_id}")
            else:
                ax.plot([], [], color=color, lw=1.8, label=case_label(row) + _status_suffix(row))
            # initial heading; successive arrows from the same pose are shorter so
            # every colour stays visible
            key = (round(row.x0, 9), round(row.y0, 9), round(row.theta0, 9))
            n_same = seen_starts.get(key, 0)
            seen_starts[key] = n_same + 1
            arrow(ax, row.x0, row.y0, row.theta0, 0.25 * span * 0.7 ** n_same, color,
                   f"arrow:initial:{row.case_id}")
            ax.plot([row.x0], [row.y0], "o", color=color, ms=4, zorder=6)
            if i < len(strips):
                sax = strips[i]
                if drawn:
                    sl, = sax.plot(d["x"], d["y"], color=color, lw=1.4, zorder=4)
                    sl.set_gid(f"strip:{row.case_id}")
                    pts, times = _draw_outlines(sax, row, d, color, outline_instants)
                    _draw_case_scene(sax, row, d, color)
                    strip_points.extend(pts)
                    strip_points.append(np.column_stack([d["x"], d["y"]]))
                    when = ", ".join(f"{t:.3g}" for t in times)
                    sax.set_title(f"{case_label(row, with_gains=False)}\n"
                                  f"car at t = {when} s", fontsize=8)
                else:
                    sax.set_title(f"{case_label(row, with_gains=False)} [{row.status}]",
                                  fontsize=8)
                arrow(sax, row.target_x, row.target_y, row.target_theta,
                       0.5 * row.plant_wheelbase, "black", "arrow:target:strip", lw=1.4,
                       zorder=7)
                sax.set_xlabel("x [m]", fontsize=8)
                sax.set_ylabel("y [m]", fontsize=8)
                sax.tick_params(labelsize=7)
        if has_scene(cases):  # the scenes of the cases, faintly where there are several
            scenes = []
            for r in cases.itertuples():
                scene = case_scene(r)[1]
                if scene is not None and scene not in scenes:
                    scenes.append(scene)
            for k, scene in enumerate(scenes):
                draw_scene(ax, scene, alpha=1.0 if len(scenes) == 1 else 0.35,
                           gid=f"scene{k}")
        targets = {(r.target_x, r.target_y, r.target_theta) for r in cases.itertuples()}
        for j, (tx, ty, tth) in enumerate(sorted(targets)):
            arrow(ax, tx, ty, tth, 0.25 * span, "black", f"arrow:target:{j}", lw=2.4, zorder=7)
            ax.plot([tx], [ty], "o", color="black", ms=5, zorder=7)
        ax.plot([], [], color="black", lw=2.4, marker=r"$\rightarrow$", ms=12, ls="none",
                label="target heading θ*")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(title or "Parallel-parking trajectories (reproduces paper Fig. 2)")
        ax.legend(loc="best", framealpha=0.9)
        if strips and strip_points:
            allp = np.vstack(strip_points)
            lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
            pad = 0.05 * (hi - lo).max()
            for sax in strips:
                sax.set_xlim(lo[0] - pad, hi[0] + pad)
                sax.set_ylim(lo[1] - pad, hi[1] + pad)
                sax.set_aspect("equal", adjustable="box")
    return fig


def _linestyle(i):
    """Solid and dashed in turn, so that mirror-image cases (equal v, a, V, rho)
    drawn on top of each other both stay visible."""
    return "-" if i % 2 == 0 else (0, (5, 3))


def _time_series(cases, traj, axes, specs, figsize, title):
    """Draw one panel per ``(column, scale, ylabel)`` in ``specs`` against t."""
    with mpl.rc_context(STYLE):
        fig, axes = new_figure(axes, figsize, nrows=len(specs), sharex=True)
        data = _by_case(traj)
        for i, row in enumerate(cases.itertuples()):
            color = case_color(i)
            d = data.get(row.case_id)
            for ax, (col, scale, _) in zip(axes, specs, strict=True):
                if d is not None and _ok(row):
                    line, = ax.plot(d["t"], d[col] * scale, color=color, lw=1.6,
                                    ls=_linestyle(i), label=case_label(row))
                    line.set_gid(f"{col}:{row.case_id}")
                else:
                    ax.plot([], [], color=color, label=case_label(row) + _status_suffix(row))
        for ax, (_, _, ylabel) in zip(axes, specs, strict=True):
            ax.set_ylabel(ylabel)
            ax.axhline(0.0, color="black", lw=0.7, zorder=1)
        axes[-1].set_xlabel("time t [s]")
        axes[0].legend(loc="best", framealpha=0.9)
        axes[0].set_title(title)
    return fig


def plot_theta_v(cases, traj, axes=None):
    """Heading theta(t) [rad] and velocity v(t) [m/s] (cf. paper Fig. 3).

    Parameters
    ----------
    cases, traj : DataFrame
        As in :func:`plot_trajectories`.
    axes : sequence of two Axes, optional

    Returns
    -------
    Figure
    """
    return _time_series(
        cases, traj, axes,
        [("theta", 1.0, "heading θ [rad]"), ("v", 1.0, "velocity v [m/s]")],
        (9.0, 6.5), "Orientation and velocity profiles (reproduces paper Fig. 3)",
    )


def plot_inputs(cases, traj, axes=None):
    """Acceleration a(t) [m/s^2] and steering angle phi(t) = arctan(varphi(t)) [deg]
    (cf. paper Fig. 4; eqs. acceleration_first, steering_1): parameters and result as in
    :func:`plot_theta_v`."""
    return _time_series(
        cases, traj, axes,
        [("accel", 1.0, "acceleration a [m/s²]"),
         ("steer", 180.0 / math.pi, r"steering angle $\phi$ [deg]")],
        (9.0, 6.5), r"Acceleration $a$ and steering angle $\phi = \arctan\varphi$ "
        "(reproduces paper Fig. 4)",
    )


def _log_lines(ax, cases, traj, column):
    """Draw ``column`` against t per case on a log axis (the case's colour, dashed every
    other case); yield ``(row, trajectory, colour)`` after each line drawn. Cases not
    ``ok``, without a trajectory or whose ``column`` does not start positive get their
    legend entry only."""
    data = _by_case(traj)
    for i, row in enumerate(cases.itertuples()):
        color = case_color(i)
        d = data.get(row.case_id)
        if d is None or not _ok(row) or not d[column].iloc[0] > 0:
            ax.plot([], [], color=color, label=case_label(row) + _status_suffix(row))
            continue
        line, = ax.semilogy(d["t"].to_numpy(), d[column].to_numpy(), color=color, lw=1.6,
                            ls=_linestyle(i), label=case_label(row))
        line.set_gid(f"{column}:{row.case_id}")
        yield row, d, color


def _park_tolerance_lines(ax, tolerances):
    """Dotted lines at the park tolerance's distance(s) [m] (``tolerances``: distance ->
    groups, :func:`~bikepark.plotting.data.park_tolerances`); with more than
    :data:`MAX_TOLERANCE_LINES` distances, the smallest and the largest, and the legend
    says how many there are."""
    if len(tolerances) == 1:
        rho = next(iter(tolerances))
        line = ax.axhline(rho, color="black", lw=0.8, ls=":",
                          label=f"{length_text(rho)} (parking threshold)")
        line.set_gid(f"park_tolerance:{rho!r}")
        return
    shown = list(tolerances.items())
    if len(shown) > MAX_TOLERANCE_LINES:
        shown = [shown[0], shown[-1]]
        labels = [f"{length_text(shown[0][0])}: smallest of {len(tolerances)} parking "
                  "thresholds", f"{length_text(shown[1][0])}: largest parking threshold"]
    else:
        labels = [f"{length_text(rho)}: parking threshold of {_groups_text(groups)}"
                  for rho, groups in shown]
    for (rho, _), label, ls in zip(shown, labels, (":", "-.", "--", (0, (1, 4))),
                                   strict=False):
        line = ax.axhline(rho, color="black", lw=0.8, ls=ls, label=label)
        line.set_gid(f"park_tolerance:{rho!r}")


def _groups_text(groups, at_most: int = 3) -> str:
    shown = ", ".join(plain_text(g) for g in groups[:at_most])
    return shown + (f" and {len(groups) - at_most} more" if len(groups) > at_most else "")


def plot_clf(cases, traj, ax=None):
    """V(t) per case on a log axis with Theorem 1's bound ``V(0) exp(-2 lambda t)``.

    Parameters
    ----------
    cases : DataFrame
        Rows with ``lam`` (Theorem 1's lambda [1/s]) and ``V0``.
    traj : DataFrame
        Long-format trajectories (``case_id, t, V``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, ax = one_axes(ax, (9.0, 5.5))
        for row, d, color in _log_lines(ax, cases, traj, "V"):
            t = d["t"].to_numpy()
            V = d["V"].to_numpy()
            bound, = ax.semilogy(t, V[0] * np.exp(-2.0 * row.lam * t), color=color, lw=1.4,
                                 ls=":", alpha=0.9)
            bound.set_gid(f"bound:{row.case_id}")
        ax.plot([], [], color="black", ls=":", lw=1.4,
                label="Theorem 1 bound V(0) exp(−2λt), λ = min(k1, k1(k2−1), k3, k4)")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("CLF V(t) [-] (log scale)")
        ax.set_title("Control Lyapunov function against Theorem 1's guarantee")
        ax.legend(loc="best", framealpha=0.9)
    return fig


def plot_rho(cases, traj, ax=None):
    """Distance to the target rho(t) [m] per case on a log axis, and the park tolerance's
    distance of the cases (``park_tolerance_rho``; one line per distinct value):
    ``cases``, ``traj`` and ``ax`` as in :func:`plot_clf` (trajectory column ``rho``);
    returns the Figure."""
    with mpl.rc_context(STYLE):
        fig, ax = one_axes(ax, (9.0, 5.0))
        list(_log_lines(ax, cases, traj, "rho"))  # draws every case
        _park_tolerance_lines(ax, park_tolerances(cases))
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("distance to target ρ [m] (log scale)")
        ax.set_title("Distance to the target")
        ax.legend(loc="best", framealpha=0.9)
    return fig


def _band(ax, sub, color, label, log=True):
    t = sub["t"].to_numpy()
    tr = (lambda q: 10.0 ** q) if log else (lambda q: q)
    ax.fill_between(t, tr(sub["q05"]), tr(sub["q95"]), color=color, alpha=0.18, lw=0)
    ax.fill_between(t, tr(sub["q25"]), tr(sub["q75"]), color=color, alpha=0.35, lw=0)
    line, = ax.plot(t, tr(sub["q50"]), color=color, lw=1.6, label=label)
    ax.plot(t, tr(sub["q100"]), color=color, lw=0.9, ls=":")
    return line


def plot_clf_band(band, axes=None):
    """Quantile bands over cases of ``V(t)/V(0)`` against ``exp(-2 lambda t)``, and of
    ``V(t) exp(2 lambda t)/V(0)``, which Theorem 1 bounds by 1.

    Parameters
    ----------
    band : DataFrame
        Output of :func:`bikepark.report.reduce.trajectory_band`: columns ``quantity``
        (``"V_ratio"``, ``"bound_ratio"``, ``"rho"``), ``set``, ``lam``, ``n``, ``t``
        and log10 quantiles ``q0, q05, q25, q50, q75, q95, q100``.
    axes : sequence of two Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axes = new_figure(axes, (9.0, 7.5), nrows=2, sharex=True)
        for i, (name, sub) in enumerate(band[band["quantity"] == "V_ratio"].groupby(
                "set", sort=False)):
            color = case_color(i)
            n = int(sub["n"].iloc[0])
            line = _band(axes[0], sub, color, f"{name} ({n} cases): median")
            line.set_gid(f"band:V_ratio:{name}")
            rates = sorted({float(sub["lam"].iloc[0]), float(sub["lam_max"].iloc[0])})
            t = sub["t"].to_numpy()
            for r in rates:
                axes[0].semilogy(t, np.exp(-2.0 * r * t), color=color, ls="--", lw=1.2)
            other = band[(band["quantity"] == "bound_ratio") & (band["set"] == name)]
            _band(axes[1], other, color, f"{name}: median").set_gid(f"band:bound_ratio:{name}")
        axes[0].plot([], [], color="black", ls="--", label="Theorem 1 bound exp(−2λt)")
        axes[0].fill_between([], [], [], color="grey", alpha=0.35, label="25–75 % of cases")
        axes[0].fill_between([], [], [], color="grey", alpha=0.18, label="5–95 % of cases")
        axes[0].plot([], [], color="grey", ls=":", label="maximum over cases")
        axes[0].set_yscale("log")
        axes[0].set_ylabel("V(t) / V(0) [-]")
        axes[0].set_title("CLF decay over all cases against Theorem 1's guarantee")
        axes[0].legend(loc="lower left", framealpha=0.9)
        axes[1].axhline(1.0, color="black", lw=1.2, ls="--", label="Theorem 1: ≤ 1")
        axes[1].set_yscale("log")
        axes[1].set_ylabel("V(t) exp(2λt) / V(0) [-]")
        axes[1].set_xlabel("time t [s]")
        axes[1].legend(loc="lower left", framealpha=0.9)
    return fig


def plot_rho_band(band, ax=None, tolerances=None):
    """Quantile bands over cases of rho(t) [m] on a log axis.

    Parameters
    ----------
    band : DataFrame
        As in :func:`plot_clf_band` (rows with ``quantity == "rho"``).
    ax : Axes, optional
    tolerances : dict of float to list of str, optional
        The park tolerances' distances [m] of the cases in the bands and their groups
        (:func:`bikepark.plotting.data.park_tolerances`), drawn as dotted lines; none
        drawn if omitted.

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, ax = one_axes(ax, (9.0, 5.0))
        for i, (name, sub) in enumerate(band[band["quantity"] == "rho"].groupby(
                "set", sort=False)):
            color = case_color(i)
            n = int(sub["n"].iloc[0])
            _band(ax, sub, color, f"{name} ({n} cases): median").set_gid(f"band:rho:{name}")
        ax.fill_between([], [], [], color="grey", alpha=0.35, label="25–75 % of cases")
        ax.fill_between([], [], [], color="grey", alpha=0.18, label="5–95 % of cases")
        ax.plot([], [], color="grey", ls=":", label="maximum over cases")
        _park_tolerance_lines(ax, tolerances or {})
        ax.set_yscale("log")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("distance to target ρ [m] (log scale)")
        ax.set_title("Distance to the target over all cases")
        ax.legend(loc="lower left", framealpha=0.9)
    return fig


