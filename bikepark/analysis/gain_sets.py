"""Every analysis of one gain set of the paper's law (:func:`analyze_gain_set`), the
refusal of one that cannot be analyzed (:func:`check_gain_set`), and a batch
(:func:`analyze`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers import PolarBicycle
from ..errors import ParameterError, SimulationError
from ..sim.case import MAX_STEPS
from .brockett import OPERATING_POINTS, Controllability, controllability
from .decay import DOP853_STABILITY_RADIUS, Rates, rate_fit_min_steps, rates
from .linearization import damp, linearize_normalized, normalized_jacobian, sorted_eigenvalues


@dataclass(frozen=True)
class GainSetAnalysis:
    """Every analysis of one (group, controller) of the paper's law.

    Attributes
    ----------
    A_linearize, A_analytic : ndarray
        The Jacobian at the origin from :func:`control.linearize` and by hand.
    eig_linearize, eig_analytic : ndarray
        Their eigenvalues, sorted.
    wn, zeta : ndarray
        ``control.damp`` of ``A_linearize`` (same order as ``eig_linearize``).
    rates : Rates
    """

    group: str
    controller: PolarBicycle
    A_linearize: np.ndarray
    A_analytic: np.ndarray
    eig_linearize: np.ndarray
    eig_analytic: np.ndarray
    wn: np.ndarray
    zeta: np.ndarray
    rates: Rates

    @property
    def jacobian_error(self) -> float:
        """``max |A_linearize - A_analytic|`` [1/s]."""
        return float(np.max(np.abs(self.A_linearize - self.A_analytic)))


def check_gain_set(group: str, controller: PolarBicycle):
    """Refuse a gain set that cannot be analyzed, before any simulation or output.

    Returns
    -------
    A_lin, A_ana : ndarray, shape (4, 4)
        python-control's numerical linearization and the hand-derived Jacobian at the
        target (:func:`normalized_jacobian`).

    Raises
    ------
    ParameterError
        Named ``cases.<group>.gains`` when the Jacobian at the target is not finite
        (gains such as k1 = 1e308 overflow its products, eq. steering_1): there is no
        linearization to report; or when the rate fit's simulation would need more than
        :data:`bikepark.sim.case.MAX_STEPS` steps (:func:`rate_fit_min_steps`: k1 = 1e20).
    """
    A_ana = normalized_jacobian(controller)
    with np.errstate(over="ignore", invalid="ignore"):
        A_lin = np.asarray(linearize_normalized(controller).A) \
            if np.isfinite(A_ana).all() else A_ana
    if not (np.isfinite(A_ana).all() and np.isfinite(A_lin).all()):
        raise ParameterError(f"cases.{group}.gains", controller.gains(),
                             "a finite Jacobian at the target: these gains overflow the "
                             "float range, so the loop has no linearization to analyze")
    steps, window, fastest = rate_fit_min_steps(controller)
    if steps > MAX_STEPS:
        raise ParameterError(
            f"cases.{group}.gains", controller.gains(),
            f"a loop the rate fit can integrate: its fastest mode, max |eig A| = "
            f"{fastest:.3g} 1/s, limits a stable DOP853 step to "
            f"{DOP853_STABILITY_RADIUS:g} / max |eig A| = "
            f"{DOP853_STABILITY_RADIUS / fastest:.3g} s, so the fitted window of "
            f"{window:.3g} s needs at least {steps:.3g} steps, more than the "
            f"{MAX_STEPS} allowed")
    return A_lin, A_ana


def analyze_gain_set(group: str, controller: PolarBicycle) -> GainSetAnalysis:
    """Linearization, eigenvalues, damping and rates of one gain set.

    Raises
    ------
    ParameterError
        As :func:`check_gain_set`, or when the rate fit's simulation fails.
    """
    A_lin, A_ana = check_gain_set(group, controller)
    wn, zeta, poles = damp(A_lin)
    try:
        fitted = rates(controller)
    except SimulationError as exc:
        raise ParameterError(f"cases.{group}.gains", controller.gains(),
                             "a loop the rate fit can integrate (its simulation failed: "
                             f"{' '.join(str(exc).split())[:120]})") from None
    return GainSetAnalysis(
        group, controller, A_lin, A_ana, poles.astype(complex),
        sorted_eigenvalues(A_ana), wn, zeta, fitted,
    )


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`analyze`.

    Attributes
    ----------
    name : str
        Spec name.
    gain_sets : list of GainSetAnalysis
    controllability : list of (group, wheelbase, Controllability)
    """

    name: str
    gain_sets: list[GainSetAnalysis]
    controllability: list[tuple[str, float, Controllability]]


def analyze(name: str, items) -> Analysis:
    """Analyze ``items``, an iterable of ``(group, PolarBicycle)``.

    Repeated ``(group, controller)`` are analyzed once; the controllability analysis
    runs once per ``(group, wheelbase)`` at each of :data:`OPERATING_POINTS`.
    """
    seen = set()
    gain_sets = []
    ctrb_rows = []
    ctrb_seen = set()
    for group, controller in items:
        key = (group, controller)
        if key in seen:
            continue
        seen.add(key)
        gain_sets.append(analyze_gain_set(group, controller))
        wheelbase = controller.wheelbase
        if (group, wheelbase) not in ctrb_seen:
            ctrb_seen.add((group, wheelbase))
            for op in OPERATING_POINTS:
                ctrb_rows.append((group, wheelbase, controllability(wheelbase, op)))
    return Analysis(name, gain_sets, ctrb_rows)
