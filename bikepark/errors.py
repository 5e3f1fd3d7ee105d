"""Exceptions raised by bikepark's library layers.

The library never imports click; the CLI turns these into ``click`` errors
(exit code 2 for bad input).
"""

from __future__ import annotations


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
        super().__init__(f"{name} = {value!r} violates {rule}")


class ExcludedSetError(BikeparkError, ValueError):
    """An initial condition lies on the excluded set ``{rho = 0}``.

    The law is undefined at ``rho = 0`` unless the car is aligned and at rest
    (already parked): a misaligned or moving car on the target must first move
    away (paper, Sec. I and Table I).
    """


class SimulationError(BikeparkError, RuntimeError):
    """The integrator failed or produced non-finite values."""
