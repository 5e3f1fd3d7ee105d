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

``p`` is positional; a module reads it by name through compile-time indices,
``K1, K2 = indices(PARAMETERS, "k1", "k2")`` (:func:`indices`), so a parameter
inserted into ``PARAMETERS`` moves every index with it.

What a type offers beyond these functions it declares on its :class:`ControllerType`
(its *capabilities*), and the rest of bikepark asks the type, never its name: a control
Lyapunov function with a guaranteed rate (``rate``: Theorem 1's columns), the
range-normalized closed loop (``normalized``), reference parameter sets for the tuner
(``references``), its legend label (``label``), the keys of a spec group's ``gains:``
shorthand (``shorthand``). A type that declares none runs on the Cartesian loop with
null Theorem 1 columns. ``docs/architecture.md`` shows how to add a controller to
bikepark and ``docs/plugins.md`` how to bring one from outside it.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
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
    ``TYPE`` (the spec's ``controller.type``). The fields are written from the records
    where the class declares none (:func:`~bikepark.params.declare_fields`), without
    defaults: a record with a default may come before a required one (``wheelbase``
    last), and the spec and :meth:`ControllerType.make` fill the defaults in. Each field
    is checked against its record at construction
    (:class:`~bikepark.params.ParameterSet`); a subclass whose docstring has no
    "Parameters" section gets one written from the records.
    """

    TYPE: ClassVar[str] = ""
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = ()
    FIELD_DEFAULTS: ClassVar[bool] = False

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


def indices(parameters, *names: str) -> tuple[int, ...]:
    """The positions of ``names`` in ``parameters`` (:class:`Parameter` records, the
    order of ``p``): module constants that index ``p`` by name, compiled in as integers.

    Raises
    ------
    ValueError
        If a name is not among the records.
    """
    order = [p.name for p in parameters]
    missing = [n for n in names if n not in order]
    if missing:
        raise ValueError(f"indices(): {', '.join(missing)} not among the parameters "
                         f"({', '.join(order)})")
    return tuple(order.index(n) for n in names)


#: The functions of a controller module and their positional arguments.
SIGNATURES = {"initial_state": ("meas", "target", "p"),
              "update": ("t", "xc", "meas", "target", "p"),
              "derivative": ("t", "xc", "meas", "target", "p"),
              "output": ("t", "xc", "meas", "target", "p"),
              "lyapunov": ("rho", "delta", "gamma", "v", "p")}
#: The parameters a type with the range-normalized loop has first, in this order: the
#: law's ``p`` (the engines integrate the paper's loop with them).
NORMALIZED_PARAMETERS = ("k1", "k2", "k3", "k4", "wheelbase")

#: Types by their parameter dataclass (each type registers itself when it is made, so a
#: worker that unpickles a plugin's parameters, and so imports its module, finds it).
_BY_PARAMS: dict[type, ControllerType] = {}


@dataclass(frozen=True)
class ControllerType:
    """A controller: its name, parameters and functions, and what it offers.

    Attributes
    ----------
    name : str
        Its name: ``params.TYPE``, the ``controller`` column of ``cases.parquet``, what
        ``case_id`` hashes (with the parameters).
    params : type
        The :class:`ControllerParams` dataclass (its own: one type per dataclass).
    functions : module
        Defines ``N_STATES``, ``STATE_NAMES``, ``initial_state``, ``update``,
        ``derivative``, ``output`` and ``lyapunov`` (see the module docstring).
    summary : str
        One line for ``bikepark controllers``.
    rate : callable, optional
        ``rate(params) -> lambda`` [1/s]: the type has a control Lyapunov function ``V``
        (its ``lyapunov``) with ``V(t) <= V(0) exp(-2 lambda t)`` along the closed loop
        on the ideal plant. Its runs on the normalized loop get Theorem 1's columns
        (``lam``, the certificate); None: no such guarantee (null columns).
    normalized : bool
        The type's closed loop on the ideal plant under continuous control is the
        paper's, with ``p`` starting ``k1, k2, k3, k4, wheelbase``
        (:data:`NORMALIZED_PARAMETERS`): the engines integrate it in range-normalized
        coordinates (the ``normalized`` loop, ``docs/numerics.md``).
    references : tuple of (str, dict)
        Named parameter sets (``{parameter: value}``, the rest fixed by the tune) the
        tuner compares its winner with.
    label : str
        A format string of the parameters for legends, e.g.
        ``"k = ({k1:g}, {k2:g}, {k3:g}, {k4:g})"``; empty: the name.
    shorthand : tuple of str
        The keys of a spec group's ``gains:`` (given instead of ``controller:``): all
        of them, required. Empty: the type has no shorthand.
    color : str, optional
        Its colour in comparison figures (a matplotlib colour; None: the style's cycle).
    """

    name: str
    params: type
    functions: ModuleType
    summary: str
    rate: Callable | None = None
    normalized: bool = False
    references: tuple = ()
    label: str = ""
    shorthand: tuple[str, ...] = ()
    color: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.params, type) and issubclass(self.params, ControllerParams)):
            raise TypeError(f"ControllerType {self.name!r}: params must be a ControllerParams "
                            f"subclass, not {self.params!r}")
        if self.params.TYPE != self.name:
            raise ValueError(f"ControllerType {self.name!r}: its params' TYPE is "
                             f"{self.params.TYPE!r}; they must be equal")
        names = tuple(p.name for p in self.params.PARAMETERS)
        if self.normalized and names[:len(NORMALIZED_PARAMETERS)] != NORMALIZED_PARAMETERS:
            raise ValueError(f"ControllerType {self.name!r}: the normalized loop needs the "
                             f"parameters {', '.join(NORMALIZED_PARAMETERS)} first")
        for key in self.shorthand:
            if key not in names:
                raise ValueError(f"ControllerType {self.name!r}: shorthand key {key!r} is "
                                 "not a parameter")
        object.__setattr__(self, "references", tuple(
            (str(label), dict(values)) for label, values in dict(self.references).items()))
        for label, values in self.references:
            unknown = [k for k in values if k not in names]
            if unknown:
                raise ValueError(f"ControllerType {self.name!r}: reference set {label!r} "
                                 f"names {', '.join(unknown)}, not parameters")
        _BY_PARAMS[self.params] = self

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self.params.PARAMETERS

    def lam(self, params: ControllerParams) -> float | None:
        """The guaranteed rate of ``params`` [1/s] (``rate``), or None without one."""
        return None if self.rate is None else float(self.rate(params))

    def legend(self, values) -> str:
        """The legend text of parameter values ``values`` (a mapping, or an object with
        the parameters as attributes: a cases row): ``label`` filled in, or the name."""
        if not self.label:
            return self.name
        if not isinstance(values, dict):
            values = {p.name: getattr(values, p.name) for p in self.parameters}
        return self.label.format(**values)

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


def made_types() -> tuple[ControllerType, ...]:
    """Every :class:`ControllerType` this process has made (imported), oldest first."""
    return tuple(_BY_PARAMS.values())


def type_of(params: ControllerParams) -> ControllerType:
    """The :class:`ControllerType` of a parameter object (of its dataclass)."""
    try:
        return _BY_PARAMS[type(params)]
    except KeyError:
        raise LookupError(f"{type(params).__qualname__} (TYPE {params.TYPE!r}) belongs to "
                          "no ControllerType") from None


def unwrap_to(angle, reference):
    """``angle + 2 pi n`` nearest to ``reference`` [rad] (continuous angles from samples)."""
    two_pi = 2.0 * math.pi
    return angle + two_pi * np.rint((reference - angle) / two_pi)
