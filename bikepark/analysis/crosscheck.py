"""The python-control closed loop against bikepark's simulator: the Cartesian plant and
the law interconnected in python-control (:func:`~.systems.closed_loop_cartesian`),
simulated with :func:`control.input_output_response`, compared with
:func:`bikepark.sim.reference.simulate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..controllers import controller_type
from ..plant import bicycle as model
from ..sim import reference
from ..sim.case import Case, initial_state, paper_cases
from .systems import closed_loop_cartesian, import_control

#: Tolerances of the cross-check's ``input_output_response`` (DOP853).
CROSS_CHECK_RTOL, CROSS_CHECK_ATOL = 1e-10, 1e-12

#: The cross-check's resolution [m, rad, m/s]: state differences below it are the two
#: integrations' own errors (both DOP853, python-control's at :data:`CROSS_CHECK_RTOL`,
#: :data:`CROSS_CHECK_ATOL`, the reference's at its own tolerances), whose digits move with
#: the rounding of one machine's libraries against another's. :func:`bounded` shows them
#: as this upper bound, so that a table of them is the same on every machine; a larger
#: difference is shown as itself.
CROSS_CHECK_RESOLUTION = 1e-7


def bounded(error: float, resolution: float = CROSS_CHECK_RESOLUTION) -> str:
    """A state difference as a table shows it: ``"< 1e-07"`` below ``resolution``,
    otherwise the difference to two significant digits (``"3.2e-06"``; NaN as ``"nan"``)."""
    error = float(error)
    if error < resolution:
        return f"< {resolution:g}"
    return f"{error:.2g}"


@dataclass(frozen=True)
class CrossCheck:
    """Largest state difference between the python-control loop and bikepark's.

    Attributes
    ----------
    max_error : dict
        ``x, y, theta, v`` -> max over the samples of the absolute difference
        [m, m, rad, m/s].
    """

    label: str
    max_error: dict[str, float]

    @property
    def worst(self) -> float:
        return max(self.max_error.values())


def cross_check(case: Case, label: str = "", rtol: float = CROSS_CHECK_RTOL,
                atol: float = CROSS_CHECK_ATOL) -> CrossCheck:
    """Simulate ``case`` with :func:`control.input_output_response` and compare.

    The reference is :func:`bikepark.sim.reference.simulate` (normalized path).
    python-control integrates :func:`closed_loop_cartesian` from the pose of the case
    and the controller's initial state (its ``initial_state``), with DOP853 at
    ``rtol, atol``.

    Returns
    -------
    CrossCheck
    """
    ct = import_control()
    initial_state(case)  # refuses a start on the excluded set
    funcs = controller_type(case.controller).functions
    meas0 = (case.x0, case.y0, case.theta0, case.v0)
    xc0 = funcs.initial_state(meas0, case.target, case.controller.as_array())
    sys = closed_loop_cartesian(case.controller, case.plant.wheelbase, case.target)
    x0 = [*meas0, *xc0[:funcs.N_STATES]]
    t = case.times
    resp = ct.input_output_response(
        sys, t, 0.0, x0, t_eval=t, solve_ivp_method="DOP853",
        solve_ivp_kwargs={"rtol": rtol, "atol": atol},
    )
    ref = reference.simulate(case)
    states = np.asarray(resp.states)
    errors = {}
    for i, name in enumerate(model.CARTESIAN_STATES):
        errors[name] = float(np.max(np.abs(states[i] - ref[name])))
    return CrossCheck(label, errors)


def cross_check_paper_cases() -> list[CrossCheck]:
    """:func:`cross_check` on the paper's four cases
    (:func:`bikepark.sim.case.paper_cases`)."""
    return [cross_check(case, label) for label, case in paper_cases().items()]
