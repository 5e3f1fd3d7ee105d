"""The controller interface: validated parameters and four functions of the closed loop.

A controller type is a module of scalar functions in python-control's
``(t, x, u, params)`` style, plus a frozen dataclass of its parameters:

``initial_state(meas, target, p) -> xc``
    The controller's own state at ``t = 0`` from the first measurement.
``update(t, xc, meas, target, p) -> xc``
    The discrete update at a sampling instant (sampled-data control).
``derivative(t, xc, meas, target, p) -> dxc``
    ``d xc / dt`` under continuous control.
``output(t, xc, meas, target, p) -> (a, phi)``
    The commanded acceleration [m/s^2] and steering angle [rad].
``lyapunov(rho, delta, gamma, v, p) -> V``
    The controller's CLF at a polar state (NaN for a controller without one): the
    ``V`` column of a trajectory.
``case_parameters(params, start, target, plant) -> (p, seconds)`` (optional)
    A controller that needs per-case data (a planner: ``reeds_shepp``) builds its own
    ``p`` here, in Python, once per case before the simulation, and returns it with the
    wall time it took (the ``plan_time`` metric). Without it ``p`` is
    :meth:`ControllerParams.as_array`.
``plan_bound(values, plant, distance) -> (samples, text)`` (optional)
    A planner bounds the samples of its plans before any is made, for every parameter
    value of ``values`` (``{parameter: values}``) and plant field value of ``plant``
    from starts at most ``distance`` [m] from the target, and says in words what it
    assumed; spec validation refuses a bound above the limit (docs/robustness.md).
``check_available()`` (optional)
    Raises a one-line :class:`~bikepark.errors.BikeparkError` when an optional package
    the type needs is not installed (spec validation calls it).

with ``meas = (x, y, theta, v)`` the measured pose and speed [m, m, rad, m/s],
``target = (x*, y*, theta*)`` [m, m, rad], ``xc`` a tuple of :data:`STATE_SLOTS`
floats (the controller's ``N_STATES`` first, zeros after) and ``p`` a 1-D float
array: the parameters in the order of the dataclass (:meth:`ControllerParams.as_array`),
or what the controller's ``case_parameters`` builds (below; an engine may pad ``p``
with zeros at the end). The functions are scalar, allocation-free
Python that numba compiles from the same bytecode
(:mod:`bikepark.sim.engines.numba`), so a controller is written once.

A controller that has a control Lyapunov function with a guaranteed rate (the
paper's law: Theorem 1) says so with :attr:`ControllerParams.lam`; only then does
a run get Theorem 1's columns. ``docs/architecture.md`` shows how to add one.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from types import ModuleType
from typing import ClassVar

import numpy as np

from ..errors import ParameterError
from ..params import Parameter, ParameterSet

#: Length of every controller state tuple ``xc`` (unused slots stay 0).
STATE_SLOTS = 4

#: The controller's model of the car's wheelbase, a parameter of every controller that
#: does not name it otherwise.
WHEELBASE = Parameter("wheelbase", "m", "the controller's wheelbase L (the plant may differ)",
                      greater_than=0.0)


class ControllerParams(ParameterSet):
    """Base of the frozen parameter dataclasses: validation, canonical form, array form.

    Subclasses are ``@dataclass(frozen=True)`` with one float field per entry of
    ``PARAMETERS`` (:class:`~bikepark.params.Parameter` records; same names, same order;
    one of them is ``wheelbase``, the controller's model of the car's L [m]) and set
    ``TYPE`` (the spec's ``controller.type``). Each field is checked against its record
    at construction (:class:`~bikepark.params.ParameterSet`); a subclass whose docstring
    has no "Parameters" section gets one written from the records.
    """

    TYPE: ClassVar[str] = ""
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = ()

    @property
    def lam(self) -> float | None:
        """Guaranteed rate lambda of the controller's CLF [1/s], or None if it has none."""
        return None

    def canonical(self) -> dict:
        """``{"type": TYPE, parameter: value, ...}``: hashed into ``case_id``."""
        return {"type": self.TYPE, **{p.name: getattr(self, p.name) for p in self.PARAMETERS}}

    def as_array(self) -> np.ndarray:
        """The parameters as floats, in ``PARAMETERS`` order (the ``p`` of the functions)."""
        return np.array([getattr(self, p.name) for p in self.PARAMETERS], dtype=float)

    def label(self) -> str:
        """Short text for legends, e.g. ``"polar_bicycle k = (0.6, 1.4, 1, 2)"``."""
        values = ", ".join(f"{getattr(self, p.name):g}" for p in self.PARAMETERS
                           if p.name != "wheelbase")
        return f"{self.TYPE} ({values})"


@dataclass(frozen=True)
class ControllerType:
    """A registered controller: its name, parameters and functions.

    Attributes
    ----------
    name : str
        The spec's ``controller.type``.
    params : type
        The :class:`ControllerParams` dataclass.
    functions : module
        Defines ``N_STATES``, ``STATE_NAMES``, ``initial_state``, ``update``,
        ``derivative`` and ``output`` (see the module docstring).
    summary : str
        One line for ``bikepark controllers``.
    """

    name: str
    params: type
    functions: ModuleType
    summary: str

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self.params.PARAMETERS

    def case_parameters(self, params: ControllerParams, start, target, plant, scene=None,
                        body=None) -> tuple[np.ndarray, float]:
        """``(p, seconds)`` of one case: the functions' ``case_parameters`` hook (a
        planner's per-case data and the wall time it took), else
        ``(params.as_array(), 0.0)``.

        Parameters
        ----------
        params : ControllerParams
        start : tuple of float
            ``(x0, y0, theta0, v0)`` [m, m, rad, m/s].
        target : tuple of float
            ``(x*, y*, theta*)`` [m, m, rad].
        plant : bikepark.plant.Plant
            The car (its limits, for a planner).
        scene : bikepark.plant.scene.Scene, optional
            The obstacles and the curb (world frame), passed to a hook that takes
            ``scene`` and ``body`` (a planner that knows the scene); the others never
            see it.
        body : bikepark.plant.body.Body, optional
            The car's body, with ``scene``.
        """
        hook = getattr(self.functions, "case_parameters", None)
        if hook is None:
            return params.as_array(), 0.0
        extra = {}
        if scene is not None and "scene" in inspect.signature(hook).parameters:
            extra = {"scene": scene, "body": body}
        p, seconds = hook(params, tuple(start), tuple(target), plant, **extra)
        return np.ascontiguousarray(p, dtype=float), float(seconds)

    def plan_bound(self, values: dict, plant: dict, distance: float):
        """``(samples, text)``: the functions' ``plan_bound`` hook (an upper bound of the
        samples of every plan of these values, and what it assumed, in words), else
        None (a controller that does not plan)."""
        hook = getattr(self.functions, "plan_bound", None)
        return None if hook is None else hook(values, plant, distance)

    def check_available(self) -> None:
        """The functions' ``check_available`` hook: a one-line
        :class:`~bikepark.errors.BikeparkError` when an optional package the type needs
        (CasADi for ``optimal``) is missing; nothing for a type that needs none."""
        hook = getattr(self.functions, "check_available", None)
        if hook is not None:
            hook()

    def make(self, **values) -> ControllerParams:
        """Parameters from keyword values, defaults filled in; unknown names are errors."""
        known = {p.name: p for p in self.parameters}
        for name in values:
            if name not in known:
                raise ParameterError(name, values[name],
                                     f"a parameter of {self.name} ({', '.join(known)})")
        args = {}
        for p in self.parameters:
            if p.name in values:
                args[p.name] = values[p.name]
            elif p.required:
                raise ParameterError(p.name, None, f"required by {self.name}")
            else:
                args[p.name] = p.default
        return self.params(**args)


def unwrap_to(angle, reference):
    """``angle + 2 pi n`` nearest to ``reference`` [rad] (continuous angles from samples)."""
    two_pi = 2.0 * math.pi
    return angle + two_pi * np.rint((reference - angle) / two_pi)
