"""Parallel parking in a slot: Blackburn's closed-form one-move minimum against the contact
geometry (the car swept along its full-lock arc just grazes the parked car ahead), the
multi-move warm start (it reaches the target and keeps its margin along the whole path,
where the scene-blind Reeds-Shepp path collides), and the planner in a scene (the plan
keeps clear of the parked cars and the curb at every shooting node and, by the travel
bound, between the nodes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from bikepark.errors import ParameterError
from bikepark.planning.parking import blackburn_extra_length, one_move_min_slot, parking_path
from bikepark.planning.reeds_shepp import pose_after, shortest_path
from bikepark.plant.body import Body, step_travel_bound, travel_bound
from bikepark.plant.geometry import rectangle_signed_distance
from bikepark.plant.scene import Rectangle, Slot, slot_scene

L = 2.7
BODY = Body(4.7, 1.85, 1.0)
STEER = math.radians(35.0)


# ---------------------------------------------------------------------------
# Blackburn's one-move minimum
# ---------------------------------------------------------------------------


def _min_clearance_on_the_arc(R, parked_width, extra, own_width=BODY.width):
    """The least signed distance between our body, swept backwards along its full-lock
    arc into the parked pose (rear axle at the origin, heading 0, the turning centre at
    (0, R) on the road side), and the parked car ahead: its rear bumper ``extra`` ahead of
    our front bumper, its kerb side on our kerb line y = -own_width / 2."""
    body = Body(BODY.length, own_width, BODY.rear_overhang)
    ahead = Rectangle(body.front + extra + BODY.length / 2,
                      -own_width / 2 + parked_width / 2, 0.0, BODY.length, parked_width)

    def clearance(alpha):  # the car turned by alpha about the centre, nose out
        pose = (R * math.sin(alpha), R * (1 - math.cos(alpha)), alpha)
        return rectangle_signed_distance(*body.rectangle(*pose), *ahead.as_tuple())

    alphas = np.linspace(0.0, math.pi / 2, 361)
    values = np.array([clearance(a) for a in alphas])
    i = int(np.argmin(values))
    lo, hi = alphas[max(i - 1, 0)], alphas[min(i + 1, len(alphas) - 1)]
    best = minimize_scalar(clearance, bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-12})
    return min(float(best.fun), float(values.min()))


@pytest.mark.parametrize("steer", [math.radians(35.0), 0.9 * math.radians(35.0),
                                   math.radians(28.0)])
@pytest.mark.parametrize("parked_width", [1.6, 1.85, 2.1])
def test_blackburn_minimum_is_where_the_swept_body_grazes_the_car_ahead(steer, parked_width):
    """The independent truth is the contact geometry: at Blackburn's extra length the
    front kerb-side corner, swept along the arc, touches the parked car (clearance 0, to
    1e-7 m: the corner passes through the parked car's corner, a kink the minimizer
    brackets to about 1e-9 rad); a millimetre more clears it, a millimetre less hits it."""
    R = L / math.tan(steer)
    r = math.hypot(R + BODY.width / 2, L)  # the outer front wheel's radius
    extra = blackburn_extra_length(r, L, BODY.front - L, parked_width)
    assert _min_clearance_on_the_arc(R, parked_width, extra) == pytest.approx(0.0, abs=1e-7)
    assert _min_clearance_on_the_arc(R, parked_width, extra + 1e-3) > 0
    assert _min_clearance_on_the_arc(R, parked_width, extra - 1e-3) < 0


def test_blackburn_does_not_depend_on_our_own_width():
    """Blackburn's r is measured to the outer (kerb-side) front wheel, whose circle fixes
    the grazing corner: with r fixed, a wider or narrower car needs the same extra
    length (the turning centre keeps its distance from the kerb line)."""
    R_kerb = L / math.tan(STEER) + BODY.width / 2  # turning centre to the kerb line
    r = math.hypot(R_kerb, L)
    extra = blackburn_extra_length(r, L, BODY.front - L, 1.85)
    for width in (1.6, 2.1):
        R = R_kerb - width / 2  # the rear axle centre's radius of that car
        assert _min_clearance_on_the_arc(R, 1.85, extra, own_width=width) == \
            pytest.approx(0.0, abs=1e-7)


def test_one_move_min_slot_for_our_body():
    """With the parked cars as wide as ours, eq. park_blackburn reduces to
    length + sqrt(F^2 + 2 R width) - F (F the rear axle to the front bumper)."""
    R = L / math.tan(STEER)
    F = BODY.front
    expected = BODY.length + math.sqrt(F * F + 2 * R * BODY.width) - F
    assert one_move_min_slot(BODY, L, STEER) == pytest.approx(expected, rel=1e-12)
    # the nominal car of the slot study: 6.29 m, 1.34 body lengths
    assert one_move_min_slot(BODY, L, STEER) / BODY.length == pytest.approx(1.3378, abs=1e-4)


@pytest.mark.parametrize("args, words", [
    ((2.0, 2.7, 1.0, 1.8), "r = 2 violates turning-circle radius r > wheelbase"),
    ((5.0, 2.7, -0.1, 1.8), "k = -0.1 violates"),
    ((5.0, 2.7, 1.0, 5.0), "w = 5 violates 0 < w < sqrt(r^2 - ell^2)"),
    ((5.0, 0.0, 1.0, 1.8), "ell = 0 violates"),
])
def test_blackburn_bad_arguments_are_one_line(args, words):
    with pytest.raises(ParameterError) as info:
        blackburn_extra_length(*args)
    assert words in str(info.value) and "\n" not in str(info.value)


def test_one_move_min_slot_needs_the_front_axle_inside_the_body():
    with pytest.raises(ParameterError, match="front axle inside the body"):
        one_move_min_slot(Body(4.0, 1.8, 2.0), 2.7, STEER)


# ---------------------------------------------------------------------------
# The multi-move warm start (eq. park_unpark)
# ---------------------------------------------------------------------------

#: The planner's turning radius on the nominal car: 0.9 of 35 degrees of steering.
R_PLAN = L / math.tan(0.9 * STEER)


def _scene(factor, curb_gap=0.25):
    return slot_scene(BODY, (0.0, 0.0, 0.0), Slot(factor * BODY.length, curb_gap))


def _start_beside_the_front_car(factor, ahead=1.5, out=1.25):
    """Our rear axle ``ahead`` [m] past the front car's front bumper, our side ``out``
    [m] from its side, heading theta* (target frame)."""
    front_bumper = BODY.length / 2 - BODY.rear_overhang + factor * BODY.length / 2 + \
        BODY.length
    return (front_bumper + ahead, BODY.width + out, 0.0)


def _path_clearances(start, segments, scene, step=0.02):
    """Clearance along a path, sampled so that no body point moves more than ``step``
    between samples (eq. body_travel): poses and their clearances."""
    pose, out = tuple(start), []
    for kappa, direction, length in segments:
        ds = step / (1 + BODY.radius * abs(kappa))
        for s in np.append(np.arange(0.0, length, ds), length):
            p = pose_after(pose, kappa, direction * s)
            out.append((p, scene.clearance(BODY, *p)))
        pose = pose_after(pose, kappa, direction * length)
    return pose, out


@pytest.mark.parametrize("factor, cusps", [(2.0, 1), (1.6, 1), (1.4, 3)])
def test_warm_start_reaches_the_target_and_keeps_its_margin(factor, cusps):
    scene, start = _scene(factor), _start_beside_the_front_car(factor)
    margin = 0.1
    path = parking_path(start, scene, BODY, R_PLAN, margin)
    end, samples = _path_clearances(start, path, scene)
    assert max(abs(end[0]), abs(end[1]), abs(end[2])) < 1e-9
    # the moves stop within 1 cm of the margin; the samples are 2 cm of travel apart
    assert min(c for _, c in samples) >= margin - 0.03
    directions = [d for _, d, _ in path]
    assert sum(a != b for a, b in zip(directions[:-1], directions[1:], strict=True)) == cusps
    assert all(abs(k) <= 1 / R_PLAN + 1e-12 for k, _, _ in path)
    # the scene-blind shortest Reeds-Shepp path from the same start hits a parked car
    _, blind = shortest_path(start, (0.0, 0.0, 0.0), R_PLAN)
    _, blind_samples = _path_clearances(start, blind, scene)
    assert min(c for _, c in blind_samples) < 0


def test_no_warm_start_where_the_slot_is_shorter_than_the_body():
    assert parking_path(_start_beside_the_front_car(0.9), _scene(0.9), BODY, R_PLAN,
                        0.05) is None


# ---------------------------------------------------------------------------
# The planner in a scene
# ---------------------------------------------------------------------------

SLOT = 1.6  # car lengths: the acceptance slot
MARGIN = 0.05


@pytest.fixture(scope="module")
def slot_plan():
    """One cheap solve: 40 intervals, the nominal car's planner limits (0.9 of 35 deg,
    25 deg/s; 1 m/s^2, 1.5 m/s: the optimal controller's defaults on it)."""
    pytest.importorskip("casadi")
    pytest.importorskip("rsplan")
    from bikepark.planning import optimal as op

    limits = op.Limits(wheelbase=L, steer_limit=0.9 * STEER, accel_limit=1.0,
                       steer_rate_limit=0.9 * math.radians(25.0), speed_limit=1.5)
    target = (3.0, -2.0, 0.4)  # not the origin: the scene and the plan are in the world
    c, s = math.cos(target[2]), math.sin(target[2])
    lx, ly, lth = _start_beside_the_front_car(SLOT)
    start = (target[0] + c * lx - s * ly, target[1] + s * lx + c * ly, target[2] + lth, 0.0)
    scene = slot_scene(BODY, target, Slot(SLOT * BODY.length, 0.25))
    plan = op.plan_optimal(start, target, limits=limits, scene=scene, body=BODY,
                           margin=MARGIN, n_fine=40)
    return plan, scene, limits, target


def test_plan_in_the_slot_is_solved_within_its_limits(slot_plan):
    plan, _, limits, target = slot_plan
    assert plan.status == "solved" and plan.guess == "parking" and plan.n_intervals == 40
    assert (plan.x[-1], plan.y[-1]) == pytest.approx(target[:2], abs=1e-6)
    assert math.remainder(plan.theta[-1] - target[2], 2 * math.pi) == pytest.approx(0, abs=1e-6)
    assert np.abs(plan.steer).max() <= limits.steer_limit * (1 + 1e-6)
    assert np.abs(plan.v).max() <= limits.speed_limit * (1 + 1e-6)
    assert np.abs(plan.steer_rate).max() <= limits.steer_rate_limit * (1 + 1e-6)
    assert plan.cusps >= 1  # it reverses into the slot, then pulls forward


def test_plan_keeps_clear_at_the_nodes_and_between_them(slot_plan):
    """At every shooting node the clearance is at least the margin; between the nodes
    the plan is sampled so finely that no body point moves more than 1 cm between two
    samples (eq. body_travel), and every sample keeps more than half of that: no contact
    anywhere on the plan."""
    from bikepark.planning import optimal as op

    plan, scene, limits, _ = slot_plan
    nodes = [scene.clearance(BODY, x, y, th) for x, y, th in zip(plan.x, plan.y, plan.theta,
                                                                strict=True)]
    assert min(nodes[1:]) >= MARGIN - 1e-6
    turn_rate = limits.speed_limit * math.tan(limits.steer_limit) / L
    dt = 0.01 / step_travel_bound(limits.speed_limit, turn_rate, 1.0, BODY.radius)
    fine = op.resample(plan, dt)
    poses = np.stack([fine.x, fine.y, fine.theta], axis=1)
    travel = [travel_bound(*(b - a), BODY.radius) for a, b in zip(poses[:-1], poses[1:],
                                                                  strict=True)]
    assert max(travel) <= 0.01 + 1e-12
    from bikepark.plant.scene import scene_clearance
    from bikepark.sim.engines.numba.compiler import compiled

    clearance, data = compiled(scene_clearance, inline=False), scene.to_array()
    clear = [clearance(data, *p, BODY.length, BODY.width, BODY.rear_overhang) for p in poses]
    assert min(clear) > 0.005


def test_a_scene_needs_a_body_and_a_good_margin():
    pytest.importorskip("casadi")
    from bikepark.planning import optimal as op

    limits = op.Limits(wheelbase=L, steer_limit=STEER, accel_limit=1.0)
    with pytest.raises(ParameterError, match="a scene needs one"):
        op.plan_optimal((10.0, 3.0, 0.0, 0.0), limits=limits, scene=_scene(1.6))
    with pytest.raises(ParameterError, match="margin >= 0"):
        op.plan_optimal((10.0, 3.0, 0.0, 0.0), limits=limits, scene=_scene(1.6), body=BODY,
                        margin=-0.1)
    # a slot shorter than the body: the car parked at the target overlaps its neighbours
    with pytest.raises(ParameterError, match="the body parked at the target clear"):
        op.plan_optimal((10.0, 3.0, 0.0, 0.0), limits=limits, scene=_scene(0.9), body=BODY)
