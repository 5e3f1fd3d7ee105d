"""The ``scipy`` engine, the reference: :func:`bikepark.sim.reference.simulate` (scipy's
DOP853) case by case, and the summaries in plain Python (the same
:func:`bikepark.sim.metrics.summarize_rows` the numba engine compiles)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ...errors import BikeparkError, ExcludedSetError
from .. import metrics
from ..case import Case, measurement_noise, noise_key
from ..contact import clearance_samples
from ..reference import simulate
from .base import (
    STATUS_EXCLUDED,
    STATUS_FAILED,
    STATUS_OK,
    ChunkResult,
    check_chunk,
    summarize_with,
)


def simulate_chunk_scipy(cases: Sequence[Case], rtol: float | None = None,
                         atol: float | None = None,
                         keys: Sequence[int] | None = None) -> ChunkResult:
    """Reference engine: each case with :func:`bikepark.sim.reference.simulate`.

    Parameters
    ----------
    cases : sequence of Case
        Cases sharing ``horizon`` and ``dt``.
    rtol, atol : float, optional
        Tolerances (the reference's defaults per path when omitted).
    keys : sequence of int, optional
        Noise stream per case (:func:`bikepark.sim.case.measurement_noise`).
    """
    t = check_chunk(cases)
    out = ChunkResult.empty(t, len(cases))
    out.plan_time = np.zeros(len(cases))
    out.compute_time = np.zeros(len(cases))
    for i, case in enumerate(cases):
        started = time.perf_counter()
        noise = None
        if case.sensing.noisy:
            noise = measurement_noise(case, noise_key(case) if keys is None else keys[i])
        try:
            traj = simulate(case, rtol=rtol, atol=atol, noise=noise)
        except ExcludedSetError as exc:
            out.status[i], out.message[i] = STATUS_EXCLUDED, str(exc)
            continue
        except (BikeparkError, ArithmeticError, ValueError) as exc:
            out.status[i], out.message[i] = STATUS_FAILED, f"{type(exc).__name__}: {exc}"
            continue
        n = len(traj)
        for name, row in out.columns.items():
            row[i, :n] = traj[name]
        out.n_valid[i] = n
        out.diverged[i] = traj.diverged
        out.plan_time[i] = traj.plan_time
        out.compute_time[i] = time.perf_counter() - started
        out.status[i], out.message[i] = STATUS_OK, ""
    return out


#: The contact checks' scan (:func:`bikepark.sim.contact.clearance_samples`), in Python.
scan_contact = clearance_samples


def summarize(result: ChunkResult, cases: Sequence[Case]):
    """:func:`bikepark.sim.metrics.summarize_rows`, run by the Python interpreter."""
    return summarize_with(metrics.summarize_rows, result, cases)
