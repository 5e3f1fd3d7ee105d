"""Planners: open-loop, time-parameterized plans from a start to a goal pose.

A planner returns sampled states and inputs of the kinematic bicycle (eq.
bicycle_cartesian) from a start to a parked target. :class:`~.base.Plan` holds sampled
arrays ``t, x, y, theta, v, accel, kappa`` with signed speed, its cusps, its length and the
time it took; the ``reeds_shepp`` controller (:mod:`bikepark.controllers.reeds_shepp`)
tracks any such plan. :mod:`.reeds_shepp` plans the shortest Reeds-Shepp path (``rsplan``)
under a speed profile; :mod:`.optimal` solves a time-optimal problem with CasADi and IPOPT
(``docs/optimal.md``) under :class:`~.limits.Limits`, from the warm starts of
:mod:`.warm_start`, in a scene too (the transcribed problem :mod:`.transcription`, its
scene part :mod:`.scene_nlp`); :mod:`.parking` has the closed-form one-move minimum
slot and the multi-move path into a slot that warm-starts it. Numerical core: imports
numpy and the plant only (``rsplan`` and ``casadi`` lazily).
"""

from .base import Plan

__all__ = ["Plan"]
