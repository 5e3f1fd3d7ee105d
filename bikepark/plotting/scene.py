"""The parking scene in figures: the parked cars, the obstacles and the curb, the car's
body along its path, the contact point, and the clearance against time (matplotlib, no
pyplot; ``docs/controllers.md``, "the car's body and the scene").

What is read off the cases table (the body and the scene of a row, the clearance of a
trajectory, the contact point, which cases to draw) is in :mod:`.data`.
"""

from __future__ import annotations

import math

import matplotlib as mpl
import numpy as np
from matplotlib.patches import Polygon

from ..plant.geometry import rectangle_corners
from .data import case_scene, clearance_series, contact_point
from .labels import case_label
from .style import STYLE, case_color, one_axes, panel_grid

#: Colours of the scene: the obstacles, the curb, the contact point.
OBSTACLE_COLOR, CURB_COLOR, CONTACT_COLOR = "#7f7f7f", "#8c564b", "#d62728"
#: Body footprints drawn along a path, at most.
FOOTPRINTS = 8


def draw_scene(ax, scene, alpha: float = 1.0, gid: str = "scene") -> None:
    """The obstacles (grey rectangles) and the curb (a brown line, hatched on its solid
    side) of ``scene`` into ``ax``; the curb spans the obstacles' extent."""
    corners = [rectangle_corners(*ob.as_tuple()) for ob in scene.obstacles]
    for k, c in enumerate(corners):
        poly = Polygon(c, closed=True, fc=OBSTACLE_COLOR, ec="black", lw=0.6,
                       alpha=0.45 * alpha, zorder=1)
        poly.set_gid(f"{gid}:obstacle:{k}")
        ax.add_patch(poly)
    if scene.curb is not None:
        c = scene.curb
        u = np.array([math.cos(c.psi), math.sin(c.psi)])
        p = np.array([c.x, c.y])
        reach = 100.0  # past any panel (the axes clip it)
        if corners:
            reach = max(float(np.abs((np.vstack(corners) - p) @ u).max()) + 2.0, reach)
        ends = np.array([p - reach * u, p + reach * u])
        line, = ax.plot(ends[:, 0], ends[:, 1], color=CURB_COLOR, lw=2.0, alpha=alpha,
                        zorder=1)
        line.set_gid(f"{gid}:curb")
        n = np.array([-u[1], u[0]])
        band = np.array([ends[0], ends[1], ends[1] - 0.4 * n, ends[0] - 0.4 * n])
        ax.add_patch(Polygon(band, closed=True, fc="none", ec=CURB_COLOR, lw=0.0,
                             hatch="////", alpha=0.5 * alpha, zorder=0))


def draw_footprints(ax, body, d, color, n: int = FOOTPRINTS, gid: str = "") -> None:
    """``n`` outlines of ``body`` at equal times along the trajectory ``d`` (``x, y,
    theta``), the last one bold."""
    m = len(d)
    if m == 0 or n <= 0:
        return
    idx = sorted({int(round(k)) for k in np.linspace(0, m - 1, n)})
    x, y, th = (d[c].to_numpy(dtype=float) for c in ("x", "y", "theta"))
    for j, k in enumerate(idx):
        last = j == len(idx) - 1
        poly = Polygon(body.corners(x[k], y[k], th[k]), closed=True, fill=False, ec=color,
                       lw=1.4 if last else 0.7, alpha=0.9 if last else 0.45, zorder=3)
        poly.set_gid(f"footprint:{gid}:{k}")
        ax.add_patch(poly)


def mark_contact(ax, body, scene, d, gid: str = "") -> tuple[float, float]:
    """The contact point at the last sample of ``d`` (a collided case stops at the first
    sample from its contact on): a red cross; returns it."""
    last = d.iloc[-1]
    px, py = contact_point(body, scene, last["x"], last["y"], last["theta"])
    mark, = ax.plot([px], [py], "x", color=CONTACT_COLOR, ms=9, mew=2.2, zorder=8)
    mark.set_gid(f"contact:{gid}")
    return px, py


def _collided(row) -> bool:
    return str(row.get("outcome")) == "collided"


def plot_scene_trajectories(cases, traj, axes=None):
    """One panel per case: its scene, its path, its body at a few instants, and where it
    touched the scene (the cross), titled with its outcome, its slot and its least
    clearance.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows of the cases to draw (with ``body_*`` and ``scene_*``
        columns).
    traj : dict of str to DataFrame
        Trajectories by case id (``t, x, y, theta``).
    axes : sequence of Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, axs = panel_grid(axes, len(cases), 2, (6.2, 3.6), (0.0, 0.7))
        axs = list(np.atleast_1d(axs))
        for i, (ax, (_, row)) in enumerate(zip(axs, cases.iterrows(), strict=False)):
            body, scene = case_scene(row)
            d = traj.get(row["case_id"])
            color = case_color(i)
            if scene is not None:
                draw_scene(ax, scene)
            if d is not None and len(d):
                line, = ax.plot(d["x"], d["y"], color=color, lw=1.2, zorder=4)
                line.set_gid(f"scene_traj:{row['case_id']}")
                if body is not None:
                    draw_footprints(ax, body, d, color, gid=row["case_id"])
                    if scene is not None and _collided(row):
                        mark_contact(ax, body, scene, d, row["case_id"])
            ax.plot([row["x0"]], [row["y0"]], "o", color="black", ms=3, zorder=6)
            title = f"{case_label(row_tuple(row), with_gains=False)}: {row['outcome']}"
            if "scene_slot_length" in row and not _nan(row["scene_slot_length"]):
                title += (f", slot {row['scene_slot_length'] / row['body_length']:.2g} L "
                          f"({row['scene_slot_length']:.3g} m)")
            if not _nan(row.get("min_clearance")):
                title += f", min clearance {100 * row['min_clearance']:.3g} cm"
            ax.set_title(title, fontsize=7.5)
            _crop(ax, scene, row, d)
            ax.set_xlabel("x [m]", fontsize=8)
            ax.set_ylabel("y [m]", fontsize=8)
            ax.tick_params(labelsize=7)
        for ax in axs[len(cases):]:
            ax.set_visible(False)
        fig.suptitle("Paths in the scene: the body at equal times (bold: the last), "
                     "the contact point (×)", fontsize=10)
    return fig


def _nan(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def row_tuple(row):
    """A Series row as the named tuple :func:`~.labels.case_label` reads."""
    from collections import namedtuple

    names = [str(k) for k in row.index]
    return namedtuple("Row", names, rename=True)(*row.to_numpy())


def scene_extent(scene, points=()) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` [m] of the scene's obstacles and ``points`` (an (n, 2) array-like)."""
    pts = [rectangle_corners(*ob.as_tuple()) for ob in scene.obstacles]
    pts += [np.atleast_2d(np.asarray(p, dtype=float)) for p in points]
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _crop(ax, scene, row, d) -> None:
    """Limits: the scene, the start and the body where the case stopped (where a
    collided case touched), with a margin of 2 m (the path may leave them)."""
    if scene is None or not scene.obstacles:
        ax.set_aspect("equal", adjustable="datalim")
        return
    points = [(row["x0"], row["y0"])]
    body, _ = case_scene(row)
    if d is not None and len(d) and body is not None:
        last = d.iloc[-1]
        points.append(body.corners(last["x"], last["y"], last["theta"]))
    lo, hi = scene_extent(scene, points)
    ax.set_xlim(lo[0] - 2.0, hi[0] + 2.0)
    ax.set_ylim(lo[1] - 2.0, hi[1] + 2.0)
    ax.set_aspect("equal", adjustable="box")


def plot_clearance(cases, traj, ax=None):
    """The clearance of the body to the scene against time (eq. scene_clearance, from the
    stored samples) of each case with a scene, a dot at ``t_contact``.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows.
    traj : dict of str to DataFrame
        Trajectories by case id (``t, x, y, theta``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    with mpl.rc_context(STYLE):
        fig, ax = one_axes(ax, (10.0, 5.0))
        for i, (_, row) in enumerate(cases.iterrows()):
            body, scene = case_scene(row)
            d = traj.get(row["case_id"])
            if scene is None or d is None or not len(d):
                continue
            c = clearance_series(body, scene, d)
            color = case_color(i)
            label = case_label(row_tuple(row), with_gains=False)
            if "scene_slot_length" in row and not _nan(row["scene_slot_length"]):
                label += f", slot {row['scene_slot_length'] / row['body_length']:.2g} L"
            line, = ax.plot(d["t"], c, color=color, lw=1.2, label=f"{label}: {row['outcome']}")
            line.set_gid(f"clearance:{row['case_id']}")
            if not _nan(row.get("t_contact")):
                ax.plot([row["t_contact"]], [0.0], "o", color=CONTACT_COLOR, ms=5, zorder=6)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("clearance [m]")
        ax.set_title("Clearance of the body to the scene (below 0: overlap depth; dots: "
                     "first contact)", fontsize=10)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    return fig


__all__ = ["draw_footprints", "draw_scene", "mark_contact", "plot_clearance",
           "plot_scene_trajectories", "scene_extent"]
