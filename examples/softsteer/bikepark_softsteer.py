"""``soft_steering``: the paper's law with a saturation-aware steering command.

The paper's law commands ``phi = arctan(varphi)`` (eq. steering_1), which a real car
clips at its steering limit ``phi_max``: the loop then runs open on the steering
whenever the law asks for more, and Theorem 1's argument no longer holds. A classic
answer for nonholonomic vehicles is to design the command bounded from the start
with a smooth saturation function (Jiang, Lefeber and Nijmeijer, "Saturated
stabilization and tracking of a nonholonomic mobile robot", Systems & Control
Letters 42(5), 2001, pp. 327-332). This variant keeps the law's acceleration and
replaces the hard clip by the smooth one of the same bound:

``phi = phi_max tanh(arctan(varphi) / phi_max)``

so the command never exceeds ``phi_max``, is the law's near ``phi = 0`` and bends
smoothly towards the limit. It is *not* a redesign: the law's backstepping still
assumes the steering it asked for, so nothing guarantees it parks; the study in
``experiments/plugin_variant.yaml`` measures what it does on the nominal car. It
declares no capabilities (no CLF rate, no normalized loop): bikepark runs it on the
Cartesian loop with null Theorem 1 columns.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import ClassVar

from bikepark.controllers import ControllerType, Parameter, indices
from bikepark.controllers import polar_bicycle as law

#: The law's parameters (its functions read them by position) and the bound.
PARAMETERS = (
    *law.PARAMETERS,
    Parameter("phi_max", "rad", "bound of the smooth steering saturation (the car's "
              "steering limit)", default=math.radians(35.0), greater_than=0.0,
              less_than=math.pi / 2, angle=True, source="Jiang et al. 2001"),
)
I_PHI_MAX, = indices(PARAMETERS, "phi_max")


@dataclass(frozen=True)
class SoftSteering(law.PolarBicycle):
    """Parameters of ``soft_steering``: the law's gains and wheelbase, and ``phi_max``."""

    TYPE: ClassVar[str] = "soft_steering"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = PARAMETERS

    phi_max: float


#: The controller's own states are the law's (the continuous delta, the 2 pi shift).
N_STATES, STATE_NAMES = law.N_STATES, law.STATE_NAMES
initial_state, update, derivative = law.initial_state, law.update, law.derivative
#: The V column is the law's CLF (no rate is claimed for this loop).
lyapunov = law.lyapunov


def soft_saturation(phi, phi_max):
    """``phi_max tanh(phi / phi_max)`` [rad]: ``phi`` near 0, never beyond ``phi_max``."""
    return phi_max * math.tanh(phi / phi_max)


def output(t, xc, meas, target, p):
    """``(a, phi)``: the law's acceleration, its steering angle softly saturated."""
    a, phi = law.output(t, xc, meas, target, p)
    return a, soft_saturation(phi, p[I_PHI_MAX])


#: The type, registered under the entry point ``soft_steering`` (pyproject.toml).
CONTROLLER = ControllerType(
    "soft_steering", SoftSteering, sys.modules[__name__],
    "the paper's law, steering softly saturated at phi_max (Jiang et al. 2001)")
