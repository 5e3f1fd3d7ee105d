"""The scene around the target: parked cars, extra obstacles and the curb, and the
clearance of the car's body to it (``docs/controllers.md``, "the car's body and the
scene").

:func:`slot_scene` builds a parallel-parking slot around the target pose (eq.
scene_slot), in the target's frame (origin at the target's rear axle, x along its
heading): with ``c0 = length / 2 - rear_overhang`` the centre of our body parked at the
target, the two parked cars have our body's dimensions and heading, stand on the
target's line (``y = 0``) with a gap of ``slot.length`` between their bumpers, centred on
our parked body: the front one centred at ``x = c0 + (slot.length + length) / 2``, the
rear one at ``x = c0 - (slot.length + length) / 2``. The curb is the line ``y = -(width /
2 + curb_gap)`` along the target's heading: a wall ``curb_gap`` beyond the right side of
the parked body; the road is its left. Extra obstacles are rectangles in the world frame.

The clearance of a body pose to a scene (eq. scene_clearance) is the least signed
distance (:mod:`.geometry`, eq. geo_signed_distance and geo_halfplane) of the body to
every obstacle and to the curb: the gap to the nearest, or minus the deepest
penetration; ``inf`` for an empty scene.

:meth:`Scene.to_array` packs a scene in a flat float array (:data:`SCENE_N` ...) that
:func:`scene_clearance`, scalar allocation-free Python that numba compiles from the same
bytecode, reads: the engines and the reference share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_finite
from ..params import Parameter, ParameterSet
from .body import Body, body_centre
from .geometry import halfplane_signed_distance, rectangle_signed_distance

#: Layout of :meth:`Scene.to_array`: the number of obstacles, 1.0 if there is a curb,
#: the curb's point and direction ``(x, y, psi)``, then one row of
#: :data:`RECTANGLE_FIELDS` per obstacle.
SCENE_N, SCENE_HAS_CURB, SCENE_CURB_X, SCENE_CURB_Y, SCENE_CURB_PSI, SCENE_DATA = range(6)
RECTANGLE_FIELDS = ("x", "y", "theta", "length", "width")
SCENE_COLUMNS = len(RECTANGLE_FIELDS)


def _finite(owner: str, obj, names) -> None:
    for name in names:
        object.__setattr__(obj, name, check_finite(f"{owner}.{name}", getattr(obj, name)))


#: An obstacle: the fields of :class:`Rectangle` and the keys of each entry of a spec's
#: ``scene.obstacles``.
RECTANGLE_PARAMETERS = (
    Parameter("x", "m", "x of the centre"),
    Parameter("y", "m", "y of the centre"),
    Parameter("theta", "rad", "heading of its length", angle=True),
    Parameter("length", "m", "side along theta", greater_than=0.0),
    Parameter("width", "m", "side across theta", greater_than=0.0),
)


@dataclass(frozen=True)
class Rectangle(ParameterSet):
    """An obstacle: a rectangle in the world frame."""

    PARAMETERS = RECTANGLE_PARAMETERS
    ERROR_PREFIX = "obstacle."

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        """``(x, y, theta, length, width)``."""
        return (self.x, self.y, self.theta, self.length, self.width)


@dataclass(frozen=True)
class Curb:
    """A wall along the line through ``(x, y)`` [m] with direction ``psi`` [rad]: the
    half-plane to the right of the direction is solid, the left is the road
    (eq. geo_halfplane)."""

    x: float
    y: float
    psi: float

    def __post_init__(self) -> None:
        _finite("curb", self, ("x", "y", "psi"))


#: A parallel-parking slot: the fields of :class:`Slot` and the keys of a spec's
#: ``scene.slot`` (eq. scene_slot).
SLOT_PARAMETERS = (
    Parameter("length", "m", "gap between the bumpers of the two parked cars "
              "(eq. scene_slot)", greater_than=0.0),
    Parameter("curb_gap", "m", "from the right side of the body parked at the target to "
              "the curb (eq. scene_slot)", at_least=0.0),
)


@dataclass(frozen=True)
class Slot(ParameterSet):
    """A parallel-parking slot around the target (eq. scene_slot)."""

    PARAMETERS = SLOT_PARAMETERS
    ERROR_PREFIX = "slot."


@dataclass(frozen=True)
class Scene:
    """Obstacles (rectangles) and an optional curb, in the world frame.

    Parameters
    ----------
    obstacles : tuple of Rectangle
    curb : Curb or None
    """

    obstacles: tuple[Rectangle, ...] = ()
    curb: Curb | None = None

    def __post_init__(self) -> None:
        obstacles = tuple(self.obstacles)
        for ob in obstacles:
            if not isinstance(ob, Rectangle):
                raise ParameterError("scene.obstacles", ob, "rectangles")
        if self.curb is not None and not isinstance(self.curb, Curb):
            raise ParameterError("scene.curb", self.curb, "a Curb or None")
        object.__setattr__(self, "obstacles", obstacles)

    @property
    def empty(self) -> bool:
        """No obstacle and no curb."""
        return not self.obstacles and self.curb is None

    def to_array(self) -> np.ndarray:
        """The flat float layout of :data:`SCENE_N` ... read by :func:`scene_clearance`."""
        out = np.zeros(SCENE_DATA + SCENE_COLUMNS * len(self.obstacles))
        out[SCENE_N] = len(self.obstacles)
        if self.curb is not None:
            out[SCENE_HAS_CURB] = 1.0
            out[SCENE_CURB_X:SCENE_DATA] = (self.curb.x, self.curb.y, self.curb.psi)
        for i, ob in enumerate(self.obstacles):
            out[SCENE_DATA + SCENE_COLUMNS * i:SCENE_DATA + SCENE_COLUMNS * (i + 1)] = \
                ob.as_tuple()
        return out

    def clearance(self, body: Body, x: float, y: float, theta: float) -> float:
        """Clearance [m] of the body at rear-axle pose ``(x, y, theta)`` (eq.
        scene_clearance): the least signed distance to the obstacles and the curb."""
        return scene_clearance(self.to_array(), float(x), float(y), float(theta),
                               body.length, body.width, body.rear_overhang)

    def in_frame(self, origin) -> Scene:
        """The same scene in the frame of the pose ``origin = (x, y, theta)`` (its origin
        at ``(x, y)``, its x axis along ``theta``)."""
        ox, oy, oth = (float(v) for v in origin)
        c, s = math.cos(oth), math.sin(oth)

        def point(px, py):
            return c * (px - ox) + s * (py - oy), -s * (px - ox) + c * (py - oy)

        obstacles = tuple(Rectangle(*point(ob.x, ob.y), ob.theta - oth, ob.length, ob.width)
                          for ob in self.obstacles)
        curb = None if self.curb is None else Curb(*point(self.curb.x, self.curb.y),
                                                   self.curb.psi - oth)
        return Scene(obstacles, curb)


def scene_clearance(data, x, y, theta, length, width, rear_overhang):
    """Clearance [m] of the body at rear-axle pose ``(x, y, theta)`` to the scene packed
    in ``data`` (:meth:`Scene.to_array`; eq. scene_clearance): the least signed distance
    to its obstacles and its curb, ``inf`` if it has neither.

    Parameters
    ----------
    data : numpy.ndarray
        The flat scene (:data:`SCENE_N`, ...).
    x, y, theta : float
        Rear-axle pose [m, m, rad].
    length, width, rear_overhang : float
        The body [m] (eq. body_rectangle).
    """
    cx, cy = body_centre(x, y, theta, length, rear_overhang)
    best = math.inf
    if data[SCENE_HAS_CURB] != 0.0:
        best = halfplane_signed_distance(cx, cy, theta, length, width, data[SCENE_CURB_X],
                                         data[SCENE_CURB_Y], data[SCENE_CURB_PSI])
    for i in range(int(data[SCENE_N])):
        j = SCENE_DATA + SCENE_COLUMNS * i
        d = rectangle_signed_distance(cx, cy, theta, length, width, data[j], data[j + 1],
                                      data[j + 2], data[j + 3], data[j + 4])
        if d < best:
            best = d
    return best


def slot_scene(body: Body, target, slot: Slot, obstacles=()) -> Scene:
    """The scene of a parallel-parking slot around ``target`` (eq. scene_slot).

    Parameters
    ----------
    body : Body
        Our car's body; the parked cars have the same dimensions.
    target : sequence of float
        Target pose ``(x [m], y [m], theta [rad])`` of our rear axle.
    slot : Slot
        The gap between the parked cars [m] and the curb's distance from our parked
        body [m].
    obstacles : sequence of Rectangle
        Extra rectangles (world frame).

    Returns
    -------
    Scene
        The rear car, the front car, then ``obstacles``; the curb.
    """
    if not isinstance(body, Body):
        raise ParameterError("body", body, "a bikepark.plant.body.Body")
    if not isinstance(slot, Slot):
        raise ParameterError("slot", slot, "a bikepark.plant.scene.Slot")
    xt, yt, tht = (check_finite(f"target[{i}]", v) for i, v in enumerate(target))
    c, s = math.cos(tht), math.sin(tht)

    def world(px, py):
        return xt + c * px - s * py, yt + s * px + c * py

    c0 = 0.5 * body.length - body.rear_overhang
    half = 0.5 * (slot.length + body.length)
    cars = tuple(Rectangle(*world(c0 + side * half, 0.0), tht, body.length, body.width)
                 for side in (-1.0, 1.0))
    curb = Curb(*world(0.0, -(0.5 * body.width + slot.curb_gap)), tht)
    return Scene(cars + tuple(obstacles), curb)
