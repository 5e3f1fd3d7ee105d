"""The controller ``reeds_shepp``: the shortest Reeds-Shepp path
(:mod:`bikepark.planning.reeds_shepp`, the ``rsplan`` package) tracked with rear-wheel
feedback (:mod:`.tracking`). ``docs/controllers.md``, "reeds_shepp".

The path is planned once per case, in Python, before the simulation
(:func:`case_parameters`): turning radius ``R = radius_factor L / tan(steer_limit)``
with the plant's steering limit, or ``default_steer`` where the plant has none
(eq. rs_radius); a trapezoidal speed profile with ``v_max`` and
``min(accel, plant accel_limit)``; a stop at each cusp and, where the plant's steering
is rate-limited, a wait at rest until the steering reaches the next run's curvature.
The planner knows the car's limits (it is given the plant's); the tracker sees only the
measurements, like every controller.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, replace
from typing import ClassVar

import bikepark.controllers.tracking as tracking  # not `from . import`: the package imports us

from .base import WHEELBASE, ControllerType, Parameter
from .tracking import PlannerParams, plan_parameters

#: The controller interface (:mod:`.base`) is the tracker's.
N_STATES, STATE_NAMES = tracking.N_STATES, tracking.STATE_NAMES
initial_state, update, derivative = tracking.initial_state, tracking.update, tracking.derivative
output, lyapunov = tracking.output, tracking.lyapunov

PARAMETERS = (
    *tracking.TRACKER_PARAMETERS,
    WHEELBASE,
    replace(tracking.V_MAX, doc="cruise speed of the profile (eq. rs_profile)"),
    replace(tracking.ACCEL, doc="acceleration and braking of the profile, at most the plant's "
            "accel_limit (eq. rs_profile)"),
    replace(tracking.DEFAULT_STEER, doc=tracking.DEFAULT_STEER.doc + " (eq. rs_radius)"),
    Parameter("radius_factor", "-", "turning radius over the minimum one (eq. rs_radius)",
              default=1.2, at_least=1.0),
    tracking.PLAN_DT,
)


@dataclass(frozen=True)
class ReedsShepp(PlannerParams):
    """Parameters of ``reeds_shepp`` (``docs/controllers.md``, "reeds_shepp")."""

    TYPE: ClassVar[str] = "reeds_shepp"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = PARAMETERS

    def turning_radius(self, plant) -> float:
        """``R = radius_factor L / tan(steer_limit or default_steer)`` (eq. rs_radius) [m]."""
        limit = plant.steer_limit if plant.steer_limit is not None else self.default_steer
        return self.radius_factor * self.wheelbase / math.tan(limit)


def make_plan(params: ReedsShepp, start, target, plant):
    """The case's plan (:func:`bikepark.planning.reeds_shepp.plan`) from the start pose
    ``(x, y, theta)`` to ``target`` under the plant's limits."""
    from ..planning.reeds_shepp import plan

    accel = params.accel if plant.accel_limit is None else min(params.accel,
                                                               plant.accel_limit)
    return plan(start[:3], target, params.turning_radius(plant), params.v_max, accel,
                params.plan_dt, params.wheelbase, plant.steer_rate_limit)


def plan_bound(values: dict, plant: dict, distance: float) -> tuple[float, str]:
    """An upper bound of the samples of every plan (eq. rs_bound) of parameters taking
    any of ``values`` (``{parameter: values}``: a sweep's values, or a tuned range's
    ends) on plants taking any of ``plant`` (``{field: values}``, a field not given at
    its default) from starts at most ``distance`` [m] from their targets, and in words
    what the bound assumed (for a message). Nothing is planned: spec validation calls
    this before any work.
    """
    from ..planning.reeds_shepp import duration_bound, length_bound

    steer = plant.get("steer_limit", (None,))
    limits = [s for s in steer if s is not None]
    if None in steer:
        limits += list(values["default_steer"])
    radius = max(values["radius_factor"]) * max(values["wheelbase"]) / math.tan(min(limits))
    length = length_bound(distance, radius)
    v_max = min(values["v_max"])
    accel = min([*values["accel"], *(a for a in plant.get("accel_limit", ()) if a is not None)])
    rates = [r for r in plant.get("steer_rate_limit", ()) if r is not None]
    dwell = math.pi / min(rates) if rates else 0.0
    plan_dt = min(values["plan_dt"])
    samples = tracking.plan_samples(duration_bound(length, v_max, accel, dwell), plan_dt)
    return samples, (f"a path of up to {length:.4g} m at v_max {v_max:g} m/s and accel "
                     f"{accel:g} m/s^2" + (f" with dwells of up to {dwell:.3g} s"
                                           if dwell else "") + f", every plan_dt {plan_dt:g} s")


def case_parameters(params: ReedsShepp, start, target, plant):
    """``(p, planning time [s])``: the tracker's gains and the sampled plan."""
    return plan_parameters(params, make_plan(params, start, target, plant))


#: The type (registered under the entry point ``reeds_shepp``).
CONTROLLER = ControllerType(
    "reeds_shepp", ReedsShepp, sys.modules[__name__],
    "shortest Reeds-Shepp path (rsplan; pip install 'rsplan==1.0.10'), speed profile, "
    "rear-wheel feedback tracking",
    color="#2ca02c")
