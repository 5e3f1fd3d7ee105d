"""Exact propagation of the bicycle over one piece of a zero-order hold.

Under sampled control the plant is open-loop between two events (a sample, a command
arriving, the end of a rate-limited ramp; ``docs/realism.md``), and each applied input
is a known function of time there: ``base + slope s + gap exp(-s / tau)``
(:func:`bikepark.plant.actuators.hold_piece`). The state follows from a cascade of
integrals, not from an ODE that needs error control:

* ``v = v0 + int a`` and the signed distance ``S = int v``: closed forms
  (:func:`bikepark.plant.actuators.hold_integrals`);
* steering constant over the piece: a circle of curvature ``kappa = tan(phi) / L``
  whatever the speed profile, ``theta = theta0 + kappa S`` and
  ``x - x0 = S cos(theta0 + kappa S / 2) sinc(kappa S / 2)`` (likewise ``y`` with
  ``sin``), which has no cancellation and is the straight line at ``kappa = 0``
  (:func:`arc`): one piece, no step, at any steering angle;
* steering moving over the piece (a ramp, a lag): ``theta' = v tan(phi) / L`` and
  ``x' = v cos theta``, ``y' = v sin theta`` are explicit functions of time, integrated
  by Gauss-Legendre collocation on ``n`` nodes (:func:`spectral_piece`): ``theta`` at
  the nodes through the collocation integration matrix, which feeds ``x`` and ``y``; the
  end values are the ``n``-stage Gauss method's, of order ``2 n``.

The node count is chosen before the piece is integrated, from a bound on the integrand
(:func:`nodes_needed`; ``docs/numerics.md``, "exact sampled-data propagation"): the
integrands are analytic inside the Bernstein ellipse ``E_rho`` through the nearest pole
of ``tan(phi(s))`` (:func:`steer_pole`), and Gauss quadrature of a function bounded by
``M`` there errs by at most ``(64/15) M rho^(-2n) / (rho^2 - 1)`` (Trefethen, "Is
Gauss quadrature better than Clenshaw-Curtis?", SIAM Review 50, 2008, Thm 4.5). A piece
whose bound needs more than :data:`MAX_NODES` nodes is halved, at most
:data:`MAX_HALVINGS` times in a row. The work per piece is therefore bounded, and there
is no step-size control, no rejected step and no step cap.

The node tables are built once, with numpy, at import (:data:`GAUSS_NODES`,
:data:`GAUSS_WEIGHTS`, :data:`GAUSS_COLLOCATION`), and compiled into the kernels as
constants.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre

from ....plant.actuators import hold_integral, hold_integrals, hold_value
from ....plant.bicycle import bicycle_rates
from .cache import add_to_stamp

#: Most Gauss-Legendre nodes on one piece; a piece whose bound needs more is halved.
MAX_NODES = 20
#: Fewest nodes on a piece with moving steering.
MIN_NODES = 2
#: Halvings of one piece in a row at most (a pole of tan(phi) within ``2^-48`` of the
#: piece's length: the wheels a hair from 90 degrees and still turning); the last part
#: then gets :data:`MAX_NODES` nodes.
MAX_HALVINGS = 48
#: Relative error per piece that the node count aims at [-]: the unit roundoff.
QUADRATURE_EPS = 2.0 ** -53
#: ``ln((32/15) / QUADRATURE_EPS)``: Trefethen's bound on ``[-1, 1]`` (64/15) relative to
#: the integral's size (``2 M`` on that interval).
LN_BOUND = math.log(32.0 / 15.0 / QUADRATURE_EPS)


def _gauss_tables(n_max: int):
    """Gauss-Legendre nodes, weights and collocation matrices on ``[0, 1]`` for
    ``n = 1 .. n_max`` (row ``n``, the first ``n`` entries).

    The collocation matrix is ``A_ij = int_0^{c_i} l_j``, ``l_j`` the Lagrange polynomial
    of node ``j``: with ``f`` at the nodes, ``A f`` is the integral of ``f``'s interpolant
    from 0 to each node (the Gauss Runge-Kutta method's matrix). It is computed in the
    Legendre basis, where the discrete orthogonality of the Gauss rule inverts the
    Vandermonde matrix exactly: ``l_j = w_j sum_k (k + 1/2) P_k(x_j) P_k``.
    """
    nodes = np.zeros((n_max + 1, n_max))
    weights = np.zeros((n_max + 1, n_max))
    colloc = np.zeros((n_max + 1, n_max, n_max))
    for n in range(1, n_max + 1):
        x, w = legendre.leggauss(n)
        # Q[i, k] = int_{-1}^{x_i} P_k
        Q = np.empty((n, n))
        for k in range(n):
            coef = np.zeros(k + 1)
            coef[k] = 1.0
            antiderivative = legendre.legint(coef, lbnd=-1.0)
            Q[:, k] = legendre.legval(x, antiderivative)
        V = legendre.legvander(x, n - 1)  # V[j, k] = P_k(x_j)
        inverse = (w[:, None] * V) * (np.arange(n) + 0.5)  # [j, k]
        nodes[n, :n] = 0.5 * (x + 1.0)
        weights[n, :n] = 0.5 * w
        colloc[n, :n, :n] = 0.5 * Q @ inverse.T
    return nodes, weights, colloc


GAUSS_NODES, GAUSS_WEIGHTS, GAUSS_COLLOCATION = _gauss_tables(MAX_NODES)

#: The Bernstein-ellipse parameters tried by :func:`nodes_needed`, descending (ratio
#: 2^(1/4) from 2^14 to 2^(5/4)), with their semi-axes and logarithms.
RHO_GRID = 2.0 ** (np.arange(56, 4, -1) / 4.0)
RHO_MAJOR = 0.5 * (RHO_GRID + 1.0 / RHO_GRID)
RHO_MINOR = 0.5 * (RHO_GRID - 1.0 / RHO_GRID)
LN_RHO = np.log(RHO_GRID)
LN_RHO2M1 = np.log(RHO_GRID ** 2 - 1.0)

for _table in (GAUSS_NODES, GAUSS_WEIGHTS, GAUSS_COLLOCATION, RHO_GRID):
    add_to_stamp(_table.tobytes())  # compiled in as constants


def arc(x, y, theta, distance, curvature):
    """The pose after driving the signed ``distance`` [m] on a circle of ``curvature``
    [1/m] from ``(x, y, theta)`` [m, m, rad].

    ``theta + kappa S``, and ``x + S cos(theta + kappa S / 2) sinc(kappa S / 2)`` (``y``
    with ``sin``): the chord of the arc, free of cancellation, and the straight line at
    ``kappa = 0``.
    """
    half = 0.5 * curvature * distance
    chord = distance
    if half != 0.0:
        chord = distance * (math.sin(half) / half)
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + 2.0 * half


def _ellipse_parameter(re, im):
    """``rho`` of the Bernstein ellipse (foci -1 and 1) through ``re + i im``."""
    major = 0.5 * (math.hypot(re - 1.0, im) + math.hypot(re + 1.0, im))
    return major + math.sqrt(max(major * major - 1.0, 0.0))


def steer_pole(base, slope, gap, lag, h):
    """The pole of ``tan(phi(s))`` nearest to the piece ``[0, h]``, with ``phi`` as in
    :func:`bikepark.plant.actuators.hold_value`.

    Poles are where ``phi = pi/2 + k pi``. On a ramp (``slope != 0``) they are real,
    ``s = (pi/2 + k pi - base) / slope``, and the nearest are those of ``+-pi/2``. Under
    the lag, ``gap e^(-s/tau) = pi/2 + k pi - base = q_k gap`` gives
    ``s = -tau ln|q_k|``, real for ``q_k > 0`` and ``+-i pi tau`` off the real axis for
    ``q_k < 0``; the nearest is among ``k = -2 .. 1``.

    Returns
    -------
    rho : float
        Bernstein-ellipse parameter of the pole in ``zeta = 2 s / h - 1`` [-].
    rate : float
        ``|phi'|`` at the pole [rad/s].
    """
    best = math.inf
    rate = 0.0
    for k in range(-2, 2):
        pole = 0.5 * math.pi + k * math.pi
        if slope != 0.0:
            if k != 0 and k != -1:
                continue
            re = (pole - base) / slope
            im = 0.0
            d = abs(slope)
        else:
            q = (pole - base) / gap
            re = -lag * math.log(abs(q))
            im = math.pi * lag if q < 0.0 else 0.0
            d = abs(pole - base) / lag
        r = _ellipse_parameter(2.0 * re / h - 1.0, 2.0 * im / h)
        if r < best:
            best = r
            rate = d
    return best, rate


def nodes_needed(h, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope, p_gap, p_lag,
                 wheelbase):
    """Gauss-Legendre nodes that integrate the piece ``[0, h]`` to :data:`QUADRATURE_EPS`
    by the a-priori bound, or 0 if that needs more than :data:`MAX_NODES`.

    For each ``rho`` of :data:`RHO_GRID` below the pole's (:func:`steer_pole`), the
    integrands are bounded on the ellipse ``E_rho`` (semi-axes ``R, B`` in time) relative
    to their size on the piece:

    * ``|tan(phi)| <= 1 + 1 / (|phi'| d)``, ``d`` the distance from ``E_rho`` to the pole
      (at least ``(h/4) (rho_p - rho) (1 - 1 / (rho rho_p))``, on the major axis),
      against ``max(1, |tan(phi)|)`` at the piece's ends (phi is monotone on a piece);
    * ``|v| <= |v(h/2)| + R max|a|``, ``a`` continued to the ellipse (the lag's
      exponential grows like ``e^((R - h/2)/tau)``), against ``max |v|`` at the ends,
      the middle and ``|a(0)| h / 2``;
    * ``|cos theta|, |sin theta| <= e^|Im theta|`` with ``|Im theta| <= B max|theta'|``.

    The node count is the least ``n`` with ``(32/15) (M / M_piece) rho^(-2n) /
    (rho^2 - 1) <= QUADRATURE_EPS`` over the ``rho`` tried (descending, stopping once
    ``n`` grows again), at least :data:`MIN_NODES`.

    Parameters
    ----------
    h : float
        Length of the piece [s].
    v0 : float
        Speed at its start [m/s].
    a_base, a_slope, a_gap, a_lag : float
        The applied acceleration (:func:`bikepark.plant.actuators.hold_piece`).
    p_base, p_slope, p_gap, p_lag : float
        The applied steering angle, moving (``p_slope`` or ``p_gap`` not 0).
    wheelbase : float
        The car's L [m].

    Returns
    -------
    int
    """
    half = 0.5 * h
    v_mid = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, half)
    v_end = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, h)
    a_start = abs(hold_value(a_base, a_slope, a_gap, a_lag, 0.0))
    v_piece = max(abs(v0), abs(v_mid), abs(v_end), a_start * half)
    if v_piece == 0.0:
        return MIN_NODES  # at rest: nothing moves
    tan_piece = max(1.0, abs(math.tan(hold_value(p_base, p_slope, p_gap, p_lag, 0.0))),
                    abs(math.tan(hold_value(p_base, p_slope, p_gap, p_lag, h))))
    rho_p, dphi = steer_pole(p_base, p_slope, p_gap, p_lag, h)
    best = 0
    for j in range(RHO_GRID.shape[0]):
        rho = RHO_GRID[j]
        if rho >= rho_p:
            continue
        major = half * RHO_MAJOR[j]
        minor = half * RHO_MINOR[j]
        distance = 0.5 * half * (rho_p - rho) * (1.0 - 1.0 / (rho * rho_p))
        tan_bound = 1.0 + 1.0 / (dphi * distance)
        a_bound = abs(a_base) + abs(a_slope) * (major + half)
        if a_gap != 0.0:
            a_bound += abs(a_gap) * math.exp(min((major - half) / a_lag, 700.0))
        v_bound = abs(v_mid) + a_bound * major
        ln_ratio = (math.log(v_bound / v_piece)
                    + max(math.log(tan_bound / tan_piece),
                          minor * v_bound * tan_bound / wheelbase))
        if not ln_ratio < 1e3:
            continue
        n = int(math.ceil((LN_BOUND + ln_ratio - LN_RHO2M1[j]) / (2.0 * LN_RHO[j])))
        if best == 0 or n < best:
            best = n
        elif n > best:
            break
    if best == 0 or best > MAX_NODES:
        return 0
    return max(best, MIN_NODES)


def spectral_piece(n, h, x0, y0, theta0, v0, a_base, a_slope, a_gap, a_lag, p_base,
                   p_slope, p_gap, p_lag, wheelbase, work):
    """The pose after the piece ``[0, h]`` with moving steering, by ``n``-node
    Gauss-Legendre collocation (see the module docstring).

    ``work`` is scratch of shape (2, :data:`MAX_NODES`): the speed and ``theta'`` at the
    nodes. Returns ``x, y, theta`` [m, m, rad].
    """
    for j in range(n):
        sigma = h * GAUSS_NODES[n, j]
        v = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, sigma)
        phi = hold_value(p_base, p_slope, p_gap, p_lag, sigma)
        work[0, j] = v
        work[1, j] = bicycle_rates(0.0, v, 0.0, phi, wheelbase)[2]
    d_theta = 0.0
    dx = 0.0
    dy = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += GAUSS_COLLOCATION[n, i, j] * work[1, j]
        rates = bicycle_rates(theta0 + h * acc, work[0, i], 0.0, 0.0, wheelbase)
        b = GAUSS_WEIGHTS[n, i]
        d_theta += b * work[1, i]
        dx += b * rates[0]
        dy += b * rates[1]
    return x0 + h * dx, y0 + h * dy, theta0 + h * d_theta


def propagate(h, state, accel, steer, wheelbase, work):
    """Propagate ``state = [x, y, theta, v]`` (in place) over a piece of length ``h`` [s]
    with no event inside.

    Parameters
    ----------
    h : float
        [s], > 0.
    state : ndarray, shape (4,)
        ``x, y, theta, v`` at the piece's start; at its end on return.
    accel, steer : ndarray, shape (4,)
        Each input's ``base, slope, gap, lag`` at the piece's start
        (:func:`bikepark.plant.actuators.hold_piece` and the actuator's lag).
    wheelbase : float
        The car's L [m].
    work : ndarray, shape (2, MAX_NODES)
        Scratch.

    Returns
    -------
    int
        Sub-pieces integrated (1 for an arc).
    """
    a_base, a_slope, a_gap, a_lag = accel[0], accel[1], accel[2], accel[3]
    p_base, p_slope, p_gap, p_lag = steer[0], steer[1], steer[2], steer[3]
    x, y, theta, v0 = state[0], state[1], state[2], state[3]
    if p_slope == 0.0 and p_gap == 0.0:  # steering constant: an arc
        _, dv, ds = hold_integrals(a_base, a_slope, a_gap, a_lag, h)
        kappa = bicycle_rates(0.0, 1.0, 0.0, p_base, wheelbase)[2]
        x, y, theta = arc(x, y, theta, v0 * h + ds, kappa)
        state[0], state[1], state[2], state[3] = x, y, theta, v0 + dv
        return 1
    done = 0.0  # [s] of the piece integrated
    count = 0
    while True:
        remaining = h - done
        sub = remaining
        halvings = 0
        n = nodes_needed(sub, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope, p_gap,
                         p_lag, wheelbase)
        while n == 0 and halvings < MAX_HALVINGS:
            sub *= 0.5
            halvings += 1
            n = nodes_needed(sub, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope,
                             p_gap, p_lag, wheelbase)
        if n == 0:
            n = MAX_NODES
        x, y, theta = spectral_piece(n, sub, x, y, theta, v0, a_base, a_slope, a_gap,
                                     a_lag, p_base, p_slope, p_gap, p_lag, wheelbase, work)
        count += 1
        if halvings == 0:
            v0 += hold_integral(a_base, a_slope, a_gap, a_lag, sub)
            break
        # the rest of the piece: each input's shape moved on by ``sub``
        v0 += hold_integral(a_base, a_slope, a_gap, a_lag, sub)
        a_base, a_slope, a_gap = _advance(a_base, a_slope, a_gap, a_lag, sub)
        p_base, p_slope, p_gap = _advance(p_base, p_slope, p_gap, p_lag, sub)
        done += sub
    state[0], state[1], state[2], state[3] = x, y, theta, v0
    return count


def _advance(base, slope, gap, lag, sigma):
    """An input's ``base, slope, gap`` (:func:`bikepark.plant.actuators.hold_piece`)
    ``sigma`` [s] later."""
    if gap != 0.0:
        return base, slope, gap * math.exp(-sigma / lag)
    return base + slope * sigma, slope, gap
