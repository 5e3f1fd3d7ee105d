"""The range-normalized closed loop linearized at its origin: python-control's
numerical Jacobian, the hand-derived one (``docs/linearization.md``), their eigenvalues
and damping.

The range-normalized closed loop (eq. polar_bicycle_singular with eqs. varphi_thm,
steering_1 and hat_a_thm substituted) is smooth at its origin;
:func:`linearize_normalized` linearizes it with :func:`control.linearize` and
:func:`normalized_jacobian` gives the Jacobian derived by hand.
"""

from __future__ import annotations

import numpy as np

from ..controllers import PolarBicycle
from .systems import closed_loop_normalized, import_control

#: Step of python-control's forward-difference linearization. At the origin the
#: right-hand side vanishes, so the truncation error is ``eps |f''| / 2`` and
#: rounding is negligible; 1e-8 keeps the error near 1e-8 (the default 1e-6
#: gives errors near 1e-6, too close to the 1e-6 agreement we test).
LINEARIZE_EPS = 1e-8


def linearize_normalized(controller: PolarBicycle, eps: float = LINEARIZE_EPS):
    """:func:`control.linearize` of the range-normalized closed loop at its origin.

    Returns
    -------
    control.StateSpace
        ``A`` is 4x4 (states ``rho, bar_delta, bar_z, bar_v``); no inputs.
    """
    ct = import_control()
    sys = closed_loop_normalized(controller)
    return ct.linearize(sys, np.zeros(4), np.zeros(0), eps=eps)


def normalized_jacobian(controller: PolarBicycle) -> np.ndarray:
    """Hand-derived Jacobian of the range-normalized closed loop at the origin.

    Derivation in ``docs/linearization.md``: at the origin ``N = 1``,
    ``psi_1 = 0``, ``psi_2 = 1``, ``gamma`` and ``z`` are of second order, so

    ``rho' = -k1 rho``, ``bar_delta' = -k1 (k2-1) bar_delta + k1 bar_z``,
    ``bar_z' = -k1 bar_delta - k3 bar_z``, ``bar_v' = -k4 bar_v``

    to first order. The wheelbase drops out (``varphi / L`` multiplies
    ``bar_v`` or ``bar_z``, so it enters only at second order).

    Parameters
    ----------
    controller : PolarBicycle
        k1..k4 [1/s], [-], [1/s], [1/s] (and L [m], which does not enter).

    Returns
    -------
    ndarray, shape (4, 4)
        ``A = d f / d(rho, bar_delta, bar_z, bar_v)`` at 0 [1/s].
    """
    k1, k2, k3, k4 = controller.gains()
    return np.array([
        [-k1, 0.0, 0.0, 0.0],
        [0.0, -k1 * (k2 - 1.0), k1, 0.0],
        [0.0, -k1, -k3, 0.0],
        [0.0, 0.0, 0.0, -k4],
    ])


def sorted_eigenvalues(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``A`` sorted by (real part, imaginary part); tiny imaginary
    parts (below ``1e-12 * max |eig|``, from rounding) are set to zero."""
    eig = np.linalg.eigvals(np.asarray(A, dtype=float)).astype(complex)
    scale = max(1.0, float(np.max(np.abs(eig)))) if eig.size else 1.0
    eig = np.where(np.abs(eig.imag) < 1e-12 * scale, eig.real + 0j, eig)
    return eig[np.lexsort((eig.imag, eig.real))]


def damp(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Natural frequencies [rad/s], damping ratios [-] and poles of ``x' = A x``.

    Uses :func:`control.damp` on ``ss(A, 0, I, 0)``; sorted as
    :func:`sorted_eigenvalues`.
    """
    ct = import_control()
    n = A.shape[0]
    wn, zeta, poles = ct.damp(ct.ss(A, np.zeros((n, 1)), np.eye(n), np.zeros((n, 1))),
                              doprint=False)
    order = np.lexsort((np.imag(poles), np.real(poles)))
    return np.asarray(wn)[order], np.asarray(zeta)[order], np.asarray(poles)[order]
