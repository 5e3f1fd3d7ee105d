"""The contact geometry (bikepark.plant.geometry, .body, .scene) against hand cases, against
shapely (GEOS, an independent polygon library) on a seeded random sample, against a
brute-force search over body points for the travel bound, and compiled by numba from the
same bytecode against the Python functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bikepark.errors import ParameterError
from bikepark.plant.body import Body, body_radius, step_travel_bound, travel_bound
from bikepark.plant.geometry import (
    halfplane_signed_distance,
    rectangle_corners,
    rectangle_signed_distance,
    separating_axis,
)
from bikepark.plant.scene import Curb, Rectangle, Scene, Slot, scene_clearance, slot_scene

shapely = pytest.importorskip("shapely")
from shapely.geometry import MultiPoint, Point, Polygon  # noqa: E402

BODY = Body(4.7, 1.85, 1.0)
R2 = math.sqrt(2.0)


def _sd(a, b):
    return rectangle_signed_distance(*a, *b)


# ---------------------------------------------------------------------------
# Hand cases (rectangles as (cx, cy, heading, length, width))
# ---------------------------------------------------------------------------

SQUARE = (0.0, 0.0, 0.0, 2.0, 2.0)


@pytest.mark.parametrize("other, expected", [
    ((3.0, 0.0, 0.0, 2.0, 2.0), 1.0),                      # side by side, 1 m apart
    ((2.0, 0.0, 0.0, 2.0, 2.0), 0.0),                      # touching along an edge
    ((2.0, 2.0, 0.0, 2.0, 2.0), 0.0),                      # touching at a corner
    ((3.0, 3.0, 0.0, 2.0, 2.0), R2),                       # corner to corner: hypot(1, 1)
    ((1.0 + R2 + 0.5, 0.0, math.pi / 4, 2.0, 2.0), 0.5),   # 45 deg: corner to edge
    ((1.0 + R2 - 0.3, 0.0, math.pi / 4, 2.0, 2.0), -0.3),  # 45 deg corner 0.3 m deep
    ((0.0, 3.0, math.pi / 2, 2.0, 2.0), 1.0),              # turned by 90 deg: same square
])
def test_hand_cases_against_a_square(other, expected):
    assert _sd(SQUARE, other) == pytest.approx(expected, abs=1e-12)
    assert _sd(other, SQUARE) == pytest.approx(expected, abs=1e-12)


def test_parallel_overlap_is_the_least_overlap_of_the_projections():
    # 4 x 2 rectangles 3 m apart lengthwise and 0.5 m sideways: they overlap by 1 m
    # along x and by 1.5 m along y; moving one by 1 m along x separates them.
    a = (0.0, 0.0, 0.0, 4.0, 2.0)
    b = (3.0, 0.5, 0.0, 4.0, 2.0)
    assert _sd(a, b) == pytest.approx(-1.0, abs=1e-12)


def test_one_inside_the_other():
    # a 1 x 1 square 0.5 m right of the centre of a 4 x 4 one: the shortest way out is
    # 2 m to the right (its left side at x = 0 must pass x = 2)
    outer = (0.0, 0.0, 0.0, 4.0, 4.0)
    inner = (0.5, 0.0, 0.0, 1.0, 1.0)
    assert _sd(outer, inner) == pytest.approx(-2.0, abs=1e-12)
    assert _sd(inner, outer) == pytest.approx(-2.0, abs=1e-12)


def test_separating_axis_points_from_b_to_a():
    ux, uy, gap = separating_axis(0.0, 5.0, 0.0, 2.0, 2.0, *SQUARE)
    assert (ux, uy) == pytest.approx((0.0, 1.0)) and gap == pytest.approx(3.0)


def test_halfplane_by_hand():
    # the line y = -1 along +x: the free side is y > -1
    assert halfplane_signed_distance(*SQUARE, 0.0, -1.0, 0.0) == pytest.approx(0.0)
    assert halfplane_signed_distance(0.0, 1.5, 0.0, 2.0, 2.0, 0.0, -1.0, 0.0) == \
        pytest.approx(1.5)
    # turned by 45 deg, the lowest corner is sqrt(2) below the centre
    assert halfplane_signed_distance(0.0, 0.0, math.pi / 4, 2.0, 2.0, 0.0, -1.0, 0.0) == \
        pytest.approx(1.0 - R2)
    # the same line walked the other way (psi = pi): the free side is y < -1
    assert halfplane_signed_distance(*SQUARE, 5.0, -1.0, math.pi) == pytest.approx(-2.0)


# ---------------------------------------------------------------------------
# Against shapely on a seeded random sample
# ---------------------------------------------------------------------------


def _random_rectangles(rng, n):
    c = rng.uniform(-3.0, 3.0, (n, 2))
    th = rng.uniform(-math.pi, math.pi, n)
    size = rng.uniform(0.3, 4.0, (n, 2))
    return [(c[i, 0], c[i, 1], th[i], size[i, 0], size[i, 1]) for i in range(n)]


def _polygon(rect):
    return Polygon(rectangle_corners(*rect))


def _penetration_by_minkowski(a, b):
    """Penetration depth of two overlapping convex polygons, independently: the distance
    from the origin to the boundary of the Minkowski difference B - A, the convex hull of
    the differences of their vertices (shapely computes the hull and the distance)."""
    pa, pb = rectangle_corners(*a), rectangle_corners(*b)
    diff = MultiPoint([tuple(q - p) for p in pa for q in pb]).convex_hull
    return diff.exterior.distance(Point(0.0, 0.0))


@pytest.fixture(scope="module")
def sample():
    rng = np.random.default_rng(20260712)
    rects = _random_rectangles(rng, 400)
    return list(zip(rects[::2], rects[1::2], strict=True))


def test_gap_and_sign_agree_with_shapely(sample):
    apart = overlapping = 0
    for a, b in sample:
        d = _sd(a, b)
        pa, pb = _polygon(a), _polygon(b)
        if pa.intersects(pb):
            assert d <= 1e-12
            overlapping += 1
        else:
            assert d == pytest.approx(pa.distance(pb), rel=1e-9, abs=1e-12)
            apart += 1
    assert apart > 40 and overlapping > 40  # the sample has both kinds


def test_penetration_depth_agrees_with_the_minkowski_difference(sample):
    checked = 0
    for a, b in sample:
        d = _sd(a, b)
        if d < 0:
            assert -d == pytest.approx(_penetration_by_minkowski(a, b), rel=1e-9, abs=1e-12)
            checked += 1
    assert checked > 40


def test_halfplane_agrees_with_shapely(sample):
    # the half-plane right of the line through (0.5, -0.2) at 30 degrees, as a big polygon
    px, py, psi = 0.5, -0.2, math.radians(30.0)
    u = np.array([math.cos(psi), math.sin(psi)])
    n = np.array([-u[1], u[0]])
    p = np.array([px, py])
    solid = Polygon([p - 100 * u, p + 100 * u, p + 100 * u - 100 * n, p - 100 * u - 100 * n])
    for a, _ in sample:
        d = halfplane_signed_distance(*a, px, py, psi)
        pa = _polygon(a)
        if pa.intersects(solid):
            depth = max(-float(np.dot(n, c - p)) for c in rectangle_corners(*a))
            assert d == pytest.approx(-depth, abs=1e-12)
        else:
            assert d == pytest.approx(pa.distance(solid), rel=1e-9)


# ---------------------------------------------------------------------------
# Compiled from the same bytecode
# ---------------------------------------------------------------------------


def test_compiled_geometry_equals_the_python_geometry(sample):
    from bikepark.sim.engines.numba.compiler import compiled

    sd = compiled(rectangle_signed_distance, inline=False)
    hp = compiled(halfplane_signed_distance, inline=False)
    clear = compiled(scene_clearance, inline=False)
    assert sd.py_func.__code__ is rectangle_signed_distance.__code__
    for a, b in sample[:60]:
        assert sd(*a, *b) == pytest.approx(_sd(a, b), rel=1e-12, abs=1e-12)
        assert hp(*a, 0.5, -0.2, 0.4) == pytest.approx(
            halfplane_signed_distance(*a, 0.5, -0.2, 0.4), rel=1e-12, abs=1e-12)
    tb, stb = compiled(travel_bound, inline=False), compiled(step_travel_bound, inline=False)
    assert tb(0.03, -0.04, 0.2, 3.0) == pytest.approx(travel_bound(0.03, -0.04, 0.2, 3.0),
                                                     rel=1e-15)  # FMA contraction
    assert stb(1.5, -0.3, 0.02, 3.0) == pytest.approx(step_travel_bound(1.5, -0.3, 0.02, 3.0),
                                                      rel=1e-15)
    scene = slot_scene(BODY, (1.0, 2.0, 0.3), Slot(7.5, 0.25),
                       (Rectangle(12.0, 3.0, 0.0, 4.7, 1.85),))
    data = scene.to_array()
    for x, y, th in [(1.0, 2.0, 0.3), (4.0, 4.0, 0.5), (-3.0, 1.0, -0.2), (9.0, 2.5, 1.0)]:
        assert clear(data, x, y, th, BODY.length, BODY.width, BODY.rear_overhang) == \
            pytest.approx(scene.clearance(BODY, x, y, th), rel=1e-12, abs=1e-12)


# ---------------------------------------------------------------------------
# The body and the travel bound
# ---------------------------------------------------------------------------


def test_body_corners_around_the_rear_axle():
    corners = BODY.corners(0.0, 0.0, 0.0)
    assert corners == pytest.approx(np.array([[3.7, 0.925], [-1.0, 0.925],
                                              [-1.0, -0.925], [3.7, -0.925]]))
    turned = BODY.corners(1.0, 2.0, math.pi / 2)  # a quarter turn about the rear axle
    assert turned == pytest.approx(np.array([[1.0 - 0.925, 5.7], [1.0 - 0.925, 1.0],
                                             [1.925, 1.0], [1.925, 5.7]]))
    assert BODY.radius == pytest.approx(math.hypot(3.7, 0.925))
    assert body_radius(4.0, 2.0, 3.0) == pytest.approx(math.hypot(3.0, 1.0))


@pytest.mark.parametrize("kwargs, words", [
    ({"length": 0.0, "width": 1.85, "rear_overhang": 0.0}, "body.length = 0 violates"),
    ({"length": 4.7, "width": -1.0, "rear_overhang": 1.0}, "body.width"),
    ({"length": 4.7, "width": 1.85, "rear_overhang": 4.7}, "rear_overhang in [0, length)"),
    ({"length": 4.7, "width": 1.85, "rear_overhang": -0.1}, "rear_overhang >= 0"),
    ({"length": "long", "width": 1.85, "rear_overhang": 1.0}, "body.length"),
])
def test_bad_bodies_are_one_line(kwargs, words):
    with pytest.raises(ParameterError) as info:
        Body(**kwargs)
    assert words in str(info.value) and "\n" not in str(info.value)


def _body_points():
    """The corners, the edge midpoints and an interior grid of BODY, rear-axle frame."""
    xs = np.linspace(-BODY.rear_overhang, BODY.front, 9)
    ys = np.linspace(-BODY.width / 2, BODY.width / 2, 5)
    return np.array([(x, y) for x in xs for y in ys])


def _points_at(points, x, y, th):
    c, s = math.cos(th), math.sin(th)
    return np.column_stack([x + c * points[:, 0] - s * points[:, 1],
                            y + s * points[:, 0] + c * points[:, 1]])


def test_travel_bound_holds_for_every_body_point_and_is_tight():
    rng = np.random.default_rng(7)
    points = _body_points()
    for _ in range(200):
        x0, y0, th0 = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)
        dx, dy, dth = rng.normal(0, 0.05), rng.normal(0, 0.05), rng.normal(0, 0.05)
        moved = np.linalg.norm(_points_at(points, x0 + dx, y0 + dy, th0 + dth)
                               - _points_at(points, x0, y0, th0), axis=1).max()
        assert moved <= travel_bound(dx, dy, dth, BODY.radius) + 1e-12
    # tight: a translation moves every point by it; a small turn about the rear axle
    # moves the farthest corner by 2 rho sin(dtheta / 2)
    assert travel_bound(0.03, 0.04, 0.0, BODY.radius) == pytest.approx(0.05)
    corner = np.array([[BODY.front, BODY.width / 2]])
    turn = np.linalg.norm(_points_at(corner, 0, 0, 0.01) - _points_at(corner, 0, 0, 0.0))
    assert turn == pytest.approx(travel_bound(0.0, 0.0, 0.01, BODY.radius), rel=1e-5)


def test_step_bound_holds_along_a_bicycle_arc():
    """Drive the bicycle on an arc at full lock in reverse and sum each corner's path:
    every path is at most h (|v| + rho |theta'|) long. Each corner turns about the
    instantaneous centre (0, R), so its path is |omega| h times its distance from it."""
    L, v, phi, h = 2.7, -1.5, math.radians(35.0), 0.2
    omega = v * math.tan(phi) / L
    corners = BODY.corners(0, 0, 0)  # in the rear-axle frame of the start pose
    ts = np.linspace(0.0, h, 2001)
    R = 1 / (math.tan(phi) / L)
    xs, ys, ths = R * np.sin(omega * ts), R * (1 - np.cos(omega * ts)), omega * ts
    path = np.stack([_points_at(corners, x, y, th) for x, y, th in zip(xs, ys, ths,
                                                                       strict=True)])
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=2).sum(axis=0)
    bound = step_travel_bound(v, omega, h, BODY.radius)
    assert lengths.max() <= bound
    exact = abs(omega) * h * np.hypot(corners[:, 0], corners[:, 1] - R)
    assert lengths == pytest.approx(exact, rel=1e-6)


# ---------------------------------------------------------------------------
# The scene
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("target", [(0.0, 0.0, 0.0), (3.0, -2.0, 0.7), (-1.0, 4.0, -2.5)])
@pytest.mark.parametrize("slot", [Slot(7.5, 0.25), Slot(5.0, 0.0), Slot(9.4, 0.6)])
def test_slot_scene_by_hand(target, slot):
    scene = slot_scene(BODY, target, slot)
    rear, front = scene.obstacles
    parked = BODY.rectangle(*target)
    half_gap = (slot.length - BODY.length) / 2
    assert _sd(parked, rear.as_tuple()) == pytest.approx(half_gap, abs=1e-12)
    assert _sd(parked, front.as_tuple()) == pytest.approx(half_gap, abs=1e-12)
    curb = scene.curb
    assert halfplane_signed_distance(*parked, curb.x, curb.y, curb.psi) == \
        pytest.approx(slot.curb_gap, abs=1e-12)
    assert scene.clearance(BODY, *target) == pytest.approx(min(half_gap, slot.curb_gap),
                                                           abs=1e-12)
    # the parked cars are our body, on the target's line, ahead of and behind it
    for car, side in ((rear, -1.0), (front, 1.0)):
        assert (car.length, car.width, car.theta) == (BODY.length, BODY.width, target[2])
        along = (car.x - parked[0]) * math.cos(target[2]) + (car.y - parked[1]) * \
            math.sin(target[2])
        assert along == pytest.approx(side * (slot.length + BODY.length) / 2)
    # the curb is on the target's right
    local = scene.in_frame(target)
    assert local.curb.y == pytest.approx(-(BODY.width / 2 + slot.curb_gap))
    assert local.curb.psi == pytest.approx(0.0)


def test_scene_clearance_is_the_least_over_obstacles_and_curb():
    extra = Rectangle(12.0, 3.0, 0.0, 4.7, 1.85)
    scene = slot_scene(BODY, (0.0, 0.0, 0.0), Slot(7.5, 0.25), (extra,))
    pose = (11.0, 0.4, 0.2)
    body = BODY.rectangle(*pose)
    parts = [_sd(body, ob.as_tuple()) for ob in scene.obstacles]
    parts.append(halfplane_signed_distance(*body, scene.curb.x, scene.curb.y, scene.curb.psi))
    assert scene.clearance(BODY, *pose) == pytest.approx(min(parts))
    assert Scene().clearance(BODY, *pose) == math.inf
    assert Scene(curb=Curb(0.0, -5.0, 0.0)).clearance(BODY, 0.0, 0.0, 0.0) == \
        pytest.approx(5.0 - BODY.width / 2)


def test_in_frame_keeps_the_clearance():
    scene = slot_scene(BODY, (2.0, 1.0, 0.4), Slot(7.0, 0.3),
                       (Rectangle(12.0, 3.0, 0.1, 2.0, 1.0),))
    origin = (2.0, 1.0, 0.4)
    local = scene.in_frame(origin)
    c, s = math.cos(0.4), math.sin(0.4)
    for x, y, th in [(5.0, 3.0, 0.2), (-1.0, 0.0, 0.5), (10.0, 2.0, -0.3)]:
        lx, ly = c * (x - 2.0) + s * (y - 1.0), -s * (x - 2.0) + c * (y - 1.0)
        assert local.clearance(BODY, lx, ly, th - 0.4) == \
            pytest.approx(scene.clearance(BODY, x, y, th), abs=1e-12)


@pytest.mark.parametrize("make, words", [
    (lambda: Slot(0.0, 0.25), "slot.length = 0 violates length > 0"),
    (lambda: Slot(7.5, -0.1), "slot.curb_gap = -0.1 violates curb_gap >= 0"),
    (lambda: Rectangle(0.0, 0.0, 0.0, -1.0, 1.0), "obstacle.length"),
    (lambda: Rectangle(0.0, float("nan"), 0.0, 1.0, 1.0), "obstacle.y"),
    (lambda: Curb(0.0, 0.0, float("inf")), "curb.psi"),
    (lambda: Scene(((1.0, 2.0, 0.0, 1.0, 1.0),)), "scene.obstacles"),
])
def test_bad_scene_parts_are_one_line(make, words):
    with pytest.raises(ParameterError) as info:
        make()
    assert words in str(info.value) and "\n" not in str(info.value)
