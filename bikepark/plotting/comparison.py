"""Controllers side by side: the comparison table, overlaid trajectories of chosen
starts and the Pareto plot of time to park against peak steering.

A *contender* is a controller type on a plant setting: ``ideal`` (no limits,
continuous control, the controller's own wheelbase) or ``realistic`` (anything else).
Every number comes from the summary columns of ``cases.parquet``
(:mod:`bikepark.sim.metrics`); peaks are medians over a contender's simulated cases.
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np

from .figures import STYLE, _new_figure

#: Starts whose trajectories the comparison overlays, at most.
MAX_STARTS = 4
#: Colours per controller type (others: the style's cycle).
CONTROLLER_COLORS = {"polar_bicycle": "#1f77b4", "aicardi": "#d62728",
                     "reeds_shepp": "#2ca02c", "optimal": "#9467bd"}


def setting(cases):
    """``"ideal"`` or ``"realistic"`` per case (a Series): the plant's limits, lags and
    dead time, sampled control, or a controller wheelbase other than the plant's."""
    import pandas as pd

    realistic = pd.Series(False, index=cases.index)
    for col in ("plant_steer_limit", "plant_steer_rate_limit", "plant_accel_limit",
                "plant_accel_rate_limit", "sensing_sample_time"):
        if col in cases:
            realistic |= cases[col].notna()
    for col in ("plant_steer_lag", "plant_accel_lag", "plant_delay"):
        if col in cases:
            realistic |= cases[col].fillna(0.0) > 0.0
    if "plant_wheelbase" in cases and "wheelbase" in cases:
        realistic |= cases["plant_wheelbase"] != cases["wheelbase"]
    return realistic.map({False: "ideal", True: "realistic"})


def contenders(cases):
    """``[((controller, setting), DataFrame), ...]`` in first-seen order."""
    keyed = cases.assign(_setting=setting(cases))
    return [(key, sub.drop(columns="_setting"))
            for key, sub in keyed.groupby(["controller", "_setting"], sort=False)]


def is_comparison(cases) -> bool:
    """The run has more than one controller type."""
    return cases["controller"].nunique() > 1


def _fmt(v, digits=3):
    return "–" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def comparison_table(cases):
    """One row per contender: outcomes, t_park, path, cusps, peaks, saturation, compute.

    Returns
    -------
    DataFrame of str
        Formatted cells (the report prints them as given).
    """
    import pandas as pd

    rows = []
    for (controller, where), sub in contenders(cases):
        ok = sub[sub["status"] == "ok"]
        n = int((sub["status"] != "excluded").sum())
        parked = ok[ok["outcome"] == "parked"]
        t_park = parked["t_park"].to_numpy(dtype=float)

        def med(col, scale=1.0, frame=ok):
            vals = frame[col].to_numpy(dtype=float) * scale
            return float(np.median(vals)) if len(vals) else math.nan

        rows.append({
            "controller": controller, "plant": where, "cases": str(n),
            "parked": f"{len(parked)} ({len(parked) / n:.0%})" if n else "–",
            "not parked": str(int((ok["outcome"] == "not_parked").sum())),
            "diverged": str(int((ok["outcome"] == "diverged").sum())),
            "failed": str(int((sub["status"] == "failed").sum())),
            "t_park med/p90 [s]": (f"{np.median(t_park):.3g} / {np.quantile(t_park, 0.9):.3g}"
                                   if len(t_park) else "–"),
            "path [m]": _fmt(med("path_length")),
            "cusps": _fmt(med("cusps")),
            "|φ| [°]": _fmt(med("peak_abs_steer", 180 / math.pi)),
            "|φ'| [°/s]": _fmt(med("peak_abs_steer_rate", 180 / math.pi)),
            "|a| [m/s²]": _fmt(med("peak_abs_accel")),
            "|jerk| [m/s³]": _fmt(med("peak_abs_jerk")),
            "steer sat.": f"{ok['steer_saturated'].mean():.0%}" if len(ok) else "–",
            "compute [ms]": _fmt(med("compute_time", 1e3)),
        })
    return pd.DataFrame(rows)


def chosen_starts(cases, at_most: int = MAX_STARTS):
    """Starts ``(x0, y0, theta0, v0)`` run by every controller type, the first
    ``at_most`` in case order."""
    keys = list(zip(cases["x0"], cases["y0"], cases["theta0"], cases["v0"], strict=True))
    n_types = cases["controller"].nunique()
    seen: dict[tuple, set] = {}
    for key, controller in zip(keys, cases["controller"], strict=True):
        seen.setdefault(key, set()).add(controller)
    return [k for k, v in seen.items() if len(v) == n_types][:at_most]


def overlay_ids(cases, starts) -> list[str]:
    """Case ids of every contender at each of ``starts``."""
    sel = [tuple(r) for r in cases[["x0", "y0", "theta0", "v0"]].to_numpy()]
    return [cid for cid, key in zip(cases["case_id"], sel, strict=True) if key in starts]


def _style(controller, where):
    return CONTROLLER_COLORS.get(controller), ("-" if where == "ideal" else "--")


def plot_overlaid_trajectories(cases, traj, starts, axes=None):
    """The path ``(x, y)`` of every contender from each start, one panel per start.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows.
    traj : dict of str to DataFrame
        Trajectories by case id (``t, x, y, ...``).
    starts : list of tuple
        ``(x0, y0, theta0, v0)`` [m, m, rad, m/s].
    axes : sequence of Axes, optional

    Returns
    -------
    Figure
    """
    n = max(len(starts), 1)
    ncols = min(n, 2)
    nrows = math.ceil(n / ncols)
    where = setting(cases)
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(axes, (5.6 * ncols, 4.4 * nrows + 0.6), nrows=nrows,
                               ncols=ncols)
        axs = list(np.atleast_1d(axs))
        for ax, start in zip(axs, starts, strict=False):
            sel = cases[(cases["x0"] == start[0]) & (cases["y0"] == start[1])
                        & (cases["theta0"] == start[2]) & (cases["v0"] == start[3])]
            for idx, row in sel.iterrows():
                d = traj.get(row["case_id"])
                if d is None:
                    continue
                color, ls = _style(row["controller"], where[idx])
                line, = ax.plot(d["x"], d["y"], ls, color=color, lw=1.2,
                                label=f"{row['controller']} ({where[idx]}): "
                                      f"{row['outcome'] or row['status']}")
                line.set_gid(f"overlay:{row['case_id']}")
            ax.plot([start[0]], [start[1]], "o", color="black", ms=4)
            ax.plot([sel.iloc[0]["target_x"]], [sel.iloc[0]["target_y"]], "*", color="black",
                    ms=9)
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"start x0 = {start[0]:g} m, y0 = {start[1]:g} m, "
                         f"θ0 = {math.degrees(start[2]):g}°, v0 = {start[3]:g} m/s",
                         fontsize=8)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6.5, loc="best")
        for ax in axs[len(starts):]:
            ax.set_visible(False)
        fig.suptitle("Overlaid trajectories (solid: ideal plant, dashed: realistic)",
                     fontsize=10.5)
    return fig


def plot_pareto(cases, ax=None):
    """Time to park against peak steering: every parked case (small markers) and each
    contender's medians (large markers); the lower-left is better on both.

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axs = _new_figure(ax, (7.5, 5.5))
        ax = list(np.atleast_1d(axs))[0]
        for (controller, where), sub in contenders(cases):
            parked = sub[(sub["status"] == "ok") & (sub["outcome"] == "parked")]
            color, _ = _style(controller, where)
            marker = "o" if where == "ideal" else "^"
            steer = np.degrees(parked["peak_abs_steer"].to_numpy(dtype=float))
            t_park = parked["t_park"].to_numpy(dtype=float)
            pts = ax.scatter(steer, t_park, s=9, color=color, marker=marker, alpha=0.35,
                             linewidths=0)
            pts.set_gid(f"pareto:cases:{controller}:{where}")
            if len(parked):
                ax.scatter([np.median(steer)], [np.median(t_park)], s=90, color=color,
                           marker=marker, edgecolors="black",
                           label=f"{controller} ({where}): {len(parked)}/{len(sub)} parked")
        ax.set_xlabel("peak |φ| [°]")
        ax.set_ylabel("t_park [s]")
        ax.set_title("Time to park against peak steering (parked cases; large: medians)",
                     fontsize=10)
        ax.legend(fontsize=7, loc="best")
    return fig


__all__ = ["chosen_starts", "comparison_table", "contenders", "is_comparison",
           "overlay_ids", "plot_overlaid_trajectories", "plot_pareto", "setting"]
