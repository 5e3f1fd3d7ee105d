"""Figures of outcomes: success against the swept settings, outcome maps, saturation,
commanded against applied inputs (matplotlib, no pyplot).

Every function takes ``cases.parquet`` rows (and, for the inputs, long-format
trajectories) as DataFrames and an optional ``ax``/``axes``, and returns the Figure.
Which settings a group sweeps is read off the rows (:func:`swept_settings`): the
parameter columns that take more than one value inside a group, the start and the noise
seed aside.
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np
from matplotlib.figure import Figure

from .figures import (
    CASE_COLORS,
    STYLE,
    _distinct_values,
    _label,
    _new_figure,
    _order,
    _value_text,
    map_panels,
    plain_text,
    swept_settings,
)

#: Colours of the outcomes (and of failed/excluded cases) in maps and bars.
OUTCOME_COLORS = {"parked": "#2ca02c", "not_parked": "#ff7f0e", "diverged": "#d62728",
                  "failed": "#000000", "excluded": "#bdbdbd"}
#: z of the Wilson score interval (95 %).
WILSON_Z = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def success_table(cases, column: str):
    """Per value of ``column``: cases, outcomes, success rate and its Wilson interval.

    Only non-excluded cases count; failed cases count as not successful.
    """
    import pandas as pd

    rows = []
    sub = cases[cases["status"] != "excluded"]
    keys = sub[column].where(sub[column].notna(), None)
    for value in _order(_distinct_values(keys)):
        sel = sub[(keys.isna()) if value is None else (keys == value)]
        n = len(sel)
        parked = int((sel["outcome"] == "parked").sum())
        lo, hi = wilson_interval(parked, n)
        rows.append({"value": value, "n": n, "parked": parked,
                     "not_parked": int((sel["outcome"] == "not_parked").sum()),
                     "diverged": int((sel["outcome"] == "diverged").sum()),
                     "failed": int((sel["status"] == "failed").sum()),
                     "rate": parked / n if n else math.nan, "lo": lo, "hi": hi,
                     "steer_saturated": float(sel["steer_saturated"].mean()),
                     "accel_saturated": float(sel["accel_saturated"].mean())})
    table = pd.DataFrame(rows)
    if len(table):  # keep None (no limit) as None, not NaN
        table["value"] = pd.Series([r["value"] for r in rows], dtype=object)
    return table


def setting_label(column: str, frames) -> tuple[str, str, float]:
    """``(label, unit, scale)`` of a swept setting; the std of ``x`` reads as the position
    noise where every frame sweeps ``y`` with it (``noise.position`` in the spec)."""
    label, unit, scale = _label(column)
    if column == "sensing_noise_x" and frames and all(
            "sensing_noise_y" in f and f["sensing_noise_x"].equals(f["sensing_noise_y"])
            for f in frames):
        label = "position noise, x and y (std)"
    return label, unit, scale


def grid_groups(cases, min_positions: int = 4) -> list[str]:
    """Groups whose starts cover at least ``min_positions`` positions (x0, y0)."""
    return [str(g) for g, sub in cases.groupby("group", sort=False)
            if sub[["x0", "y0"]].drop_duplicates().shape[0] >= min_positions]


def outcome_shares(cases):
    """Per start position (x0, y0): the starts there (excluded ones aside) and how many
    parked, did not park, diverged or failed, over every other start coordinate and
    seed.

    Returns
    -------
    DataFrame
        Columns ``x0, y0, n, parked, not_parked, diverged, failed, share`` (``share`` =
        parked / n, NaN where every start is excluded).
    """
    import pandas as pd

    frame = cases.assign(
        _n=(cases["status"] != "excluded").astype(int),
        _parked=((cases["status"] == "ok") & (cases["outcome"] == "parked")).astype(int),
        _not_parked=((cases["status"] == "ok") & (cases["outcome"] == "not_parked"))
        .astype(int),
        _diverged=((cases["status"] == "ok") & (cases["outcome"] == "diverged")).astype(int),
        _failed=(cases["status"] == "failed").astype(int))
    agg = frame.groupby(["x0", "y0"], sort=True)[
        ["_n", "_parked", "_not_parked", "_diverged", "_failed"]].sum().reset_index()
    agg.columns = ["x0", "y0", "n", "parked", "not_parked", "diverged", "failed"]
    agg["share"] = pd.Series(np.where(agg["n"] > 0, agg["parked"] / agg["n"].where(
        agg["n"] > 0, 1), np.nan), index=agg.index)
    return agg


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
        The groups drawn (default: :func:`grid_groups` that sweep ``column``, or, for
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
        values = _order(list(dict.fromkeys(
            v for g in groups for v in _distinct_values(frames[g][column]))))
        cells = []
        for g in groups:
            sub = frames[g]
            keys = sub[column].where(sub[column].notna(), None)
            cells.append([(g, v, sub[keys.isna() if v is None else keys == v])
                          for v in values])
    nrows = max(len(cells), 1)
    ncols = max((len(r) for r in cells), default=1)
    if column is not None:
        label, unit, scale = setting_label(column, list(frames.values()))
    cmap = mpl.colormaps["RdYlGn"]
    norm = mpl.colors.Normalize(0.0, 1.0)
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(axes, (2.3 * ncols + 1.4, 2.35 * nrows + 0.9), nrows=nrows,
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
                    f"{group}\n{label} = {_value_text(value, scale)}"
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


def _sweeps(cases):
    """``[(column, [(group, DataFrame), ...]), ...]``: for each swept setting the groups
    that sweep it (cases of other groups are not mixed in)."""
    by_column: dict[str, list] = {}
    swept = swept_settings(cases)
    for group, sub in cases.groupby("group", sort=False):
        for column in swept[group]:
            by_column.setdefault(column, []).append((group, sub))
    return list(by_column.items())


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
    sweeps = _sweeps(cases)
    n = max(len(sweeps), 1)
    ncols = min(n, 3)
    nrows = math.ceil(n / ncols)
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(axes, (4.2 * ncols + 0.6, 3.4 * nrows + 0.8), nrows=nrows,
                               ncols=ncols)
        for ax, (column, groups) in zip(axs, sweeps, strict=False):
            label, unit, scale = setting_label(column, [sub for _, sub in groups])
            values = _order(list(dict.fromkeys(
                v for _, sub in groups for v in success_table(sub, column)["value"])))
            position = {v: k for k, v in enumerate(values)}
            for i, (group, sub) in enumerate(groups):
                table = success_table(sub, column)
                x = np.array([position[v] for v in table["value"]], dtype=float)
                color = CASE_COLORS[i % len(CASE_COLORS)]
                y = table[quantity].to_numpy(dtype=float)
                line, = ax.plot(x, y, "o-", color=color, label=plain_text(group), ms=4)
                line.set_gid(f"{quantity}:{group}:{column}")
                if quantity == "rate" and _draws_interval(sub, table):
                    band = ax.fill_between(x, table["lo"], table["hi"], color=color,
                                           alpha=0.15, lw=0)
                    band.set_gid(f"interval:{group}:{column}")
            ax.set_xticks(np.arange(len(values)), [_value_text(v, scale) for v in values],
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


def plot_outcome_map(cases, axes=None, max_panels=16):
    """Outcome over the start position (x0, y0): parked, not parked, diverged, failed,
    excluded, one panel per :func:`outcome_panels` (several starts at one position show
    the share of each outcome as stacked markers).

    Returns
    -------
    Figure
    """
    panels = [p for p in map_panels(cases) if p[1][["x0", "y0"]].drop_duplicates()
              .shape[0] >= 4][:max_panels]
    n = max(len(panels), 1)
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(axes, (3.4 * ncols + 0.6, 3.3 * nrows + 1.0), nrows=nrows,
                               ncols=ncols)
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
        handles = [mpl.lines.Line2D([], [], ls="none", marker="s", color=c, label=k.replace(
            "_", " ")) for k, c in OUTCOME_COLORS.items()]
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
        fig, axs = _new_figure(axes, (10.5, 2.3 * n + 0.8), nrows=n, ncols=2)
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


def outcome_overview(cases):
    """Counts and rates per group, formatted for the summary pages (strings)."""
    import pandas as pd

    rows = []
    for group, sub in cases.groupby("group", sort=False):
        ok = sub[sub["status"] == "ok"]
        n = int((sub["status"] != "excluded").sum())
        parked = int((ok["outcome"] == "parked").sum())
        lo, hi = wilson_interval(parked, n)
        t_park = ok.loc[ok["outcome"] == "parked", "t_park"]
        rows.append({
            "group": str(group)[:28], "cases": str(len(sub)),
            "parked": str(parked), "not parked": str(int((ok["outcome"] == "not_parked")
                                                          .sum())),
            "diverged": str(int((ok["outcome"] == "diverged").sum())),
            "failed": str(int((sub["status"] == "failed").sum())),
            "success [95% CI]": (f"{parked / n:.0%} [{lo:.0%}, {hi:.0%}]" if n else "–"),
            "t_park med [s]": f"{t_park.median():.3g}" if len(t_park) else "–",
            "|φ| max [°]": f"{math.degrees(ok['peak_abs_steer'].max()):.3g}" if len(ok)
            else "–",
            "steer sat.": f"{ok['steer_saturated'].mean():.0%}" if len(ok) else "–",
        })
    return pd.DataFrame(rows)


__all__ = ["OUTCOME_COLORS", "Figure", "grid_groups", "outcome_overview", "outcome_shares",
           "plot_inputs_commanded_applied", "plot_outcome_map", "plot_outcome_shares",
           "plot_success_curves", "setting_label", "success_table", "wilson_interval"]
