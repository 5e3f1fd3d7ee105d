"""Animated parking maneuvers: one panel per case, drawn to scale (matplotlib, no pyplot).

:func:`animate_cases` takes ``cases.parquet`` rows and their long-format trajectories
(``case_id, t, x, y, theta, v, accel, steer`` and, in runs with a realistic plant,
``accel_cmd, steer_cmd``) and returns a :class:`ParkingAnimation`: a
:class:`matplotlib.figure.Figure` built directly (never through ``pyplot``), the frame
times, and :meth:`ParkingAnimation.draw_frame` that sets every artist to frame ``k``.
Saving (GIF, MP4) is :mod:`bikepark.animate`'s business.

Each case gets a panel with its label (:func:`~bikepark.plotting.labels.case_label`):
the car as in the report's small panels (:func:`~bikepark.plotting.car.car_outline`,
the true wheelbase ``plant_wheelbase``), both axles, the front wheels turned by the applied
steering angle phi and ghosted at the commanded one where the two differ, the target pose
(dashed), the path so far, and three gauges: v [m/s], a [m/s^2] and phi [deg], a and phi
with the plant's limit (``plant_accel_limit``, ``plant_steer_limit``) where it has one.
Every panel has the same scale and limits, so cases compare side by side; a clock shows
the simulated time.

Frame ``k`` shows the simulated time ``t_k = k speed / fps`` and the last frame the end
of the longest trajectory (:func:`frame_times`); the trajectories are interpolated
linearly in ``t`` (``theta`` is continuous), and a case whose trajectory ended before
``t_k`` (diverged) stays at its last pose.

Artists carry gids, as in :mod:`bikepark.plotting.figures`: ``car:<case_id>`` (body),
``axle:rear:<case_id>``, ``axle:front:<case_id>``, ``wheels:<case_id>`` (four segments,
rear ones first), ``wheels_cmd:<case_id>`` (the ghosted front wheels), ``path:<case_id>``,
``target:<case_id>``, ``gauge:<column>:<case_id>`` (a bar of width value / range),
``gauge_cmd:<column>:<case_id>``, ``limit:<column>:<case_id>`` and ``clock``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import matplotlib as mpl
import numpy as np
from matplotlib.artist import Artist
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from .car import body_corners, car_outline
from .data import case_scene, contact_point
from .frames import frame_times, nice_above, nice_below
from .labels import case_label
from .scene import CONTACT_COLOR, draw_scene, scene_extent
from .style import CASE_COLORS, STYLE

#: Trajectory columns an animation needs.
REQUIRED_COLUMNS = ("t", "x", "y", "theta", "v", "accel", "steer")
#: The commanded inputs, drawn where they were stored.
COMMAND_COLUMNS = ("accel_cmd", "steer_cmd")
#: Resolution of every frame [dpi]: a power of two, so ``pixels / DPI`` inches are exact.
DPI = 64
#: Simulated time of path drawn behind the car without ``trail`` [s].
TRAIL_SECONDS = 3.0
#: The commanded wheels are ghosted where they differ from the applied ones by more [rad].
GHOST_TOLERANCE = math.radians(0.5)
#: Colour of the target pose, the ghosted wheels and the gauges' tracks.
GREY = "#7f7f7f"
#: Colour of the limits on the gauges.
LIMIT_COLOR = "#d62728"
#: Fraction of the case colour in the body's fill (the rest is white).
FILL_FRACTION = 0.25

#: The gauges: (symbol, column, commanded column, unit, scale to the unit, limit column).
GAUGES = (
    ("v", "v", None, "m/s", 1.0, None),
    ("a", "accel", "accel_cmd", "m/s²", 1.0, "plant_accel_limit"),
    ("φ", "steer", "steer_cmd", "°", 180.0 / math.pi, "plant_steer_limit"),
)


def _mix(color, fraction: float, base="white") -> tuple[float, float, float]:
    """``fraction`` of ``color`` and the rest of ``base``, as an opaque RGB triple."""
    c = np.array(mpl.colors.to_rgb(color))
    b = np.array(mpl.colors.to_rgb(base))
    return tuple(float(v) for v in b + fraction * (c - b))


def palette(n_cases: int) -> list[tuple[int, int, int]]:
    """The colours a frame of ``n_cases`` panels is quantized to (8-bit RGB): white,
    the drawing's colours and their blends with white and black (what antialiasing
    makes of them); fewer than 256, so a GIF has a free index for transparency."""
    bases = ["black", GREY, LIMIT_COLOR,
             *(CASE_COLORS[i % len(CASE_COLORS)] for i in range(max(1, n_cases)))]
    bases = list(dict.fromkeys(bases))
    colors = [(1.0, 1.0, 1.0)]
    for b in bases:
        colors += [_mix(b, f / 8.0) for f in range(1, 9)]
        if b not in ("black",):
            colors += [_mix(b, f / 4.0, "black") for f in (1, 2, 3)]
            colors += [_mix(b, 0.5, _mix(b, FILL_FRACTION))]
    out = list(dict.fromkeys(tuple(round(255 * v) for v in c) for c in colors))
    return out[:255]


def _limit(row, column) -> float | None:
    """A plant limit of a cases row, or None (no such column, or null: no limit)."""
    if column is None:
        return None
    value = getattr(row, column, None)
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _label(row) -> str:
    try:
        return case_label(row)
    except (AttributeError, TypeError, ValueError):
        return f"{row.group}: {row.case_id}"


@dataclass
class Track:
    """One case's stored trajectory as arrays (sorted by ``t``), and its row."""

    row: object
    columns: dict[str, np.ndarray]

    @property
    def t_end(self) -> float:
        """Last stored time [s]."""
        return float(self.columns["t"][-1])

    def at(self, t: float) -> dict[str, float]:
        """Every column linearly interpolated at ``t`` [s] (the last sample after the
        end; ``theta`` is continuous, so it interpolates)."""
        tt = self.columns["t"]
        return {c: float(np.interp(t, tt, v)) for c, v in self.columns.items()}


class _Background(Artist):
    """A whole-figure RGBA image drawn pixel for pixel at the lower-left corner, under
    every axes (what :meth:`ParkingAnimation.bake` rendered once); unlike
    :meth:`~matplotlib.figure.Figure.figimage` it is never resampled, which costs as much
    as the rest of a frame."""

    zorder = -1

    def __init__(self, rgba: np.ndarray):
        super().__init__()
        self._rgba = np.ascontiguousarray(rgba[::-1])  # Agg draws rows bottom-up

    def draw(self, renderer) -> None:
        if not self.get_visible():
            return
        gc = renderer.new_gc()
        renderer.draw_image(gc, 0, 0, self._rgba)
        gc.restore()


@dataclass
class _Panel:
    """The artists of one case."""

    track: Track
    color: str
    body: Polygon
    rear_axle: object
    front_axle: object
    wheels: LineCollection
    wheels_cmd: LineCollection
    path: object
    status: object
    #: Per gauge: (column, cmd column, scale, range, bar, cmd line, text, symbol, unit).
    gauges: list = field(default_factory=list)
    #: The contact point of a collided case, shown from its end on (None: no contact).
    contact: object = None


class ParkingAnimation:
    """Cases drawn side by side, one frame per time of :attr:`times`.

    Build it with :func:`animate_cases`. :meth:`draw_frame` sets the artists to frame
    ``k``; :meth:`func_animation` wraps it in a :class:`matplotlib.animation.FuncAnimation`.

    Attributes
    ----------
    fig : Figure
    times : ndarray
        Simulated time of each frame [s].
    fps : float
        Frames per second of the clip [1/s].
    speed : float
        Simulated seconds per second of clip [-].
    case_ids : list of str
        The cases drawn, in panel order.
    """

    def __init__(self, fig, panels, times, fps, speed, clock, clock_format, trail):
        self.fig = fig
        self._panels = panels
        self.times = times
        self.fps = fps
        self.speed = speed
        self.case_ids = [p.track.row.case_id for p in panels]
        self._clock = clock
        self._clock_format = clock_format
        self._trail = trail
        #: Fixed artists drawn after a live one of their axes (found by :meth:`bake`).
        self.overlays: list = []

    def _live(self) -> list:
        """The artists a frame changes."""
        live = [self._clock]
        for p in self._panels:
            live += [p.body, p.wheels, p.wheels_cmd, p.rear_axle, p.front_axle, p.path,
                     p.status]
            for g in p.gauges:
                live += list(g[4:7])
        return live

    def _overlays(self, live) -> list:
        """The fixed artists an axes draws after one of its live artists (the limit marks
        on the gauges): an axes draws its children sorted by zorder, stably, so these
        must be drawn every frame, over the live ones, to give the same pixels."""
        ids = {id(a) for a in live}
        out = []
        for ax in self.fig.axes:
            children = [a for a in ax.get_children() if a is not ax.patch and a.get_visible()]
            seen_live = False
            for a in sorted(children, key=lambda a: a.get_zorder()):
                if id(a) in ids:
                    seen_live = True
                elif seen_live:
                    out.append(a)
        return out

    def bake(self) -> None:
        """Render everything no frame changes once, into a background image
        (:class:`_Background`, blitted as is), and hide it: a frame
        then draws only :meth:`_live` artists over it. The pixels are those of drawing the
        whole figure, at a fraction of the cost (text is what a frame costs): the fixed
        artists an axes draws after a live one stay (:meth:`_overlays`); the live ones are
        clipped to their axes, which do not overlap, and the clock is drawn above the
        figure's other texts."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        self.overlays = self._overlays(self._live())
        live = self._live() + self.overlays
        ids = {id(a) for a in live}
        shown = [(a, a.get_visible()) for a in live]
        for a, _ in shown:
            a.set_visible(False)
        canvas = FigureCanvasAgg(self.fig)
        canvas.draw()
        background = np.asarray(canvas.buffer_rgba()).copy()
        for a, visible in shown:
            a.set_visible(visible)
        for ax in self.fig.axes:
            for child in ax.get_children():
                if id(child) not in ids:
                    child.set_visible(False)
        for text in self.fig.texts:
            if id(text) not in ids:
                text.set_visible(False)
        self.fig.add_artist(_Background(background))

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return len(self.times)

    @property
    def duration(self) -> float:
        """Length of the clip, ``n_frames / fps`` [s]."""
        return self.n_frames / self.fps

    def state(self, k: int, case_id: str) -> dict[str, float]:
        """The interpolated trajectory of ``case_id`` at frame ``k``'s time."""
        panel = self._panels[self.case_ids.index(case_id)]
        return panel.track.at(float(self.times[k]))

    def draw_frame(self, k: int) -> list:
        """Set every artist to frame ``k`` (time ``times[k]``); return the artists."""
        t = float(self.times[k])
        changed = [self._clock]
        self._clock.set_text(self._clock_format.format(t))
        for p in self._panels:
            changed += self._draw_panel(p, t)
        return changed

    def _draw_panel(self, p: _Panel, t: float) -> list:
        track, row = p.track, p.track.row
        s = track.at(t)
        L = float(row.plant_wheelbase)
        body, wheels = car_outline(s["x"], s["y"], s["theta"], s["steer"], L)
        p.body.set_xy(body)
        p.wheels.set_segments(wheels)
        centers = [w.mean(axis=0) for w in wheels]
        p.rear_axle.set_data(*np.column_stack([centers[0], centers[1]]))
        p.front_axle.set_data(*np.column_stack([centers[2], centers[3]]))
        steer_cmd = s.get("steer_cmd", s["steer"])
        ghost = abs(steer_cmd - s["steer"]) > GHOST_TOLERANCE
        p.wheels_cmd.set_visible(ghost)
        if ghost:
            p.wheels_cmd.set_segments(car_outline(s["x"], s["y"], s["theta"], steer_cmd,
                                                  L)[1][2:])
        tt = track.columns["t"]
        lo = 0 if self._trail else int(np.searchsorted(tt, t - TRAIL_SECONDS, side="right"))
        hi = int(np.searchsorted(tt, t, side="left"))
        px = np.append(track.columns["x"][lo:hi], s["x"])
        py = np.append(track.columns["y"][lo:hi], s["y"])
        p.path.set_data(px, py)
        p.status.set_text(_status(row, t, track.t_end))
        changed = [p.body, p.wheels, p.wheels_cmd, p.rear_axle, p.front_axle, p.path,
                   p.status]
        if p.contact is not None:
            p.contact.set_visible(t >= track.t_end)
            changed.append(p.contact)
        for col, cmd_col, scale, span, bar, cmd_line, text, sym, unit in p.gauges:
            value = s[col]
            bar.set_width(float(np.clip(value * scale / span, -1.0, 1.0)))
            sep = "" if unit == "°" else " "
            shown = round(value * scale, _decimals(span)) + 0.0  # no "-0.0"
            text.set_text(f"{sym} {shown:+.{_decimals(span)}f}{sep}{unit}")
            if cmd_col is not None and cmd_col in s:
                cmd = s[cmd_col]
                off = abs(cmd - value) * scale > 1e-3 * span
                cmd_line.set_visible(off)
                x = float(np.clip(cmd * scale / span, -1.0, 1.0))
                cmd_line.set_xdata([x, x])
            changed += [bar, cmd_line, text]
        return changed

    def func_animation(self):
        """A :class:`matplotlib.animation.FuncAnimation` of the frames (for notebooks:
        ``to_jshtml()``), one frame every ``1000 / fps`` ms."""
        from matplotlib.animation import FuncAnimation

        return FuncAnimation(self.fig, self.draw_frame, frames=self.n_frames,
                             interval=1000.0 / self.fps, blit=False, repeat=True,
                             cache_frame_data=False)


def _decimals(span: float) -> int:
    """Decimals of a gauge's value text: about three significant digits of ``span``."""
    return max(0, min(3, 2 - math.floor(math.log10(span))))


def _status(row, t: float, t_end: float) -> str:
    """Outcome text of a case once it is reached: parked from ``t_park``, and the
    outcome of a case that stopped early from its end."""
    t_park = getattr(row, "t_park", None)
    outcome = str(getattr(row, "outcome", "") or "")
    if outcome == "parked" and t_park is not None and math.isfinite(t_park) and t >= t_park:
        return f"parked at {t_park:.3g} s"
    if outcome and outcome != "parked" and t >= t_end and t_end < float(row.horizon):
        return f"{outcome.replace('_', ' ')} at {t_end:.3g} s"
    return ""


def _grid(n: int, width: float, height: float, cell_aspect: float = 1.6) -> tuple[int, int]:
    """``(rows, cols)`` of ``n`` panels whose cells come closest to ``cell_aspect``."""
    best = None
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        score = abs(math.log((width / cols) / (height / rows) / cell_aspect))
        if best is None or score < best[0] - 1e-12:
            best = (score, rows, cols)
    return best[1], best[2]


def _body_extent(tracks) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners [m] of every body at every sample and of every
    target pose."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for tr in tracks:
        corners = body_corners(float(tr.row.plant_wheelbase))
        poses = [(tr.columns["x"], tr.columns["y"], tr.columns["theta"]),
                 (np.array([tr.row.target_x]), np.array([tr.row.target_y]),
                  np.array([tr.row.target_theta]))]
        for x, y, th in poses:
            c, s = np.cos(th), np.sin(th)
            px = x[:, None] + c[:, None] * corners[:, 0] - s[:, None] * corners[:, 1]
            py = y[:, None] + s[:, None] * corners[:, 0] + c[:, None] * corners[:, 1]
            lo = np.minimum(lo, [px.min(), py.min()])
            hi = np.maximum(hi, [px.max(), py.max()])
    return lo, hi


def _limits(lo, hi, width_px: float, height_px: float):
    """x and y limits [m] holding ``[lo, hi]`` with a margin, at one scale in both axes
    for an axes of ``width_px`` x ``height_px``."""
    center = (lo + hi) / 2
    span = np.maximum(hi - lo, 1e-3) * 1.08
    scale = max(span[0] / width_px, span[1] / height_px)  # [m/px]
    half = np.array([width_px, height_px]) * scale / 2
    return (center[0] - half[0], center[0] + half[0]), (center[1] - half[1], center[1] + half[1])


def _tracks(cases, traj) -> list[Track]:
    """One :class:`Track` per row of ``cases`` with its trajectory rows of ``traj``."""
    missing = [c for c in REQUIRED_COLUMNS if c not in traj.columns]
    if missing:
        raise ValueError(f"trajectories lack columns {missing}")
    present = [c for c in (*REQUIRED_COLUMNS, *COMMAND_COLUMNS) if c in traj.columns]
    groups = {cid: d for cid, d in traj.groupby("case_id", sort=False)}
    out = []
    for row in cases.itertuples():
        d = groups.get(row.case_id)
        if d is None or len(d) == 0:
            raise ValueError(f"case {row.case_id} has no trajectory rows")
        d = d.sort_values("t", kind="stable")
        out.append(Track(row, {c: d[c].to_numpy(dtype=float) for c in present}))
    return out


def animate_cases(cases, traj, fps: float = 12.0, speed: float = 1.0, trail: bool = False,
                  size: tuple[int, int] = (640, 360), title: str | None = None,
                  bake: bool = True) -> ParkingAnimation:
    """Build the animation of some cases, one panel each, side by side.

    Parameters
    ----------
    cases : DataFrame
        ``cases.parquet`` rows of the cases to draw, in panel order (``ok`` cases; the
        columns ``case_id, group, plant_wheelbase, target_x, target_y, target_theta,
        horizon`` are used, the limits ``plant_accel_limit, plant_steer_limit`` and
        ``outcome, t_park`` where present).
    traj : DataFrame
        Their long-format trajectories: ``case_id, t, x, y, theta, v, accel, steer``,
        and ``accel_cmd, steer_cmd`` where stored.
    fps : float
        Frames per second of the clip [1/s], > 0.
    speed : float
        Simulated seconds per second of clip [-], > 0.
    trail : bool
        Draw the whole path so far; without it, its last :data:`TRAIL_SECONDS`.
    size : (int, int)
        Frame width and height [px].
    title : str, optional
        Shown right of the clock (e.g. the run's name).
    bake : bool
        Render what no frame changes once (:meth:`ParkingAnimation.bake`); False draws
        the whole figure every frame (same pixels, slower).

    Returns
    -------
    ParkingAnimation
        At frame 0.
    """
    if not (fps > 0 and speed > 0):
        raise ValueError(f"fps = {fps:g} and speed = {speed:g} must be > 0")
    if len(cases) == 0:
        raise ValueError("no cases to draw")
    tracks = _tracks(cases, traj)
    times = frame_times(max(tr.t_end for tr in tracks), fps, speed)
    W, H = (int(v) for v in size)
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=(W / DPI, H / DPI), dpi=DPI, facecolor="white")
        fs = float(np.clip(min(H / 30.0, W / 45.0), 7.0, 16.0))  # base font [px]
        pt = 72.0 / DPI  # [pt/px]
        pad = 4.0
        band = 1.5 * fs + pad
        clock = fig.text(pad / W, 1 - (pad + 0.1 * fs) / H, "", ha="left", va="top",
                         fontsize=1.1 * fs * pt, fontweight="bold", gid="clock", zorder=3.5)
        step = speed / fps
        clock_format = "t = {:.%df} s" % max(1, math.ceil(-math.log10(step) - 1e-9))
        right = f"×{speed:g}" + (f" · {title}" if title else "")
        fig.text(1 - pad / W, 1 - (pad + 0.1 * fs) / H, right, ha="right", va="top",
                 fontsize=fs * pt, color="#404040")
        rows, cols = _grid(len(tracks), W, H - band)
        cell_w, cell_h = (W - pad) / cols, (H - band) / rows
        gauge_w = float(np.clip(0.3 * cell_w, 70.0, 220.0))
        ranges = _gauge_ranges(tracks)
        heads = []
        for tr in tracks:
            label = _label(tr.row)
            head_fs = fs * 0.95
            lines = [label]
            if len(label) * 0.55 * head_fs > cell_w - pad and "; " in label:
                lines = label.split("; ", 1)
            longest = max(len(s) for s in lines)
            heads.append((lines, min(head_fs, (cell_w - pad) / (0.55 * longest))))
        # one header height for all, so every map has the same size, limits and scale
        head_h = max(len(lines) * 1.2 * head_fs + 2.0 for lines, head_fs in heads)
        map_w = max(cell_w - gauge_w - 2 * pad, 10.0)
        map_h = max(cell_h - head_h - 2 * pad, 10.0)
        layout = []
        for i, (lines, head_fs) in enumerate(heads):
            r, c = divmod(i, cols)
            x0, top = pad + c * cell_w, H - band - r * cell_h
            fig.text(x0 / W, top / H, "\n".join(lines), ha="left", va="top",
                     fontsize=head_fs * pt, color=CASE_COLORS[i % len(CASE_COLORS)],
                     linespacing=1.1)
            layout.append((x0, top - head_h - pad - map_h, map_w, map_h, head_fs))
        lo, hi = _scene_extent(tracks) or _body_extent(tracks)
        xlim, ylim = _limits(lo, hi, layout[0][2], layout[0][3])
        bar_len = nice_below((xlim[1] - xlim[0]) / 5)
        panels = []
        for i, (tr, (x0, y0, map_w, map_h, _)) in enumerate(zip(tracks, layout, strict=True)):
            color = CASE_COLORS[i % len(CASE_COLORS)]
            ax = fig.add_axes((x0 / W, y0 / H, map_w / W, map_h / H))
            panels.append(_map_panel(ax, tr, color, xlim, ylim, bar_len, fs * pt))
            gx = x0 + map_w + pad
            gax = fig.add_axes((gx / W, y0 / H, (gauge_w - pad) / W, map_h / H))
            panels[-1].gauges = _gauges(gax, tr, color, ranges, fs * pt)
        anim = ParkingAnimation(fig, panels, times, fps, speed, clock, clock_format, trail)
        anim.draw_frame(0)
        if bake:
            anim.bake()
    return anim


def _gauge_ranges(tracks) -> dict[str, float]:
    """Half-range of each gauge in its unit, shared by every panel: phi to 90 degrees,
    v and a to a round number above every value, command and limit drawn."""
    out = {"steer": 90.0}
    for _, col, cmd_col, _, scale, limit_col in GAUGES[:2]:
        peak = 0.0
        for tr in tracks:
            for c in (col, cmd_col):
                if c is not None and c in tr.columns:
                    peak = max(peak, float(np.max(np.abs(tr.columns[c]))) * scale)
            lim = _limit(tr.row, limit_col)
            if lim is not None:
                peak = max(peak, lim * scale)
        out[col] = nice_above(max(peak, 0.1))
    return out


def _map_panel(ax, tr: Track, color, xlim, ylim, bar_len: float, fontsize: float) -> _Panel:
    """The x-y panel of one case: target pose, scale bar, start, path, car."""
    row = tr.row
    cid = row.case_id
    L = float(row.plant_wheelbase)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_autoscale_on(False)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.grid(False)
    for spine in ax.spines.values():
        spine.set_color(GREY)
        spine.set_linewidth(0.8)
    body, wheels = car_outline(row.target_x, row.target_y, row.target_theta, 0.0, L)
    target = Polygon(body, closed=True, fill=False, ec=GREY, lw=1.0, ls=(0, (4, 3)),
                     zorder=1, gid=f"target:{cid}")
    ax.add_patch(target)
    ax.add_collection(LineCollection(wheels, colors=GREY, linewidths=1.5, zorder=1,
                                     capstyle="butt"))
    ax.plot([row.target_x], [row.target_y], "+", color="black", ms=6, mew=1.0, zorder=1)
    ax.plot([tr.columns["x"][0]], [tr.columns["y"][0]], "o", color=color, ms=3, zorder=2)
    x_bar = xlim[0] + 0.04 * (xlim[1] - xlim[0])
    y_bar = ylim[0] + 0.06 * (ylim[1] - ylim[0])
    ax.plot([x_bar, x_bar + bar_len], [y_bar, y_bar], color="black", lw=1.5,
            solid_capstyle="butt", gid="scalebar")
    ax.text(x_bar + bar_len / 2, y_bar, f"{bar_len:g} m", ha="center", va="bottom",
            fontsize=0.85 * fontsize)
    path, = ax.plot([], [], color=color, lw=1.6, zorder=4.5, gid=f"path:{cid}")
    car = Polygon(np.zeros((4, 2)), closed=True, fc=_mix(color, FILL_FRACTION), ec=color,
                  lw=1.6, zorder=4, gid=f"car:{cid}")
    ax.add_patch(car)
    rear, = ax.plot([], [], color="black", lw=1.0, zorder=5, gid=f"axle:rear:{cid}")
    front, = ax.plot([], [], color="black", lw=1.0, zorder=5, gid=f"axle:front:{cid}")
    ghost = LineCollection([np.zeros((2, 2))] * 2, colors=GREY, linewidths=2.5, zorder=5,
                           capstyle="butt", gid=f"wheels_cmd:{cid}")
    ghost.set_visible(False)
    ax.add_collection(ghost)
    wh = LineCollection([np.zeros((2, 2))] * 4, colors="black", linewidths=3.0, zorder=6,
                        capstyle="butt", gid=f"wheels:{cid}")
    ax.add_collection(wh)
    status = ax.text(0.03, 0.96, "", transform=ax.transAxes, ha="left", va="top",
                     fontsize=0.9 * fontsize, gid=f"status:{cid}", clip_on=True)
    body, scene = case_scene(row)
    contact = None
    if scene is not None:
        draw_scene(ax, scene, gid=f"scene:{cid}")
        if str(getattr(row, "outcome", "")) == "collided":
            end = {c: tr.columns[c][-1] for c in ("x", "y", "theta")}
            px, py = contact_point(body, scene, end["x"], end["y"], end["theta"])
            contact, = ax.plot([px], [py], "x", color=CONTACT_COLOR, ms=10, mew=2.5,
                               zorder=7, gid=f"contact:{cid}")
            contact.set_visible(False)
    return _Panel(tr, color, car, rear, front, wh, ghost, path, status, contact=contact)


def _scene_extent(tracks):
    """With a scene: the corners [m] of every case's obstacles, start, target and the
    body where it stopped (where a collided case touched), 2 m around (a path leaving the
    scene runs off the panel); None without."""
    lo, hi, found = np.full(2, np.inf), np.full(2, -np.inf), False
    for tr in tracks:
        body, scene = case_scene(tr.row)
        if scene is None or not scene.obstacles:
            continue
        found = True
        start = (tr.columns["x"][0], tr.columns["y"][0])
        end = body.corners(tr.columns["x"][-1], tr.columns["y"][-1], tr.columns["theta"][-1])
        a, b = scene_extent(scene, [start, (tr.row.target_x, tr.row.target_y), end])
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return (lo - 2.0, hi + 2.0) if found else None


def _gauges(ax, tr: Track, color, ranges, fontsize: float) -> list:
    """Three gauges of one case (v, a, phi): a bar from 0 to the applied value, a tick at
    the commanded one, the limits where the plant has them (marks on the bar, the value
    under its right end)."""
    cid = tr.row.case_id
    ax.set_xlim(-1.08, 1.08)
    ax.set_ylim(0.0, 3.0)
    ax.set_axis_off()
    out = []
    for j, (sym, col, cmd_col, unit, scale, limit_col) in enumerate(GAUGES):
        yc = 2.45 - 0.95 * j  # bar centre; the value above it, the limit below
        span = ranges[col]
        ax.add_patch(Rectangle((-1.0, yc - 0.1), 2.0, 0.2, fc=_mix(GREY, 0.25), ec="none",
                               zorder=1))
        ax.plot([0.0, 0.0], [yc - 0.16, yc + 0.16], color=GREY, lw=0.8, zorder=2)
        bar = Rectangle((0.0, yc - 0.1), 0.0, 0.2, fc=color, ec="none", zorder=3,
                        gid=f"gauge:{col}:{cid}")
        ax.add_patch(bar)
        cmd_line, = ax.plot([0.0, 0.0], [yc - 0.18, yc + 0.18], color="black", lw=1.2,
                            zorder=4, gid=f"gauge_cmd:{col}:{cid}", visible=False)
        text = ax.text(-1.0, yc + 0.2, "", ha="left", va="bottom", fontsize=0.9 * fontsize,
                       gid=f"gauge_text:{col}:{cid}", clip_on=True)
        lim = _limit(tr.row, limit_col)
        if lim is not None:
            x = min(lim * scale / span, 1.0)
            marks, = ax.plot([-x, x], [yc, yc], ls="none", marker="|", ms=9, mew=1.6,
                             color=LIMIT_COLOR, zorder=5, gid=f"limit:{col}:{cid}")
            sep = "" if unit == "°" else " "
            ax.text(1.0, yc - 0.16, f"limit ±{lim * scale:.3g}{sep}{unit}", ha="right",
                    va="top", fontsize=0.8 * fontsize, color=LIMIT_COLOR,
                    gid=f"limit_text:{col}:{cid}")
        out.append((col, cmd_col if cmd_col in tr.columns else None, scale, span, bar,
                    cmd_line, text, sym, unit))
    return out
