"""Figures of outcomes: success against the swept settings, outcome maps, saturation,
commanded against applied inputs (matplotlib, no pyplot).

Every function takes ``cases.parquet`` rows (and, for the inputs, long-format
trajectories) as DataFrames and an optional ``ax``/``axes``, and returns the Figure.
Which settings a group sweeps, the rates and the shares are read off the rows by
:mod:`bikepark.plotting.data` (:func:`~bikepark.plotting.data.swept_settings`: the
parameter columns that take more than one value inside a group, the start and the noise
seed aside).
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np

from .data import (
    MAP_MAX_PANELS,
    distinct_values,
    grid_groups,
    outcome_shares,
    position_panels,
    rows_with,
    sorted_values,
    success_table,
    swept_settings,
)
from .data import sweeps as swept_columns
from .labels import plain_text, setting_label, value_text
from .style import STYLE, case_color, new_figure, panel_grid

#: Colours of the outcomes (and of failed/excluded cases) in maps and bars.
OUTCOME_COLORS = {"parked": "#2ca02c", "not_parked": "#ff7f0e", "diverged": "#d62728",
                  "collided": "#9467bd", "failed": "#000000", "excluded": "#bdbdbd"}


def plot_outcome_shares(cases, column: str | None = None, groups=None, axes=None):
    """Share of the starts at each position (x0, y0) that park, over the other start
    coordinates (headings, speeds) and seeds: one row of panels per group, one panel per
    value of the swept setting ``column`` (``None``: one panel per group). Colour: the
    share parked; text: parked / starts; a red ring where some start diverged.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows.
    column : str, optional
        The swept setting; ``None`` for groups that sweep nothing but the start.
    groups : list of str, optional
        The groups drawn (default: the
        :func:`~bikepark.plotting.data.grid_groups` that sweep ``column``, or, for
        ``None``, that sweep nothing).
    axes : array of Axes, optional

    Returns
    -------
    Figure
    """
    swept = swept_settings(cases)
    if groups is None:
        groups = [g for g in grid_groups(cases)
                  if (column in swept[g] if column is not None else not swept[g])]
    frames = {g: cases[cases["group"] == g] for g in groups}
    if column is None:
        cells = [[(g, None, frames[g]) for g in groups]]
    else:
        values = sorted_values(list(dict.fromkeys(
            v for g in groups for v in distinct_values(frames[g][column]))))
        cells = [[(g, v, rows_with(frames[g], column, v)) for v in values] for g in groups]
    nrows = max(len(cells), 1)
    ncols = max((len(r) for r in cells), default=1)
    if column is not None:
        label, unit, scale = setting_label(column, list(frames.values()))
    cmap = mpl.colormaps["RdYlGn"]
    norm = mpl.colors.Normalize(0.0, 1.0)
    with mpl.rc_context(STYLE):
        fig, axs = new_figure(axes, (2.3 * ncols + 1.4, 2.35 * nrows + 0.9), nrows=nrows,
                              ncols=ncols)
        axs = np.asarray(axs).reshape(nrows, ncols)
        for r, row in enumerate(cells):
            for c in range(ncols):
                ax = axs[r, c]
                if c >= len(row):
                    ax.set_visible(False)
                    continue
                group, value, sub = row[c]
                if len(sub) == 0:
                    ax.set_visible(False)
                    continue
                agg = outcome_shares(sub)
                have = agg["n"] > 0
                pts = ax.scatter(agg["x0"][have], agg["y0"][have], c=agg["share"][have],
                                 cmap=cmap, norm=norm, s=95, marker="s", linewidths=0)
                pts.set_gid(f"share:{group}:{value}")
                div = agg[have & (agg["diverged"] > 0)]
                ring = ax.scatter(div["x0"], div["y0"], s=150, marker="o",
                                  facecolors="none", edgecolors="#d62728", linewidths=0.8)
                ring.set_gid(f"diverged:{group}:{value}")
                ax.scatter(agg["x0"][~have], agg["y0"][~have], s=20, marker="o",
                           color=OUTCOME_COLORS["excluded"])
                for a in agg[have].itertuples():
                    ax.text(a.x0, a.y0, f"{a.parked}/{a.n}", ha="center", va="center",
                            fontsize=4.5, color="black")
                tx, ty = sub.iloc[0][["target_x", "target_y"]]
                ax.plot([tx], [ty], "*", color="black", ms=5)
                ax.set_aspect("equal", adjustable="datalim")
                ax.margins(0.12)
                head = str(group) if column is None else (
                    f"{group}\n{label} = {value_text(value, scale)}"
                    f"{' ' + unit if unit and value is not None else ''}")
                ax.set_title(head, fontsize=6.5)
                ax.tick_params(labelsize=6)
                if r == nrows - 1:
                    ax.set_xlabel("x0 [m]", fontsize=7)
                if c == 0:
                    ax.set_ylabel("y0 [m]", fontsize=7)
        fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axs.ravel().tolist(),
                     shrink=0.6, label="share of the starts there that park")
        what = "per group" if column is None else f"against {label}"
        fig.suptitle(f"Where the law parks from, {what}: parked / starts per "
                     "position (over headings, speeds, seeds); red ring: some diverged; "
                     "★: target", fontsize=9)
    return fig


#: A group's success curve gets its interval band when it has noise, or at least this
#: many cases per value (a sample of starts): a handful of noise-free starts is no
#: sample, and its rate needs no interval.
INTERVAL_MIN_CASES = 20
NOISE_COLUMNS = ("sensing_noise_x", "sensing_noise_y", "sensing_noise_theta",
                 "sensing_noise_v")


def _draws_interval(sub, table) -> bool:
    noisy = any(c in sub and (sub[c].fillna(0.0) > 0).any() for c in NOISE_COLUMNS)
    return noisy or bool(len(table) and table["n"].min() >= INTERVAL_MIN_CASES)


def plot_success_curves(cases, axes=None, quantity: str = "rate"):
    """Success rate (``quantity="rate"``) or time saturated (``"steer_saturated"``,
    ``"accel_saturated"``) against each swept setting, one panel per setting, one line
    per group that sweeps it. A rate gets its 95 % Wilson interval as a band when the
    group has measurement noise or at least :data:`INTERVAL_MIN_CASES` cases per value.

    Returns
    -------
    Figure
    """
    sweeps = swept_columns(cases)
    with mpl.rc_context(STYLE):
        fig, axs = panel_grid(axes, len(sweeps), 3, (4.2, 3.4), (0.6, 0.8))
        for ax, (column, groups) in zip(axs, sweeps, strict=False):
            label, unit, scale = setting_label(column, [sub for _, sub in groups])
            values = sorted_values(list(dict.fromkeys(
                v for _, sub in groups for v in success_table(sub, column)["value"])))
            position = {v: k for k, v in enumerate(values)}
            for i, (group, sub) in enumerate(groups):
                table = success_table(sub, column)
                x = np.array([position[v] for v in table["value"]], dtype=float)
                color = case_color(i)
                y = table[quantity].to_numpy(dtype=float)
                line, = ax.plot(x, y, "o-", color=color, label=plain_text(group), ms=4)
                line.set_gid(f"{quantity}:{group}:{column}")
                if quantity == "rate" and _draws_interval(sub, table):
                    band = ax.fill_between(x, table["lo"], table["hi"], color=color,
                                           alpha=0.15, lw=0)
                    band.set_gid(f"interval:{group}:{column}")
            ax.set_xticks(np.arange(len(values)), [value_text(v, scale) for v in values],
                          fontsize=7.5, rotation=30)
            ax.set_xlabel(f"{label} [{unit}]" if unit else label)
            ax.set_ylim(-0.03, 1.03)
            ax.set_ylabel({"rate": "fraction parked",
                           "steer_saturated": "fraction of time steering saturated",
                           "accel_saturated": "fraction of time acceleration saturated"}
                          .get(quantity, quantity))
            ax.legend(fontsize=7, loc="best")
        for ax in list(axs)[len(sweeps):]:
            ax.set_visible(False)
        what = {"rate": "Parking success (bands: 95 % Wilson intervals, for noisy groups "
                        f"and groups of >= {INTERVAL_MIN_CASES} cases per value)",
                "steer_saturated": "Time with the steering command beyond its limit",
                "accel_saturated": "Time with the acceleration command beyond its limit"}
        fig.suptitle(what.get(quantity, quantity) + " against each swept setting",
                     fontsize=10.5)
    return fig


def plot_outcome_map(cases, axes=None, max_panels=MAP_MAX_PANELS):
    """Outcome over the start position (x0, y0): parked, not parked, diverged, failed,
    excluded, one panel per
    :func:`~bikepark.plotting.data.position_panels` (several starts at one position show
    the share of each outcome as stacked markers).

    Returns
    -------
    Figure
    """
    panels = position_panels(cases)[:max_panels]
    with mpl.rc_context(STYLE):
        fig, axs = panel_grid(axes, len(panels), 4, (3.4, 3.3), (0.6, 1.0))
        for ax, (title, sub) in zip(axs, panels, strict=False):
            kind = np.where(sub["status"] == "ok", sub["outcome"].astype(object),
                            sub["status"].astype(object))
            for name, color in OUTCOME_COLORS.items():
                sel = kind == name
                if not sel.any():
                    continue
                marker = {"failed": "x", "excluded": "o"}.get(name, "s")
                pts = ax.scatter(sub["x0"][sel], sub["y0"][sel], c=color, s=22, marker=marker,
                                 label=name.replace("_", " "), linewidths=1.0)
                pts.set_gid(f"outcome:{name}:{title}")
            tx, ty = sub.iloc[0][["target_x", "target_y"]]
            ax.plot([tx], [ty], "*", color="black", ms=9)
            ax.set_aspect("equal", adjustable="box")
            ax.set_title(title, fontsize=7.5)
            ax.set_xlabel("x0 [m]")
            ax.set_ylabel("y0 [m]")
        for ax in list(axs)[len(panels):]:
            ax.set_visible(False)
        collided = bool((cases["outcome"] == "collided").any())
        handles = [mpl.lines.Line2D([], [], ls="none", marker="s", color=c, label=k.replace(
            "_", " ")) for k, c in OUTCOME_COLORS.items() if k != "collided" or collided]
        fig.legend(handles=handles, loc="lower center", ncols=5, fontsize=8)
        fig.suptitle("Outcome over the start position (★: target)", fontsize=10.5)
    return fig


#: The inputs' axes end at this many times the limit when the command goes further.
CMD_AXIS_LIMITS = 4.0


def plot_inputs_commanded_applied(cases, traj, axes=None):
    """Commanded against applied steering angle and acceleration over time, for a few
    representative cases (one row per case).

    Returns
    -------
    Figure
    """
    n = max(len(cases), 1)
    with mpl.rc_context(STYLE):
        fig, axs = new_figure(axes, (10.5, 2.3 * n + 0.8), nrows=n, ncols=2)
        axs = np.asarray(axs).reshape(n, 2)
        data = {cid: d.sort_values("t") for cid, d in traj.groupby("case_id", sort=False)}
        for (ax_s, ax_a), row in zip(axs, cases.itertuples(), strict=False):
            d = data.get(row.case_id)
            title = f"{plain_text(row.group)}: ({row.x0:g}, {row.y0:g}) m, {row.outcome}"
            if d is None:
                ax_s.set_title(title + " (no trajectory)", fontsize=8)
                continue
            for ax, (cmd, applied, scale, unit, limit) in (
                    (ax_s, ("steer_cmd", "steer", 180 / math.pi, "deg",
                            getattr(row, "plant_steer_limit", None))),
                    (ax_a, ("accel_cmd", "accel", 1.0, "m/s²",
                            getattr(row, "plant_accel_limit", None)))):
                c, = ax.plot(d["t"], d[cmd] * scale, color="#7f7f7f", lw=1.0,
                             label="commanded", drawstyle="steps-post")
                c.set_gid(f"{cmd}:{row.case_id}")
                a, = ax.plot(d["t"], d[applied] * scale, color="#1f77b4", lw=1.4,
                             label="applied")
                a.set_gid(f"{applied}:{row.case_id}")
                if limit is not None and np.isfinite(limit):
                    for sign in (1, -1):
                        ax.axhline(sign * limit * scale, color="#d62728", lw=0.8, ls="--")
                    peak = float(np.nanmax(np.abs(d[cmd].to_numpy(dtype=float)),
                                           initial=0.0))
                    if peak > CMD_AXIS_LIMITS * limit:  # keep the applied input readable
                        ax.set_ylim(-CMD_AXIS_LIMITS * limit * scale,
                                    CMD_AXIS_LIMITS * limit * scale)
                        ax.text(0.01, 0.02, f"commanded peak {peak * scale:.3g} {unit}: "
                                "beyond the axis", transform=ax.transAxes, fontsize=6.5,
                                color="#7f7f7f")
                ax.set_ylabel(f"{'φ' if cmd == 'steer_cmd' else 'a'} [{unit}]")
                ax.set_title(title, fontsize=8)
            ax_a.legend(fontsize=7, loc="best")
        for ax in axs[-1]:
            ax.set_xlabel("t [s]")
        fig.suptitle("Commanded (grey, held) and applied (blue) inputs; red dashes: limits",
                     fontsize=10.5)
    return fig


