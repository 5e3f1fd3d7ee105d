"""Per-case summary metrics of simulated trajectories (pure numpy, vectorized over cases).

Definitions (documented in ``docs/data.md``):

``t_park`` [s]
    First sample time after which, to the end of the horizon, ``rho < 1 cm``,
    ``|wrap(theta - theta*)| < 1 degree`` and ``|v| < 1 cm/s`` all hold; NaN if
    they do not hold at the last sample.
``t_rho_1cm`` [s]
    First sample time after which ``rho < 1 cm`` holds to the end; NaN if never.
``peak_abs_steer`` [rad], ``peak_abs_accel`` [m/s^2]
    Maxima of ``|phi(t)|`` and ``|a(t)|`` over the samples.
``path_length`` [m]
    Trapezoidal integral of ``|v(t)|`` over the horizon.
``cusps`` [-]
    Direction reversals: sign changes of v with hysteresis ``CUSP_HYSTERESIS``
    (v must pass from above +1 mm/s to below -1 mm/s or back), so the
    vanishing tail of a converged run does not count.
``V0`` [-]
    ``V(0)`` (eq. CLF_singular).
``bound_ratio`` [-]
    ``max_t V(t) / (V(0) exp(-2 lambda t))``, ``lambda = min(k1, k1(k2-1), k3, k4)``;
    Theorem 1 says it is at most 1. NaN when ``V(0) = 0`` (a parked start).
"""

from __future__ import annotations

import numpy as np

PARK_RHO = 0.01  # [m]
PARK_THETA = np.deg2rad(1.0)  # [rad]
PARK_V = 0.01  # [m/s]
RHO_PARKED = 0.01  # [m]
CUSP_HYSTERESIS = 1e-3  # [m/s]
#: Tolerance above 1 before a case's ``bound_ratio`` is flagged as violating Theorem 1.
BOUND_TOLERANCE = 1e-6

SUMMARY_COLUMNS = (
    "x_final", "y_final", "theta_final", "v_final", "rho_final",
    "t_park", "t_rho_1cm", "peak_abs_steer", "peak_abs_accel", "path_length", "cusps",
    "V0", "bound_ratio",
)


def _wrap(angle):
    return np.mod(angle + np.pi, 2.0 * np.pi) - np.pi


def first_time_holding(t: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """First time after which ``ok`` holds to the end, per row; NaN if not at the end.

    Parameters
    ----------
    t : ndarray, shape (n_samples,)
        Sample times [s].
    ok : ndarray of bool, shape (n_cases, n_samples)

    Returns
    -------
    ndarray, shape (n_cases,)
    """
    ok = np.asarray(ok, dtype=bool)
    n = ok.shape[1]
    # index of the last sample where ok is False, -1 if none
    rev = ok[:, ::-1]
    last_bad = np.where(rev.all(axis=1), -1, n - 1 - np.argmax(~rev, axis=1))
    first_good = last_bad + 1
    out = np.full(ok.shape[0], np.nan)
    holds = first_good < n
    out[holds] = t[first_good[holds]]
    return out


def count_cusps(v: np.ndarray, hysteresis: float = CUSP_HYSTERESIS) -> np.ndarray:
    """Direction reversals per row of ``v`` [m/s], with hysteresis [m/s]."""
    v = np.asarray(v, dtype=float)
    sign = np.where(v > hysteresis, 1, np.where(v < -hysteresis, -1, 0))
    counts = np.zeros(v.shape[0], dtype=np.int64)
    for i in range(v.shape[0]):
        s = sign[i][sign[i] != 0]
        counts[i] = int(np.count_nonzero(s[1:] != s[:-1])) if s.size else 0
    return counts


def bound_ratio(t: np.ndarray, V: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """``max_t V(t) / (V(0) exp(-2 lambda t))`` per row (Theorem 1 says <= 1).

    Parameters
    ----------
    t : ndarray, shape (n_samples,)
        Times [s].
    V : ndarray, shape (n_cases, n_samples)
        CLF values.
    rate : ndarray, shape (n_cases,)
        Guaranteed rates lambda [1/s].
    """
    V = np.asarray(V, dtype=float)
    V0 = V[:, :1]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = V * np.exp(2.0 * np.asarray(rate)[:, None] * t[None, :]) / V0
    out = np.nanmax(np.where(np.isfinite(ratio), ratio, np.nan), axis=1, initial=-np.inf)
    out[~(V0[:, 0] > 0)] = np.nan
    return out


def summarize(t: np.ndarray, columns: dict[str, np.ndarray], rate, theta_target) -> dict:
    """Summary metrics (see module docstring) for stacked trajectories.

    Parameters
    ----------
    t : ndarray, shape (n_samples,)
        Times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        Trajectory columns (``x, y, theta, v, accel, steer, rho, V``, ...).
    rate : array_like, shape (n_cases,)
        Theorem 1's lambda per case [1/s].
    theta_target : array_like, shape (n_cases,)
        Target heading theta* per case [rad].

    Returns
    -------
    dict of str to ndarray, shape (n_cases,)
        Keys :data:`SUMMARY_COLUMNS`.
    """
    x, y, theta, v = (columns[k] for k in ("x", "y", "theta", "v"))
    rho = columns["rho"]
    theta_target = np.asarray(theta_target, dtype=float)[:, None]
    parked = (
        (rho < PARK_RHO) & (np.abs(_wrap(theta - theta_target)) < PARK_THETA)
        & (np.abs(v) < PARK_V)
    )
    speed = np.abs(v)
    path = np.sum(0.5 * (speed[:, 1:] + speed[:, :-1]) * np.diff(t)[None, :], axis=1)
    return {
        "x_final": x[:, -1], "y_final": y[:, -1], "theta_final": theta[:, -1],
        "v_final": v[:, -1], "rho_final": rho[:, -1],
        "t_park": first_time_holding(t, parked),
        "t_rho_1cm": first_time_holding(t, rho < RHO_PARKED),
        "peak_abs_steer": np.max(np.abs(columns["steer"]), axis=1),
        "peak_abs_accel": np.max(np.abs(columns["accel"]), axis=1),
        "path_length": path,
        "cusps": count_cusps(v),
        "V0": columns["V"][:, 0],
        "bound_ratio": bound_ratio(t, columns["V"], np.asarray(rate, dtype=float)),
    }
