"""The limits a planner plans under: the car's wheelbase, steering, steering-rate,
acceleration, jerk and speed limits, checked by the plant's own records (one rule each,
:data:`bikepark.plant.PLANT_PARAMETERS`), and built from a plant by
:meth:`Limits.from_plant` (eq. opt_limits)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ..params import Parameter, ParameterSet, by_name
from ..plant import PLANT_PARAMETERS

_PLANT = by_name(PLANT_PARAMETERS)

#: The planner's parameters: the plant's records (one rule each), the steering and
#: acceleration limits required here, and a speed limit of the plan's own.
LIMITS_PARAMETERS = (
    _PLANT["wheelbase"],
    replace(_PLANT["steer_limit"], nullable=False,
            doc="steering limit |phi| <= steer_limit; required: it sets the minimum turning "
                "radius L / tan(steer_limit) of the Reeds-Shepp warm start"),
    replace(_PLANT["accel_limit"], nullable=False,
            doc="acceleration limit |a| <= accel_limit; required: without it the minimum "
                "time is 0"),
    _PLANT["steer_rate_limit"],
    replace(_PLANT["accel_rate_limit"],
            doc="jerk bound |a_{k+1} - a_k| <= accel_rate_limit T / N between consecutive "
                "shooting intervals (eq. ocp_jerk)"),
    Parameter("speed_limit", "m/s", "speed limit |v| <= speed_limit",
              nullable=True, greater_than=0.0),
)


@dataclass(frozen=True)
class Limits(ParameterSet):
    """The car and its limits for the planner (field names as in :class:`bikepark.plant.Plant`)."""

    PARAMETERS = LIMITS_PARAMETERS

    @classmethod
    def from_plant(cls, plant, *, factor: float = 1.0, wheelbase: float | None = None,
                   default_steer: float | None = None, accel: float | None = None,
                   speed_limit: float | None = None) -> Limits:
        """The limits a planner plans under for the car ``plant`` (eq. opt_limits).

        ``factor`` times the plant's steering, steering-rate and acceleration limits
        (< 1 leaves a tracker authority); ``default_steer`` where the plant has no
        steering limit; the acceleration at most ``accel`` (``accel`` where the plant
        has no limit); the speed at most ``speed_limit``. The plant's jerk limit is not
        planned for (eq. opt_limits).

        Parameters
        ----------
        plant : bikepark.plant.Plant
        factor : float
            The plan's limits over the plant's [-].
        wheelbase : float, optional
            The planner's model of L [m] (a controller's own); default the plant's.
        default_steer : float, optional
            Steering limit where the plant has none [rad].
        accel : float, optional
            Acceleration limit of the plan [m/s^2].
        speed_limit : float, optional
            Speed limit of the plan [m/s].
        """
        steer = plant.steer_limit if plant.steer_limit is not None else default_steer
        if plant.accel_limit is None:
            accel_limit = accel
        else:
            accel_limit = factor * plant.accel_limit
            accel_limit = accel_limit if accel is None else min(accel, accel_limit)
        rate = None if plant.steer_rate_limit is None else factor * plant.steer_rate_limit
        return cls(wheelbase=plant.wheelbase if wheelbase is None else wheelbase,
                   steer_limit=None if steer is None else factor * steer,
                   accel_limit=accel_limit, steer_rate_limit=rate, speed_limit=speed_limit)

    @property
    def turning_radius(self) -> float:
        """Minimum turning radius ``L / tan(steer_limit)`` [m]."""
        return self.wheelbase / math.tan(self.steer_limit)


__all__ = ["LIMITS_PARAMETERS", "Limits"]
