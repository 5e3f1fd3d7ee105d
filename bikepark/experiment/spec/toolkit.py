"""The validation toolkit of every spec language: one-line errors with the file and the
key path, key checks with "did you mean", numbers, sweeps, targets, parameter records.

A spec parser makes one :class:`Context` per document and asks it for each value::

    ctx = Context("tune.yaml")
    ctx.check_keys(data, "", ("name", "tune"), required=("name",))
    k1 = ctx.sweep(data["k1"], "tune.k1")           # a tuple of floats
    limit = ctx.parameter_sweep(value, "plant.steer_limit", STEER_LIMIT_RECORD)

Every method raises :class:`SpecError`, ``<file>: <key path> = <value>: <rule>`` on one
line (a key path such as ``cases.forward.gains.k2``, :func:`join`).

A *sweep* is a number, a non-empty list of distinct numbers, ``{linspace: [start, stop,
num]}``, or (angles) ``{degrees: <sweep>}``; ``null`` where a value may be absent.
"""

from __future__ import annotations

import difflib
import json
import math
import re

from ...errors import BikeparkError, ParameterError, short_repr
from ...params import Parameter

#: Values of one ``linspace`` at most, unless a spec's ``options.max_linspace`` says
#: otherwise (docs/robustness.md).
MAX_LINSPACE = 1_000_000
#: A name (of a spec, a group): it names files and labels.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
NAME_RULE = ("must be a non-empty string of letters, digits, '_', '-', '.' (it names "
             "files and labels)")
#: The keys of a target pose.
TARGET_KEYS = ("x", "y", "theta")
_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_.\-]+$")


class SpecError(BikeparkError, ValueError):
    """A spec is malformed; the message is one line naming file, key path, value and rule."""


def hint(key, allowed) -> str:
    """``"; did you mean 'k1'?"`` for a misspelled ``key`` of ``allowed``, else ``""``."""
    close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def key_text(key) -> str:
    """A key as it appears in a key path: plain keys as they are, others quoted and
    escaped (a key with a newline or a control character stays on one line)."""
    text = str(key)
    return text if _PLAIN_KEY.match(text) else json.dumps(text)[:40]


def join(path: str, key) -> str:
    """The key path of ``key`` under ``path`` (``""``: the top level)."""
    return f"{path}.{key_text(key)}" if path else key_text(key)


def show(value) -> str:
    """A value as a message shows it, as a spec writes it (:func:`~bikepark.errors.short_repr`:
    ``0.1``, ``null``, ``[1, 2]``, strings quoted), truncated."""
    return short_repr(value)


def canonical_json(obj) -> str:
    """The JSON a spec's hash is taken of: sorted keys, no spaces, no NaN."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


class Context:
    """Validation of one document: builds one-line :class:`SpecError` messages
    ``<source>: <path> = <value>: <rule>``.

    Parameters
    ----------
    source : str
        The file name shown first in every message.
    """

    def __init__(self, source: str):
        self.source = source

    def error(self, path: str, rule: str, value=None, show_value: bool = True) -> SpecError:
        """The error of ``path`` (returned, for the caller to raise)."""
        if show_value:
            return SpecError(f"{self.source}: {path} = {show(value)}: {rule}")
        return SpecError(f"{self.source}: {path}: {rule}")

    # -- keys ---------------------------------------------------------------------

    def check_keys(self, mapping, path: str, allowed, required=()) -> None:
        """``mapping`` is a mapping of string keys among ``allowed`` (a "did you mean"
        for a misspelled one) holding every key of ``required``."""
        where = path or "top level"
        if not isinstance(mapping, dict):
            raise self.error(path or "<document>", "must be a mapping (key: value)", mapping)
        for key in mapping:
            if not isinstance(key, str):
                raise self.error(where, f"keys must be strings, found {short_repr(key)}",
                                 show_value=False)
            if key not in allowed:
                raise self.error(join(path, key), f"unknown key{hint(key, allowed)} "
                                 f"(allowed: {', '.join(allowed)})", show_value=False)
        for key in required:
            if key not in mapping:
                raise self.error(join(path, key), "missing (required)", show_value=False)

    def choice(self, value, path: str, known, what: str) -> str:
        """``value`` is one of ``known`` (``unknown <what>; did you mean ...``)."""
        if not isinstance(value, str) or value not in known:
            raise self.error(path, f"unknown {what}{hint(value, known)} (known: "
                             f"{', '.join(known)})", value)
        return value

    def name(self, value, path: str, names: str) -> str:
        """A name (:data:`NAME_RE`) of what ``names`` says, e.g. ``"the run directory"``."""
        if not isinstance(value, str) or not NAME_RE.match(value):
            raise self.error(path, f"{NAME_RULE} (it names {names})", value)
        return value

    # -- numbers ------------------------------------------------------------------

    def number(self, value, path: str) -> float:
        """A finite real number (not a boolean) as a float."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(path, "must be a number", value)
        try:
            value = float(value)
        except OverflowError:
            raise self.error(path, "must be finite (out of the float range)", value) from None
        if not math.isfinite(value):
            raise self.error(path, "must be finite", value)
        return value + 0.0

    def positive(self, value, path: str, rule: str) -> float:
        """A number > 0 (``rule`` reported otherwise, e.g. ``"horizon T > 0"``)."""
        v = self.number(value, path)
        if not v > 0:
            raise self.error(path, rule, v)
        return v

    def integer(self, value, path: str, low: int, high: int | None = None) -> int:
        """An integer ``>= low`` (and ``< high`` where given); not a float, not a bool."""
        if isinstance(value, bool) or not isinstance(value, int) or value < low \
                or (high is not None and value >= high):
            rule = (f"must be an integer >= {low}" if high is None
                    else f"an integer in [{low}, {_power_text(high)})")
            raise self.error(path, rule, value)
        return value

    # -- sweeps -------------------------------------------------------------------

    def sweep(self, value, path: str, angle: bool = False, nullable: bool = False,
              max_linspace: int = MAX_LINSPACE) -> tuple:
        """A number, a non-empty list of distinct numbers, ``{linspace: [a, b, n]}`` or
        (angles only) ``{degrees: <sweep>}``; ``null`` where ``nullable``."""
        if value is None and nullable:
            return (None,)
        if isinstance(value, dict):
            if len(value) != 1:
                raise self.error(path, "a mapping here holds exactly one key, linspace"
                                 + (" or degrees" if angle else ""), value)
            (key, arg), = value.items()
            allowed = ("linspace", "degrees") if angle else ("linspace",)
            if key not in allowed:
                raise self.error(join(path, str(key)), f"unknown key{hint(key, allowed)} "
                                 f"(allowed: {', '.join(allowed)})", show_value=False)
            if key == "degrees":
                inner = self.sweep(arg, join(path, key), nullable=nullable,
                                   max_linspace=max_linspace)
                values = tuple(None if v is None else math.radians(v) + 0.0 for v in inner)
            else:
                values = self.linspace(arg, join(path, key), max_linspace)
        elif isinstance(value, list):
            if not value:
                raise self.error(path, "empty grid: a list needs at least one value", value)
            values = tuple(None if (v is None and nullable) else self.number(v, f"{path}[{i}]")
                           for i, v in enumerate(value))
        else:
            if isinstance(value, bool) or not isinstance(value, int | float):
                rule = "must be a number, a list of numbers or {linspace: [start, stop, num]}"
                if angle:
                    rule += " or {degrees: ...}"
                if nullable:
                    rule += " or null (none)"
                raise self.error(path, rule, value)
            values = (self.number(value, path),)
        if len(set(values)) != len(values):
            raise self.error(path, "values of a sweep must be distinct (after conversion)",
                             list(values))
        return values

    def linspace(self, arg, path: str, max_linspace: int = MAX_LINSPACE) -> tuple[float, ...]:
        """``[start, stop, num]``: ``num`` evenly spaced values, ``stop`` exact."""
        if not isinstance(arg, list) or len(arg) != 3:
            raise self.error(path, "must be a list [start, stop, num]", arg)
        start = self.number(arg[0], f"{path}[0]")
        stop = self.number(arg[1], f"{path}[1]")
        num = arg[2]
        if isinstance(num, bool) or not isinstance(num, int):
            raise self.error(f"{path}[2]", "num must be an integer", num)
        if num < 1:
            raise self.error(f"{path}[2]", "empty grid: num >= 1", num)
        if num > max_linspace:
            raise self.error(f"{path}[2]", f"num <= {max_linspace} (options.max_linspace "
                             "raises the limit)", num)
        if num > 1 and start == stop:
            raise self.error(path, "start == stop with num > 1 gives repeated values", arg)
        if num == 1:
            return (start,)
        step = (stop - start) / (num - 1)
        if not math.isfinite(step):
            raise self.error(path, "stop - start must be finite", arg)
        values = [start + i * step for i in range(num - 1)] + [stop]
        return tuple(v + 0.0 for v in values)

    def single(self, value, path: str, what: str, angle: bool = False) -> float:
        """One value written as a sweep (a number, or ``{degrees: x}`` for an angle):
        ``"a <what> holds one value, not a sweep"`` otherwise."""
        values = self.sweep(value, path, angle=angle)
        if len(values) != 1:
            raise self.error(path, f"{what} holds one value, not a sweep", value)
        return values[0]

    def parameter_sweep(self, value, path: str, parameter: Parameter,
                        max_linspace: int = MAX_LINSPACE) -> tuple:
        """A sweep of the record ``parameter``: degrees where it is an angle, ``null``
        where it is nullable, every value within its rule (``must satisfy <rule>``, with
        an angle's bounds in degrees)."""
        values = self.sweep(value, path, angle=parameter.angle, nullable=parameter.nullable,
                            max_linspace=max_linspace)
        numbers = [v for v in values if v is not None]
        if parameter.kind == "float" and not parameter.integer and len(numbers) > 2:
            # a float's rule is an interval: its extremes pass exactly when every value
            # does (a million-value sweep is checked in two calls, not a million)
            try:
                parameter.check(min(numbers))
                parameter.check(max(numbers))
                return values
            except ParameterError:
                pass  # the loop below names the first value out of the rule
        for v in values:
            self.check_parameter(v, path, parameter)
        return values

    def check_parameter(self, value, path: str, parameter: Parameter):
        """``value`` within the rule of ``parameter`` (:meth:`parameter_sweep`)."""
        try:
            return parameter.check(value)
        except ParameterError:
            raise self.error(path, f"must satisfy {spec_rule(parameter)}", value) from None

    # -- composite values ---------------------------------------------------------

    def target(self, value, path: str) -> tuple[float, float, float]:
        """A target pose ``{x, y, theta}`` [m, m, rad] (``theta`` may be in degrees)."""
        self.check_keys(value, path, TARGET_KEYS, required=TARGET_KEYS)
        out = []
        for k in TARGET_KEYS:
            v = value[k]
            if k == "theta" and isinstance(v, dict):
                out.append(self.single(v, join(path, k), "a target", angle=True))
            else:
                out.append(self.number(v, join(path, k)))
        return tuple(out)


def spec_rule(parameter: Parameter) -> str:
    """The rule of a record as a spec states it: an angle's bounds in degrees, ``null``
    for an absent value."""
    return parameter.rule(degrees=True, null="null for none")


def _power_text(n: int) -> str:
    return f"2**{n.bit_length() - 1}" if n > 2**16 and n & (n - 1) == 0 else str(n)


__all__ = ["MAX_LINSPACE", "NAME_RE", "NAME_RULE", "TARGET_KEYS", "Context", "SpecError",
           "canonical_json", "hint", "join", "key_text", "show", "spec_rule"]
