"""How fast the loop converges: Theorem 1's rate, the slowest eigenvalue's decay rate
and the rate fitted from a simulated trajectory's tail, side by side (:func:`rates`).

The fitted rate comes from :func:`bikepark.sim.reference.simulate` on the normalized
path; :func:`rate_fit_min_steps` bounds the steps of that simulation from the
linearization alone, so that a stiff gain set is refused before it runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..controllers import PolarBicycle
from ..controllers import polar_bicycle as law
from ..errors import ParameterError
from ..sim import reference
from ..sim.case import Case
from ..sim.trajectory import Trajectory
from .linearization import normalized_jacobian, sorted_eigenvalues

#: Reference initial condition for the fitted rate: the paper's forward
#: benchmark start ``(x0, y0, theta0, v0) = (0, 1, 0, 0)``, target at the origin.
REFERENCE_INITIAL = (0.0, 1.0, 0.0, 0.0)

#: The fit of ``ln |Theta|_S`` uses samples with ``|Theta|_S`` above this floor,
#: far above the integrator's absolute tolerance :data:`FIT_ATOL`.
FIT_FLOOR = 1e-10

#: The fit uses the last ``FIT_FRACTION`` of the horizon (the tail).
FIT_FRACTION = 0.5

#: The horizon of the rate simulation is chosen so that the slowest linear mode
#: decays by this factor: ``T = ln(FIT_DECAY_FACTOR) / sigma``.
FIT_DECAY_FACTOR = 1e10

#: Cap on ``k1 T`` of the rate simulation: rho decays like ``exp(-k1 t)``, and
#: the trajectory's polar columns (from which the normalized states are
#: recovered, ``bar_delta = delta / rho``) lose their digits once
#: ``rho`` nears the bottom of the float range (``exp(-708)``).
FIT_MAX_K1_T = 450.0

#: Samples in the rate simulation.
FIT_SAMPLES = 2000

#: Tolerances of the rate simulation (normalized path, DOP853).
FIT_RTOL, FIT_ATOL = 1e-11, 1e-15

#: Radius of the stability region of DOP853, the explicit Runge-Kutta pair that
#: integrates the rate simulation, over the left half-plane: the largest ``|z|`` with
#: ``Re z <= 0`` and ``|R(z)| <= 1``, where ``R(z) = 1 + z b^T (I - z A)^-1 1`` is the
#: stability polynomial of its tableau (6.792, rounded up; ``tests/test_analysis.py``
#: derives it from scipy's coefficients). On a decaying mode ``lambda`` a step ``h`` is
#: stable only if ``|h lambda| <=`` this, whatever the tolerances.
DOP853_STABILITY_RADIUS = 6.8

#: A fitted rate is flagged as below Theorem 1's guarantee when
#: ``fitted < (1 - RATE_FLAG_RTOL) lambda``; the margin absorbs the fitting error
#: (a few 1e-4 relative on the paper's gains) when the slowest mode *is* the
#: guarantee (lambda = k1 or k4), so that only real violations are flagged.
RATE_FLAG_RTOL = 1e-2


@dataclass(frozen=True)
class Rates:
    """Three decay rates of one gain set [1/s].

    Attributes
    ----------
    lam : float
        Theorem 1's ``lambda = min(k1, k1 (k2-1), k3, k4)``.
    slowest_eigenvalue : float
        ``-max Re(eig A)`` of the linearization at the origin.
    fitted : float
        Slope of ``-ln |Theta|_S`` against time over the tail of a simulated
        trajectory, ``|Theta|_S = rho + |bar_delta| + |bar_z| + |bar_v|``
        (eq. metric_S).
    fit_t0, fit_t1 : float
        Time window of the fit [s].
    fit_points : int
        Number of samples in the fit.
    fit_rms : float
        RMS residual of the fit of ``ln |Theta|_S`` [-].
    below_guarantee : bool
        ``fitted < (1 - RATE_FLAG_RTOL) lam``.
    """

    lam: float
    slowest_eigenvalue: float
    fitted: float
    fit_t0: float
    fit_t1: float
    fit_points: int
    fit_rms: float
    below_guarantee: bool


def below_guarantee(fitted: float, lam: float, rtol: float = RATE_FLAG_RTOL) -> bool:
    """Whether a fitted rate is below Theorem 1's guarantee: ``fitted < (1 - rtol) lam``."""
    return bool(fitted < (1.0 - rtol) * lam)


def theta_norm(traj: Trajectory, controller: PolarBicycle) -> np.ndarray:
    """``|Theta|_S = rho + |bar_delta| + |bar_z| + |bar_v|`` (eq. metric_S) along ``traj``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rho, bd, bz, bv = law.polar_to_normalized(traj["rho"], traj["delta"], traj["gamma"],
                                                  traj["v"], controller.k1, controller.k2)
    return rho + np.abs(bd) + np.abs(bz) + np.abs(bv)


def fit_decay_rate(t: np.ndarray, norm: np.ndarray, fraction: float = FIT_FRACTION,
                   floor: float = FIT_FLOOR) -> tuple[float, float, float, int, float]:
    """Least-squares slope of ``-ln norm`` against ``t`` over the tail.

    Parameters
    ----------
    t : ndarray
        Times [s].
    norm : ndarray
        A positive norm along the trajectory.
    fraction : float
        Fraction of the horizon (the last part) to fit.
    floor : float
        Samples with ``norm <= floor`` are left out (rounding level).

    Returns
    -------
    rate, t0, t1, points, rms : float, float, float, int, float
        Rate [1/s], fit window [s], number of samples, RMS residual of the log.

    Raises
    ------
    ParameterError
        If fewer than 10 samples are usable.
    """
    t = np.asarray(t, dtype=float)
    norm = np.asarray(norm, dtype=float)
    mask = (t >= t[-1] - fraction * (t[-1] - t[0])) & (norm > floor) & np.isfinite(norm)
    if np.count_nonzero(mask) < 10:
        raise ParameterError("fit window", int(np.count_nonzero(mask)),
                             f"at least 10 samples with |Theta|_S > {floor}")
    tt, yy = t[mask], np.log(norm[mask])
    slope, intercept = np.polyfit(tt, yy, 1)
    rms = float(np.sqrt(np.mean((yy - (slope * tt + intercept)) ** 2)))
    return float(-slope), float(tt[0]), float(tt[-1]), int(tt.size), rms


def rate_case(controller: PolarBicycle,
              initial: tuple[float, float, float, float] = REFERENCE_INITIAL,
              slowest: float | None = None) -> Case:
    """The case simulated for the fitted rate.

    Horizon ``T = min(ln(FIT_DECAY_FACTOR) / sigma, FIT_MAX_K1_T / k1)`` (rounded
    up to 0.1 s), with ``sigma`` the slowest eigenvalue's decay rate, and
    ``FIT_SAMPLES`` samples.
    """
    if slowest is None:
        slowest = -float(np.max(sorted_eigenvalues(normalized_jacobian(controller)).real))
    horizon = min(math.log(FIT_DECAY_FACTOR) / slowest, FIT_MAX_K1_T / controller.k1)
    horizon = math.ceil(10.0 * horizon) / 10.0
    x0, y0, theta0, v0 = initial
    return Case(x0, y0, theta0, v0, controller, target=(0.0, 0.0, 0.0), horizon=horizon,
                dt=horizon / FIT_SAMPLES)


def rate_fit_min_steps(controller: PolarBicycle) -> tuple[float, float, float]:
    """A lower bound on the steps of the rate simulation, from the linearization alone.

    The fit reads the last :data:`FIT_FRACTION` of :func:`rate_case`'s horizon ``T``,
    where the loop has decayed onto its linearization ``A`` at the origin
    (:func:`normalized_jacobian`). There an explicit step ``h`` is stable only if
    ``h |lambda| <= DOP853_STABILITY_RADIUS`` for every eigenvalue ``lambda`` of ``A``,
    so the window takes at least ``FIT_FRACTION T rho(A) / DOP853_STABILITY_RADIUS``
    steps, ``rho(A) = max |eig A|`` (the fastest mode) [1/s]. Large gains make the loop
    stiff: k1 = 1e20 gives ``rho(A)`` near 1e20 1/s on a 0.1 s horizon.

    Returns
    -------
    steps, window, fastest : float
        The bound [-], the fitted window ``FIT_FRACTION T`` [s] and ``rho(A)`` [1/s].
    """
    eig = sorted_eigenvalues(normalized_jacobian(controller))
    window = FIT_FRACTION * rate_case(controller, slowest=-float(np.max(eig.real))).horizon
    fastest = float(np.max(np.abs(eig)))
    return window * fastest / DOP853_STABILITY_RADIUS, window, fastest


def rates(controller: PolarBicycle,
          initial: tuple[float, float, float, float] = REFERENCE_INITIAL) -> Rates:
    """Theorem 1's rate, the slowest eigenvalue's decay rate, and the fitted rate.

    The fitted rate comes from :func:`bikepark.sim.reference.simulate` (normalized
    path, tolerances :data:`FIT_RTOL`, :data:`FIT_ATOL`) from ``initial``
    (default :data:`REFERENCE_INITIAL`) over :func:`rate_case`'s horizon.

    Raises
    ------
    SimulationError, ExcludedSetError
        From the simulation.
    """
    A = normalized_jacobian(controller)
    sigma = -float(np.max(sorted_eigenvalues(A).real))
    case = rate_case(controller, initial, sigma)
    traj = reference.simulate(case, rtol=FIT_RTOL, atol=FIT_ATOL)
    fitted, t0, t1, points, rms = fit_decay_rate(traj["t"], theta_norm(traj, controller))
    lam = controller.lam
    return Rates(lam, sigma, fitted, t0, t1, points, rms, below_guarantee(fitted, lam))
