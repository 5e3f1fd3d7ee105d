"""Planners: open-loop, time-parameterized plans from a start to a goal pose.

A planner returns a :class:`~.base.Plan` (sampled arrays ``t, x, y, theta, v, a,
kappa`` with signed speed, its cusps, its length, the time it took); the
``reeds_shepp`` controller (:mod:`bikepark.controllers.reeds_shepp`) tracks any such
plan. :mod:`.reeds_shepp` plans the shortest Reeds-Shepp path (``rsplan``) under a
speed profile. Numerical core: imports numpy and the plant only (``rsplan`` lazily).
"""

from .base import Plan

__all__ = ["Plan"]
