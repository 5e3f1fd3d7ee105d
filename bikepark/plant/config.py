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
from dataclasses import dataclass, fields

from ..errors import ParameterError, check_finite

#: The steering angle of the bicycle lives in ``(-pi/2, pi/2)`` (eq. bicycle_cartesian).
MAX_STEER = math.pi / 2


@dataclass(frozen=True)
class Plant:
    """The true car: wheelbase and actuators (saturation, rate limit, lag, dead time).

    Parameters
    ----------
    wheelbase : float
        The car's true wheelbase L [m], > 0 (the controller has its own).
    steer_limit : float or None
        Steering saturation ``|phi| <= steer_limit`` [rad], in ``(0, pi/2)``; None: none.
    steer_rate_limit : float or None
        ``|dphi/dt| <= steer_rate_limit`` [rad/s], > 0; None: none.
    steer_lag : float
        First-order time constant of the steering actuator [s], >= 0.
    accel_limit : float or None
        ``|a| <= accel_limit`` [m/s^2], > 0; None: none.
    accel_rate_limit : float or None
        ``|da/dt| <= accel_rate_limit`` (jerk) [m/s^3], > 0; None: none.
    accel_lag : float
        First-order time constant of the drive/brake actuator [s], >= 0.
    delay : float
        Dead time from sampling to actuation [s], >= 0 (needs sampled control).
    """

    wheelbase: float
    steer_limit: float | None = None
    steer_rate_limit: float | None = None
    steer_lag: float = 0.0
    accel_limit: float | None = None
    accel_rate_limit: float | None = None
    accel_lag: float = 0.0
    delay: float = 0.0

    def __post_init__(self) -> None:
        wheelbase = check_finite("wheelbase", self.wheelbase)
        if not wheelbase > 0:
            raise ParameterError("wheelbase", wheelbase, "wheelbase L > 0")
        object.__setattr__(self, "wheelbase", wheelbase)
        for name in ("steer_limit", "steer_rate_limit", "accel_limit", "accel_rate_limit"):
            value = getattr(self, name)
            if value is None:
                continue
            value = check_finite(name, value)
            if not value > 0:
                raise ParameterError(name, value, f"{name} > 0 (or none)")
            object.__setattr__(self, name, value)
        if self.steer_limit is not None and not self.steer_limit < MAX_STEER:
            raise ParameterError("steer_limit", self.steer_limit,
                                 "steer_limit < pi/2 (90 degrees): phi lives in (-pi/2, pi/2)")
        for name in ("steer_lag", "accel_lag", "delay"):
            value = check_finite(name, getattr(self, name))
            if not value >= 0:
                raise ParameterError(name, value, f"{name} >= 0")
            object.__setattr__(self, name, value + 0.0)

    @property
    def ideal(self) -> bool:
        """No saturation, rate limit, lag or dead time: the paper's plant."""
        return (self.steer_limit is None and self.steer_rate_limit is None
                and self.accel_limit is None and self.accel_rate_limit is None
                and self.steer_lag == 0.0 and self.accel_lag == 0.0 and self.delay == 0.0)

    def canonical(self) -> dict:
        """Every field by name (``None`` for an absent limit): hashed into ``case_id``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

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
PLANT_FIELDS = tuple(f.name for f in fields(Plant))
