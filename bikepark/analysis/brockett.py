"""Why nothing smooth works in Cartesian coordinates: the Cartesian plant (eq.
bicycle_cartesian) linearized at rest and along a straight-line motion, and the rank of
its controllability matrix (Brockett's obstruction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from .linearization import LINEARIZE_EPS
from .systems import import_control, plant_system

#: Operating points of the Cartesian plant for the controllability analysis:
#: name -> (state (x, y, theta, v), input (accel, steer)). "moving" is a
#: straight-line motion at 1 m/s (a = 0, phi = 0): the trajectory ``x = t``
#: is time-varying, but the plant's Jacobian does not depend on x and y, so the
#: linearization along it is the constant pair (A, B) computed here.
OPERATING_POINTS = {
    "rest": ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0)),
    "moving": ((0.0, 0.0, 0.0, 1.0), (0.0, 0.0)),
}

#: Relative tolerance on singular values for the controllability rank.
RANK_RTOL = 1e-9


@dataclass(frozen=True)
class Controllability:
    """Controllability of the plant's linearization at an operating point.

    Attributes
    ----------
    operating_point : str
        Name (key of :data:`OPERATING_POINTS`).
    state : tuple of float
        ``(x, y, theta, v)`` [m, m, rad, m/s].
    inputs : tuple of float
        ``(accel, steer)`` [m/s^2, rad].
    A, B : ndarray
        :func:`control.linearize` of the plant, shapes (4, 4) and (4, 2).
    rank : int
        Rank of ``control.ctrb(A, B)`` (singular values above
        ``RANK_RTOL * max``).
    singular_values : ndarray
        Singular values of the controllability matrix, descending.
    """

    operating_point: str
    state: tuple[float, float, float, float]
    inputs: tuple[float, float]
    A: np.ndarray
    B: np.ndarray
    rank: int
    singular_values: np.ndarray

    @property
    def controllable(self) -> bool:
        return self.rank == self.A.shape[0]


def controllability(wheelbase: float, operating_point: str) -> Controllability:
    """Linearize the Cartesian plant at an operating point and rank its ``ctrb``.

    At rest (``v = 0``) the linearization has ``B = [e_v, 0]`` (steering does
    nothing when the car stands still) and ``A e_v = (cos theta, sin theta, 0, 0)``,
    so the rank is 2 < 4: the linearization is not controllable, and no smooth
    feedback stabilizes the pose through it (Brockett's condition rules out any
    continuous static feedback). Along a straight-line motion (``v != 0``) the
    rank is 4.

    Parameters
    ----------
    wheelbase : float
        Wheelbase L [m].
    operating_point : str
        A key of :data:`OPERATING_POINTS`.
    """
    ct = import_control()
    if operating_point not in OPERATING_POINTS:
        raise ParameterError("operating_point", operating_point,
                             f"one of {sorted(OPERATING_POINTS)}")
    state, inputs = OPERATING_POINTS[operating_point]
    lin = ct.linearize(plant_system(wheelbase), np.array(state), np.array(inputs),
                       eps=LINEARIZE_EPS)
    A, B = np.asarray(lin.A), np.asarray(lin.B)
    sv = np.linalg.svd(ct.ctrb(A, B), compute_uv=False)
    rank = int(np.count_nonzero(sv > RANK_RTOL * sv[0])) if sv[0] > 0 else 0
    return Controllability(operating_point, state, inputs, A, B, rank, sv)
