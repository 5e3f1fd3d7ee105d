"""The paper's law (Todorovski, Kim, Astolfi and Krstic), exactly as printed, and the
controller ``polar_bicycle`` built on it.

This is the one file that holds the printed law. The law's functions are pure
functions of floats or numpy arrays (vectorized: one call evaluates the law for many
states), with only arithmetic and numpy ufuncs and no branches, so numba compiles the
same source (:mod:`bikepark.sim.engines.numba`). Equation labels are the ``\\label``
names of the paper's LaTeX source (``docs/equations.md`` lists them). The controller
interface (:mod:`bikepark.controllers.base`) is at the end of the file.

Glossary (see also ``docs/glossary.md``)
----------------------------------------
rho : distance to the target [m]
delta : polar angle, direction from the car to the target relative to theta* [rad];
    a real number, carried continuously (it winds)
gamma : line-of-sight angle ``delta - theta + theta*`` [rad]
v : forward velocity [m/s]
z : backstepping variable ``gamma + arctan(k2 delta)`` (eq. backstepping_z) [rad]
hat_v : backstepping velocity ``v - k1 N(k2 delta) rho`` (eq. backstepping_v_hat) [m/s]
bar_delta, bar_z, bar_v : range-normalized ``delta/rho``, ``z/rho``, ``hat_v/rho``
    (eqs. bar_delta, bar_z, bar_v) [1/m], [1/m], [1/s]
varphi : auxiliary steering input ``tan(phi)`` [-]
phi : steering angle ``arctan(varphi)`` [rad]
a : longitudinal acceleration [m/s^2]
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ..plant.bicycle import initial_polar, wrap_angle
from .base import WHEELBASE, ControllerParams, ControllerType, Parameter, indices, unwrap_to

# ---------------------------------------------------------------------------
# Parameters (Theorem 1)
# ---------------------------------------------------------------------------

#: The parameters of the law, in the order of ``p`` (:meth:`PolarBicycle.as_array`).
PARAMETERS = (
    Parameter("k1", "1/s", "gain of hat_v (eq. backstepping_v_hat) and of the rho dynamics",
              greater_than=0.0, source="Theorem 1"),
    Parameter("k2", "-", "gain of z (eq. backstepping_z)", greater_than=1.0,
              source="Theorem 1"),
    Parameter("k3", "1/s", "gain of bar_z (eq. varphi_thm)", greater_than=0.0,
              source="Theorem 1"),
    Parameter("k4", "1/s", "gain of bar_v (eq. hat_a_thm)", greater_than=0.0,
              source="Theorem 1"),
    replace(WHEELBASE, doc="the law's wheelbase L (the plant may differ)"),
)
#: Positions of the parameters in ``p`` (compiled in as integers).
I_K1, I_K2, I_K3, I_K4, I_L = indices(PARAMETERS, "k1", "k2", "k3", "k4", "wheelbase")
#: The paper's two gain sets ``(k1, k2, k3, k4)`` (Sec. V): forward parking from rest and
#: reverse parking from ``v0 = -1.6 m/s``.
PAPER_GAINS = {"forward": (0.6, 1.4, 1.0, 2.0), "reverse": (1.2, 1.5, 0.4, 0.8)}


def guaranteed_rate(k1, k2, k3, k4):
    """Theorem 1's rate ``lambda = min(k1, k1 (k2 - 1), k3, k4)`` [1/s]: along the closed
    loop ``V(t) <= V(0) exp(-2 lambda t)`` (proof of Theorem 1, eq. CLF_singular).

    Parameters
    ----------
    k1, k2, k3, k4 : float
        The gains (Theorem 1) [1/s], [-], [1/s], [1/s].
    """
    return min(k1, k1 * (k2 - 1.0), k3, k4)


@dataclass(frozen=True)
class PolarBicycle(ControllerParams):
    """Parameters of the paper's law (Theorem 1: ``k1, k3, k4 > 0``, ``k2 > 1``).

    Raises
    ------
    ParameterError
        If a value violates its rule; the message names it, its value and the rule.
    """

    TYPE: ClassVar[str] = "polar_bicycle"
    PARAMETERS: ClassVar[tuple[Parameter, ...]] = PARAMETERS

    @property
    def lam(self) -> float:
        """Theorem 1's guaranteed rate (:func:`guaranteed_rate`) [1/s]."""
        return guaranteed_rate(self.k1, self.k2, self.k3, self.k4)

    def gains(self) -> tuple[float, float, float, float]:
        """``(k1, k2, k3, k4)``."""
        return (self.k1, self.k2, self.k3, self.k4)

    def label(self) -> str:
        return f"k = ({self.k1:g}, {self.k2:g}, {self.k3:g}, {self.k4:g})"


# ---------------------------------------------------------------------------
# Auxiliary functions (eqs. psi_1_definition, psi_2_definition, N(s))
# ---------------------------------------------------------------------------


def N(s):
    """``N(s) = sqrt(1 + s^2)`` (eq. N(s)); ``N(s) >= 1``."""
    return np.sqrt(1.0 + s * s)


def sinc(u):
    """Unnormalized sinc ``sin(u)/u`` with ``sinc(0) = 1`` [-]."""
    return np.sinc(u / np.pi)


def psi(r, s):
    """``(psi_1, psi_2)`` without cancellation (eqs. psi_1_definition, psi_2_definition).

    Uses ``cos(r - s) - cos s = 2 sin(r/2) sin(s - r/2)`` and
    ``sin(r - s) + sin s = 2 sin(r/2) cos(s - r/2)``, so
    ``psi_1 = sinc(r/2) sin(s - r/2)`` and ``psi_2 = sinc(r/2) cos(s - r/2)``.
    The rounding error ``e`` of ``w = fl(s - r/2)`` is recovered exactly
    (Knuth's two-sum) and applied to first order, so the result stays accurate
    to a few ulps of its own magnitude even near the zeros of ``sin(s - r/2)``.
    The smooth extension at ``r = 0`` (``psi_1 = sin s``, ``psi_2 = cos s``)
    comes out of the same formula.

    Parameters
    ----------
    r : float or ndarray
        First argument, evaluated at ``z = rho bar_z`` in the law [rad].
    s : float or ndarray
        Second argument, evaluated at ``gamma`` in the law [rad].

    Returns
    -------
    psi_1, psi_2 : float or ndarray
    """
    half = 0.5 * r
    b = -half
    w = s + b
    bb = w - s
    e = (s - (w - bb)) + (b - bb)
    sw = np.sin(w)
    cw = np.cos(w)
    sc = sinc(half)
    return sc * (sw + e * cw), sc * (cw - e * sw)


def psi_1(r, s):
    """``psi_1(r, s) = (cos(r - s) - cos s) / r`` (eq. psi_1_definition), smooth at r = 0."""
    return psi(r, s)[0]


def psi_2(r, s):
    """``psi_2(r, s) = (sin(r - s) + sin s) / r`` (eq. psi_2_definition), smooth at r = 0."""
    return psi(r, s)[1]


# ---------------------------------------------------------------------------
# Coordinates (eqs. backstepping_z, backstepping_v_hat, bar_delta, bar_z, bar_v)
# ---------------------------------------------------------------------------


def polar_to_normalized(rho, delta, gamma, v, k1, k2):
    """Polar state to range-normalized state.

    Parameters
    ----------
    rho : float or ndarray
        Distance to the target [m], > 0.
    delta : float or ndarray
        Polar angle [rad] (real, continuous).
    gamma : float or ndarray
        Line-of-sight angle [rad].
    v : float or ndarray
        Velocity [m/s].
    k1, k2 : float or ndarray
        Gains [1/s], [-].

    Returns
    -------
    rho, bar_delta, bar_z, bar_v : float or ndarray
        eqs. bar_delta, bar_z (``z = gamma + arctan(k2 delta)``, eq. backstepping_z),
        bar_v (``hat_v = v - k1 N(k2 delta) rho``, eq. backstepping_v_hat).
    """
    z = gamma + np.arctan(k2 * delta)
    hat_v = v - k1 * N(k2 * delta) * rho
    return rho, delta / rho, z / rho, hat_v / rho


def normalized_to_polar(rho, bar_delta, bar_z, bar_v, k1, k2):
    """Range-normalized state to polar state (eqs. gamma_from_X, v_from_X).

    Returns
    -------
    rho, delta, gamma, v : float or ndarray
        ``delta = rho bar_delta``, ``gamma = rho bar_z - arctan(k2 rho bar_delta)``,
        ``v = rho bar_v + k1 rho N(k2 rho bar_delta)``.
    """
    # k2 * rho * bar_delta, not k2 * delta: the same expression (and rounding) as in
    # feedback_normalized, so a compiler shares the arctan and the square root
    delta = rho * bar_delta
    gamma = rho * bar_z - np.arctan(k2 * rho * bar_delta)
    v = rho * bar_v + k1 * rho * N(k2 * rho * bar_delta)
    return rho, delta, gamma, v


# ---------------------------------------------------------------------------
# The law
# ---------------------------------------------------------------------------


def feedback_normalized(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase):
    """The law in range-normalized coordinates, in the paper's order of evaluation.

    ``tilde_varphi`` (eq. varphi_thm), then ``varphi`` (eq. steering_1), then
    ``hat_a`` (eq. hat_a_thm, which uses ``varphi``). ``psi_1, psi_2`` are
    evaluated at ``(rho bar_z, gamma)`` with
    ``gamma = rho bar_z - arctan(k2 rho bar_delta)`` (eq. gamma_from_X).

    Parameters
    ----------
    rho : float or ndarray
        Distance to the target [m], > 0.
    bar_delta, bar_z : float or ndarray
        Range-normalized angles [1/m].
    bar_v : float or ndarray
        Range-normalized velocity [1/s].
    k1, k2, k3, k4 : float or ndarray
        Gains (Theorem 1) [1/s], [-], [1/s], [1/s].
    wheelbase : float or ndarray
        Wheelbase L [m].

    Returns
    -------
    tilde_varphi : float or ndarray
        eq. varphi_thm [1/(m s)].
    varphi : float or ndarray
        eq. steering_1, ``tan(phi)`` [-].
    hat_a : float or ndarray
        eq. hat_a_thm [1/s^2].
    """
    L = wheelbase
    z = rho * bar_z
    n = N(k2 * rho * bar_delta)
    gamma = z - np.arctan(k2 * rho * bar_delta)
    p1, p2 = psi(z, gamma)
    p2_m = p2 - rho * bar_delta * p1
    # eq. varphi_thm
    tilde_varphi = (
        -k3 * bar_z
        - k1 * n * p1 * rho**3
        - k1 * n * p2_m * bar_delta
    )
    # eq. steering_1
    varphi = (L / (k1 * n)) * (
        -tilde_varphi
        + k1 * bar_z
        - k1 * rho * n * p1 * bar_z**2
        + (k1 + k1 * k2 / n**2) * (n * p2 * bar_z - k2 * bar_delta)
        + (
            (1.0 / n - rho * bar_z * p1) * bar_z
            + (1.0 + k2 / n**2) * (p2 * bar_z - k2 * bar_delta / n)
        )
        * bar_v
    )
    # eq. hat_a_thm
    hat_a = (
        -k4 * bar_v
        - (p1 * rho**2 * bar_z - rho / n) * rho
        - (p2_m * bar_z + (1.0 - k2) * bar_delta / n) * bar_delta
        + (varphi / L) * bar_z
    )
    return tilde_varphi, varphi, hat_a


def feedback_polar(rho, delta, gamma, v, k1, k2, k3, k4, wheelbase):
    """The law as a function of the polar state: acceleration ``a`` and ``varphi``.

    Order of evaluation (``docs/numerics.md``): ``z, bar_delta, bar_z, bar_v`` ->
    ``tilde_varphi`` (eq. varphi_thm) -> ``varphi`` (eq. steering_1) ->
    ``hat_a`` (eq. hat_a_thm) -> ``tilde_a`` (eq. acceleration_second) ->
    ``a`` (eq. acceleration_first); the last four in :func:`feedback_from_normalized`.

    Parameters
    ----------
    rho : float or ndarray
        Distance to the target [m], > 0.
    delta : float or ndarray
        Polar angle [rad], real (continuous).
    gamma : float or ndarray
        Line-of-sight angle [rad].
    v : float or ndarray
        Velocity [m/s].
    k1, k2, k3, k4, wheelbase : float or ndarray
        As :func:`feedback_from_normalized`.

    Returns
    -------
    a, varphi : float or ndarray
        As :func:`feedback_from_normalized` (eq. acceleration_first, eq. steering_1).
    """
    z = gamma + np.arctan(k2 * delta)
    hat_v = v - k1 * N(k2 * delta) * rho
    return feedback_from_normalized(rho, delta / rho, z / rho, hat_v / rho, k1, k2, k3, k4,
                                    wheelbase)


def feedback_from_normalized(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase):
    """The law's physical inputs ``a`` and ``varphi`` from the range-normalized state.

    ``varphi`` and ``hat_a`` from :func:`feedback_normalized`, then ``tilde_a``
    (eq. acceleration_second) and ``a`` (eq. acceleration_first), with
    ``delta = rho bar_delta``, ``z = rho bar_z``, ``hat_v = rho bar_v`` and
    ``gamma`` from eq. gamma_from_X. This is what the simulators evaluate along a
    trajectory (they integrate the normalized state), without a round trip
    through the polar state.

    Parameters
    ----------
    rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase : float or ndarray
        As :func:`feedback_normalized`.

    Returns
    -------
    a : float or ndarray
        Longitudinal acceleration (eq. acceleration_first) [m/s^2].
    varphi : float or ndarray
        Auxiliary steering input ``tan(phi)`` (eq. steering_1) [-].
    """
    delta = rho * bar_delta
    z = rho * bar_z
    n = N(k2 * rho * bar_delta)
    gamma = z - np.arctan(k2 * rho * bar_delta)
    hat_v = rho * bar_v
    _, varphi, hat_a = feedback_normalized(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase)
    p1, p2 = psi(z, gamma)
    # eq. acceleration_second
    tilde_a = rho * (
        hat_a
        - k1 * bar_v
        + k1 * n * p1 * rho * bar_z * bar_v
        + (p1 * rho * bar_z - 1.0 / n) * bar_v**2
    )
    # eq. acceleration_first
    a = tilde_a - k1 * (hat_v + k1 * n * rho) * (
        1.0
        + k2**3 * delta**2 / n**2
        - n * (p1 + k2**2 * delta / n**2 * p2) * z
    )
    return a, varphi


def steering_angle(varphi):
    """Steering angle ``phi = arctan(varphi)`` [rad], in ``(-pi/2, pi/2)``."""
    return np.arctan(varphi)


# ---------------------------------------------------------------------------
# Closed loop in range-normalized coordinates and the CLF
# ---------------------------------------------------------------------------


def closed_loop_normalized(log_rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase):
    """Right-hand side of the closed loop in ``(ln rho, bar_delta, bar_z, bar_v)``.

    eq. polar_bicycle_singular with ``tilde_varphi`` (eq. varphi_thm), ``varphi``
    (eq. steering_1) and ``hat_a`` (eq. hat_a_thm) substituted. The first
    component is ``d(ln rho)/dt = (d rho/dt) / rho``, which is bounded, so error
    control stays meaningful as ``rho -> 0`` (``docs/numerics.md``, trap 4).

    Parameters
    ----------
    log_rho : float or ndarray
        ``ln rho`` [-] (rho in m).
    bar_delta, bar_z : float or ndarray
        Range-normalized angles [1/m].
    bar_v : float or ndarray
        Range-normalized velocity [1/s].
    k1, k2, k3, k4, wheelbase : float or ndarray
        Gains and wheelbase L [m].

    Returns
    -------
    d_log_rho, d_bar_delta, d_bar_z, d_bar_v : float or ndarray
        Time derivatives [1/s], [1/(m s)], [1/(m s)], [1/s^2].
    """
    rho = np.exp(log_rho)
    z = rho * bar_z
    n = N(k2 * rho * bar_delta)
    gamma = z - np.arctan(k2 * rho * bar_delta)
    p1, p2 = psi(z, gamma)
    p2_m = p2 - rho * bar_delta * p1
    tilde_varphi, varphi, hat_a = feedback_normalized(
        rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4, wheelbase
    )
    d_log_rho = -k1 + k1 * n * p1 * rho * bar_z + (p1 * rho * bar_z - 1.0 / n) * bar_v
    d_bar_delta = (
        -k1 * (k2 - 1.0) * bar_delta
        + k1 * n * p2_m * bar_z
        + (p2_m * bar_z + (1.0 - k2) * bar_delta / n) * bar_v
    )
    d_bar_z = tilde_varphi - (varphi / wheelbase) * bar_v
    d_bar_v = hat_a
    return d_log_rho, d_bar_delta, d_bar_z, d_bar_v


def clf(rho, bar_delta, bar_z, bar_v):
    """The CLF ``V = (rho^2 + bar_delta^2 + bar_z^2 + bar_v^2) / 2`` (eq. CLF_singular)."""
    return 0.5 * (rho * rho + bar_delta * bar_delta + bar_z * bar_z + bar_v * bar_v)


def clf_derivative(rho, bar_delta, bar_z, bar_v, k1, k2, k3, k4):
    """Theorem 1's ``dV/dt = -k1 rho^2 - k1 (k2-1) bar_delta^2 - k3 bar_z^2 - k4 bar_v^2``.

    eq. dot_V_exp_sing.
    """
    return (
        -k1 * rho * rho
        - k1 * (k2 - 1.0) * bar_delta * bar_delta
        - k3 * bar_z * bar_z
        - k4 * bar_v * bar_v
    )


# ---------------------------------------------------------------------------
# The controller interface (bikepark.controllers.base)
# ---------------------------------------------------------------------------

#: The controller's own states: the continuous polar angle delta (``docs/numerics.md``,
#: trap 2) and the multiple of 2 pi that makes the initial gamma wrapped (trap 1).
N_STATES = 2
STATE_NAMES = ("delta", "theta_shift")


def initial_state(meas, target, p):
    """``(delta0, theta_shift, 0, 0)``: delta0 and gamma0 wrapped to ``(-pi, pi]``
    (:func:`bikepark.plant.bicycle.initial_polar`); ``theta_shift`` is the multiple of
    2 pi with ``gamma = delta - (theta + theta_shift) + theta*``."""
    kind, rho, delta, gamma, theta_shift = initial_polar(meas[0], meas[1], meas[2], meas[3],
                                                         target)
    return (delta, theta_shift, 0.0, 0.0)


def update(t, xc, meas, target, p):
    """Sampled control: delta of the measured pose, unwrapped from the previous sample."""
    measured = wrap_angle(np.arctan2(-(meas[1] - target[1]), -(meas[0] - target[0]))
                          - target[2])
    return (unwrap_to(measured, xc[0]), xc[1], 0.0, 0.0)


def derivative(t, xc, meas, target, p):
    """Continuous control: ``delta' = v sin(gamma) / rho`` (eq. dot_delta); 0 on the target."""
    rho = np.hypot(meas[0] - target[0], meas[1] - target[1])
    if rho == 0.0:
        return (0.0, 0.0, 0.0, 0.0)
    gamma = xc[0] - (meas[2] + xc[1]) + target[2]
    return (meas[3] * np.sin(gamma) / rho, 0.0, 0.0, 0.0)


def output(t, xc, meas, target, p):
    """``(a, phi)``: eq. acceleration_first and ``phi = arctan(varphi)`` (eq. steering_1)
    from the measured pose and the continuous delta. On the target itself (``rho = 0``,
    the excluded set, where the law is undefined) the command is ``(0, 0)``."""
    rho = np.hypot(meas[0] - target[0], meas[1] - target[1])
    if rho == 0.0:
        return 0.0, 0.0
    gamma = xc[0] - (meas[2] + xc[1]) + target[2]
    a, varphi = feedback_polar(rho, xc[0], gamma, meas[3], p[I_K1], p[I_K2], p[I_K3],
                               p[I_K4], p[I_L])
    return a, steering_angle(varphi)


def lyapunov(rho, delta, gamma, v, p):
    """The CLF ``V`` (eq. CLF_singular) at a polar state, with the law's ``k1, k2``."""
    _, bar_delta, bar_z, bar_v = polar_to_normalized(rho, delta, gamma, v, p[I_K1], p[I_K2])
    return clf(rho, bar_delta, bar_z, bar_v)


#: The type (registered under the entry point ``polar_bicycle``): Theorem 1's CLF and
#: rate, the range-normalized loop, the paper's gain sets for the tuner, the ``gains:``
#: shorthand.
CONTROLLER = ControllerType(
    "polar_bicycle", PolarBicycle, sys.modules[__name__],
    "the paper's law (Theorem 1): polar and range-normalized coordinates, backstepping",
    rate=PolarBicycle.lam.fget, normalized=True,
    references={f"paper_{label}": dict(zip(("k1", "k2", "k3", "k4"), gains, strict=True))
                for label, gains in PAPER_GAINS.items()},
    label="k = ({k1:g}, {k2:g}, {k3:g}, {k4:g})", shorthand=("k1", "k2", "k3", "k4"),
    color="#1f77b4")
