"""The paper's loop between the numba kernels and the chunk: its initial states and
parameters from a chunk's cases (:func:`prepare`, compiled from
:func:`bikepark.sim.case.initial_state`'s own functions) and its output columns from
normalized states (:func:`outputs`, compiled from the law's functions that the scipy
engine's outputs use). :mod:`.engine` re-exports both."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ....controllers.polar_bicycle import (
    clf,
    feedback_from_normalized,
    normalized_to_polar,
    polar_to_normalized,
    steering_angle,
)
from ....plant.bicycle import KIND_EXCLUDED, KIND_RUN, initial_polar, polar_to_cartesian
from ...case import Case
from ...trajectory import OUTPUT_COLUMNS
from .cache import compile_once
from .compiler import compiled

#: The output columns of the paper's loop (the commanded inputs are the applied ones).
NORMALIZED_OUTPUTS = tuple(c for c in OUTPUT_COLUMNS if c not in ("accel_cmd", "steer_cmd"))


def _outputs_py(states, params, target, theta_shift, ok, cols):
    """The output columns :data:`NORMALIZED_OUTPUTS` from normalized states, compiled from
    the law's own functions."""
    n_cases = states.shape[1]
    m = states.shape[2]
    for i in range(n_cases):
        if not ok[i]:
            continue
        k1, k2, k3, k4, L = params[i, 0], params[i, 1], params[i, 2], params[i, 3], params[i, 4]
        tgt = (target[i, 0], target[i, 1], target[i, 2])
        for j in range(m):
            bd = states[1, i, j]
            bz = states[2, i, j]
            bv = states[3, i, j]
            rho = np.exp(states[0, i, j])
            rho, delta, gamma, v = normalized_to_polar(rho, bd, bz, bv, k1, k2)
            x, y, theta = polar_to_cartesian(rho, delta, gamma, tgt)
            accel, varphi = feedback_from_normalized(rho, bd, bz, bv, k1, k2, k3, k4, L)
            steer = steering_angle(varphi)
            cols[0, i, j] = x
            cols[1, i, j] = y
            cols[2, i, j] = theta - theta_shift[i]
            cols[3, i, j] = v
            cols[4, i, j] = accel
            cols[5, i, j] = steer
            cols[6, i, j] = rho
            cols[7, i, j] = delta
            cols[8, i, j] = gamma
            cols[9, i, j] = clf(rho, bd, bz, bv)


_outputs_kernel = None


def outputs(states, params, target, theta_shift, ok) -> np.ndarray:
    """Output columns :data:`NORMALIZED_OUTPUTS` from normalized states, shape (10, n, m).

    Compiled from the same law functions as the scipy engine's outputs; rows with
    ``ok`` false are NaN.
    """
    global _outputs_kernel
    if _outputs_kernel is None:
        _outputs_kernel = compiled(_outputs_py, inline=False)
    ok = np.ascontiguousarray(ok, dtype=np.bool_)
    cols = np.empty((len(NORMALIZED_OUTPUTS),) + states.shape[1:])
    compile_once(_outputs_kernel, "outputs", states, np.ascontiguousarray(params),
                 np.ascontiguousarray(target), np.ascontiguousarray(theta_shift, dtype=float),
                 ok, cols)
    cols[:, ~ok] = np.nan
    return cols


def _prepare_py(start, params, target, y0, theta_shift, kind):
    """Compiled :func:`bikepark.sim.case.initial_state` over a chunk (same source:
    ``initial_polar`` and ``polar_to_normalized``); ``start`` rows are
    ``x0, y0, theta0, v0``."""
    for i in range(start.shape[0]):
        k, rho, delta, gamma, shift = initial_polar(
            start[i, 0], start[i, 1], start[i, 2], start[i, 3],
            (target[i, 0], target[i, 1], target[i, 2]))
        kind[i] = k
        if k != KIND_EXCLUDED:
            theta_shift[i] = shift
        if k == KIND_RUN:
            _, bd, bz, bv = polar_to_normalized(rho, delta, gamma, start[i, 3], params[i, 0],
                                                params[i, 1])
            y0[i, 0] = math.log(rho)
            y0[i, 1] = bd
            y0[i, 2] = bz
            y0[i, 3] = bv


_prepare_kernel = None


def prepare(cases: Sequence[Case]):
    """Initial states and parameters of a chunk of paper's-loop cases, for the kernels.

    Returns
    -------
    y0 : ndarray, shape (n, 4)
        ``ln rho0, bar_delta0, bar_z0, bar_v0`` (NaN for parked/excluded cases).
    params : ndarray, shape (n, 5)
        ``k1, k2, k3, k4, L``.
    target : ndarray, shape (n, 3)
    theta_shift : ndarray, shape (n,)
    kind : ndarray of int64, shape (n,)
        :data:`bikepark.plant.bicycle.KIND_RUN`, ``KIND_PARKED`` or ``KIND_EXCLUDED``.
    """
    global _prepare_kernel
    if _prepare_kernel is None:
        _prepare_kernel = compiled(_prepare_py, inline=False)
    n = len(cases)
    y0 = np.full((n, 4), np.nan)
    start = np.array([(c.x0, c.y0, c.theta0, c.v0) for c in cases], dtype=float).reshape(n, 4)
    params = np.array([c.controller.as_array() for c in cases], dtype=float).reshape(n, -1)
    target = np.array([c.target for c in cases], dtype=float).reshape(n, 3)
    theta_shift = np.zeros(n)
    kind = np.zeros(n, dtype=np.int64)
    if n:
        compile_once(_prepare_kernel, "prepare", start, params, target, y0, theta_shift, kind)
    return y0, params, target, theta_shift, kind


__all__ = ["NORMALIZED_OUTPUTS", "outputs", "prepare"]
