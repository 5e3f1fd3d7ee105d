"""Plot functions for the paper's figures and the run report (matplotlib, no pyplot).

Every function takes pandas DataFrames in the run-directory columns (see the data
contract: ``cases.parquet`` rows and long-format trajectory rows ``case_id, t, x, y,
theta, v, accel, steer, rho, delta, gamma, V``) and an optional ``ax``/``axes`` to draw
into, and returns the :class:`matplotlib.figure.Figure`. Figures are built with
:class:`matplotlib.figure.Figure` directly (never through ``pyplot``), so no global
backend or figure registry is touched; styling is applied through
:data:`STYLE` inside :func:`matplotlib.rc_context`, which :mod:`bikepark.report` also
wraps around saving so the output is byte-reproducible.

Paper figures reproduced (Todorovski, Kim, Astolfi, Krstic, Sec. V):

* Fig. 2 (``fig:cartesian_pp_trajectories``): :func:`plot_trajectories`;
* Fig. 3 (``fig:v_theta_trajectories``): :func:`plot_theta_v`;
* Fig. 4 (``fig:inputs``): :func:`plot_inputs`, ``phi = arctan(varphi)`` (eq. steering_1).
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, Polygon

#: rcParams of every bikepark figure: fonts shipped with matplotlib, fixed hash salt,
#: no interactive backend involved.
STYLE = {
    "font.family": "DejaVu Sans",
    "font.sans-serif": ["DejaVu Sans"],
    "font.monospace": ["DejaVu Sans Mono"],
    "mathtext.fontset": "dejavusans",
    "font.size": 10.0,
    "axes.titlesize": 11.0,
    "axes.labelsize": 10.0,
    "legend.fontsize": 8.5,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "figure.titlesize": 12.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "svg.hashsalt": "bikepark",
    "svg.fonttype": "path",
    "pdf.fonttype": 42,
    "pdf.compression": 6,
    "path.simplify": True,
    "image.cmap": "viridis",
    "axes.prop_cycle": mpl.cycler(color=[
        "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
        "#17becf", "#7f7f7f", "#bcbd22",
    ]),
}

#: Case colours, in case order.
CASE_COLORS = STYLE["axes.prop_cycle"].by_key()["color"]

#: Metrics drawn as maps over (x0, y0): column -> (title, unit, scale to display unit).
MAP_METRICS = {
    "t_park": ("parking time t_park", "s", 1.0),
    "peak_abs_steer": ("peak |steering angle φ|", "deg", 180.0 / math.pi),
    "peak_abs_accel": ("peak |acceleration a|", "m/s²", 1.0),
    "path_length": ("path length", "m", 1.0),
    "cusps": ("cusps (direction reversals)", "-", 1.0),
}

# Car body in the body frame, rear axle at the origin (the model's reference point:
# theta' = v tan(phi) / L), as fractions of the wheelbase L.
_REAR_OVERHANG, _FRONT_OVERHANG, _HALF_WIDTH = 0.2, 0.2, 0.21


def _new_figure(ax, figsize, nrows=1, ncols=1, sharex=False):
    """Return ``(fig, axes)``: the given axes' figure, or a new constrained figure."""
    if ax is not None:
        axes = np.atleast_1d(ax)
        return axes.flat[0].figure, axes
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes.ravel()


def plain_text(text) -> str:
    """``text`` (a group name, a path: anything not written by bikepark) with every ``$``
    escaped, so matplotlib draws it as it is instead of parsing it as mathtext (an
    unbalanced ``$\\frac{$`` would otherwise stop the report)."""
    return str(text).replace("$", r"\$")


def gains_label(row) -> str:
    """``"k = (k1, k2, k3, k4)"`` of a cases row of the paper's law; the controller type
    (``"reeds_shepp"``) of a row of another controller (its k columns are null)."""
    controller = getattr(row, "controller", "polar_bicycle")
    if controller != "polar_bicycle":
        return str(controller)
    return f"k = ({row.k1:g}, {row.k2:g}, {row.k3:g}, {row.k4:g})"


def _paper_name(row) -> str | None:
    """Name of the paper's benchmark case matching ``row`` (Sec. V), or None."""
    from ..sim.case import LOOP_NORMALIZED, paper_cases

    if getattr(row, "loop", LOOP_NORMALIZED) != LOOP_NORMALIZED:
        return None
    for name, c in paper_cases().items():
        values = (c.x0, c.y0, c.theta0, c.v0, *c.controller.as_array(), *c.target)
        got = (row.x0, row.y0, row.theta0, row.v0, row.k1, row.k2, row.k3, row.k4,
               row.wheelbase, row.target_x, row.target_y, row.target_theta)
        if all(math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12)
               for a, b in zip(values, got, strict=True)):
            return name.replace(" y0=", ", y0 = ")
    return None


def case_label(row, with_gains: bool = True, escape: bool = True) -> str:
    """Legend label of a case: the paper's name if it is a benchmark case, else the
    group and initial condition; then the gains. ``escape``: the group through
    :func:`plain_text` (for matplotlib; ``False`` for plain-text files)."""
    name = _paper_name(row)
    if name is None:
        group = plain_text(row.group) if escape else row.group
        name = (f"{group}: ({row.x0:g}, {row.y0:g}) m, θ0 = "
                f"{math.degrees(row.theta0):.0f}°, v0 = {row.v0:g} m/s")
    return f"{name}; {gains_label(row)}" if with_gains else name


def is_paper_run(cases) -> bool:
    """True if the run's cases are exactly the paper's four benchmark cases."""
    from ..sim.case import paper_cases

    names = {_paper_name(r) for r in cases.itertuples()}
    return len(cases) == len(paper_cases()) and None not in names and len(names) == len(cases)


def _by_case(traj):
    """Dict ``case_id -> DataFrame`` of a long-format trajectory frame, sorted by t."""
    return {cid: d.sort_values("t") for cid, d in traj.groupby("case_id", sort=False)}


def _ok(row) -> bool:
    return str(row.status) == "ok"


def _status_suffix(row) -> str:
    return "" if _ok(row) else f" [{row.status}]"


def car_outline(x, y, theta, steer, wheelbase):
    """Body polygon and front-wheel segments of a car with rear axle at ``(x, y)``.

    Parameters
    ----------
    x, y : float
        Rear-axle position [m].
    theta : float
        Heading [rad].
    steer : float
        Steering angle phi [rad] (front wheels).
    wheelbase : float
        Wheelbase L [m].

    Returns
    -------
    body : ndarray, shape (4, 2)
        Corners of the body rectangle [m].
    wheels : list of ndarray, shape (2, 2)
        Segments of the four wheels [m] (front ones turned by ``steer``).
    """
    L = wheelbase
    hw = _HALF_WIDTH * L
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    body = np.array([[-_REAR_OVERHANG * L, -hw], [(1 + _FRONT_OVERHANG) * L, -hw],
                     [(1 + _FRONT_OVERHANG) * L, hw], [-_REAR_OVERHANG * L, hw]])
    body = body @ rot.T + [x, y]
    half = 0.09 * L
    wheels = []
    for ax_x, ang in ((0.0, 0.0), (L, steer)):
        d = half * np.array([math.cos(ang), math.sin(ang)])
        for side in (-0.75 * hw, 0.75 * hw):
            seg = np.array([[ax_x, side] - d, [ax_x, side] + d]) @ rot.T + [x, y]
            wheels.append(seg)
    return body, wheels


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


def _arrow(ax, x, y, angle, length, color, gid, lw=2.0, zorder=5):
    arrow = FancyArrowPatch(
        (x, y), (x + length * math.cos(angle), y + length * math.sin(angle)),
        arrowstyle="-|>", mutation_scale=14, color=color, lw=lw, zorder=zorder,
        shrinkA=0, shrinkB=0,
    )
    arrow.set_gid(gid)
    ax.add_patch(arrow)
    return arrow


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


def plot_trajectories(cases, traj, ax=None, outline_instants=4, title=None):
    """x-y paths with initial and target headings (cf. paper Fig. 2), and below them
    one small panel per case with the car outline at a few instants.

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
            color = CASE_COLORS[i % len(CASE_COLORS)]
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
            _arrow(ax, row.x0, row.y0, row.theta0, 0.25 * span * 0.7 ** n_same, color,
                   f"arrow:initial:{row.case_id}")
            ax.plot([row.x0], [row.y0], "o", color=color, ms=4, zorder=6)
            if i < len(strips):
                sax = strips[i]
                if drawn:
                    sl, = sax.plot(d["x"], d["y"], color=color, lw=1.4, zorder=4)
                    sl.set_gid(f"strip:{row.case_id}")
                    pts, times = _draw_outlines(sax, row, d, color, outline_instants)
                    strip_points.extend(pts)
                    strip_points.append(np.column_stack([d["x"], d["y"]]))
                    when = ", ".join(f"{t:.3g}" for t in times)
                    sax.set_title(f"{case_label(row, with_gains=False)}\n"
                                  f"car at t = {when} s", fontsize=8)
                else:
                    sax.set_title(f"{case_label(row, with_gains=False)} [{row.status}]",
                                  fontsize=8)
                _arrow(sax, row.target_x, row.target_y, row.target_theta,
                       0.5 * row.plant_wheelbase, "black", "arrow:target:strip", lw=1.4,
                       zorder=7)
                sax.set_xlabel("x [m]", fontsize=8)
                sax.set_ylabel("y [m]", fontsize=8)
                sax.tick_params(labelsize=7)
        targets = {(r.target_x, r.target_y, r.target_theta) for r in cases.itertuples()}
        for j, (tx, ty, tth) in enumerate(sorted(targets)):
            _arrow(ax, tx, ty, tth, 0.25 * span, "black", f"arrow:target:{j}", lw=2.4, zorder=7)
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
        fig, axes = _new_figure(axes, figsize, nrows=len(specs), sharex=True)
        data = _by_case(traj)
        for i, row in enumerate(cases.itertuples()):
            color = CASE_COLORS[i % len(CASE_COLORS)]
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
    (cf. paper Fig. 4; eqs. acceleration_first, steering_1).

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
        [("accel", 1.0, "acceleration a [m/s²]"),
         ("steer", 180.0 / math.pi, r"steering angle $\phi$ [deg]")],
        (9.0, 6.5), r"Acceleration $a$ and steering angle $\phi = \arctan\varphi$ "
        "(reproduces paper Fig. 4)",
    )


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
        fig, axes = _new_figure(ax, (9.0, 5.5))
        ax = axes[0]
        data = _by_case(traj)
        for i, row in enumerate(cases.itertuples()):
            color = CASE_COLORS[i % len(CASE_COLORS)]
            d = data.get(row.case_id)
            if d is None or not _ok(row) or not d["V"].iloc[0] > 0:
                ax.plot([], [], color=color, label=case_label(row) + _status_suffix(row))
                continue
            t = d["t"].to_numpy()
            V = d["V"].to_numpy()
            line, = ax.semilogy(t, V, color=color, lw=1.6, ls=_linestyle(i),
                                label=case_label(row))
            line.set_gid(f"V:{row.case_id}")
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
    """Distance to the target rho(t) [m] per case on a log axis.

    Parameters
    ----------
    cases, traj : DataFrame
        As in :func:`plot_clf` (trajectory column ``rho``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axes = _new_figure(ax, (9.0, 5.0))
        ax = axes[0]
        data = _by_case(traj)
        for i, row in enumerate(cases.itertuples()):
            color = CASE_COLORS[i % len(CASE_COLORS)]
            d = data.get(row.case_id)
            if d is None or not _ok(row) or not d["rho"].iloc[0] > 0:
                ax.plot([], [], color=color, label=case_label(row) + _status_suffix(row))
                continue
            line, = ax.semilogy(d["t"], d["rho"], color=color, lw=1.6, ls=_linestyle(i),
                                label=case_label(row))
            line.set_gid(f"rho:{row.case_id}")
        ax.axhline(0.01, color="black", lw=0.8, ls=":", label="1 cm (parking threshold)")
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
        Output of :func:`bikepark.report.trajectory_band`: columns ``quantity``
        (``"V_ratio"``, ``"bound_ratio"``, ``"rho"``), ``set``, ``lam``, ``n``, ``t``
        and log10 quantiles ``q0, q05, q25, q50, q75, q95, q100``.
    axes : sequence of two Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axes = _new_figure(axes, (9.0, 7.5), nrows=2, sharex=True)
        for i, (name, sub) in enumerate(band[band["quantity"] == "V_ratio"].groupby(
                "set", sort=False)):
            color = CASE_COLORS[i % len(CASE_COLORS)]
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


def plot_rho_band(band, ax=None):
    """Quantile bands over cases of rho(t) [m] on a log axis.

    Parameters
    ----------
    band : DataFrame
        As in :func:`plot_clf_band` (rows with ``quantity == "rho"``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axes = _new_figure(ax, (9.0, 5.0))
        ax = axes[0]
        for i, (name, sub) in enumerate(band[band["quantity"] == "rho"].groupby(
                "set", sort=False)):
            color = CASE_COLORS[i % len(CASE_COLORS)]
            n = int(sub["n"].iloc[0])
            _band(ax, sub, color, f"{name} ({n} cases): median").set_gid(f"band:rho:{name}")
        ax.fill_between([], [], [], color="grey", alpha=0.35, label="25–75 % of cases")
        ax.fill_between([], [], [], color="grey", alpha=0.18, label="5–95 % of cases")
        ax.plot([], [], color="grey", ls=":", label="maximum over cases")
        ax.axhline(0.01, color="black", lw=0.8, ls=":", label="1 cm (parking threshold)")
        ax.set_yscale("log")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("distance to target ρ [m] (log scale)")
        ax.set_title("Distance to the target over all cases")
        ax.legend(loc="lower left", framealpha=0.9)
    return fig


#: Parameter columns that are not settings (the start, the noise stream, the bookkeeping).
NOT_SETTINGS = ("case_id", "group", "x0", "y0", "theta0", "v0", "sensing_seed", "status",
                "message", "lam", "loop")
#: Settings shown in other units: column -> (label, unit, scale).
DISPLAY = {
    "plant_steer_limit": ("steering limit", "deg", 180 / math.pi),
    "plant_steer_rate_limit": ("steering rate limit", "deg/s", 180 / math.pi),
    "plant_steer_lag": ("steering lag", "s", 1.0),
    "plant_accel_limit": ("acceleration limit", "m/s²", 1.0),
    "plant_accel_rate_limit": ("jerk limit", "m/s³", 1.0),
    "plant_accel_lag": ("acceleration lag", "s", 1.0),
    "plant_delay": ("dead time", "s", 1.0),
    "plant_wheelbase": ("plant wheelbase", "m", 1.0),
    "sensing_sample_time": ("sample time", "s", 1.0),
    "sensing_noise_x": ("position noise x (std)", "m", 1.0),
    "sensing_noise_y": ("position noise y (std)", "m", 1.0),
    "sensing_noise_theta": ("heading noise (std)", "deg", 180 / math.pi),
    "sensing_noise_v": ("speed noise (std)", "m/s", 1.0),
}
def setting_columns(cases) -> list[str]:
    """Parameter columns of the rows, in column order (the start, the noise stream, the
    bookkeeping and the summary metrics aside)."""
    from ..sim.metrics import SUMMARY_COLUMNS

    return [c for c in cases.columns if c not in NOT_SETTINGS and c not in SUMMARY_COLUMNS]


def _distinct_values(series) -> list:
    values = series.tolist()
    seen = []
    for v in values:
        key = None if v is None or (isinstance(v, float) and math.isnan(v)) else v
        if key not in seen:
            seen.append(key)
    return seen


def swept_settings(cases) -> dict[str, list[str]]:
    """``group -> settings it sweeps`` (columns with more than one value in the group).

    A column equal row by row to one listed before it (``sensing_noise_y`` beside
    ``sensing_noise_x`` when a spec sweeps ``noise.position``) is one setting, not two,
    and is left out.
    """
    out = {}
    for group, sub in cases.groupby("group", sort=False):
        kept = []
        for c in setting_columns(cases):
            if len(_distinct_values(sub[c])) > 1 and not any(
                    sub[c].equals(sub[k]) for k in kept):
                kept.append(c)
        out[group] = kept
    return out


def _label(column: str) -> tuple[str, str, float]:
    if column in DISPLAY:
        return DISPLAY[column]
    return column, "", 1.0


def _value_text(value, scale: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "none"
    if isinstance(value, str):
        return value
    return f"{value * scale:.3g}"


def _order(values):
    """Sorted values with ``None`` (no limit) last."""
    finite = sorted(v for v in values if v is not None)
    return finite + ([None] if None in values else [])


def map_panels(cases):
    """Panels of a map over the start position: one per group and combination of its
    swept settings and of theta0 and v0 (only the start's position varies in a panel).

    Returns
    -------
    list of (str, DataFrame)
    """
    panels = []
    swept = swept_settings(cases)
    for group, sub in cases.groupby("group", sort=False):
        keys = [c for c in ("theta0", "v0")
                if c in sub.columns and len(_distinct_values(sub[c])) > 1] + swept[group]
        if not keys:
            panels.append((plain_text(group), sub))
            continue
        frame = sub.copy()
        for k in keys:
            frame[k] = frame[k].astype(object).where(frame[k].notna(), "none")
        for values, part in frame.groupby(keys, sort=False, dropna=False):
            values = values if isinstance(values, tuple) else (values,)
            parts = []
            for k, v in zip(keys, values, strict=True):
                name, unit, scale = _label(k) if k not in ("theta0", "v0") else \
                    (("θ0", "deg", 180 / math.pi) if k == "theta0" else ("v0", "m/s", 1.0))
                parts.append(f"{name} {_value_text(None if v == 'none' else v, scale)}"
                             f"{' ' + unit if unit and v != 'none' else ''}")
            panels.append((f"{plain_text(group)}: " + ", ".join(parts),
                           sub.loc[part.index]))
    return panels


def _edges(values):
    v = np.asarray(values, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def plot_map(cases, metric, axes=None, max_panels=16):
    """Map of one summary metric over the initial position (x0, y0).

    One panel per (group, theta0, gain set) (:func:`map_panels`); a shared colour
    scale; grey cells for cases where the metric is undefined (e.g. not parked
    within the horizon), red crosses for failed and grey circles for excluded cases.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows (no trajectories needed).
    metric : str
        A key of :data:`MAP_METRICS`.
    axes : sequence of Axes, optional
        One per panel.
    max_panels : int
        Panels drawn at most (the first ones in sorted order); the title says so.

    Returns
    -------
    Figure
    """
    title, unit, scale = MAP_METRICS[metric]
    panels = map_panels(cases)
    shown = panels[:max_panels]
    n = len(shown)
    ncols = min(n, 4) if n > 4 else min(n, 2) if n > 1 else 1
    nrows = math.ceil(n / ncols)
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(axes, (3.6 * ncols + 1.4, 3.3 * nrows + 0.9),
                               nrows=nrows, ncols=ncols)
        values = cases[metric].to_numpy(dtype=float) * scale
        ok = (cases["status"] == "ok").to_numpy() & np.isfinite(values)
        vmin = float(np.min(values[ok])) if ok.any() else 0.0
        vmax = float(np.max(values[ok])) if ok.any() else 1.0
        if vmax <= vmin:
            vmax = vmin + 1.0
        cmap = mpl.colormaps["viridis"].with_extremes(bad="#d9d9d9")
        norm = mpl.colors.Normalize(vmin, vmax)
        mappable = None
        for ax, (ptitle, sub) in zip(axs, shown, strict=False):
            x0 = sub["x0"].to_numpy(dtype=float)
            y0 = sub["y0"].to_numpy(dtype=float)
            z = sub[metric].to_numpy(dtype=float) * scale
            z = np.where((sub["status"] == "ok").to_numpy(), z, np.nan)
            xs, ys = np.unique(x0), np.unique(y0)
            raster = len(sub) > 2000
            if len(xs) * len(ys) <= 4 * len(sub):
                grid = np.full((len(ys), len(xs)), np.nan)
                grid[np.searchsorted(ys, y0), np.searchsorted(xs, x0)] = z
                mappable = ax.pcolormesh(_edges(xs), _edges(ys), grid, cmap=cmap, norm=norm,
                                         rasterized=raster)
            else:
                mappable = ax.scatter(x0, y0, c=z, cmap=cmap, norm=norm, s=14, marker="s",
                                      plotnonfinite=True, rasterized=raster)
            mappable.set_gid(f"map:{metric}:{ptitle}")
            st = sub["status"].to_numpy()
            if (st == "failed").any():
                ax.plot(x0[st == "failed"], y0[st == "failed"], "x", color="red", ms=6,
                        mew=1.5, ls="none", gid="failed")
            if (st == "excluded").any():
                ax.plot(x0[st == "excluded"], y0[st == "excluded"], "o", mfc="none",
                        mec="black", ms=6, ls="none", gid="excluded")
            tx, ty, tth = sub.iloc[0][["target_x", "target_y", "target_theta"]]
            span = max(np.ptp(x0), np.ptp(y0), 1.0)
            _arrow(ax, tx, ty, tth, 0.12 * span, "black", "arrow:target", lw=1.6)
            ax.set_aspect("equal", adjustable="box")
            ax.grid(False)
            ax.set_title(ptitle, fontsize=8.5)
            ax.set_xlabel("x0 [m]")
            ax.set_ylabel("y0 [m]")
        for ax in list(axs)[n:]:
            ax.set_visible(False)
        if mappable is not None:
            cb = fig.colorbar(mappable, ax=list(axs[:n]), shrink=0.9)
            cb.set_label(f"{title} [{unit}]")
        more = f" (first {n} of {len(panels)} panels)" if len(panels) > n else ""
        fig.suptitle(f"{title} over the initial position{more}\n"
                     "grey: undefined (not parked within the horizon, or failed/excluded); "
                     "red ×: failed; ○: excluded; black arrow: target",
                     fontsize=10)
    return fig


def _column_widths(content):
    """Relative column widths of a table from the longest cell of each column."""
    widths = []
    for col in content.columns:
        cells = [str(v) for v in content[col]]
        widths.append(max([1.2 * len(str(col))] + [len(c) for c in cells]) + 2)
    return np.array(widths, dtype=float)


def plot_text_page(title, blocks, figsize=(8.27, 11.69)):
    """A page of monospace text blocks and tables (summary and analysis pages).

    Parameters
    ----------
    title : str
        Page title.
    blocks : list of (str, str | DataFrame)
        ``(heading, content)``: a string is printed in monospace, a DataFrame as a
        table (cells printed as given: format them first).
    figsize : tuple of float
        Page size [in]; A4 portrait by default.

    Returns
    -------
    Figure
    """
    heading_lines, gap_lines, row_lines = 1.9, 1.0, 1.55
    needed = 0.0
    for _, content in blocks:
        body = (1.15 * (content.count("\n") + 1) if isinstance(content, str)
                else row_lines * (len(content) + 1))
        needed += heading_lines + body + gap_lines
    line = min(0.0155 * 11.69 / figsize[1], 0.9 / needed)  # of the page height
    points = line * figsize[1] * 72.0  # one line [pt]
    font = min(8.5, 0.72 * points)
    char = 0.52 * font / 72.0 / figsize[0]  # a mean character, of the page width
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=figsize)
        # a text page shows names, paths and messages as they are: no mathtext
        fig.suptitle(title, y=0.985, parse_math=False)
        top = 0.945
        for heading, content in blocks:
            fig.text(0.05, top, heading, fontsize=font + 2, fontweight="bold", va="top",
                     parse_math=False)
            top -= heading_lines * line
            if isinstance(content, str):
                fig.text(0.05, top, content, family="monospace", fontsize=font, va="top",
                         linespacing=1.15, parse_math=False)
                top -= 1.15 * (content.count("\n") + 1) * line
            else:
                widths = _column_widths(content)
                width = float(widths.sum()) * char
                tfont = font * min(1.0, 0.9 / width)
                width = min(width, 0.9)
                height = row_lines * (len(content) + 1) * line
                ax = fig.add_axes([0.05, top - height, width, height])
                ax.axis("off")
                table = ax.table(cellText=content.to_numpy().tolist(),
                                 colLabels=list(content.columns), cellLoc="center",
                                 colWidths=list(widths / widths.sum()), bbox=[0, 0, 1, 1])
                table.auto_set_font_size(False)
                table.set_fontsize(tfont)
                for (r, _), cell in table.get_celld().items():
                    cell.get_text().set_parse_math(False)
                    cell.set_linewidth(0.4)
                    if r == 0:
                        cell.set_facecolor("#e8e8e8")
                        cell.set_text_props(fontweight="bold")
                top -= height
            top -= gap_lines * line
    return fig


def plot_image(image, title, figsize=(8.27, 7.0)):
    """A page showing an image array (e.g. an analysis's ``pole_map.png``).

    Parameters
    ----------
    image : ndarray
        RGB(A) array as returned by :func:`matplotlib.image.imread`.
    title : str

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=figsize, layout="constrained")
        ax = fig.subplots()
        ax.imshow(image, interpolation="antialiased")
        ax.axis("off")
        ax.set_title(title)
    return fig
