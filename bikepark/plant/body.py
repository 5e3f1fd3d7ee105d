"""The car's body: a rectangle around the rear axle, and how far it can travel in a step.

The body (eq. body_rectangle) is a rectangle of ``length`` by ``width`` [m] whose long
axis is the car's heading ``theta``, with the rear bumper ``rear_overhang`` [m] behind
the rear axle centre ``(x, y)`` (the point the bicycle model integrates, eq.
bicycle_cartesian) and the front bumper ``length - rear_overhang`` ahead of it. Its
centre is ``(x, y) + (length / 2 - rear_overhang) (cos theta, sin theta)``.

Travel (eq. body_travel): every body point is ``p = r + Rot(theta) q`` with ``r`` the rear
axle and ``|q| <= rho``, the body radius (the distance from the rear axle to the farthest
corner, eq. body_radius). Between two poses a body point moves by
``|Delta r + (Rot(theta_1) - Rot(theta_0)) q| <= |Delta r| + 2 |sin(Delta theta / 2)| rho
<= |Delta r| + rho |Delta theta|`` (:func:`travel_bound`). Along a motion with speed
``|v| <= V`` and turn rate ``|theta'| <= W`` over a step ``h``, each body point's path is
at most ``h (V + rho W)`` long (:func:`step_travel_bound`); that bounds how far any body
point gets from where it was at either end of the step, so a contact between two
clearance checks cannot be deeper than half of it (signed distances are 1-Lipschitz in
the positions of the body's points).

The scalar functions are allocation-free Python that numba compiles from the same
bytecode (:func:`bikepark.sim.engines.numba.compiler.compiled`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..params import Parameter, ParameterSet
from .geometry import rectangle_corners


def body_centre(x, y, theta, length, rear_overhang):
    """Centre of the body rectangle [m] of a car whose rear axle is at ``(x, y)`` [m]
    with heading ``theta`` [rad] (eq. body_rectangle)."""
    offset = 0.5 * length - rear_overhang
    return x + offset * math.cos(theta), y + offset * math.sin(theta)


def body_radius(length, width, rear_overhang):
    """Distance [m] from the rear axle centre to the farthest body corner (eq.
    body_radius): ``hypot(max(rear_overhang, length - rear_overhang), width / 2)``."""
    reach = length - rear_overhang
    if rear_overhang > reach:
        reach = rear_overhang
    return math.sqrt(reach * reach + 0.25 * width * width)


def travel_bound(dx, dy, dtheta, radius):
    """Bound [m] on how far any body point moves between two poses (eq. body_travel):
    ``hypot(dx, dy) + radius |dtheta|``.

    Parameters
    ----------
    dx, dy : float
        Displacement of the rear axle centre [m].
    dtheta : float
        Change of heading [rad] (unwrapped).
    radius : float
        Body radius [m] (:func:`body_radius`).
    """
    return math.sqrt(dx * dx + dy * dy) + radius * abs(dtheta)


def step_travel_bound(speed, turn_rate, h, radius):
    """Bound [m] on the path length of every body point over a step (eq. body_travel):
    ``h (speed + radius turn_rate)``.

    Parameters
    ----------
    speed : float
        A bound on ``|v|`` over the step [m/s].
    turn_rate : float
        A bound on ``|dtheta/dt|`` over the step [rad/s].
    h : float
        Step length [s], >= 0.
    radius : float
        Body radius [m] (:func:`body_radius`).
    """
    return h * (abs(speed) + radius * abs(turn_rate))


#: The car's body: the fields of :class:`Body` and the keys of a spec's ``plant.body``
#: (eq. body_rectangle).
BODY_PARAMETERS = (
    Parameter("length", "m", "bumper to bumper (eq. body_rectangle)", greater_than=0.0),
    Parameter("width", "m", "side to side (eq. body_rectangle)", greater_than=0.0),
    Parameter("rear_overhang", "m", "from the rear axle centre back to the rear bumper, "
              "less than length (eq. body_rectangle)", at_least=0.0),
)


@dataclass(frozen=True)
class Body(ParameterSet):
    """The car's body, a rectangle around the rear axle (eq. body_rectangle)."""

    PARAMETERS = BODY_PARAMETERS
    ERROR_PREFIX = "body."

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.rear_overhang < self.length:
            raise ParameterError("body.rear_overhang", self.rear_overhang,
                                 f"rear_overhang in [0, length) = [0, {self.length:g}) m")

    @property
    def front(self) -> float:
        """From the rear axle centre forward to the front bumper [m]."""
        return self.length - self.rear_overhang

    @property
    def radius(self) -> float:
        """Distance from the rear axle centre to the farthest corner [m] (eq. body_radius)."""
        return body_radius(self.length, self.width, self.rear_overhang)

    def rectangle(self, x: float, y: float, theta: float) -> tuple[float, float, float,
                                                                   float, float]:
        """``(cx, cy, heading, length, width)`` of the body at rear-axle pose
        ``(x [m], y [m], theta [rad])``."""
        cx, cy = body_centre(x, y, theta, self.length, self.rear_overhang)
        return cx, cy, theta, self.length, self.width

    def corners(self, x: float, y: float, theta: float) -> np.ndarray:
        """The body's corners at rear-axle pose ``(x, y, theta)``, shape (4, 2) [m],
        front-left, rear-left, rear-right, front-right."""
        return rectangle_corners(*self.rectangle(x, y, theta))
