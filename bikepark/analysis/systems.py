"""The closed loop as python-control systems: the plant, a controller, their
interconnection, and the range-normalized loop.

:func:`plant_system` wraps the Cartesian bicycle (eq. bicycle_cartesian) of
:mod:`bikepark.plant.bicycle`, :func:`controller_system` a controller's own functions
(the ones the engines compile), :func:`closed_loop_cartesian` interconnects them by
signal name, and :func:`closed_loop_normalized` is the paper's loop in
``(rho, bar_delta, bar_z, bar_v)`` (eq. polar_bicycle_singular) from the law's own
right-hand side: nothing is retyped.

python-control (which imports matplotlib) is imported lazily, by
:func:`import_control`, so importing this module stays cheap.
"""

from __future__ import annotations

import numpy as np

from ..controllers import PolarBicycle, controller_type
from ..controllers import polar_bicycle as law
from ..plant import bicycle as model
from ..plant.config import Plant

#: Names of the range-normalized states (eqs. bar_delta, bar_z, bar_v).
NORMALIZED_STATES = model.NORMALIZED_STATES


def import_control():
    """The ``control`` module (python-control), imported on first use."""
    import control

    return control


def gain_params(controller: PolarBicycle) -> dict[str, float]:
    """The ``params`` of :func:`closed_loop_normalized`: ``k1..k4`` and ``wheelbase``."""
    k1, k2, k3, k4 = controller.gains()
    return {"k1": k1, "k2": k2, "k3": k3, "k4": k4, "wheelbase": controller.wheelbase}


def plant_system(wheelbase: float, name: str = "bicycle"):
    """The Cartesian kinematic bicycle (eq. bicycle_cartesian) as an ``nlsys``.

    Parameters
    ----------
    wheelbase : float
        Wheelbase L [m] (the system parameter ``wheelbase``).
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        States and outputs ``x, y`` [m], ``theta`` [rad], ``v`` [m/s]; inputs
        ``accel`` [m/s^2] and ``steer`` (steering angle phi) [rad].
    """
    ct = import_control()
    wheelbase = Plant(wheelbase).wheelbase
    return ct.nlsys(
        model.bicycle_cartesian,
        lambda t, x, u, params: x,
        inputs=list(model.INPUTS), outputs=list(model.CARTESIAN_STATES),
        states=list(model.CARTESIAN_STATES), params={"wheelbase": wheelbase}, name=name,
    )


def controller_system(controller, target: tuple[float, float, float] = (0.0, 0.0, 0.0),
                      name: str = "law"):
    """A controller of :mod:`bikepark.controllers` as an ``nlsys``.

    The system wraps the controller's own functions (``derivative`` and ``output``, the
    same the engines compile): inputs the measured pose and speed, states the
    controller's ``N_STATES`` states, outputs ``accel`` and ``steer``. For the paper's
    law its states are the continuous polar angle delta, integrated as
    ``delta' = v sin(gamma) / rho`` (eq. dot_delta; ``docs/numerics.md``, trap 2), and
    the constant ``theta_shift``; its outputs are eq. acceleration_first and
    ``steer = arctan(varphi)`` (eq. steering_1). On the target itself (``rho = 0``) the
    command is zero: python-control's static I/O iteration starts from zero internal
    signals, so the first evaluation may see the pose (0, 0).

    Parameters
    ----------
    controller : ControllerParams
        E.g. :class:`bikepark.controllers.PolarBicycle`.
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``x, y, theta, v``; outputs ``accel`` [m/s^2], ``steer`` [rad].
    """
    ct = import_control()
    funcs = controller_type(controller).functions
    p = controller.as_array()
    n = funcs.N_STATES
    target = tuple(float(v) for v in target)

    def pad(xc):
        return tuple(xc[:n]) + (0.0,) * (4 - n)

    def update(t, xc, u, params):
        return np.array(funcs.derivative(t, pad(xc), tuple(u), target, p)[:n], dtype=float)

    def output(t, xc, u, params):
        return np.array(funcs.output(t, pad(xc), tuple(u), target, p), dtype=float)

    return ct.nlsys(update, output, inputs=list(model.CARTESIAN_STATES),
                    outputs=list(model.INPUTS), states=list(funcs.STATE_NAMES), name=name)


def closed_loop_cartesian(controller, wheelbase: float | None = None,
                          target: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    """Plant and controller interconnected by signal name with :func:`control.interconnect`.

    Parameters
    ----------
    controller : ControllerParams
        The controller (its own wheelbase among its parameters).
    wheelbase : float, optional
        The plant's wheelbase L [m]; default the controller's.
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].

    Returns
    -------
    control.InterconnectedSystem
        No inputs; states ``bicycle_x, bicycle_y, bicycle_theta, bicycle_v`` and the
        controller's (``law_delta, law_theta_shift`` for the paper's law), in that
        order; outputs ``x, y, theta, v, accel, steer``.
    """
    ct = import_control()
    plant = plant_system(controller.wheelbase if wheelbase is None else wheelbase)
    controller = controller_system(controller, target)
    return ct.interconnect(
        [plant, controller], inplist=[],
        outlist=list(model.CARTESIAN_STATES) + list(model.INPUTS),
        name="closed_loop_cartesian",
    )


def normalized_rhs(t, state, u, params):
    """Closed loop in ``(rho, bar_delta, bar_z, bar_v)``, from the law's own RHS.

    Wraps :func:`bikepark.controllers.polar_bicycle.closed_loop_normalized` (which integrates
    ``ln rho``): ``rho' = rho d(ln rho)/dt``. The formula of
    eq. polar_bicycle_singular is smooth on all of R^4, and it is equivariant
    under ``S(rho, bar_delta, bar_z, bar_v) = (-rho, -bar_delta, -bar_z, bar_v)``
    (``rho bar_delta``, ``rho bar_z`` and hence ``N``, ``gamma``, ``psi_1``,
    ``psi_2`` are invariant; ``tilde_varphi`` and ``varphi`` are odd, ``hat_a``
    is even): ``f(S x) = S f(x)``. For ``rho < 0`` the RHS is evaluated as
    ``S f(S x)``, so the system is defined (and smooth) on all of R^4 without
    retyping the law; at ``rho = 0``, ``ln rho = -inf`` and ``rho' = 0``.

    Parameters
    ----------
    t : float
        Time [s] (unused).
    state : array_like, shape (4,)
        ``rho`` [m], ``bar_delta, bar_z`` [1/m], ``bar_v`` [1/s].
    u : array_like, shape (0,)
        No inputs.
    params : dict
        ``k1, k2, k3, k4, wheelbase``.

    Returns
    -------
    ndarray, shape (4,)
        ``(rho', bar_delta', bar_z', bar_v')``.
    """
    rho, bd, bz, bv = (np.asarray(c, dtype=float) for c in state)
    sign = np.where(rho < 0.0, -1.0, 1.0)
    abs_rho = np.abs(rho)
    with np.errstate(divide="ignore"):
        log_rho = np.log(abs_rho)
    d_log_rho, d_bd, d_bz, d_bv = law.closed_loop_normalized(
        log_rho, sign * bd, sign * bz, bv, params["k1"], params["k2"], params["k3"],
        params["k4"], params["wheelbase"],
    )
    return np.array([rho * d_log_rho, sign * d_bd, sign * d_bz, d_bv])


def closed_loop_normalized(controller: PolarBicycle):
    """The range-normalized closed loop as an ``nlsys`` (no inputs, outputs = states).

    States ``rho, bar_delta, bar_z, bar_v`` (see :func:`normalized_rhs`).
    """
    ct = import_control()
    return ct.nlsys(
        normalized_rhs, None, inputs=0, states=list(NORMALIZED_STATES),
        outputs=list(NORMALIZED_STATES),
        params=gain_params(controller),
        name="closed_loop_normalized",
    )
