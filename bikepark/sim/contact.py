"""Contact of the car's body with the scene: the checks, the first contact, the stop.

A case with a scene (:attr:`bikepark.sim.case.Case.scene`) is checked for contact
(``docs/controllers.md``, "the car's body and the scene"): the clearance of its body
(eq. scene_clearance, :func:`bikepark.plant.scene.scene_clearance`, the one geometry of
:mod:`bikepark.plant.geometry`) is evaluated at check instants at most
:data:`CONTACT_TRAVEL` of travel of any body point apart (eq. body_travel), so a contact
cannot slip between two checks, nor be deeper than half that when it is found.

The check instants are the samples of a refined output grid: the engine integrates the
case with the output step ``dt / m`` (its integration does not depend on the output grid:
the adaptive loops sample their dense output, the sampled loop its exact pieces), the
travel bound between every two consecutive samples is computed from their speeds,
accelerations and steering (:func:`clearance_samples`), and where it exceeds
:data:`CONTACT_TRAVEL` the case is integrated again with ``m`` raised accordingly
(:func:`simulate_with_contact`). Every output sample of the case's own grid is one of the
checks. Then:

- ``min_clearance`` is the least clearance over the checks up to the stop;
- ``t_contact`` is the first time the clearance goes below 0, interpolated linearly
  between the last check at or above 0 and the first below;
- a case with contact stops, like a diverging one, at the first output sample at or
  after ``t_contact``: its outcome is ``collided`` (:data:`bikepark.sim.metrics.OUTCOMES`),
  exactly where ``min_clearance < 0``, and the chunk goes on.

A case whose refined run stops past a divergence bound (checked at the refined samples)
keeps its output samples up to the last one at or before that check.

:func:`clearance_samples` is scalar, allocation-free Python: the numba engine compiles
it from the same bytecode, the scipy engine runs it as it is.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from ..errors import SimulationError
from ..plant.body import body_radius, step_travel_bound
from ..plant.scene import scene_clearance
from .case import Case

#: The most any body point may travel between two contact checks [m] (eq. body_travel).
CONTACT_TRAVEL = 0.01
#: The speed [m/s] and the steering tangent [-] the first refined grid is made for; where
#: a case goes faster or steers harder, its checks are refined further.
GRID_SPEED, GRID_STEER_TAN = 2.0, 0.7
#: Refinements of one case at most (each multiplies ``m`` by the excess of the travel).
MAX_REFINEMENTS = 4
#: Samples of a refined grid at most, per case (memory: about 100 bytes per sample).
MAX_CHECK_SAMPLES = 2_000_000


def clearance_samples(t, n, x, y, theta, v, accel, steer, wheelbase, scene, length, width,
                      rear_overhang, clearance, travel):
    """The clearance at each of ``n`` samples and the travel bound from the previous one.

    Parameters
    ----------
    t : ndarray, shape (m,)
        Sample times [s].
    n : int
        Valid samples.
    x, y, theta, v, accel, steer : ndarray
        Rear-axle pose [m, m, rad], speed [m/s], applied acceleration [m/s^2] and
        steering angle [rad] at the samples.
    wheelbase : float
        The plant's wheelbase L [m] (the turn rate is ``v tan(steer) / L``,
        eq. bicycle_cartesian).
    scene : ndarray
        The flat scene (:meth:`bikepark.plant.scene.Scene.to_array`).
    length, width, rear_overhang : float
        The body [m] (eq. body_rectangle).
    clearance : ndarray, shape (m,)
        Out: eq. scene_clearance at sample ``j`` [m].
    travel : ndarray, shape (m,)
        Out: a bound on the travel of any body point from sample ``j - 1`` to ``j``
        (eq. body_travel with the larger speed of the two, plus half the step times the
        larger acceleration, and the larger steering tangent) [m]; 0 at ``j = 0``.

    Returns
    -------
    float
        The largest travel bound between two samples [m].
    """
    radius = body_radius(length, width, rear_overhang)
    worst = 0.0
    for j in range(n):
        clearance[j] = scene_clearance(scene, x[j], y[j], theta[j], length, width,
                                       rear_overhang)
        if j == 0:
            travel[j] = 0.0
            continue
        h = t[j] - t[j - 1]
        speed = max(abs(v[j]), abs(v[j - 1])) + 0.5 * h * max(abs(accel[j]), abs(accel[j - 1]))
        tangent = max(abs(math.tan(steer[j])), abs(math.tan(steer[j - 1])))
        travel[j] = step_travel_bound(speed, speed * tangent / wheelbase, h, radius)
        if travel[j] > worst:
            worst = travel[j]
    return worst


def first_grid_factor(case: Case) -> int:
    """``m`` of a case's first refined grid: :data:`CONTACT_TRAVEL` of travel per sample
    at :data:`GRID_SPEED` and :data:`GRID_STEER_TAN` (eq. body_travel)."""
    body = case.body
    travel = step_travel_bound(GRID_SPEED, GRID_SPEED * GRID_STEER_TAN / case.plant.wheelbase,
                               case.dt, body.radius)
    return max(1, math.ceil(travel / CONTACT_TRAVEL))


def contact_summary(t, clearance, n, m):
    """Where a refined run of ``n`` samples (every ``m``-th one an output sample) stops,
    and its contact metrics.

    Returns
    -------
    n_out : int
        Output samples kept (up to the first one at or after the first contact).
    min_clearance : float
        Least clearance of the refined samples up to the last kept output sample [m].
    t_contact : float
        The first time the clearance goes below 0 (NaN: none) [s].
    """
    below = np.flatnonzero(clearance[:n] < 0.0)
    if below.size == 0:
        n_out = (n - 1) // m + 1
        return n_out, float(np.min(clearance[:(n_out - 1) * m + 1])), math.nan
    jc = int(below[0])
    if jc == 0:
        t_contact = float(t[0])
    else:
        c0, c1 = clearance[jc - 1], clearance[jc]
        t_contact = float(t[jc - 1] + (t[jc] - t[jc - 1]) * c0 / (c0 - c1))
    k = min(-(-jc // m), (n - 1) // m)
    return k + 1, float(np.min(clearance[:k * m + 1])), t_contact


def simulate_with_contact(run: Callable, cases: Sequence[Case], keys: Sequence[int] | None,
                          scan: Callable):
    """A chunk simulated by ``run`` with the contact checks of its cases with a scene.

    Parameters
    ----------
    run : callable
        ``run(cases, keys) -> ChunkResult``: an engine.
    cases : sequence of Case
        The chunk.
    keys : sequence of int or None
        Noise streams per case.
    scan : callable
        :func:`clearance_samples`, compiled or not.

    Returns
    -------
    ChunkResult
        With ``min_clearance``, ``t_contact`` and ``collided`` per case (NaN and False
        without a scene).
    """
    from .engines.base import STATUS_FAILED, STATUS_OK, ChunkResult

    n = len(cases)
    with_scene = [i for i, c in enumerate(cases) if c.scene is not None]
    if len(with_scene) < n:
        scened = set(with_scene)
        plain = [i for i in range(n) if i not in scened]
        sub = run([cases[i] for i in plain], None if keys is None else [keys[i] for i in plain])
        if not with_scene:
            result = sub
        else:
            result = ChunkResult.empty(sub.t, n)
            result.plan_time, result.compute_time = np.zeros(n), np.zeros(n)
            _copy_rows(result, plain, sub, range(len(plain)), 1, None)
    else:
        result = ChunkResult.empty(cases[0].times, n)
        result.plan_time, result.compute_time = np.zeros(n), np.zeros(n)
    result.min_clearance = np.full(n, np.nan)
    result.t_contact = np.full(n, np.nan)
    result.collided = np.zeros(n, dtype=np.bool_)
    for i in with_scene:
        case = cases[i]
        m = first_grid_factor(case)
        horizon = case.horizon
        for _ in range(MAX_REFINEMENTS + 1):
            steps = round(horizon / case.dt)
            if steps * m + 1 > MAX_CHECK_SAMPLES:
                result.status[i] = STATUS_FAILED
                result.message[i] = (f"SimulationError: the contact checks need more than "
                                     f"{MAX_CHECK_SAMPLES} samples ({m} per output step)")
                break
            fine = replace(case, horizon=horizon, dt=case.dt / m)
            sub = run([fine], None if keys is None else [keys[i]])
            if sub.status[0] != STATUS_OK:
                _copy_rows(result, [i], sub, [0], m, None)
                break
            nf = int(sub.n_valid[0])
            cols = {name: np.ascontiguousarray(sub.columns[name][0]) for name in
                    ("x", "y", "theta", "v", "accel", "steer")}
            clearance = np.empty(len(sub.t))
            travel = np.empty(len(sub.t))
            body = case.body
            scan(np.ascontiguousarray(sub.t), nf, cols["x"], cols["y"], cols["theta"],
                 cols["v"], cols["accel"], cols["steer"], case.plant.wheelbase,
                 case.scene.to_array(), body.length, body.width, body.rear_overhang,
                 clearance, travel)
            n_out, least, t_contact = contact_summary(sub.t, clearance, nf, m)
            worst = float(np.max(travel[:(n_out - 1) * m + 1]))
            if not math.isfinite(worst):
                raise SimulationError("non-finite travel bound")  # pragma: no cover
            if worst > CONTACT_TRAVEL:
                # the checks so far stay checks (m grows by an integer factor); a case with
                # contact stops by the sample it stopped at so far
                m *= math.ceil(1.05 * worst / CONTACT_TRAVEL)
                if math.isfinite(t_contact):
                    horizon = max(1, n_out - 1) * case.dt
                continue
            _copy_rows(result, [i], sub, [0], m, n_out)
            result.min_clearance[i] = least
            result.t_contact[i] = t_contact
            result.collided[i] = least < 0.0
            if result.collided[i]:
                result.diverged[i] = False
            break
        else:
            result.status[i] = STATUS_FAILED
            result.message[i] = (f"SimulationError: the contact checks were refined "
                                 f"{MAX_REFINEMENTS} times and still exceed "
                                 f"{CONTACT_TRAVEL:g} m of travel between two")
    return result


def _copy_rows(result, rows, sub, sub_rows, m: int, n_out: int | None) -> None:
    """Rows ``sub_rows`` of ``sub`` (every ``m``-th sample) into rows ``rows`` of
    ``result``; ``n_out``: valid output samples (None: from ``sub``)."""
    for i, j in zip(rows, sub_rows, strict=True):
        result.status[i], result.message[i] = sub.status[j], sub.message[j]
        if n_out is None:
            k = 0 if sub.n_valid[j] == 0 else (int(sub.n_valid[j]) - 1) // m + 1
        else:
            k = n_out
        for name, values in sub.columns.items():
            result.columns[name][i, :] = np.nan
            result.columns[name][i, :k] = values[j, ::m][:k]
        result.n_valid[i] = k
        result.diverged[i] = sub.diverged[j] and (n_out is None
                                                  or k == (int(sub.n_valid[j]) - 1) // m + 1)
        if sub.plan_time is not None:
            result.plan_time[i] = sub.plan_time[j]
        if sub.compute_time is not None:
            result.compute_time[i] += sub.compute_time[j]
