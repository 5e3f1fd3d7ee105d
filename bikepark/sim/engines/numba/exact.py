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
Gauss quadrature better than Clenshaw-Curtis?", SIAM Review 50, 2008, Thm 4.5; the count
drops the ``1 / (rho^2 - 1)``, for the coupled stages). A piece whose bound needs more
than :data:`MAX_NODES` nodes is halved, at most :data:`MAX_HALVINGS` times in a row and
into :data:`MAX_SUBPIECES` sub-pieces at most. The work per piece is therefore bounded,
and there is no step-size control, no rejected step and no step cap.

The node tables are built once, with numpy, at import (:data:`GAUSS_NODES`,
:data:`GAUSS_WEIGHTS`, :data:`GAUSS_COLLOCATION`), and compiled into the kernels as
constants (a function of this file's source, which the compile cache's stamp covers).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre

from ....plant.actuators import hold_integral, hold_integrals, hold_value
from ....plant.bicycle import bicycle_rates

#: Most Gauss-Legendre nodes on one piece; a piece whose bound needs more is halved.
MAX_NODES = 20
#: Fewest nodes on a piece with moving steering.
MIN_NODES = 2
#: Halvings in a row at most, and sub-pieces at most, of one piece: the pole of tan(phi)
#: within ``2^-48`` of the piece (the wheels a hair from 90 degrees and still turning; a
#: ramp that ends on the float nearest 90 degrees has it there); the rest of the piece
#: then gets :data:`MAX_NODES` nodes in one go. Near a pole the sub-pieces shrink
#: geometrically towards it, so 48 halvings or 200 sub-pieces are reached only within a
#: few ulps of 90 degrees.
MAX_HALVINGS = 48
MAX_SUBPIECES = 200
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
#: The same tables packed, as the kernels read them (row ``n`` contiguous: a few cache
#: lines per piece): nodes and weights of ``n`` nodes from ``NODE_START[n]``, the
#: collocation matrix row by row from ``COLLOCATION_START[n]``.
NODE_START = np.array([n * (n - 1) // 2 for n in range(MAX_NODES + 2)])
COLLOCATION_START = np.array([sum(m * m for m in range(n)) for n in range(MAX_NODES + 2)])
PACKED_NODES = np.concatenate([GAUSS_NODES[n, :n] for n in range(MAX_NODES + 1)])
PACKED_WEIGHTS = np.concatenate([GAUSS_WEIGHTS[n, :n] for n in range(MAX_NODES + 1)])
PACKED_COLLOCATION = np.concatenate([GAUSS_COLLOCATION[n, :n, :n].ravel()
                                     for n in range(MAX_NODES + 1)])

#: The Bernstein-ellipse parameters :func:`nodes_needed` may try, ascending (ratio sqrt(2)
#: from 2^(3/2) to 2^12), with their semi-axes and logarithms.
RHO_GRID = 2.0 ** (np.arange(3, 25) / 2.0)
RHO_MAJOR = 0.5 * (RHO_GRID + 1.0 / RHO_GRID)
RHO_MINOR = 0.5 * (RHO_GRID - 1.0 / RHO_GRID)
INV_2LN_RHO = 0.5 / np.log(RHO_GRID)
INV_RHO = 1.0 / RHO_GRID


def arc(x, y, theta, distance, curvature):
    """The pose after driving the signed ``distance`` [m] on a circle of ``curvature``
    [1/m] from ``(x, y, theta)`` [m, m, rad].

    ``theta + kappa S``, and ``x + S cos(theta + kappa S / 2) sinc(kappa S / 2)`` (``y``
    with ``sin``): the chord of the arc, free of cancellation, and the straight line at
    ``kappa = 0``.
    """
    half = 0.5 * curvature * distance
    if abs(half) <= TURN_BELOW:  # sinc by its Taylor polynomial (see _turn)
        h2 = half * half
        chord = distance * (1.0 - h2 * (1.0 / 6.0) * (1.0 - h2 * (1.0 / 20.0) * (
            1.0 - h2 * (1.0 / 42.0) * (1.0 - h2 * (1.0 / 72.0)))))
    else:
        chord = distance * (math.sin(half) / half)
    mid = theta + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), theta + 2.0 * half


def _ellipse_parameter(re, im):
    """``rho`` of the Bernstein ellipse (foci -1 and 1) through ``re + i im``."""
    if im == 0.0:
        major = max(abs(re), 1.0)
    else:
        major = 0.5 * (math.hypot(re - 1.0, im) + math.hypot(re + 1.0, im))
    return major + math.sqrt(max(major * major - 1.0, 0.0))


def _ln_above(x):
    """An upper bound of ``ln x`` for ``x > 0`` without a logarithm where it is cheap:
    ``x - 1`` up to 2 (within 0.31), ``(x - 1) / sqrt(x)`` up to 16 (within 1.0), ``ln x``
    above."""
    if x <= 2.0:
        return x - 1.0
    if x <= 16.0:
        return (x - 1.0) / math.sqrt(x)
    return math.log(x)


def steer_pole(base, slope, gap, lag, h):
    """The pole of ``tan(phi(s))`` nearest to the piece ``[0, h]``, with ``phi`` as in
    :func:`bikepark.plant.actuators.hold_value`.

    Poles are where ``phi = pi/2 + k pi``. On a ramp (``slope != 0``) they are real,
    ``s = (pi/2 + k pi - base) / slope``, and the nearest are those of ``+-pi/2``, one
    ahead of the piece and one behind it. Under the lag, ``gap e^(-s/tau) = pi/2 + k pi
    - base = q_k gap`` gives ``s = -tau ln|q_k|``, real for ``q_k > 0`` and ``+-i pi
    tau`` off the real axis for ``q_k < 0``; the nearest is among ``k = -2 .. 1``.

    Returns
    -------
    rho : float
        Bernstein-ellipse parameter of the pole in ``zeta = 2 s / h - 1`` [-].
    rate : float
        ``|phi'|`` at the pole [rad/s].
    """
    if slope != 0.0:  # real poles: the one nearer to [0, h] has the smaller |zeta|
        zeta_up = abs(2.0 * (0.5 * math.pi - base) / (slope * h) - 1.0)
        zeta_down = abs(2.0 * (-0.5 * math.pi - base) / (slope * h) - 1.0)
        return _ellipse_parameter(min(zeta_up, zeta_down), 0.0), abs(slope)
    best = math.inf
    rate = 0.0
    for k in range(-2, 2):
        pole = 0.5 * math.pi + k * math.pi
        q = (pole - base) / gap
        re = -lag * math.log(abs(q))
        im = math.pi * lag if q < 0.0 else 0.0
        r = _ellipse_parameter(2.0 * re / h - 1.0, 2.0 * im / h)
        if r < best:
            best = r
            rate = abs(pole - base) / lag
    return best, rate


def _nodes_at(j, half, v_mid, inv_v, a_base, a_slope, a_gap, a_lag, inv_tan, rho_p,
              inv_rho_p, inv_dphi, inv_wheelbase):
    """The real-valued node count of the bound on the ellipse ``RHO_GRID[j]`` (see
    :func:`nodes_needed`; ``inv_*`` are reciprocals); inf where the bounds overflow."""
    rho = RHO_GRID[j]
    major = half * RHO_MAJOR[j]
    minor = half * RHO_MINOR[j]
    distance = 0.5 * half * (rho_p - rho) * (1.0 - INV_RHO[j] * inv_rho_p)
    tan_bound = 1.0 + inv_dphi / distance
    a_bound = abs(a_base) + abs(a_slope) * (major + half)
    if a_gap != 0.0:
        a_bound += abs(a_gap) * math.exp(min((major - half) / a_lag, 700.0))
    v_bound = abs(v_mid) + a_bound * major
    # the larger of ln(tan bound ratio) and |Im theta|; _ln_above(r) <= r - 1, so the
    # logarithm is needed only where |Im theta| is below r - 1 (the same value, cheaper)
    turning = minor * v_bound * tan_bound * inv_wheelbase
    tan_ratio = tan_bound * inv_tan
    if turning < tan_ratio - 1.0:
        turning = max(_ln_above(tan_ratio), turning)
    ln_ratio = _ln_above(v_bound * inv_v) + turning
    if not ln_ratio < 1e3:
        return math.inf
    return (LN_BOUND + ln_ratio) * INV_2LN_RHO[j]


#: Where :func:`nodes_needed` starts its search on a case's first piece: ``rho = 2^7``.
START_HINT = 11


def nodes_needed(h, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope, p_gap, p_lag,
                 wheelbase, tan_start, hint):
    """Gauss-Legendre nodes that integrate the piece ``[0, h]`` to :data:`QUADRATURE_EPS`
    by the a-priori bound (0 if that needs more than :data:`MAX_NODES`), and the index of
    :data:`RHO_GRID` that gave it.

    On the ellipse ``E_rho`` (semi-axes ``R, B`` in time) the integrands are bounded
    relative to their size on the piece:

    * ``|tan(phi)| <= 1 + 1 / (|phi'| d)``, ``d`` the distance from ``E_rho`` to the pole
      (:func:`steer_pole`; at least ``(h/4) (rho_p - rho) (1 - 1 / (rho rho_p))``, on the
      major axis), against ``max(1, |tan(phi)|)`` at the piece's ends (phi is monotone
      on a piece);
    * ``|v| <= |v(h/2)| + R max|a|``, ``a`` continued to the ellipse (the lag's
      exponential grows like ``e^((R - h/2)/tau)``), against ``max |v|`` at the ends,
      the middle and ``|a(0)| h / 2``;
    * ``|cos theta|, |sin theta| <= e^|Im theta|`` with ``|Im theta| <= B max|theta'|``.

    The logarithms of these ratios are bounded from above (:func:`_ln_above`). Gauss
    quadrature of a function bounded by ``M`` on ``E_rho`` errs by at most
    ``(64/15) M rho^(-2n) / (rho^2 - 1)``; the stage values of the collocation (theta at
    the nodes, feeding x and y) err like the product of two interpolation errors, so the
    node count is the least ``n`` with ``(32/15) (M / M_piece) rho^(-2n) <=
    QUADRATURE_EPS``, without quadrature's ``1 / (rho^2 - 1)`` (measured: about one node
    more than the least count that reaches rounding), at least :data:`MIN_NODES`. Every
    ``rho`` below the pole gives a valid count; the least is searched among the grid
    points next to ``hint`` (the previous piece's, :data:`START_HINT` at first), below
    the pole.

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
    tan_start : float
        ``tan(phi)`` at the piece's start.
    hint : int
        Index of :data:`RHO_GRID` to search around.

    Returns
    -------
    n : int
    index : int
    """
    half = 0.5 * h
    v_mid = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, half)
    v_end = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, h)
    a_start = abs(hold_value(a_base, a_slope, a_gap, a_lag, 0.0))
    v_piece = max(abs(v0), abs(v_mid), abs(v_end), a_start * half)
    if v_piece == 0.0:
        return MIN_NODES, hint  # at rest: nothing moves
    tan_end = _tan_ahead(tan_start, p_slope * h) if p_gap == 0.0 else math.nan
    if tan_end != tan_end:
        tan_end = math.tan(hold_value(p_base, p_slope, p_gap, p_lag, h))
    tan_piece = max(1.0, abs(tan_start), abs(tan_end))  # phi is monotone on a piece
    rho_p, dphi = steer_pole(p_base, p_slope, p_gap, p_lag, h)
    if not RHO_GRID[0] < rho_p:
        return 0, hint
    center = min(max(hint, 1), RHO_GRID.shape[0] - 2)
    if not RHO_GRID[center - 1] < rho_p:  # the pole came closer: start below it
        center = max(int(math.ceil(2.0 * math.log2(rho_p))) - 5, 1)
    inv_v = 1.0 / v_piece
    inv_tan = 1.0 / tan_piece
    inv_rho_p = 1.0 / rho_p
    inv_dphi = 1.0 / dphi
    inv_wheelbase = 1.0 / wheelbase
    best = math.inf
    index = center
    for j in range(center - 1, center + 2):
        if RHO_GRID[j] < rho_p:
            n = _nodes_at(j, half, v_mid, inv_v, a_base, a_slope, a_gap, a_lag, inv_tan,
                          rho_p, inv_rho_p, inv_dphi, inv_wheelbase)
            if n < best:
                best = n
                index = j
    if not best <= MAX_NODES:
        return 0, index
    return max(int(math.ceil(best)), MIN_NODES), index


#: ``|delta|`` [rad] up to which :func:`spectral_piece` turns ``(cos theta0, sin
#: theta0)`` by ``delta`` with Taylor polynomials (:func:`_turn`) instead of calling
#: ``cos`` and ``sin``: the omitted terms are below ``delta^10 / 10!``, 2e-19 here.
TURN_BELOW = 0.0625


def _turn(c0, s0, d):
    """``(cos(theta0 + d), sin(theta0 + d))`` from ``c0, s0 = cos theta0, sin theta0``,
    for ``|d| <=`` :data:`TURN_BELOW`."""
    d2 = d * d  # Horner in d^2, the constant ratios folded at compile time
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (
        1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0)))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (
        1.0 - d2 * (1.0 / 56.0))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


def _tan_ahead(t0, e):
    """``tan(phi0 + e)`` from ``t0 = tan(phi0)`` for ``|e| <=`` :data:`TURN_BELOW` and
    ``|t0 tan(e)| <= 1/2`` (else NaN): the addition theorem, with ``tan e`` a Taylor
    polynomial (the omitted terms are below ``0.004 e^13``, 1e-17 relative here)."""
    e2 = e * e
    te = e * (1.0 + e2 * (1.0 / 3.0 + e2 * (2.0 / 15.0 + e2 * (17.0 / 315.0 + e2 * (
        62.0 / 2835.0 + e2 * (1382.0 / 155925.0))))))
    if abs(t0 * te) > 0.5:
        return math.nan
    return (t0 + te) / (1.0 - t0 * te)


def _first(pair):
    return pair[0]


def _second(pair):
    return pair[1]


def _same(value):
    return value


def _rates(cos_sin, v, tan_phi, wheelbase):
    """:func:`bikepark.plant.bicycle.bicycle_rates` (the one right-hand side) from
    ``(cos theta, sin theta)`` and ``tan(phi)`` computed by the quadrature."""
    return bicycle_rates(cos_sin, v, 0.0, tan_phi, wheelbase, _first, _second, _same)


def spectral_piece(n, h, x0, y0, theta0, v0, a_base, a_slope, a_gap, a_lag, p_base,
                   p_slope, p_gap, p_lag, wheelbase, tan_start, work):
    """The pose after the piece ``[0, h]`` with moving steering, by ``n``-node
    Gauss-Legendre collocation (see the module docstring).

    ``work`` is scratch of shape (2, :data:`MAX_NODES`): the speed and ``theta'`` at the
    nodes. On a ramp of the steering, ``tan(phi)`` at the nodes comes from ``tan(phi)`` at
    the start by the addition theorem (:func:`_tan_ahead`), and ``cos theta, sin theta``
    from their values at the start by a rotation (:func:`_turn`), where those are exact
    to rounding (``tan_start``: ``tan(phi)`` at the start). Returns ``x, y, theta`` [m, m,
    rad].
    """
    t0 = tan_start if p_gap == 0.0 else math.nan
    nodes = NODE_START[n]
    rows = COLLOCATION_START[n]
    for j in range(n):
        sigma = h * PACKED_NODES[nodes + j]
        v = v0 + hold_integral(a_base, a_slope, a_gap, a_lag, sigma)
        work[0, j] = v
        e = p_slope * sigma
        tan_phi = _tan_ahead(t0, e) if abs(e) <= TURN_BELOW else math.nan
        if tan_phi != tan_phi:  # the addition theorem does not hold here
            tan_phi = math.tan(hold_value(p_base, p_slope, p_gap, p_lag, sigma))
        work[1, j] = _rates((1.0, 0.0), v, tan_phi, wheelbase)[2]
    c0, s0, _, _ = bicycle_rates(theta0, 1.0, 0.0, 0.0, wheelbase)
    d_theta = 0.0
    dx = 0.0
    dy = 0.0
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += PACKED_COLLOCATION[rows + i * n + j] * work[1, j]
        d = h * acc  # theta at node i, from theta0
        if abs(d) <= TURN_BELOW:
            rate_x, rate_y, _, _ = _rates(_turn(c0, s0, d), work[0, i], 0.0, wheelbase)
        else:
            rate_x, rate_y, _, _ = bicycle_rates(theta0 + d, work[0, i], 0.0, 0.0, wheelbase)
        b = PACKED_WEIGHTS[nodes + i]
        d_theta += b * work[1, i]
        dx += b * rate_x
        dy += b * rate_y
    return x0 + h * dx, y0 + h * dy, theta0 + h * d_theta


def propagate(h, y, row, accel, steer, wheelbase, work, hint):
    """Propagate the state ``y[row] = x, y, theta, v`` (in place) over a piece of length
    ``h`` [s] with no event inside.

    Parameters
    ----------
    h : float
        [s], > 0.
    y : ndarray, shape (k, 4)
        States; row ``row`` at the piece's start, at its end on return.
    row : int
    accel, steer : tuple of float
        Each input's ``(base, slope, gap, lag)`` at the piece's start
        (:func:`bikepark.plant.actuators.hold_piece` and the actuator's lag).
    wheelbase : float
        The car's L [m].
    work : ndarray, shape (2, MAX_NODES)
        Scratch.
    hint : int
        Where :func:`nodes_needed` starts its search (the previous piece's index).

    Returns
    -------
    count : int
        Sub-pieces integrated (1 for an arc).
    hint : int
        The index for the next piece.
    """
    a_base, a_slope, a_gap, a_lag = accel
    p_base, p_slope, p_gap, p_lag = steer
    x, yy, theta, v0 = y[row, 0], y[row, 1], y[row, 2], y[row, 3]
    if p_slope == 0.0 and p_gap == 0.0:  # steering constant: an arc
        _, dv, ds = hold_integrals(a_base, a_slope, a_gap, a_lag, h)
        kappa = bicycle_rates(0.0, 1.0, 0.0, p_base, wheelbase)[2]
        x, yy, theta = arc(x, yy, theta, v0 * h + ds, kappa)
        y[row, 0], y[row, 1], y[row, 2], y[row, 3] = x, yy, theta, v0 + dv
        return 1, hint
    done = 0.0  # [s] of the piece integrated
    count = 0
    while True:
        sub = h - done
        halvings = 0
        tan_start = math.tan(hold_value(p_base, p_slope, p_gap, p_lag, 0.0))
        n, hint = nodes_needed(sub, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope,
                               p_gap, p_lag, wheelbase, tan_start, hint)
        while n == 0 and halvings < MAX_HALVINGS:
            sub *= 0.5
            halvings += 1
            n, hint = nodes_needed(sub, v0, a_base, a_slope, a_gap, a_lag, p_base, p_slope,
                                   p_gap, p_lag, wheelbase, tan_start, hint)
        if n == 0 or count + 1 >= MAX_SUBPIECES:  # within ulps of the pole: the rest at once
            n = MAX_NODES
            sub = h - done
            halvings = 0
        x, yy, theta = spectral_piece(n, sub, x, yy, theta, v0, a_base, a_slope, a_gap,
                                      a_lag, p_base, p_slope, p_gap, p_lag, wheelbase,
                                      tan_start, work)
        count += 1
        v0 += hold_integral(a_base, a_slope, a_gap, a_lag, sub)
        if halvings == 0:
            break
        # the rest of the piece: each input's shape moved on by ``sub``
        a_base, a_slope, a_gap = _advance(a_base, a_slope, a_gap, a_lag, sub)
        p_base, p_slope, p_gap = _advance(p_base, p_slope, p_gap, p_lag, sub)
        done += sub
    y[row, 0], y[row, 1], y[row, 2], y[row, 3] = x, yy, theta, v0
    return count, hint


def _advance(base, slope, gap, lag, sigma):
    """An input's ``base, slope, gap`` (:func:`bikepark.plant.actuators.hold_piece`)
    ``sigma`` [s] later."""
    if gap != 0.0:
        return base, slope, gap * math.exp(-sigma / lag)
    return base + slope * sigma, slope, gap
