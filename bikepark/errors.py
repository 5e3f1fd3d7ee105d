"""Exceptions raised by bikepark's library layers.

The library never imports click; the CLI turns these into ``click`` errors
(exit code 2 for bad input).
"""

from __future__ import annotations

import json
import math
import reprlib


class _Plain(reprlib.Repr):
    """:func:`short_repr`'s writer: values as a spec writes them (YAML flow style), never
    as Python reprs, truncated while they are built."""

    def repr1(self, x, level):
        if getattr(x, "ndim", None) == 0 and callable(getattr(x, "item", None)):
            x = x.item()  # a numpy scalar: its Python value
        if x is None:
            return "null"
        if isinstance(x, bool):
            return "true" if x else "false"
        if isinstance(x, float):
            return plain_number(x)
        if isinstance(x, str):
            if len(x) > self.maxstring:
                i = max(0, (self.maxstring - 3) // 2)
                x = x[:i] + "..." + x[len(x) - i:]
            return json.dumps(x)
        if isinstance(x, list | tuple | set | frozenset):
            return self._sequence(list(x) if not isinstance(x, set | frozenset)
                                  else sorted(x, key=str), level)
        if isinstance(x, dict):
            return self._mapping(x, level)
        if hasattr(x, "isoformat"):  # a YAML timestamp
            return x.isoformat()
        if callable(getattr(x, "ravel", None)) and callable(getattr(x, "tolist", None)):
            return self._sequence(x.ravel()[:self.maxlist + 1].tolist(), level)  # an array
        return super().repr1(x, level)

    def _sequence(self, items, level) -> str:
        if level <= 0:
            return "[...]"
        shown = [self.repr1(v, level - 1) for v in items[:self.maxlist]]
        if len(items) > self.maxlist:
            shown.append("...")
        return "[" + ", ".join(shown) + "]"

    def _mapping(self, mapping, level) -> str:
        if level <= 0:
            return "{...}"
        shown = [f"{self.repr1(k, level - 1) if not isinstance(k, str) else _key(k)}: "
                 f"{self.repr1(v, level - 1)}"
                 for k, v in list(mapping.items())[:self.maxdict]]
        if len(mapping) > self.maxdict:
            shown.append("...")
        return "{" + ", ".join(shown) + "}"


def _key(key: str) -> str:
    return key if key and all(c.isalnum() or c in "_.-" for c in key) and len(key) <= 40 \
        else json.dumps(key[:40])


_REPR = _Plain()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4
_REPR.maxlevel = 2


def plain_number(value: float) -> str:
    """A float as a user writes it: ``0``, ``0.1``, ``-2``, ``1e-09``, ``inf`` (whole
    numbers without ``.0``, others in Python's shortest round-trip form)."""
    if math.isfinite(value) and value == int(value) and abs(value) < 1e16:
        return str(int(value))
    return repr(value)


def short_repr(value: object) -> str:
    """``value`` for a one-line message, as a spec would write it: numbers plainly
    (``0.1, 0, -2``), ``null``, ``true``, strings in double quotes, lists as ``[a, b]``
    and mappings as ``{k: v}`` (YAML flow style), truncated while it is built (a huge or
    deeply nested value from a malformed spec costs no more than a small one)."""
    text = _REPR.repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class BikeparkError(Exception):
    """Base class of every error bikepark raises on purpose."""


class ParameterError(BikeparkError, ValueError):
    """A gain, wheelbase, horizon or step violates its rule.

    Parameters
    ----------
    name : str
        Name of the offending parameter (``"k2"``, ``"wheelbase"``, ...).
    value : object
        The value that was given.
    rule : str
        The rule it violates, e.g. ``"k2 > 1 (Theorem 1)"``.
    """

    def __init__(self, name: str, value: object, rule: str):
        self.name = name
        self.value = value
        self.rule = rule
        super().__init__(f"{name} = {short_repr(value)} violates {rule}")


class PluginError(BikeparkError):
    """A controller named by a spec cannot be used: its module or attribute is missing,
    it does not import, it breaks the controller interface, or numba cannot compile it.
    The message is one line naming the plugin, the function and the reason."""


class ExcludedSetError(BikeparkError, ValueError):
    """An initial condition lies on the excluded set ``{rho = 0}``.

    The law is undefined at ``rho = 0`` unless the car is aligned and at rest
    (already parked): a misaligned or moving car on the target must first move
    away (paper, Sec. I and Table I).
    """


class StorageError(BikeparkError):
    """The file system refused a write while results were being stored (disk full, file
    too large, I/O error): an environment failure, not bad input (``bikepark`` exits
    with code 1). What was complete before stays on disk (docs/robustness.md).

    Parameters
    ----------
    message : str
        One line: the file, the system's reason and how to go on.
    """


class OutputError(BikeparkError):
    """An output path cannot be written at all (read-only, no permission, not a
    directory, under ``/proc``, a name too long): bad input, exit code 2, found before
    any work where it can be (docs/robustness.md)."""


class SimulationError(BikeparkError, RuntimeError):
    """The integrator failed or produced non-finite values."""


def check_finite(name: str, value: object) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` naming ``name``.

    Booleans are refused (``True`` is not a gain), and so are values outside the float
    range (an integer with 400 digits).
    """
    import math

    if isinstance(value, bool):
        raise ParameterError(name, value, "must be a real number")
    try:
        value = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(name, value, "must be a real number") from None
    if not math.isfinite(value):
        raise ParameterError(name, value, "must be finite")
    return value
