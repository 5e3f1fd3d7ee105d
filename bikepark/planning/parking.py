"""Parallel parking by geometry: the closed-form one-move minimum slot, and a multi-move
path into a slot from circular arcs (``docs/optimal.md``, "parking in a scene").

**The one-move minimum** (eq. park_blackburn). S. R. Blackburn, "The Geometry of Perfect
Parking", report, Department of Mathematics, Royal Holloway, University of London, 30
November 2009 (commissioned by Vauxhall Motors), eq. (1): a car that reverses into the
space at full lock until it is parallel to the kerb, then drives straight forward, needs a
space of at least its own length plus

    sqrt((r^2 - l^2) + (l + k)^2 - (sqrt(r^2 - l^2) - w)^2) - l - k

with ``r`` the radius of its kerb-to-kerb turning circle (from the turning centre to the
centre of the *outer front wheel*: the kerb-side front wheel on this arc), ``l`` its
wheelbase, ``k`` the distance from the front wheel centre to the front bumper, ``w`` the
width of the parked car ahead. :func:`blackburn_extra_length` is that expression.

**Which radius.** The bicycle model turns its *rear axle centre* on the radius
``R = L / tan(phi_max)`` (eq. rs_radius). Blackburn's model puts the wheels flush with the
body's sides, the turning centre on the rear axle line, the car and the parked cars flush
with the kerb: then ``sqrt(r^2 - l^2) = R + width / 2`` (the kerb side of the car), so
``r = hypot(R + width / 2, L)``. :func:`one_move_min_slot` makes this conversion; with the
parked car as wide as ours it reduces to ``length + sqrt(F^2 + 2 R width) - F``, ``F =
length - rear_overhang`` (the rear axle to the front bumper). It counts the gap between
the bumpers of the two parked cars: the car ends the arc touching the rear car (zero
clearance at both ends), which the formula allows; the rear overhang swings over the kerb
line by ``hypot(R + width / 2, rear_overhang) - R - width / 2`` during the arc, which it
does not consider. Independent of the car's own width (the front kerb-side corner is the
one that grazes the parked car's rear street-side corner).

**A multi-move path** (eq. park_unpark), the warm start of the planner in a scene: leaving
a slot is found by driving, and parking is leaving backwards. From the target, back up
straight until the clearance to the scene (eq. scene_clearance) reaches a margin; then,
until a way out is free, drive forward at full lock away from the curb until the
clearance reaches the margin and back at full lock towards the curb likewise (each move
turns the car further out; Vlasak, Sojka and Hanzalek, "Parallel Parking: Optimal Entry
and Minimum Slot Dimensions", SciTePress 2022, arXiv:2205.02523, likewise compute their
feasible paths by simulating the car's movement between the slot's entry and goal
positions). The way out is a forward arc at
full lock away from the curb, a straight stretch if needed and a full-lock arc back to
the target's heading at the start's offset (or, where that shape does not fit, the
shortest Reeds-Shepp path to the start), checked like the moves; the start is joined by
the shortest Reeds-Shepp path (scene-blind). The path into the slot is that way out
reversed: the segments in reverse order, each driven in the other direction.

Driving along an arc is checked rigorously at a resolution: each step is at most
``(clearance - margin) / (1 + rho |kappa|)`` long, so that by the travel bound (eq.
body_travel) no body point comes nearer than the margin during it; a move stops at the
last step that keeps the margin (within :data:`MIN_STEP`).
"""

from __future__ import annotations

import math

from ..errors import ParameterError, check_finite
from ..plant.body import Body
from ..plant.scene import Scene, scene_clearance

#: The smallest step along an arc [m]: a move stops within this of the margin.
MIN_STEP = 0.01
#: A move shorter than this [m] makes no progress: the way out is blocked.
MIN_MOVE = 0.05
#: A goal within this of a pose's line (heading [rad] and offset [m]) is joined straight.
SNAP = 1e-9
#: The steepest heading [rad] of the way out before it adds a straight stretch.
MAX_EXIT_HEADING = math.radians(75.0)


def blackburn_extra_length(r: float, ell: float, k: float, w: float) -> float:
    """Extra length [m] beyond the car's own that a one-move parallel park needs:
    Blackburn (2009), eq. (1) (eq. park_blackburn), with his letters (``ell`` his ``l``).

    Parameters
    ----------
    r : float
        Radius of the kerb-to-kerb turning circle [m]: turning centre to the centre of
        the outer front wheel, ``r > ell``.
    ell : float
        Wheelbase [m], > 0.
    k : float
        Front wheel centre to the front bumper [m], >= 0.
    w : float
        Width of the parked car ahead [m], ``0 < w < sqrt(r^2 - ell^2)`` (its street-side
        corner lies between the kerb and the turning centre).

    Returns
    -------
    float
        ``sqrt((r^2 - ell^2) + (ell + k)^2 - (sqrt(r^2 - ell^2) - w)^2) - ell - k`` [m].
    """
    r, ell, k, w = (check_finite(name, v) for name, v in (("r", r), ("ell", ell), ("k", k),
                                                         ("w", w)))
    if not ell > 0:
        raise ParameterError("ell", ell, "wheelbase ell > 0")
    if not r > ell:
        raise ParameterError("r", r, f"turning-circle radius r > wheelbase ell = {ell:g} m")
    if not k >= 0:
        raise ParameterError("k", k, "front overhang k >= 0")
    side = math.sqrt(r * r - ell * ell)
    if not 0 < w < side:
        raise ParameterError("w", w, f"0 < w < sqrt(r^2 - ell^2) = {side:g} m")
    return math.sqrt(side * side + (ell + k) ** 2 - (side - w) ** 2) - ell - k


def one_move_min_slot(body: Body, wheelbase: float, steer_limit: float) -> float:
    """Blackburn's one-move minimum (eq. park_blackburn) for our body and bicycle: the gap
    [m] between the bumpers of two parked cars of our body's dimensions into which the car
    reverses in one full-lock arc.

    Parameters
    ----------
    body : Body
        The car's body; the parked cars have the same. Its front bumper must be ahead of
        the front axle (``body.front >= wheelbase``).
    wheelbase : float
        L [m] > 0.
    steer_limit : float
        Full lock ``phi_max`` [rad] in (0, pi/2): the rear axle centre turns on
        ``R = L / tan(phi_max)``, the outer front wheel on ``r = hypot(R + width / 2, L)``.

    Returns
    -------
    float
        ``body.length + blackburn_extra_length(r, L, body.front - L, body.width)`` [m].
    """
    wheelbase = check_finite("wheelbase", wheelbase)
    steer_limit = check_finite("steer_limit", steer_limit)
    if not wheelbase > 0:
        raise ParameterError("wheelbase", wheelbase, "wheelbase > 0")
    if not 0 < steer_limit < math.pi / 2:
        raise ParameterError("steer_limit", steer_limit, "0 < steer_limit < pi/2")
    if not body.front >= wheelbase:
        raise ParameterError("body.rear_overhang", body.rear_overhang,
                             "length - rear_overhang >= wheelbase (the front axle inside "
                             "the body)")
    R = wheelbase / math.tan(steer_limit)
    r = math.hypot(R + 0.5 * body.width, wheelbase)
    return body.length + blackburn_extra_length(r, wheelbase, body.front - wheelbase,
                                                body.width)


# ---------------------------------------------------------------------------
# A multi-move path into a slot (eq. park_unpark)
# ---------------------------------------------------------------------------


def _along(pose, kappa, direction, length):
    from .reeds_shepp import pose_after

    return pose_after(pose, kappa, direction * length)


class _Driver:
    """Drives the body along arcs in a scene, checking the clearance (module docstring)."""

    def __init__(self, scene: Scene, body: Body, margin: float):
        self.data = scene.to_array()
        self.body = body
        self.margin = margin

    def clearance(self, pose) -> float:
        b = self.body
        return scene_clearance(self.data, *pose, b.length, b.width, b.rear_overhang)

    def advance(self, pose, kappa, direction, max_length):
        """How far [m] the car drives from ``pose`` on ``kappa`` [1/m] in ``direction``
        (at most ``max_length``) with the clearance at least the margin."""
        scale = 1.0 + self.body.radius * abs(kappa)
        s, c = 0.0, self.clearance(pose)
        if c < self.margin:
            return 0.0
        while s < max_length:
            ds = min(max((c - self.margin) / scale, MIN_STEP), max_length - s)
            c_next = self.clearance(_along(pose, kappa, direction, s + ds))
            if c_next < self.margin:
                return s
            s, c = s + ds, c_next
        return max_length

    def clear(self, pose, segments) -> bool:
        """Whether the whole path ``segments`` from ``pose`` keeps the margin."""
        for kappa, direction, length in segments:
            if self.advance(pose, kappa, direction, length) < length:
                return False
            pose = _along(pose, kappa, direction, length)
        return True


def _end(pose, segments):
    for kappa, direction, length in segments:
        pose = _along(pose, kappa, direction, length)
    return pose


def _way_out(pose, goal_y, R, side):
    """The exit shape from ``pose``: a forward arc at full lock to the road side, a
    straight stretch if needed, a full-lock arc back to heading 0 at ``y = goal_y``; None
    where it does not fit (the start is too little off the line)."""
    x, y, th = pose
    beta = side * th
    need = side * (goal_y - y)
    cos_alpha = (math.cos(beta) + 1.0 - need / R) / 2.0
    if not cos_alpha < math.cos(beta) or beta < 0:
        return None
    alpha = math.acos(max(cos_alpha, -1.0))
    straight = 0.0
    if alpha > MAX_EXIT_HEADING:
        alpha = MAX_EXIT_HEADING
        rest = need - R * (math.cos(beta) - math.cos(alpha)) - R * (1.0 - math.cos(alpha))
        straight = rest / math.sin(alpha)
    segments = [(side / R, 1, R * (alpha - beta))]
    if straight > 0:
        segments.append((0.0, 1, straight))
    segments.append((-side / R, 1, R * alpha))
    return [seg for seg in segments if seg[2] > 0]


def parking_path(start, scene: Scene, body: Body, turning_radius: float, margin: float,
                 max_moves: int = 12):
    """A path from ``start`` into the slot at the origin (eq. park_unpark), or None.

    Parameters
    ----------
    start : sequence of float
        ``(x [m], y [m], theta [rad])`` in the target's frame.
    scene : Scene
        In the target's frame (:meth:`Scene.in_frame`).
    body : Body
    turning_radius : float
        R [m] of the full-lock arcs (the rear axle centre's).
    margin : float
        Clearance [m] the moves keep, > 0 (a target with less gets half its own).
    max_moves : int
        Shuffles (forward and back) tried before giving up.

    Returns
    -------
    list of (kappa, direction, length) or None
        Curvature [1/m], +1 forward / -1 reverse, length [m] > 0, from the start to the
        target; None when the way out is not found within ``max_moves``.
    """
    R = float(turning_radius)
    origin = (0.0, 0.0, 0.0)
    driver = _Driver(scene, body, margin)
    at_target = driver.clearance(origin)
    if at_target <= 0:
        return None
    driver.margin = min(margin, 0.5 * at_target)
    if scene.curb is not None:  # leave the slot away from the curb
        sides = [1 if math.cos(scene.curb.psi) >= 0 else -1]
    else:
        sides = [1, -1]
    best = None
    for side in sides:
        out = _unpark(driver, start, R, side, max_moves)
        if out is not None and (best is None or len(out) < len(best)):
            best = out
    if best is None:
        return None
    joint = _joint(_end(origin, best), tuple(float(v) for v in start[:3]), R)
    way_out = best + joint
    return [(kappa, -direction, length) for kappa, direction, length in reversed(way_out)]


def _joint(pose, goal, R):
    """The shortest Reeds-Shepp path from ``pose`` to ``goal``; a straight line where
    ``goal`` lies on ``pose``'s line within :data:`SNAP` (rsplan misses it there: a 13 m
    loop instead of a 6 m line at a 1e-12 rad or 4e-16 m offset)."""
    from .reeds_shepp import shortest_path

    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    along, across = c * dx + s * dy, -s * dx + c * dy
    turn = (goal[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    if abs(turn) < SNAP and abs(across) < SNAP:
        return [(0.0, 1 if along > 0 else -1, abs(along))] if abs(along) > SNAP else []
    return list(shortest_path(pose, goal, R)[1])


def _unpark(driver: _Driver, start, R, side, max_moves):
    """The moves out of the slot and the way out (unparking time), or None."""
    reach = 4.0 * driver.body.length
    quarter = 0.5 * math.pi * R
    pose = (0.0, 0.0, 0.0)
    moves = []
    back = driver.advance(pose, 0.0, -1, reach)
    if back > 0:
        moves.append((0.0, -1, back))
        pose = _along(pose, 0.0, -1, back)
    for _ in range(max_moves):
        candidates = [_way_out(pose, float(start[1]), R, side)]
        candidates.append(_joint(pose, tuple(float(v) for v in start[:3]), R))
        for way in candidates:
            if way and driver.clear(pose, way):
                return moves + list(way)
        for kappa, direction in ((side / R, 1), (-side / R, -1)):
            length = driver.advance(pose, kappa, direction, quarter)
            if length < MIN_MOVE:
                return None
            moves.append((kappa, direction, length))
            pose = _along(pose, kappa, direction, length)
    return None
