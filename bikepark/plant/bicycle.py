"""The kinematic bicycle in Cartesian and polar coordinates (no I/O, no plotting).

Models follow python-control's ``(t, x, u, params)`` convention. States and
inputs are named in :data:`CARTESIAN_STATES`, :data:`POLAR_STATES` and
:data:`INPUTS`. Every function here is branch-free arithmetic on floats or numpy
arrays, so :mod:`bikepark.sim.engines.numba` compiles the same source.

The kinematics of eq. bicycle_cartesian are written once, in :func:`bicycle_rates`
(scalar); every closed loop calls it (both engines' Cartesian loops), and the models of
python-control (:func:`bicycle_cartesian`) and of CasADi
(:mod:`bikepark.planning.optimal`) are thin wrappers that pass their own ``cos``,
``sin`` and ``tan``.
"""

from __future__ import annotations

import math

import numpy as np

CARTESIAN_STATES = ("x", "y", "theta", "v")
POLAR_STATES = ("rho", "delta", "gamma", "v")
NORMALIZED_STATES = ("rho", "bar_delta", "bar_z", "bar_v")
INPUTS = ("accel", "steer")


def wrap_angle(angle):
    """Wrap an angle to ``(-pi, pi]`` [rad].

    Branch-free arithmetic (``-pi`` moves to ``pi`` by adding exactly ``2 pi``), so
    a scalar stays a scalar and the numba engine compiles the same code. This is the
    one angle wrap of bikepark: every other module calls it.
    """
    wrapped = np.mod(angle + np.pi, 2.0 * np.pi) - np.pi
    return wrapped + 2.0 * np.pi * (wrapped == -np.pi)


def bicycle_rates(theta, v, a, phi, wheelbase, cos=math.cos, sin=math.sin, tan=math.tan):
    """Right-hand side of the Cartesian kinematic bicycle (eq. bicycle_cartesian).

    Parameters
    ----------
    theta : float
        Heading [rad].
    v : float
        Velocity [m/s].
    a : float
        Applied acceleration [m/s^2].
    phi : float
        Applied steering angle [rad] in ``(-pi/2, pi/2)``.
    wheelbase : float
        Wheelbase L [m].
    cos, sin, tan : callable
        The trigonometric functions: ``math``'s by default (scalars, and what numba
        compiles); numpy's for arrays, CasADi's for its symbols.

    Returns
    -------
    tuple
        ``(x', y', theta', v') = (v cos theta, v sin theta, v tan(phi) / L, a)``.
    """
    return v * cos(theta), v * sin(theta), v * tan(phi) / wheelbase, a


def bicycle_cartesian(t, state, u, params):
    """Cartesian kinematic bicycle (eq. bicycle_cartesian).

    Parameters
    ----------
    t : float
        Time [s] (unused: the model is time invariant).
    state : array_like, shape (4, ...)
        ``x, y`` position [m], heading ``theta`` [rad], velocity ``v`` [m/s].
    u : array_like, shape (2, ...)
        Acceleration ``a`` [m/s^2] and steering angle ``phi`` [rad] in ``(-pi/2, pi/2)``.
    params : dict
        ``wheelbase``: L [m].

    Returns
    -------
    ndarray, shape (4, ...)
        :func:`bicycle_rates` of the state and the inputs.
    """
    x, y, theta, v = state
    a, phi = u
    return np.array(bicycle_rates(theta, v, a, phi, params["wheelbase"], np.cos, np.sin,
                                  np.tan))


def bicycle_polar(t, state, u, params):
    """Polar kinematic bicycle (eq. bicycle_polar) under ``phi = arctan(varphi)``.

    Parameters
    ----------
    t : float
        Time [s] (unused).
    state : array_like, shape (4, ...)
        ``rho`` [m] > 0, ``delta`` [rad], ``gamma`` [rad], ``v`` [m/s].
    u : array_like, shape (2, ...)
        Acceleration ``a`` [m/s^2] and auxiliary steering ``varphi = tan(phi)`` [-].
    params : dict
        ``wheelbase``: L [m].

    Returns
    -------
    ndarray, shape (4, ...)
        ``(-v cos gamma, v sin(gamma)/rho, v sin(gamma)/rho - v varphi / L, a)``.
    """
    rho, delta, gamma, v = state
    a, varphi = u
    wheelbase = params["wheelbase"]
    los = v / rho * np.sin(gamma)
    return np.array([-v * np.cos(gamma), los, los - v / wheelbase * varphi, a])


def cartesian_to_polar(x, y, theta, target=(0.0, 0.0, 0.0)):
    """Cartesian pose to polar coordinates for a target ``(x*, y*, theta*)`` (Table I).

    ``delta`` is the direction from the car to the target, relative to the
    target heading, ``atan2(-(y - y*), -(x - x*)) - theta*``, wrapped to
    ``(-pi, pi]``; it equals Table I's ``atan2(y - y*, x - x*) - theta* + pi``
    up to a multiple of 2 pi and makes mirror-image initial conditions give
    mirror-image runs (``docs/numerics.md``, trap 1). ``gamma = delta - theta + theta*``
    is wrapped to ``(-pi, pi]`` as well: use this map for initial conditions
    only; along a run delta and gamma are carried continuously.

    Parameters
    ----------
    x, y : float or ndarray
        Position [m].
    theta : float or ndarray
        Heading [rad].
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].

    Returns
    -------
    rho, delta, gamma : float or ndarray
        [m], [rad], [rad].
    """
    target_x, target_y, target_theta = target
    dx = x - target_x
    dy = y - target_y
    rho = np.hypot(dx, dy)
    delta = wrap_angle(np.arctan2(-dy, -dx) - target_theta)
    gamma = wrap_angle(delta - theta + target_theta)
    return rho, delta, gamma


def polar_to_cartesian(rho, delta, gamma, target=(0.0, 0.0, 0.0)):
    """Polar coordinates back to a Cartesian pose (inverse of :func:`cartesian_to_polar`).

    Parameters
    ----------
    rho : float or ndarray
        Distance to the target [m].
    delta, gamma : float or ndarray
        Polar and line-of-sight angles [rad] (any real value).
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].

    Returns
    -------
    x, y, theta : float or ndarray
        ``x = x* - rho cos(delta + theta*)``, ``y = y* - rho sin(delta + theta*)``,
        ``theta = delta - gamma + theta*`` (not wrapped) [m, m, rad].
    """
    target_x, target_y, target_theta = target
    direction = delta + target_theta
    return (target_x - rho * np.cos(direction), target_y - rho * np.sin(direction),
            delta - gamma + target_theta)


#: ``kind`` codes of :func:`initial_polar`: a start to simulate, a start already parked
#: (on the target, aligned and at rest), a start on the excluded set ``{rho = 0}``.
KIND_RUN, KIND_PARKED, KIND_EXCLUDED = 0, 1, 2


def initial_polar(x0, y0, theta0, v0, target=(0.0, 0.0, 0.0)):
    """Polar initial state of a start and where it lies with respect to the excluded set.

    Parameters
    ----------
    x0, y0 : float
        Initial position [m].
    theta0 : float
        Initial heading [rad].
    v0 : float
        Initial velocity [m/s].
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].

    Returns
    -------
    kind : int
        :data:`KIND_RUN`; :data:`KIND_PARKED` (``rho0 = 0``, aligned and at rest: the
        car stays put); :data:`KIND_EXCLUDED` (``rho0 = 0`` otherwise: the law is
        undefined there).
    rho, delta, gamma : float
        :func:`cartesian_to_polar` of the start [m], [rad], [rad].
    theta_shift : float
        The multiple of 2 pi to subtract from ``delta - gamma + theta*`` so that the
        output theta starts at ``theta0`` [rad].
    """
    target_theta = target[2]
    rho, delta, gamma = cartesian_to_polar(x0, y0, theta0, target)
    shift = (delta - gamma + target_theta) - theta0
    shift = 2.0 * np.pi * np.rint(shift / (2.0 * np.pi))
    kind = KIND_RUN
    if rho == 0.0:
        kind = KIND_EXCLUDED
        if wrap_angle(theta0 - target_theta) == 0.0 and v0 == 0.0:
            kind = KIND_PARKED
    return kind, rho, delta, gamma, shift
