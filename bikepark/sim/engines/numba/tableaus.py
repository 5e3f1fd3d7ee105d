"""Butcher tableaus of the compiled integrator's three Runge-Kutta pairs.

The Dormand-Prince tableaus (``"RK45"``, ``"DOP853"``) are read from scipy
(:mod:`scipy.integrate._ivp`), not retyped; Tsitouras 5(4)'s (``"Tsit5"``) is
:func:`tsit5_tableau`, checked against the order conditions in
``tests/test_engine.py``. :func:`load_tableaus` keeps them in a small ``.npz`` next to
the compile cache, so a process that only loads compiled kernels never imports scipy.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from ....errors import ParameterError
from .cache import cache_dirs

#: Method name -> code (the layout :func:`_tableau` returns: 0 RK45-like, 1 DOP853).
METHOD_CODES = {"Tsit5": 2, "RK45": 0, "DOP853": 1}


def _tableau(method: str):
    """Arrays of ``method`` in the layout of the integrator (:mod:`.integrator`).

    Returns ``(code, order, n_stages, A, B, C, E, E3, D)``: ``A`` holds the
    stages and, for DOP853, the three extra stages of the dense output,
    ``E`` (RK45) or ``E5``, ``E3`` (DOP853) the error weights, ``D`` the dense
    output matrix (RK45: ``P``).
    """
    from scipy.integrate._ivp import dop853_coefficients as dc
    from scipy.integrate._ivp import rk

    if method == "DOP853":
        s = dc.N_STAGES
        A = np.ascontiguousarray(dc.A, dtype=float)
        C = np.ascontiguousarray(dc.C, dtype=float)
        return (1, rk.DOP853.error_estimator_order, s, A, np.array(dc.B, float), C,
                np.array(dc.E5, float), np.array(dc.E3, float),
                np.ascontiguousarray(dc.D, dtype=float))
    if method == "RK45":
        cls = rk.RK45
        s = cls.n_stages
        A = np.zeros((s + 1, s + 1))
        A[:s, :s - 1] = cls.A
        C = np.zeros(s + 1)
        C[:s] = cls.C
        return (0, cls.error_estimator_order, s, A, np.array(cls.B, float), C,
                np.array(cls.E, float), np.zeros(s + 1), np.ascontiguousarray(cls.P, float))
    if method == "Tsit5":
        return tsit5_tableau()
    raise ParameterError("method", method, f"one of {', '.join(METHOD_CODES)}")


def tsit5_tableau():
    """Tsitouras' 5(4) pair with its free 4th-order interpolant, in RK45's layout.

    Ch. Tsitouras, "Runge-Kutta pairs of order 5(4) satisfying only the first
    column simplifying assumption", Comput. Math. Appl. 62 (2011) 770-775; the
    float64 values as tabulated by OrdinaryDiffEq.jl (``Tsit5ConstantCacheActual``,
    ``Tsit5Interp``). 7 stages, first same as last; the 5th-order solution uses
    the last row of ``A`` (``a7j``), the error weights are ``b_hat - b``, and the
    interpolant is ``y_old + h sum_i K_i b_i(x)`` with
    ``b_i(x) = sum_r P[i, r] x^(r+1)``. ``tests/test_engine.py`` checks the order
    conditions (5 for the step, 4 for the embedded pair and the interpolant).
    """
    s = 6
    A = np.zeros((s + 1, s + 1))
    A[1, 0] = 0.161
    A[2, :2] = (-0.008480655492356989, 0.335480655492357)
    A[3, :3] = (2.8971530571054935, -6.359448489975075, 4.3622954328695815)
    A[4, :4] = (5.325864828439257, -11.748883564062828, 7.4955393428898365,
                -0.09249506636175525)
    A[5, :5] = (5.86145544294642, -12.92096931784711, 8.159367898576159, -0.071584973281401,
                -0.028269050394068383)
    B = np.array([0.09646076681806523, 0.01, 0.4798896504144996, 1.379008574103742,
                  -3.290069515436081, 2.324710524099774])
    C = np.array([0.0, 0.161, 0.327, 0.9, 0.9800255409045097, 1.0, 0.0])
    E = np.array([-0.00178001105222577714, -0.0008164344596567469, 0.007880878010261995,
                  -0.1447110071732629, 0.5823571654525552, -0.45808210592918697,
                  0.015151515151515152])
    P = np.array([
        [1.0, -2.763706197274826, 2.9132554618219126, -1.0530884977290216],
        [0.0, 0.13169999999999998, -0.2234, 0.1017],
        [0.0, 3.9302962368947516, -5.941033872131505, 2.490627285651253],
        [0.0, -12.411077166933676, 30.33818863028232, -16.548102889244902],
        [0.0, 37.50931341651104, -88.1789048947664, 47.37952196281928],
        [0.0, -27.896526289197286, 65.09189467479366, -34.87065786149661],
        [0.0, 1.5, -4.0, 2.5],
    ])
    return (0, 4, s, A, B, C, E, np.zeros(s + 1), P)


def load_tableaus() -> dict:
    """The tableaus of :data:`METHOD_CODES`, read from scipy once per machine.

    Importing :mod:`scipy.integrate` costs more per process than
    loading the compiled kernels; the arrays are therefore kept in a small
    ``.npz`` next to the compile cache, keyed on the size and mtime of scipy's
    ``rk.py`` and ``dop853_coefficients.py`` (found without importing scipy).
    """
    import importlib.util

    spec = importlib.util.find_spec("scipy")
    key = "none"
    if spec is not None and spec.submodule_search_locations:
        ivp = Path(list(spec.submodule_search_locations)[0]) / "integrate" / "_ivp"
        try:
            stats = [os.stat(ivp / f) for f in ("rk.py", "dop853_coefficients.py")]
            key = hashlib.sha256(repr([(st.st_size, st.st_mtime_ns) for st in stats])
                                 .encode()).hexdigest()[:16]
        except OSError:
            pass
    name = f"tableaus-{key}.npz"
    for directory in cache_dirs():
        path = directory / name
        if path.exists():
            try:
                with np.load(path) as data:
                    items = {k: data[k] for k in data.files}
                return {m: tuple(items[f"{m}_{k}"].item() if items[f"{m}_{k}"].ndim == 0
                                 else items[f"{m}_{k}"] for k in range(9))
                        for m in METHOD_CODES}
            except (OSError, KeyError, ValueError):
                pass
    tableaus = {m: _tableau(m) for m in METHOD_CODES}
    arrays = {f"{m}_{k}": np.asarray(v) for m, tab in tableaus.items()
              for k, v in enumerate(tab)}
    for directory in cache_dirs():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            tmp = directory / f"{name}.{os.getpid()}.tmp.npz"
            np.savez(tmp, **arrays)
            os.replace(tmp, directory / name)
            break
        except OSError:
            continue
    return tableaus


#: The tableau of every method, by name.
TABLEAUS = load_tableaus()
