"""Frame times of a clip and the round numbers of its scale bars and gauges: pure
functions of :mod:`bikepark.plotting.animation` (no matplotlib)."""

from __future__ import annotations

import math

import numpy as np


def frame_count(t_max: float, fps: float, speed: float) -> int:
    """Frames of a clip of ``t_max`` [s] (:func:`frame_times`): ``ceil(t_max fps /
    speed) + 1``, counted without allocating (an absurd count is returned as
    ``2**62``, for the caller to refuse)."""
    n = t_max * fps / speed
    if not n < 2.0 ** 62:
        return 2 ** 62
    return math.ceil(n - 1e-9) + 1


def frame_times(t_max: float, fps: float, speed: float) -> np.ndarray:
    """Simulated times of the frames, ``t_k = k speed / fps`` [s], and a last frame at
    ``t_max`` exactly, so the clip always ends on the end of the run.

    Parameters
    ----------
    t_max : float
        Longest trajectory drawn [s].
    fps : float
        Frames per second of the clip [1/s].
    speed : float
        Simulated seconds per second of clip [-].

    Returns
    -------
    ndarray, shape (ceil(t_max fps / speed) + 1,)
        Increasing; the last is ``t_max``.
    """
    times = np.arange(frame_count(t_max, fps, speed)) * speed / fps
    times[-1] = t_max
    return times


def nice_above(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 times a power of ten that is >= ``value`` (> 0)."""
    if not value > 0 or not math.isfinite(value):
        return 1.0
    p = 10.0 ** math.floor(math.log10(value))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * p >= value * (1 - 1e-12):
            return m * p
    return 10.0 * p


def nice_below(value: float) -> float:
    """The largest of 1, 2, 5 times a power of ten that is <= ``value`` (> 0)."""
    p = 10.0 ** math.floor(math.log10(value))
    for m in (5.0, 2.0, 1.0):
        if m * p <= value * (1 + 1e-12):
            return m * p
    return p


__all__ = ["frame_count", "frame_times", "nice_above", "nice_below"]
