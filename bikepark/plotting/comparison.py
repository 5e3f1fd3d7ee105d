"""Controllers side by side: overlaid trajectories of chosen starts and the time to park
against peak steering (matplotlib, no pyplot).

A *contender* is a controller type on a plant setting: ``ideal`` (no limits,
continuous control, the controller's own wheelbase) or ``realistic`` (anything else;
:func:`bikepark.plotting.data.plant_setting`). Every number comes from the summary
columns of ``cases.parquet`` (:mod:`bikepark.sim.metrics`); the contenders, the chosen
starts and the comparison table are read off them by :mod:`bikepark.plotting.data` and
:mod:`bikepark.report.tables`.
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np

from .data import contenders, plant_setting
from .style import STYLE, one_axes, panel_grid


def controller_colors(names) -> dict:
    """A colour per controller type of ``names``: the type's ``color``, else the next
    colour of the style's cycle that no type of ``names`` declares (also for a type not
    known to this process), in the order of ``names``."""
    from ..controllers import known

    declared = {}
    for name in names:
        ctype = known(name)
        if ctype is not None and ctype.color is not None:
            declared[name] = ctype.color
    with mpl.rc_context(STYLE):
        cycle = [c["color"] for c in mpl.rcParams["axes.prop_cycle"]]
    free = iter([c for c in cycle if c not in declared.values()] or cycle)
    colors = {}
    for name in dict.fromkeys(names):
        colors[name] = declared.get(name) or next(free, None)
    return colors


def _style(colors, controller, where):
    return colors[controller], ("-" if where == "ideal" else "--")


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
    where = plant_setting(cases)
    colors = controller_colors(cases["controller"])
    with mpl.rc_context(STYLE):
        fig, axs = panel_grid(axes, len(starts), 2, (5.6, 4.4), (0.0, 0.6))
        axs = list(np.atleast_1d(axs))
        for ax, start in zip(axs, starts, strict=False):
            sel = cases[(cases["x0"] == start[0]) & (cases["y0"] == start[1])
                        & (cases["theta0"] == start[2]) & (cases["v0"] == start[3])]
            labels = _overlay_labels(sel, where)
            for idx, row in sel.iterrows():
                d = traj.get(row["case_id"])
                if d is None:
                    continue
                color, ls = _style(colors, row["controller"], where[idx])
                line, = ax.plot(d["x"], d["y"], ls, color=color, lw=1.2,
                                label=labels.get(idx, "_nolegend_"))
                line.set_gid(f"overlay:{row['case_id']}")
            ax.plot([start[0]], [start[1]], "o", color="black", ms=4)
            ax.plot([sel.iloc[0]["target_x"]], [sel.iloc[0]["target_y"]], "*", color="black",
                    ms=9)
            _scenes_and_crop(ax, sel, start, traj)
            ax.set_title(f"start x0 = {start[0]:g} m, y0 = {start[1]:g} m, "
                         f"θ0 = {math.degrees(start[2]):g}°, v0 = {start[3]:g} m/s",
                         fontsize=8)
            ax.set_xlabel("x [m]")
            ax.set_ylabel("y [m]")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=6.5, loc="best")
        for ax in axs[len(starts):]:
            ax.set_visible(False)
        fig.suptitle("Overlaid trajectories (solid: ideal plant, dashed: realistic; each "
                     "panel cropped around its start and target: a diverging path runs "
                     "off it)", fontsize=10.5)
    return fig


def _overlay_labels(sel, where) -> dict:
    """Legend labels by row index: each case's outcome where a contender has one case at
    the start; else one label per contender (on its first case) counting its outcomes
    (e.g. a swept slot)."""
    keys = {idx: (row["controller"], where[idx]) for idx, row in sel.iterrows()}
    groups: dict[tuple, list] = {}
    for idx, key in keys.items():
        groups.setdefault(key, []).append(idx)
    labels = {}
    for (controller, setting), idxs in groups.items():
        outcomes = [sel.at[i, "outcome"] or sel.at[i, "status"] for i in idxs]
        if len(idxs) == 1:
            labels[idxs[0]] = f"{controller} ({setting}): {outcomes[0]}"
            continue
        counts = ", ".join(f"{outcomes.count(o)} {o}" for o in dict.fromkeys(outcomes))
        labels[idxs[0]] = f"{controller} ({setting}): {counts}"
    return labels


#: Margin around the start, the target and the paths that do not diverge, of an overlay
#: panel without a scene [m].
CROP_MARGIN = 1.0


def _scenes_and_crop(ax, sel, start, traj) -> None:
    """With a scene: draw the distinct scenes of the panel's cases (faintly where there
    are several, e.g. a swept slot) and crop to them and the start, 2 m around (a path
    that leaves them runs off the panel). Without one: crop to the start, the target and
    the paths of the cases that do not diverge, :data:`CROP_MARGIN` around, so that the
    circles of a diverging path, which would fill the panel, do not hide every path that
    parks (a diverging path runs off the panel; its legend entry says ``diverged``)."""
    from .data import case_scene, has_scene
    from .scene import draw_scene, scene_extent

    if not has_scene(sel):
        points = [(start[0], start[1]), (sel.iloc[0]["target_x"], sel.iloc[0]["target_y"])]
        for _, row in sel.iterrows():
            d = traj.get(row["case_id"])
            if d is not None and row["outcome"] != "diverged":
                points += list(zip(d["x"], d["y"], strict=True))
        xy = np.asarray(points, dtype=float)
        xy = xy[np.isfinite(xy).all(axis=1)]
        lo, hi = xy.min(axis=0) - CROP_MARGIN, xy.max(axis=0) + CROP_MARGIN
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        return
    scenes = []
    for _, row in sel.iterrows():
        _, scene = case_scene(row)
        if scene is not None and scene not in scenes:
            scenes.append(scene)
    lo, hi = np.array([start[0], start[1]]), np.array([start[0], start[1]])
    for k, scene in enumerate(scenes):
        draw_scene(ax, scene, alpha=1.0 if len(scenes) == 1 else 0.35, gid=f"scene{k}")
        if scene.obstacles:
            a, b = scene_extent(scene, [start[:2]])
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    ax.set_xlim(lo[0] - 2.0, hi[0] + 2.0)
    ax.set_ylim(lo[1] - 2.0, hi[1] + 2.0)
    ax.set_aspect("equal", adjustable="box")


def plot_time_against_steering(cases, ax=None):
    """Time to park against peak steering: every parked case (small markers) and each
    contender's medians (large markers); the lower-left is better on both.

    Returns
    -------
    Figure
    """
    colors = controller_colors(cases["controller"])
    with mpl.rc_context(STYLE):
        fig, ax = one_axes(ax, (7.5, 5.5))
        for (controller, where), sub in contenders(cases):
            parked = sub[(sub["status"] == "ok") & (sub["outcome"] == "parked")]
            color, _ = _style(colors, controller, where)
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


__all__ = ["controller_colors", "plot_overlaid_trajectories", "plot_time_against_steering"]
