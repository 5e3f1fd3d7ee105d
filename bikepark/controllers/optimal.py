"""The controller ``optimal``: a time-optimal plan under the case's plant limits
(:func:`bikepark.planning.optimal.plan_optimal`, CasADi and IPOPT) tracked with rear-wheel
feedback (:mod:`.tracking`). ``docs/controllers.md``, "optimal".

The plan is solved once per case, in Python, before the simulation
(:func:`case_parameters`), and tracked open-loop in time (no receding horizon: the
tracker corrects the deviations; replanning every sample would cost a solve, 0.1 to 1 s,
per sample). The planner's limits (eq. opt_limits) are the plant's, times
``limit_factor`` (< 1 leaves the tracker steering and braking authority); where the plant
has none, ``default_steer`` and ``accel`` stand in, and the speed is at most ``v_max``
(the same envelope as ``reeds_shepp``'s defaults, so the two compare under one car).
The plan starts with straight wheels (``phi_start = 0``, the plant's initial steering).

A solver failure is an outcome of the case, not a crash of the batch: the case's plan
is then to stay at rest at the start, so the car does not move and the case ends
``not_parked``; the solve time still counts in ``plan_time``.
"""

from __future__ import annotations

import dataclasses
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
    replace(tracking.V_MAX, doc=tracking.V_MAX.doc + " (eq. opt_limits)"),
    replace(tracking.ACCEL, doc="acceleration limit of the plan, at most limit_factor times the "
            "plant's accel_limit (eq. opt_limits)"),
    replace(tracking.DEFAULT_STEER, doc=tracking.DEFAULT_STEER.doc + " (eq. opt_limits)"),
    Parameter("limit_factor", "-", "the plan's steering, steering-rate and acceleration "
              "limits over the plant's, at most 1 (eq. opt_limits)", default=0.9,
              greater_than=0.0, at_most=1.0),
    Parameter("energy_weight", "s^4/m^2", "weight w of the cost T + w integral a^2 dt "
              "(eq. ocp_cost, docs/optimal.md)", default=0.0, at_least=0.0),
    Parameter("n_intervals", "-", "shooting intervals of the refined solve (an integer; "
              "the warm-started solves use half as many, at least 10)", default=60.0,
              at_least=10.0, less_than=1001.0, integer=True),
    tracking.PLAN_DT,
)


@dataclass(frozen=True)
class Optimal(PlannerParams):
    """Parameters of ``optimal`` (``docs/controllers.md``, "optimal")."""

    TYPE: ClassVar[str] = "optimal"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = PARAMETERS

    def limits(self, plant):
        """The planner's :class:`~bikepark.planning.optimal.Limits` for ``plant``
        (eq. opt_limits): ``f`` = ``limit_factor`` times the plant's steering, steering
        rate and acceleration limits (``default_steer``, none, ``accel`` where it has
        none), the acceleration at most ``accel``, the speed at most ``v_max``."""
        from ..planning.optimal import Limits

        return Limits.from_plant(plant, factor=self.limit_factor, wheelbase=self.wheelbase,
                                 default_steer=self.default_steer, accel=self.accel,
                                 speed_limit=self.v_max)


def check_available() -> None:
    """:class:`~bikepark.planning.optimal.MissingDependencyError` (one line) unless
    CasADi and rsplan import."""
    from ..planning import optimal

    optimal.check_available()


def make_plan(params: Optimal, start, target, plant, scene=None, body=None):
    """The case's plan as a :class:`bikepark.planning.Plan` (``status`` the solver's;
    a failed solve is a plan that stays at rest at the start): with a ``scene``
    (:class:`bikepark.plant.scene.Scene`, world frame) and the car's ``body``
    (:class:`bikepark.plant.body.Body`), one that keeps the body out of the scene
    (``docs/optimal.md``, "parking in a scene")."""
    from ..planning import optimal

    n = int(params.n_intervals)
    limits = params.limits(plant)
    v0 = float(start[3]) if len(start) > 3 else 0.0
    if abs(v0) > limits.speed_limit:  # a start faster than v_max: the plan may keep it
        limits = dataclasses.replace(limits, speed_limit=abs(v0))
    solution = optimal.plan_optimal((*start[:3], v0), target, limits=limits,
                                    energy_weight=params.energy_weight,
                                    n_coarse=max(10, n // 2), n_fine=n, scene=scene,
                                    body=body)
    return optimal.as_plan(solution, params.plan_dt)


def plan_bound(values: dict, plant: dict, distance: float) -> tuple[float, str]:
    """An upper bound of the samples of every plan of parameters taking any of
    ``values`` (``{parameter: values}``), and in words what it assumed: a plan lasts at
    most :data:`bikepark.planning.optimal.MAX_DURATION` (the problem's bound on T), and
    is resampled every ``plan_dt``. Nothing is solved (spec validation calls this)."""
    from ..planning.optimal import MAX_DURATION

    plan_dt = min(values["plan_dt"])
    return (tracking.plan_samples(MAX_DURATION, plan_dt),
            f"a plan of up to {MAX_DURATION:g} s every plan_dt {plan_dt:g} s")


def case_parameters(params: Optimal, start, target, plant, scene=None, body=None):
    """``(p, planning time [s])``: the tracker's gains and the sampled plan (in the
    ``scene`` with the car's ``body``, if given: :func:`make_plan`)."""
    return plan_parameters(params, make_plan(params, start, target, plant, scene, body))


#: The type (registered under the entry point ``optimal``).
CONTROLLER = ControllerType(
    "optimal", Optimal, sys.modules[__name__],
    "time-optimal plan under the plant's limits (CasADi + IPOPT; pip install "
    "'bikepark[optimal]'), rear-wheel feedback tracking",
    color="#9467bd")
