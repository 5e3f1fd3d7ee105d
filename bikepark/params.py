"""Parameter records: the one declaration of every configuration field.

A :class:`Parameter` states a field's name, unit, meaning, default and rule (bounds, an
angle, may be null, an integer, where the rule comes from). From the records of a
frozen dataclass (its ``PARAMETERS``) follow:

- its validation at construction (:class:`ParameterSet`): a one-line
  :class:`~bikepark.errors.ParameterError` naming the field, the value and the rule;
- the spec's keys of its section and their checks (:mod:`bikepark.experiment.spec`:
  which keys exist, which may be given in degrees or as ``null``, the rule reported);
- its fields, written from the records where the class body declares none
  (:class:`ParameterSet`): the records are the one list of the fields;
- its numpydoc "Parameters" section, written from the records when the class docstring
  has none (:func:`numpydoc_parameters`).

``tests/test_params.py`` checks that every such dataclass has one field per record (same
names, same order, the records' defaults) and that its "Parameters" section names each
record with its unit. The records of the car are :data:`bikepark.plant.PLANT_PARAMETERS`,
of the sensing and the park tolerance in :mod:`bikepark.sim.case`, of the planner's
limits in :mod:`bikepark.planning.optimal`, of each controller in its module.
"""

from __future__ import annotations

import math
import numbers
import textwrap
from dataclasses import dataclass, fields
from typing import ClassVar

from .errors import ParameterError, check_finite

#: Value types of a record: ``"float"`` (ints are converted) or ``"int"`` (an exact
#: integer: floats are refused, the value stays an int).
KINDS = ("float", "int")


@dataclass(frozen=True)
class Parameter:
    """One parameter: name, unit, meaning, default and rule.

    Parameters
    ----------
    name : str
        The field (and spec key).
    unit : str
        Its unit, e.g. ``"m/s^2"`` (``"-"``: none).
    doc : str
        What it means, with the equation label where there is one.
    default : float or None
        The value when none is given; None: required, unless ``nullable``.
    greater_than, at_least, less_than, at_most : float or None
        The rule: ``value > greater_than``, ``value >= at_least``, ``value < less_than``,
        ``value <= at_most``.
    angle : bool
        An angle [rad]: a spec may give it as ``{degrees: ...}``.
    source : str
        Where the rule comes from (``"Theorem 1"``, an equation label).
    integer : bool
        A whole number (a float that is one).
    nullable : bool
        None is a value: an absent limit ("none"; ``null`` in a spec). With ``default``
        None the parameter is then optional and absent by default.
    label : str
        How the rule names the parameter (default ``name``), e.g. ``"noise std"``.
    kind : {"float", "int"}
        ``"int"``: an exact integer (a seed), refused as a float and kept an int.
    """

    name: str
    unit: str
    doc: str
    default: float | None = None
    greater_than: float | None = None
    at_least: float | None = None
    less_than: float | None = None
    angle: bool = False
    source: str = ""
    integer: bool = False
    nullable: bool = False
    label: str = ""
    kind: str = "float"
    at_most: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:  # pragma: no cover (a programming error)
            raise TypeError(f"Parameter {self.name}: kind {self.kind!r} not in {KINDS}")

    @property
    def required(self) -> bool:
        """No default and no "none": the value must be given."""
        return self.default is None and not self.nullable

    def rule(self, degrees: bool = False, null: str = "none") -> str:
        """The rule in words, e.g. ``"k2 > 1 (Theorem 1)"``.

        Parameters
        ----------
        degrees : bool
            Bounds of an angle in degrees (what a spec writes), else in radians.
        null : str
            What "no value" is called (``"null for none"`` in a spec).
        """
        name = self.label or self.name
        bounds = ((">", self.greater_than), (">=", self.at_least), ("<", self.less_than),
                  ("<=", self.at_most))
        if self.kind == "int" and self.greater_than is None and None not in (
                self.at_least, self.less_than):  # e.g. "seed an integer in [0, 2**63)"
            parts = [f"{name} an integer in [{self._bound_text(self.at_least, degrees)}, "
                     f"{self._bound_text(self.less_than, degrees)})"]
            bounds = ()
        else:
            parts = [f"{name} an integer"] if self.kind == "int" else []
        for op, bound in bounds:
            if bound is not None:
                parts.append(f"{name} {op} {self._bound_text(bound, degrees)}")
        if self.integer:
            parts.append(f"{name} an integer")
        text = " and ".join(parts) or f"{name} finite"
        extras = ([self.source] if self.source else []) + \
            ([f"or {null}"] if self.nullable else [])
        return f"{text} ({'; '.join(extras)})" if extras else text

    def _bound_text(self, bound: float, degrees: bool) -> str:
        if bound == 0:
            return "0"
        if self.kind == "int" and bound >= 2**16 and math.log2(bound).is_integer():
            return f"2**{int(math.log2(bound))}"
        if self.angle and degrees:
            return f"{math.degrees(bound):g} degrees"
        if self.angle:
            for n in range(1, 13):
                m = bound / math.pi * n
                if abs(m - round(m)) < 1e-12:
                    m = round(m)
                    head = "pi" if m == 1 else f"{m}pi"
                    return head if n == 1 else f"{head}/{n}"
        return f"{bound:g}"

    def check(self, value, where: str = ""):
        """``value`` as a float (an int for ``kind="int"``; None where ``nullable``), or a
        :class:`ParameterError` naming ``where + name`` and the rule."""
        name = where + self.name
        if value is None and self.nullable:
            return None
        if self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise ParameterError(name, value, self.rule())
            value = int(value)
        else:
            value = check_finite(name, value)
        ok = ((self.greater_than is None or value > self.greater_than)
              and (self.at_least is None or value >= self.at_least)
              and (self.less_than is None or value < self.less_than)
              and (self.at_most is None or value <= self.at_most)
              and (not self.integer or value == round(value)))
        if not ok:
            raise ParameterError(name, value, self.rule())
        return value if self.kind == "int" else value + 0.0

    def type_text(self) -> str:
        """The numpydoc type: ``float``, ``int``, ``float or None``."""
        return self.kind + (" or None" if self.nullable else "")


def by_name(records) -> dict[str, Parameter]:
    """``{name: record}`` of a sequence of records."""
    return {p.name: p for p in records}


def numpydoc_parameters(records, indent: int = 4, width: int = 88) -> str:
    """The numpydoc "Parameters" section of ``records``: each name, type, meaning,
    unit, rule and default."""
    pad = " " * indent
    lines = [f"{pad}Parameters", f"{pad}----------"]
    for p in records:
        lines.append(f"{pad}{p.name} : {p.type_text()}")
        doc = p.doc[:1].upper() + p.doc[1:]
        if p.required:
            default = "required"
        elif p.default is None:
            default = "default none"
        else:
            default = f"default {p.default:g}"
            if p.angle:
                default += f" ({math.degrees(p.default):g} degrees)"
        text = f"{doc} [{p.unit}]; {p.rule()}; {default}."
        lines += textwrap.wrap(text, width=width, initial_indent=pad * 2,
                               subsequent_indent=pad * 2, break_on_hyphens=False)
    return "\n".join(lines) + "\n"


def with_parameters_section(doc: str, records) -> str:
    """``doc`` with the "Parameters" section of ``records`` before its first numpydoc
    section (``Raises``, ``Notes``...) or at its end."""
    lines = doc.rstrip().split("\n")
    at = next((k - 1 for k in range(1, len(lines))
               if set(lines[k].strip()) == {"-"} and lines[k - 1].strip()), len(lines))
    head = "\n".join(lines[:at]).rstrip()
    tail = "\n".join(lines[at:])
    section = numpydoc_parameters(records)
    return f"{head}\n\n{section}" + (f"\n{tail}\n    " if tail else "    ")


def declare_fields(cls: type) -> None:
    """Write the fields of ``cls`` from its ``PARAMETERS`` into its class body, for
    ``@dataclass`` to read: for each record that neither the body nor a dataclass base
    declares, an annotation (:meth:`Parameter.type_text`) and, where
    ``cls.FIELD_DEFAULTS``, the record's default as the field's (none for a required
    record). :class:`ParameterSet` calls it for each subclass, before the decorator
    runs."""
    own = cls.__dict__.get("__annotations__", {})
    inherited = getattr(cls, "__dataclass_fields__", {})
    annotations = dict(own)
    for p in cls.PARAMETERS:
        if p.name in own or p.name in inherited:
            continue
        annotations[p.name] = p.type_text().replace(" or None", " | None")
        if cls.FIELD_DEFAULTS and not p.required:
            setattr(cls, p.name, p.default)
    cls.__annotations__ = annotations


#: The ParameterSet classes whose fields were found equal to their records.
_MATCHED: set[type] = set()


class ParameterSet:
    """Base of the frozen dataclasses declared by records: one field per entry of
    ``PARAMETERS`` (same names, same order), each checked at construction.

    A subclass states its records and is decorated ``@dataclass(frozen=True)``; its
    fields are written from the records (:func:`declare_fields`) for every record that
    neither the class body nor a dataclass base declares, so a class that declares none
    has them all, in the records' order, typed by :meth:`Parameter.type_text`. A class
    may still declare its fields itself (a plugin written against the documented
    interface); they are then checked against the records at the first construction.
    A subclass whose docstring has no "Parameters" section gets one written from its
    records (:func:`numpydoc_parameters`).
    """

    PARAMETERS: ClassVar[tuple[Parameter, ...]] = ()
    #: Prefix of the names in errors (``"park_tolerance."`` names
    #: ``"park_tolerance.rho"``).
    ERROR_PREFIX: ClassVar[str] = ""
    #: The written fields take their records' defaults (None for an absent limit), so the
    #: dataclass can be made with the required values alone.
    FIELD_DEFAULTS: ClassVar[bool] = True

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        declare_fields(cls)
        doc = cls.__dict__.get("__doc__")
        if doc and cls.PARAMETERS and "Parameters\n" not in doc:
            cls.__doc__ = with_parameters_section(doc, cls.PARAMETERS)

    def __post_init__(self) -> None:
        cls = type(self)
        if cls not in _MATCHED:  # once per class: the fields are the records
            names = tuple(f.name for f in fields(self))
            expected = tuple(p.name for p in self.PARAMETERS)
            if names != expected:  # pragma: no cover (a programming error in a subclass)
                raise TypeError(f"{cls.__name__}: fields {names} != PARAMETERS {expected}")
            _MATCHED.add(cls)
        prefix = self.ERROR_PREFIX
        for p in self.PARAMETERS:
            object.__setattr__(self, p.name, p.check(getattr(self, p.name), prefix))

    def canonical(self) -> dict:
        """Every parameter by name (None for an absent limit)."""
        return {p.name: getattr(self, p.name) for p in self.PARAMETERS}


__all__ = ["KINDS", "Parameter", "ParameterSet", "by_name", "declare_fields",
           "numpydoc_parameters", "with_parameters_section"]
