"""Rectangles and half-planes: corners, separating axes, signed distances.

The one owner of the contact geometry (``docs/controllers.md``, "the car's body and the
scene"): the car's body (:mod:`.body`), the parked cars and extra obstacles of a scene
(:mod:`.scene`) are rectangles, the curb is a half-plane. A rectangle is given by its
centre ``(cx, cy)`` [m], its heading [rad] (the direction of its length), its
``length`` and its ``width`` [m].

The signed distance ``d(A, B)`` of two closed convex sets (eq. geo_signed_distance):

- ``d > 0``: they are disjoint and ``d`` is their Euclidean distance (the gap);
- ``d = 0``: they touch;
- ``d < 0``: their interiors overlap and ``-d`` is the penetration depth, the length of
  the shortest translation of one of them after which the interiors are disjoint.

For two convex polygons both are found on the separating axes (eq. geo_sat): project both
on the unit normal ``u`` of each edge; the projections' gap on ``u`` is
``g(u) = |(c_B - c_A) . u| - h_A(u) - h_B(u)`` with ``h`` the projected half-extents.
``max_u g(u) > 0`` iff the polygons are disjoint; then the distance is the least distance
from a corner of one to an edge of the other (eq. geo_gap), which may exceed
``max_u g(u)`` (corner to corner). Otherwise ``d = max_u g(u) <= 0``: the shortest
separating translation of two convex polygons lies along an edge normal (the edges of
their Minkowski difference are parallel to theirs), and ``-max_u g(u)`` is the least
overlap of the projections over the four axes.

A half-plane (the curb) is the side of a line right of its direction ``(cos psi,
sin psi)``; the free side is the left, with unit normal ``n = (-sin psi, cos psi)``. A
rectangle's signed distance to it is ``min_i n . (corner_i - p)`` over its corners, ``p``
a point of the line (eq. geo_halfplane): the gap, or minus the depth of the deepest
corner (the shortest translation, along ``n``).

Every scalar function here is branchy, allocation-free Python that numba compiles from
the same bytecode (:func:`bikepark.sim.engines.numba.compiler.compiled`), so the engines
and the reference use one geometry.
"""

from __future__ import annotations

import math

import numpy as np


def rectangle_corner(cx, cy, heading, length, width, i):
    """Corner ``i`` (0..3, counter-clockwise from the front-left) of a rectangle [m].

    Parameters
    ----------
    cx, cy : float
        Centre [m].
    heading : float
        Direction of the length [rad].
    length, width : float
        Side lengths [m].
    i : int
        0 front-left, 1 rear-left, 2 rear-right, 3 front-right.

    Returns
    -------
    (float, float)
        The corner's ``(x, y)`` [m].
    """
    sx = 1.0 if i == 0 or i == 3 else -1.0
    sy = 1.0 if i <= 1 else -1.0
    hl = 0.5 * length * sx
    hw = 0.5 * width * sy
    c = math.cos(heading)
    s = math.sin(heading)
    return cx + c * hl - s * hw, cy + s * hl + c * hw


def rectangle_corners(cx, cy, heading, length, width) -> np.ndarray:
    """The four corners of a rectangle, shape (4, 2) [m], counter-clockwise from the
    front-left (:func:`rectangle_corner`; for drawing and the planner's constraints)."""
    return np.array([rectangle_corner(cx, cy, heading, length, width, i) for i in range(4)])


def point_segment_distance(px, py, ax, ay, bx, by):
    """Euclidean distance [m] from the point ``(px, py)`` to the segment from ``(ax, ay)``
    to ``(bx, by)``."""
    ex = bx - ax
    ey = by - ay
    ee = ex * ex + ey * ey
    t = 0.0
    if ee > 0.0:
        t = ((px - ax) * ex + (py - ay) * ey) / ee
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
    dx = px - (ax + t * ex)
    dy = py - (ay + t * ey)
    return math.sqrt(dx * dx + dy * dy)


def _half_extent(heading, length, width, ux, uy):
    """Half the width of the projection of a rectangle on the unit axis ``(ux, uy)``."""
    c = math.cos(heading)
    s = math.sin(heading)
    return 0.5 * length * abs(c * ux + s * uy) + 0.5 * width * abs(-s * ux + c * uy)


def separating_axis(ax, ay, ath, al, aw, bx, by, bth, bl, bw):
    """The edge normal of two rectangles A and B on which their projections are farthest
    apart (eq. geo_sat).

    Parameters
    ----------
    ax, ay, ath, al, aw : float
        Rectangle A: centre [m], heading [rad], length and width [m].
    bx, by, bth, bl, bw : float
        Rectangle B, likewise.

    Returns
    -------
    ux, uy : float
        The unit axis, oriented from B towards A.
    gap : float
        ``g(u)`` on it [m]: > 0 iff A and B are disjoint; when they overlap, minus the
        least overlap of the projections (the penetration depth).
    """
    dx = ax - bx
    dy = ay - by
    best = -math.inf
    bux = 1.0
    buy = 0.0
    for k in range(4):
        th = ath if k < 2 else bth
        if k % 2 == 0:
            ux = math.cos(th)
            uy = math.sin(th)
        else:
            ux = -math.sin(th)
            uy = math.cos(th)
        proj = dx * ux + dy * uy
        gap = abs(proj) - _half_extent(ath, al, aw, ux, uy) - _half_extent(bth, bl, bw, ux, uy)
        if gap > best:
            best = gap
            if proj < 0.0:
                bux = -ux
                buy = -uy
            else:
                bux = ux
                buy = uy
    return bux, buy, best


def _corner_edge_distance(ax, ay, ath, al, aw, bx, by, bth, bl, bw):
    """Least distance [m] from a corner of A to an edge of B (eq. geo_gap, one way)."""
    best = math.inf
    for i in range(4):
        px, py = rectangle_corner(ax, ay, ath, al, aw, i)
        for j in range(4):
            qx, qy = rectangle_corner(bx, by, bth, bl, bw, j)
            rx, ry = rectangle_corner(bx, by, bth, bl, bw, (j + 1) % 4)
            d = point_segment_distance(px, py, qx, qy, rx, ry)
            if d < best:
                best = d
    return best


def rectangle_signed_distance(ax, ay, ath, al, aw, bx, by, bth, bl, bw):
    """Signed distance ``d(A, B) = d(B, A)`` [m] of two rectangles, given as in
    :func:`separating_axis` (eq. geo_signed_distance): the gap when they are disjoint, 0
    when they touch, minus the penetration depth (the length of the shortest translation
    that separates their interiors) when they overlap."""
    _, _, gap = separating_axis(ax, ay, ath, al, aw, bx, by, bth, bl, bw)
    if gap <= 0.0:
        return gap
    d1 = _corner_edge_distance(ax, ay, ath, al, aw, bx, by, bth, bl, bw)
    d2 = _corner_edge_distance(bx, by, bth, bl, bw, ax, ay, ath, al, aw)
    return d1 if d1 < d2 else d2


def halfplane_signed_distance(cx, cy, heading, length, width, px, py, psi):
    """Signed distance [m] of a rectangle to the half-plane right of the line through
    ``(px, py)`` with direction ``psi`` [rad] (eq. geo_halfplane): the gap to the line when
    the rectangle lies on its left, else minus the depth of its deepest corner.

    Parameters
    ----------
    cx, cy, heading, length, width : float
        The rectangle: centre [m], heading [rad], length and width [m].
    px, py : float
        A point of the line [m].
    psi : float
        Direction of the line [rad]; the free side is its left.

    Returns
    -------
    float
        [m]
    """
    nx = -math.sin(psi)
    ny = math.cos(psi)
    best = math.inf
    for i in range(4):
        qx, qy = rectangle_corner(cx, cy, heading, length, width, i)
        d = nx * (qx - px) + ny * (qy - py)
        if d < best:
            best = d
    return best
