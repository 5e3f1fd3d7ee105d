"""The classic polar-coordinate law for the unicycle (Aicardi, Casalino, Bicchi and
Balestrino, "Closed loop steering of unicycle-like vehicles via Lyapunov techniques",
IEEE Robotics & Automation Magazine 2(1), 1995), lifted to the bicycle: controller
``aicardi``.

Equations and labels are in ``docs/controllers.md`` (section "aicardi"). In the
paper's notation the unicycle's polar state is the distance ``e`` to the goal, the
angle ``theta`` of the line from the car to the goal measured from the goal's heading,
and ``alpha = theta - heading``. These are bikepark's ``rho``, ``delta`` and ``gamma``
(``docs/glossary.md``), wrapped to ``(-pi, pi]``:

- eq. aicardi_u: ``u = gamma_a cos(alpha) e`` (the velocity command) [m/s];
- eq. aicardi_omega: ``omega = k alpha + gamma_a (cos(alpha) sin(alpha) / alpha)
  (alpha + h theta)`` (the turn-rate command) [rad/s];
- eq. aicardi_V: ``V = (e^2 + alpha^2 + h theta^2) / 2``, with
  ``dV/dt = -gamma_a cos^2(alpha) e^2 - k alpha^2 <= 0`` on the unicycle.

The lift to the bicycle (eqs. aicardi_phi, aicardi_a):

- steering ``phi = arctan(L omega / v_eff)``: the curvature ``omega / v`` the unicycle
  asks for, with ``v_eff = sign(v) max(|v|, v_min)`` (sign of ``u`` where ``v = 0``,
  forward if both are 0). At ``v -> 0`` the curvature ``omega / v`` is unbounded; the
  floor ``v_min`` keeps ``phi`` defined and below 90 degrees in magnitude, and is a
  parameter so its effect can be swept;
- acceleration ``a = k_v (u - v)``: a first-order speed loop.

Near the goal ``v ~ u = gamma_a cos(alpha) e``, so the curvature demand
``omega / (gamma_a cos(alpha) e)`` grows like ``1 / e`` unless ``alpha`` vanishes
faster: this is what the paper's range-normalized coordinates are built to avoid, and
what a comparison shows as steering saturation near the goal.

The gear (eq. aicardi_gear): Aicardi's law drives ``alpha`` to 0, so it arrives facing
the goal. A car whose goal lies behind it (``cos alpha < 0`` at the start) is steered as
the unicycle whose front is the car's rear (heading and goal heading turned by pi,
velocity reversed), so it backs into the goal instead of turning round. The gear is the
controller's one state, chosen at the start and kept; the angles are read wrapped from
every measurement. ``gamma_a`` is the paper's gain gamma, renamed so it cannot be
taken for bikepark's line-of-sight angle gamma.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import ClassVar

from ..plant.bicycle import wrap_angle
from .base import WHEELBASE, ControllerParams, ControllerType, Parameter, indices

SOURCE = "Aicardi et al. 1995"

PARAMETERS = (
    Parameter("gamma_a", "1/s", "speed gain gamma of eq. aicardi_u (the paper's gamma)",
              default=0.5, greater_than=0.0, source=SOURCE),
    Parameter("k", "1/s", "heading gain k of eq. aicardi_omega", default=2.0,
              greater_than=0.0, source=SOURCE),
    Parameter("h", "-", "weight h of the goal-heading angle theta in eqs. aicardi_omega, "
              "aicardi_V", default=3.0, greater_than=0.0, source=SOURCE),
    Parameter("k_v", "1/s", "gain of the speed loop a = k_v (u - v) (eq. aicardi_a)",
              default=2.0, greater_than=0.0),
    Parameter("v_min", "m/s", "speed floor of the curvature division (eq. aicardi_phi)",
              default=0.05, greater_than=0.0),
    WHEELBASE,
)
#: Positions of the parameters in ``p`` (compiled in as integers).
I_GAMMA_A, I_K, I_H, I_K_V, I_V_MIN, I_WHEELBASE = indices(
    PARAMETERS, "gamma_a", "k", "h", "k_v", "v_min", "wheelbase")


@dataclass(frozen=True)
class Aicardi(ControllerParams):
    """Parameters of the lifted Aicardi law (``docs/controllers.md``, "aicardi")."""

    TYPE: ClassVar[str] = "aicardi"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = PARAMETERS


#: The controller's state: the gear ``s`` chosen at the start (``+1`` forward, ``-1``
#: backward, eq. aicardi_gear).
N_STATES = 1
STATE_NAMES = ("gear",)


def polar(meas, target):
    """``(e, alpha, theta)`` of Aicardi et al. from ``meas = (x, y, heading, v)``.

    Parameters
    ----------
    meas : tuple of float
        ``(x, y, heading, v)`` [m, m, rad, m/s].
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].

    Returns
    -------
    e : float
        Distance to the goal (bikepark's rho) [m].
    alpha : float
        Line-of-sight angle relative to the heading, wrapped (bikepark's gamma) [rad].
    theta : float
        Direction from the car to the goal relative to theta*, wrapped (bikepark's
        delta) [rad].
    """
    dx = target[0] - meas[0]
    dy = target[1] - meas[1]
    e = math.hypot(dx, dy)
    theta = wrap_angle(math.atan2(dy, dx) - target[2])
    alpha = wrap_angle(theta + target[2] - meas[2])
    return e, alpha, theta


def geared_polar(gear, meas, target):
    """``(e, alpha, theta)`` of the unicycle whose front is the car's front (``gear = 1``)
    or its rear (``gear = -1``: heading and goal heading turned by pi, eq. aicardi_gear)."""
    if gear < 0.0:
        return polar((meas[0], meas[1], meas[2] + math.pi, -meas[3]),
                     (target[0], target[1], target[2] + math.pi))
    return polar(meas, target)


def unicycle_commands(e, alpha, theta, p):
    """``(u, omega)``: eqs. aicardi_u and aicardi_omega [m/s, rad/s].

    ``cos(alpha) sin(alpha) / alpha`` is taken as 1 at ``alpha = 0`` (its limit).
    """
    gamma_a, k, h = p[I_GAMMA_A], p[I_K], p[I_H]
    c = math.cos(alpha)
    sinc = 1.0 if alpha == 0.0 else math.sin(alpha) / alpha
    u = gamma_a * c * e
    omega = k * alpha + gamma_a * c * sinc * (alpha + h * theta)
    return u, omega


def initial_state(meas, target, p):
    """``(gear, 0, 0, 0)``: forward if the goal is not behind the car (``cos alpha >= 0``
    at the start), else backward (eq. aicardi_gear)."""
    _, alpha, _ = polar(meas, target)
    return (1.0 if math.cos(alpha) >= 0.0 else -1.0, 0.0, 0.0, 0.0)


def update(t, xc, meas, target, p):
    """The gear is kept: ``xc`` unchanged."""
    return (xc[0], 0.0, 0.0, 0.0)


def derivative(t, xc, meas, target, p):
    """The gear is constant: ``(0, 0, 0, 0)``."""
    return (0.0, 0.0, 0.0, 0.0)


def output(t, xc, meas, target, p):
    """``(a, phi)``: eqs. aicardi_a and aicardi_phi from the measured pose and speed.

    In gear ``-1`` the unicycle's velocity is the car's reversed, its turn rate the
    car's (eq. aicardi_gear). On the goal itself (``e = 0``) the command is
    ``(-k_v v, 0)``: stop, wheels straight.
    """
    gear = xc[0]
    e, alpha, theta = geared_polar(gear, meas, target)
    v = meas[3]
    k_v, v_min, L = p[I_K_V], p[I_V_MIN], p[I_WHEELBASE]
    if e == 0.0:
        return -k_v * v, 0.0
    u_g, omega = unicycle_commands(e, alpha, theta, p)
    u = gear * u_g
    a = k_v * (u - v)
    sign = 1.0
    if v < 0.0 or (v == 0.0 and (u < 0.0 or (u == 0.0 and gear < 0.0))):
        sign = -1.0
    v_eff = sign * max(abs(v), v_min)
    return a, math.atan(L * omega / v_eff)


def lyapunov(rho, delta, gamma, v, p):
    """Aicardi's ``V = (e^2 + alpha^2 + h theta^2) / 2`` (eq. aicardi_V) of the forward
    unicycle, angles wrapped (a trajectory in gear -1 shows the forward unicycle's V)."""
    alpha = wrap_angle(gamma)
    theta = wrap_angle(delta)
    return 0.5 * (rho * rho + alpha * alpha + p[I_H] * theta * theta)


#: The type (registered under the entry point ``aicardi``).
CONTROLLER = ControllerType(
    "aicardi", Aicardi, sys.modules[__name__],
    "Aicardi et al. 1995: the unicycle's polar law, steering atan(L omega / v), speed loop",
    color="#d62728")
