"""Why a compiled kernel stopped a case, and what that means in public.

The kernels (:mod:`.integrator`, :mod:`.sampled`) report one ``CODE_*`` per case;
:data:`KERNEL_STATUS` is the one table from those codes to the public ``status`` of
:mod:`bikepark.sim.engines.base` (``ok``, ``failed``, ``excluded``) and the reason a
failed case gives. Where a start lies (:data:`bikepark.plant.bicycle.KIND_RUN`,
``KIND_PARKED``, ``KIND_EXCLUDED``) decides whether a kernel sees the case at all
(:data:`START_STATUS`). ``docs/glossary.md`` lists the public statuses.
"""

from __future__ import annotations

from ....plant.bicycle import KIND_EXCLUDED, KIND_PARKED, KIND_RUN
from ..base import STATUS_EXCLUDED, STATUS_FAILED, STATUS_OK

#: Per-case codes of the kernels.
(CODE_OK, CODE_NONFINITE, CODE_STEP_SMALL, CODE_MAX_STEPS, CODE_SKIP, CODE_DIVERGED,
 CODE_STIFF) = range(7)

#: Kernel code -> (public status, reason of a failed case; ``{max_steps}`` is filled in).
#: ``CODE_DIVERGED`` is an ``ok`` case whose outcome is ``diverged``; ``CODE_STIFF`` is
#: ``failed`` only where no implicit solver takes the case over
#: (:func:`bikepark.sim.engines.numba.engine.integrate_normalized`); ``CODE_SKIP`` is a
#: start the kernel was not given (:data:`START_STATUS` decides its status).
KERNEL_STATUS = {
    CODE_OK: (STATUS_OK, ""),
    CODE_DIVERGED: (STATUS_OK, ""),
    CODE_NONFINITE: (STATUS_FAILED, "non-finite state or right-hand side"),
    CODE_STEP_SMALL: (STATUS_FAILED,
                      "required step size is less than spacing between numbers"),
    CODE_MAX_STEPS: (STATUS_FAILED, "maximum number of steps ({max_steps}) exceeded"),
    CODE_STIFF: (STATUS_FAILED, "stiff: the explicit steps are limited by stability"),
    CODE_SKIP: (STATUS_FAILED, "not simulated"),
}

#: Start kind -> public status without simulation (None: the kernel simulates it).
START_STATUS = {KIND_RUN: None, KIND_PARKED: STATUS_OK, KIND_EXCLUDED: STATUS_EXCLUDED}


def finish_case(i, code, t, count, jj, status, t_reached, nfev, n_done):
    """Record case ``i``'s end in the kernels' outputs: its code, the time reached [s],
    the work done (right-hand-side evaluations, or pieces) and the samples written."""
    status[i] = code
    t_reached[i] = t
    nfev[i] = count
    n_done[i] = jj
