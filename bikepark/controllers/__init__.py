"""Controllers: the interface (:mod:`.base`) and its implementations, by spec name.

``polar_bicycle`` (:mod:`.polar_bicycle`) is the paper's law. :data:`CONTROLLERS`
maps every ``controller.type`` of a spec to its :class:`~.base.ControllerType`.
Imports numpy and the plant only.
"""

from __future__ import annotations

from . import polar_bicycle
from .base import STATE_SLOTS, ControllerParams, ControllerType, Parameter
from .polar_bicycle import PolarBicycle

#: Every controller type, by the name a spec gives it.
CONTROLLERS: dict[str, ControllerType] = {
    "polar_bicycle": ControllerType(
        "polar_bicycle", PolarBicycle, polar_bicycle,
        "the paper's law (Theorem 1): polar and range-normalized coordinates, backstepping"),
}

#: The controller of a spec group that gives ``gains`` and no ``controller``.
DEFAULT_CONTROLLER = "polar_bicycle"


def controller_type(params: ControllerParams) -> ControllerType:
    """The registered type of a parameter object."""
    return CONTROLLERS[params.TYPE]


__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLER", "STATE_SLOTS", "ControllerParams",
           "ControllerType", "Parameter", "PolarBicycle", "controller_type"]
