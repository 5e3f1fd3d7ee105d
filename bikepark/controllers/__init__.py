"""Controllers: the interface (:mod:`.base`) and its implementations, by spec name.

``polar_bicycle`` (:mod:`.polar_bicycle`) is the paper's law. :data:`CONTROLLERS`
maps every ``controller.type`` of a spec to its :class:`~.base.ControllerType`.
Imports numpy and the plant only.
"""

from __future__ import annotations

from . import aicardi, optimal, polar_bicycle, reeds_shepp
from .aicardi import Aicardi
from .base import STATE_SLOTS, ControllerParams, ControllerType, Parameter
from .optimal import Optimal
from .polar_bicycle import PolarBicycle
from .reeds_shepp import ReedsShepp

#: Every controller type, by the name a spec gives it.
CONTROLLERS: dict[str, ControllerType] = {
    "polar_bicycle": ControllerType(
        "polar_bicycle", PolarBicycle, polar_bicycle,
        "the paper's law (Theorem 1): polar and range-normalized coordinates, backstepping"),
    "aicardi": ControllerType(
        "aicardi", Aicardi, aicardi,
        "Aicardi et al. 1995: the unicycle's polar law, steering atan(L omega / v), speed "
        "loop"),
    "reeds_shepp": ControllerType(
        "reeds_shepp", ReedsShepp, reeds_shepp,
        "shortest Reeds-Shepp path (rsplan; pip install 'rsplan==1.0.10'), speed profile, "
        "rear-wheel feedback tracking"),
    "optimal": ControllerType(
        "optimal", Optimal, optimal,
        "time-optimal plan under the plant's limits (CasADi + IPOPT; pip install "
        "'bikepark[optimal]'), rear-wheel feedback tracking"),
}

#: The controller of a spec group that gives ``gains`` and no ``controller``.
DEFAULT_CONTROLLER = "polar_bicycle"


def describe() -> str:
    """Every controller type, its parameters, units, defaults and rules, as text (what
    ``bikepark controllers`` prints)."""
    import math

    lines = []
    for name, ctype in CONTROLLERS.items():
        lines.append(f"{name}: {ctype.summary}")
        if name == DEFAULT_CONTROLLER:
            lines.append("  (also a group's 'gains: {k1, k2, k3, k4}' without 'controller')")
        for p in ctype.parameters:
            if p.name == "wheelbase":
                default = "the spec's wheelbase"
            elif p.required:
                default = "required"
            elif p.angle:
                default = f"{p.default:g} ({math.degrees(p.default):g} degrees)"
            else:
                default = f"{p.default:g}"
            lines.append(f"  {p.name:<14} [{p.unit}]  default {default}; {p.rule()}: {p.doc}")
    return "\n".join(lines)


def controller_type(params: ControllerParams) -> ControllerType:
    """The registered type of a parameter object."""
    return CONTROLLERS[params.TYPE]


__all__ = ["CONTROLLERS", "Aicardi", "DEFAULT_CONTROLLER", "STATE_SLOTS", "ControllerParams",
           "ControllerType", "Optimal", "Parameter", "PolarBicycle", "ReedsShepp",
           "controller_type", "describe"]
