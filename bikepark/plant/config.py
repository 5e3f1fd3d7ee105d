"""The car a case drives: its true wheelbase and its actuator chain.

:class:`Plant` is the plant half of a case (the controller half lives in
:mod:`bikepark.controllers`). The ideal plant of the paper is ``Plant(wheelbase)``:
no limits, no lags, no dead time. Every field is checked at construction, with a
:class:`~bikepark.errors.ParameterError` naming the field, the value and the rule.
The semantics of the actuator chain are in ``docs/realism.md`` and in
:mod:`bikepark.plant.actuators`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import Parameter, ParameterSet

#: The steering angle of the bicycle lives in ``(-pi/2, pi/2)`` (eq. bicycle_cartesian).
MAX_STEER = math.pi / 2

#: The car's parameters: the fields of :class:`Plant` and the keys of a spec's ``plant``
#: section, with their units, defaults and rules (docs/realism.md: their semantics).
PLANT_PARAMETERS = (
    Parameter("wheelbase", "m", "the car's true wheelbase L (the controller has its own)",
              greater_than=0.0),
    Parameter("steer_limit", "rad", "steering saturation |phi| <= steer_limit",
              nullable=True, greater_than=0.0, less_than=MAX_STEER, angle=True,
              source="eq. bicycle_cartesian"),
    Parameter("steer_rate_limit", "rad/s", "steering rate limit |dphi/dt| <= steer_rate_limit",
              nullable=True, greater_than=0.0, angle=True),
    Parameter("steer_lag", "s", "first-order time constant of the steering actuator",
              default=0.0, at_least=0.0),
    Parameter("accel_limit", "m/s^2", "acceleration saturation |a| <= accel_limit",
              nullable=True, greater_than=0.0),
    Parameter("accel_rate_limit", "m/s^3", "jerk limit |da/dt| <= accel_rate_limit",
              nullable=True, greater_than=0.0),
    Parameter("accel_lag", "s", "first-order time constant of the drive/brake actuator",
              default=0.0, at_least=0.0),
    Parameter("delay", "s", "dead time from sampling to actuation (needs sampled control)",
              default=0.0, at_least=0.0),
)


@dataclass(frozen=True)
class Plant(ParameterSet):
    """The true car: wheelbase and actuators (saturation, rate limit, lag, dead time)."""

    PARAMETERS = PLANT_PARAMETERS

    @property
    def ideal(self) -> bool:
        """No saturation, rate limit, lag or dead time: the paper's plant."""
        return (self.steer_limit is None and self.steer_rate_limit is None
                and self.accel_limit is None and self.accel_rate_limit is None
                and self.steer_lag == 0.0 and self.accel_lag == 0.0 and self.delay == 0.0)

    def canonical(self) -> dict:
        """Every field by name (``None`` for an absent limit): hashed into ``case_id``."""
        return super().canonical()

    def actuator_array(self) -> tuple[float, ...]:
        """``(steer_limit, steer_rate_limit, steer_lag, accel_limit, accel_rate_limit,
        accel_lag)`` with ``inf`` for an absent limit: the layout of
        :mod:`bikepark.plant.actuators` [rad, rad/s, s, m/s^2, m/s^3, s]."""
        inf = math.inf

        def lim(v):
            return inf if v is None else v

        return (lim(self.steer_limit), lim(self.steer_rate_limit), self.steer_lag,
                lim(self.accel_limit), lim(self.accel_rate_limit), self.accel_lag)


#: Field names of :class:`Plant`, in order (the spec's ``plant`` keys).
PLANT_FIELDS = tuple(p.name for p in PLANT_PARAMETERS)
