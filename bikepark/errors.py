"""Exceptions raised by bikepark's library layers.

The library never imports click; the CLI turns these into ``click`` errors
(exit code 2 for bad input).
"""

from __future__ import annotations

import reprlib

_REPR = reprlib.Repr()
_REPR.maxstring = 60
_REPR.maxother = 60
_REPR.maxlong = 40
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 4
_REPR.maxlevel = 2


def short_repr(value: object) -> str:
    """``repr(value)``, truncated while it is built (a huge or deeply nested value from a
    malformed spec costs no more than a small one)."""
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
