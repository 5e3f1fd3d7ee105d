"""The ``numba`` engine: an adaptive explicit Runge-Kutta pair compiled with numba.

The closed loop is integrated in ``(ln rho, bar_delta, bar_z, bar_v)``, like
:func:`bikepark.simulate.simulate` (eq. polar_bicycle_singular with the law
substituted, numerics notes trap 4), looping over the cases of a chunk in
compiled code, with one of three pairs: Tsitouras 5(4) (``"Tsit5"``, the
default, free 4th-order dense output), Dormand-Prince 5(4) (``"RK45"``, same
structure) or Dormand-Prince 8(5,3) (``"DOP853"``, 7th-order dense output).
Outputs on the case grid ``t = 0, dt, ..., T`` come from the dense output, not
from stopping at each sample. The step-size controller, the initial step and
the dense output are scipy's (:mod:`scipy.integrate._ivp.rk`); the Dormand-Prince
tableaus are read from scipy (once per machine, see :func:`_load_tableaus`), not
retyped; Tsit5's is :func:`tsit5_tableau`, checked against the order conditions
in ``tests/test_engine.py``.

Error norm: scipy's weighted RMS norm with weights ``atol + rtol |y_k|``, divided
by ``max(1, rho)`` [m]. The stored outputs x, y, theta, v are, to first order,
``rho`` times the errors of the normalized states (``theta = rho bar_z - ...``,
``v = rho bar_v + ...``), so while the car is more than a metre from the target
the steps are controlled in the units the user reads; closer in, the norm is
scipy's. Without this factor the worst errors sat in the first tenth of a
second of the start-up transient, at rho of 5 m, and jumped erratically with
the tolerance; with it the same accuracy costs fewer steps.

Why Tsit5 (measured, ``benchmarks/RESULTS.md``): at their defaults, which meet
the 1e-6 bar on issue 6's workload with a margin, Tsit5 needs about 1,750
right-hand-side evaluations per case, RK45 about 2,300 and DOP853 about 3,500
(both Dormand-Prince pairs lose in the violent start-up transient, where their
dense output, not the step error estimate, is what misses).

Single source of truth for the law
----------------------------------
The law is not re-typed here. :func:`jit_law` recreates each function of
:mod:`bikepark.law` (and :func:`bikepark.model.polar_to_cartesian`) from its own
code object with :class:`types.FunctionType`, in a namespace that maps the
law's global names (``np``, ``N``, ``psi``, ``sinc``, ...) to their jitted
versions, and compiles it with :func:`numba.njit`, in dependency order. What
numba compiles is therefore the very bytecode numpy runs.

Compile cache
-------------
numba's ``cache=True`` keys a function's cache on the content of *its own*
source file and its own bytecode; it does not notice a change in the source of
a function it calls. The kernels here call the law, so with plain
``cache=True`` an edit of ``law.py`` would leave a stale compiled law inside the
cached kernels. Every dispatcher here therefore gets a :class:`_BikeparkCache`:
numba's own :class:`numba.core.caching.FunctionCache`, with a locator whose
source stamp is the SHA-256 of ``law.py``, ``model.py``, ``metrics.py`` (whose thresholds
the summary kernel compiles in) and this file together
(any edit of any of them recompiles everything), stored in a ``numba``
subdirectory of ``bikepark/__pycache__`` (or of ``$NUMBA_CACHE_DIR`` when set,
or of the user cache directory when the package directory is read-only). The
cost of compiling (8-12 s) is thus paid once per machine and source version;
a warm process loads the kernels from disk in about 0.3 s, numba's own start-up
cost (see ``benchmarks/RESULTS.md``). This relies on numba's caching classes
(``FunctionCache``, ``CompileResultCacheImpl``, the ``*CacheLocator`` classes and
the dispatcher's ``_cache`` attribute); ``tests/test_engine.py`` checks that the
stamp is in force.

Statuses follow :func:`bikepark.engines.simulate_chunk_scipy`: excluded set ->
``skipped`` with :func:`bikepark.simulate.initial_state`'s message; a parked
start -> constant trajectory; non-finite state or right-hand side, step-size
underflow, or too many steps -> ``failed`` with the reason; rows of non-``ok``
cases are NaN.
"""

from __future__ import annotations

import hashlib
import math
import os
import types
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
from numba.core import caching

from . import law, metrics, model
from .engines import (
    STATUS_FAILED,
    STATUS_OK,
    STATUS_SKIPPED,
    ChunkResult,
    check_chunk,
)
from .errors import ParameterError
from .metrics import CUSP_HYSTERESIS, PARK_RHO, PARK_THETA, PARK_V, RHO_PARKED
from .simulate import TRAJECTORY_COLUMNS, Case, excluded_message, parked_trajectory

#: Default tolerances per method. Each meets the 1e-6 bar on x, y, theta, v against
#: DOP853 at rtol 1e-12, atol 1e-14 with a margin: on issue 6's workload (Tsit5: 2.0e-7)
#: and on 600 seeded cases with winding starts, reverse gains, v0 != 0 and moved
#: targets (Tsit5: 7.8e-7); see tests/test_engine.py and benchmarks/RESULTS.md.
DEFAULT_TOLERANCES = {"Tsit5": (8e-9, 8e-9), "RK45": (4e-9, 4e-9), "DOP853": (3e-11, 3e-11)}
DEFAULT_METHOD = "Tsit5"
#: Default cap on the number of steps (accepted and rejected) per case.
DEFAULT_MAX_STEPS = 200_000
#: Default cap on the first step [s]. scipy's initial-step heuristic picks a step that
#: the error estimate accepts but whose 4th-order dense output misses the violent
#: start-up transient (v reaches 26 m/s by t = 0.4 s): on issue 6's workload the worst
#: error sits at the first samples. Capping the first step at 1 ms (the controller then
#: grows it by up to 10x per step) lowers that error for the same tolerance
#: (benchmarks/RESULTS.md, "method choice").
DEFAULT_FIRST_STEP = 1e-3

# ---------------------------------------------------------------------------
# Butcher tableaus (read from scipy, not retyped)
# ---------------------------------------------------------------------------

METHOD_CODES = {"Tsit5": 2, "RK45": 0, "DOP853": 1}


def _tableau(method: str):
    """Arrays of ``method`` in the layout of :func:`_solve_range_py`.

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


def _cache_dirs() -> list[Path]:
    """Candidate directories of the compile cache, in numba's locator order."""
    dirs = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        dirs.append(Path(os.environ["NUMBA_CACHE_DIR"]) / "bikepark")
    dirs.append(Path(__file__).parent / "__pycache__" / "numba")
    dirs.append(Path(os.path.expanduser("~")) / ".cache" / "bikepark")
    return dirs


def _load_tableaus() -> dict:
    """The tableaus of :data:`METHOD_CODES`, read from scipy once per machine.

    Importing :mod:`scipy.integrate` costs 0.3-0.8 s per process, more than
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
    for directory in _cache_dirs():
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
    for directory in _cache_dirs():
        try:
            directory.mkdir(parents=True, exist_ok=True)
            tmp = directory / f"{name}.{os.getpid()}.tmp.npz"
            np.savez(tmp, **arrays)
            os.replace(tmp, directory / name)
            break
        except OSError:
            continue
    return tableaus


_TABLEAUS = _load_tableaus()

# ---------------------------------------------------------------------------
# Compile cache keyed on every source file the kernels compile
# ---------------------------------------------------------------------------

_SOURCES = (Path(law.__file__), Path(model.__file__), Path(metrics.__file__),
            Path(__file__))


def _source_stamp() -> str:
    h = hashlib.sha256()
    for path in _SOURCES:
        h.update(path.read_bytes())
    for method in sorted(_TABLEAUS):  # the tableaus are compiled in as constants
        for item in _TABLEAUS[method]:
            h.update(np.asarray(item, dtype=float).tobytes())
    return h.hexdigest()


_SOURCE_STAMP = _source_stamp()


class _StampMixin:
    def get_source_stamp(self):
        return _SOURCE_STAMP


class _UserProvidedLocator(_StampMixin, caching.UserProvidedCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(self._cache_path, "bikepark")


class _InTreeLocator(_StampMixin, caching.InTreeCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(self._cache_path, "numba")


class _UserWideLocator(_StampMixin, caching.UserWideCacheLocator):
    def __init__(self, py_func, py_file):
        super().__init__(py_func, py_file)
        self._cache_path = os.path.join(self._cache_path, "bikepark")


class _CacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class _BikeparkCache(caching.FunctionCache):
    """numba's function cache with a source stamp covering law, model and engine."""

    _impl_class = _CacheImpl


def _jit(func, **options):
    """``numba.njit(**options)(func)`` with the :class:`_BikeparkCache` attached.

    ``error_model="numpy"``: a division by zero gives inf/NaN, which the kernels
    detect and report as a failed case, instead of raising out of the chunk.

    ``fastmath={"contract"}``: LLVM may fuse a multiply and an add into one FMA
    (one rounding instead of two; 5% faster right-hand side on this machine
    class). No other fast-math flag: no reassociation, no reciprocal or
    approximate functions, NaN and inf kept, so the two-sum of
    :func:`bikepark.law.psi` (additions only, of an exact product ``0.5 r``)
    stays exact; ``tests/test_engine.py`` compares the compiled law with numpy's.
    """
    options.setdefault("error_model", "numpy")
    options.setdefault("fastmath", {"contract"})
    dispatcher = numba.njit(**options)(func)
    dispatcher._cache = _BikeparkCache(func)
    return dispatcher


# ---------------------------------------------------------------------------
# The law, compiled from its own bytecode
# ---------------------------------------------------------------------------

#: Functions of :mod:`bikepark.law` compiled, in dependency order.
LAW_FUNCTIONS = (
    "N", "sinc", "psi", "polar_to_normalized", "normalized_to_polar",
    "feedback_normalized", "feedback_from_normalized", "feedback_polar", "steering_angle",
    "closed_loop_normalized", "clf", "clf_derivative",
)


#: Functions of :mod:`bikepark.model` compiled after the law, in dependency order.
MODEL_FUNCTIONS = ("wrap_angle", "cartesian_to_polar", "polar_to_cartesian", "initial_polar")


def jit_law() -> types.SimpleNamespace:
    """Compile :mod:`bikepark.law` (and :data:`MODEL_FUNCTIONS`) with numba.

    Each function is rebuilt from its own code object in a namespace where
    ``np`` is numpy and every other global name is the jitted version of the
    law function of that name (or an integer constant of its module), then
    wrapped in :func:`numba.njit`. A global name that is none of these is an
    error (the law would no longer be compiled from one source).

    Returns
    -------
    types.SimpleNamespace
        Attribute per compiled function (numba dispatchers, lazily compiled).
    """
    namespace: dict[str, object] = {"np": np}
    compiled = {}
    sources = ([(law, name) for name in LAW_FUNCTIONS]
               + [(model, name) for name in MODEL_FUNCTIONS])
    for module, name in sources:
        func = getattr(module, name)
        code = func.__code__
        for g in code.co_names:  # module-level integer constants (model.KIND_RUN, ...)
            if g not in namespace and type(getattr(module, g, None)) is int:
                namespace[g] = getattr(module, g)
        missing = [g for g in code.co_names if g not in namespace and not _is_attribute(code, g)]
        if missing:
            raise RuntimeError(f"{module.__name__}.{name} uses globals {missing} that are not "
                               "compiled before it; update LAW_FUNCTIONS")
        clone = types.FunctionType(code, namespace, func.__name__, func.__defaults__,
                                   func.__closure__)
        clone.__qualname__ = func.__qualname__
        clone.__module__ = func.__module__
        clone.__doc__ = func.__doc__
        # inline="always" inlines the law into its callers at numba-IR level, so
        # LLVM can share the subexpressions that closed_loop_normalized and
        # feedback_normalized both compute (about 1.5x faster right-hand side).
        dispatcher = _jit(clone, cache=True, inline="always")
        namespace[name] = dispatcher
        compiled[name] = dispatcher
    return types.SimpleNamespace(**compiled)


def _is_attribute(code, name: str) -> bool:
    """True if ``name`` is only ever used as an attribute (``np.sin``) in ``code``."""
    import dis

    for ins in dis.get_instructions(code):
        if ins.argval == name and ins.opname in ("LOAD_GLOBAL", "LOAD_NAME"):
            return False
    return True


JIT = jit_law()
_closed_loop = JIT.closed_loop_normalized
_normalized_to_polar = JIT.normalized_to_polar
_polar_to_cartesian = JIT.polar_to_cartesian
_initial_polar = JIT.initial_polar
_polar_to_normalized = JIT.polar_to_normalized
_feedback_from_normalized = JIT.feedback_from_normalized
_steering_angle = JIT.steering_angle
_clf = JIT.clf
_wrap_angle = JIT.wrap_angle


# ---------------------------------------------------------------------------
# Integrator kernels
# ---------------------------------------------------------------------------

#: Per-case integration status codes of the kernels.
CODE_OK, CODE_NONFINITE, CODE_STEP_SMALL, CODE_MAX_STEPS, CODE_SKIP = 0, 1, 2, 3, 4
_FAIL_REASONS = {
    CODE_NONFINITE: "non-finite state or right-hand side",
    CODE_STEP_SMALL: "required step size is less than spacing between numbers",
    CODE_MAX_STEPS: "maximum number of steps ({max_steps}) exceeded",
}


#: Cases integrated side by side in one loop of the kernels, their stages interleaved.
#: Each stage of a Runge-Kutta step waits for the previous one; two independent
#: chains let the CPU overlap one case's right-hand side with the other's (one
#: evaluation in a dependent chain: 72 ns alone, 53 ns with two chains, on this
#: machine class; benchmarks/RESULTS.md). Every case still takes exactly the steps
#: it would take alone, so results do not depend on the lanes (tests/test_engine.py).
N_LANES = 2
#: Cases per work item of the prange kernel.
PARALLEL_BLOCK = 8


def _rhs_py(y, lane, p, out, row):
    """``out[lane, row] = closed_loop_normalized(y[lane])`` with parameters ``p[lane]``;
    False if any component is not finite.

    Indices rather than array views: numba reference-counts views, and that cost
    per stage is comparable to the law itself.
    """
    a, b, c, d = _closed_loop(y[lane, 0], y[lane, 1], y[lane, 2], y[lane, 3],
                              p[lane, 0], p[lane, 1], p[lane, 2], p[lane, 3], p[lane, 4])
    out[lane, row, 0] = a
    out[lane, row, 1] = b
    out[lane, row, 2] = c
    out[lane, row, 3] = d
    return math.isfinite(a + b + c + d)


_rhs = _jit(_rhs_py, cache=True, inline="always")


def _rms_py(v, lane, n):
    acc = 0.0
    for k in range(n):
        acc += v[lane, k] * v[lane, k]
    return math.sqrt(acc / n)


_rms = _jit(_rms_py, cache=True, inline="always")


def _start_py(i, lane, y0, p, order, rtol, atol, t_bound, first_step, y, f, ytmp, K, scale,
              err, err3, out):
    """Load case ``i`` into ``lane``: ``y``, ``f = rhs(y)`` and the first step.

    scipy's ``select_initial_step``, then the cap ``first_step`` (if > 0).
    Returns ``(status code, first step [s], right-hand-side evaluations)``.
    """
    n = 4
    for k in range(n):
        y[lane, k] = y0[i, k]
        out[k, i, 0] = y0[i, k]
    evals = 1
    if not _rhs(y, lane, p, K, 0):
        return CODE_NONFINITE, 0.0, evals
    for k in range(n):
        f[lane, k] = K[lane, 0, k]
    for k in range(n):
        scale[lane, k] = atol + abs(y[lane, k]) * rtol
        err[lane, k] = y[lane, k] / scale[lane, k]
        err3[lane, k] = f[lane, k] / scale[lane, k]
    d0 = _rms(err, lane, n)
    d1 = _rms(err3, lane, n)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, t_bound)
    for k in range(n):
        ytmp[lane, k] = y[lane, k] + h0 * f[lane, k]
    evals += 1
    if not _rhs(ytmp, lane, p, K, 1):
        return CODE_NONFINITE, 0.0, evals
    for k in range(n):
        err[lane, k] = (K[lane, 1, k] - f[lane, k]) / scale[lane, k]
    d2 = _rms(err, lane, n) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    h_abs = min(100.0 * h0, h1, t_bound)
    if first_step > 0.0:
        h_abs = min(h_abs, first_step)
    return CODE_OK, h_abs, evals


_start = _jit(_start_py, cache=True)


def _finish_py(i, code, t, evals, out, m, status, t_reached, nfev):
    """Record case ``i``'s end; an ``ok`` case with a non-finite sample is non-finite."""
    if code == CODE_OK:
        for k in range(4):
            for jj in range(m):
                if not math.isfinite(out[k, i, jj]):
                    code = CODE_NONFINITE
    status[i] = code
    t_reached[i] = t
    nfev[i] = evals


_finish = _jit(_finish_py, cache=True, inline="always")


# Placeholders: _build_kernels binds the tableau of each method (and the matching
# _solve_range) in a copy of this module's namespace, as compile-time constants.
DENSE = ORDER = N_STAGES = N_EXT = N_DENSE = None
A = B = E = E3 = D = None
_solve_range = None


def _solve_range_py(lo, hi, y0, params, active, t_samples, rtol, atol, max_steps, first_step,
                    out, status, t_reached, nfev):
    """Integrate cases ``lo .. hi-1``, :data:`N_LANES` at a time; states into ``out[:, i, :]``.

    scipy's ``RungeKutta._step_impl`` per case (error norm: see the module docstring),
    with the stages of the cases in the lanes interleaved. The tableau (``A``, ``B``,
    ``E``, ``E3``, ``D``, ``N_STAGES``, ``N_EXT``, ``ORDER``, ``DENSE``) is a set of
    globals bound per method by :func:`_build_kernels`, so numba compiles it as
    constants (unrolled stages). Fills ``status``, ``t_reached`` and ``nfev`` per case.
    """
    n = 4
    m = t_samples.shape[0]
    t_bound = t_samples[m - 1]
    n_stages = N_STAGES
    n_ext = N_EXT
    error_exponent = -1.0 / (ORDER + 1)
    K = np.empty((N_LANES, n_ext, n))
    y = np.empty((N_LANES, n))
    y_new = np.empty((N_LANES, n))
    y_old = np.empty((N_LANES, n))
    ytmp = np.empty((N_LANES, n))
    f = np.empty((N_LANES, n))
    scale = np.empty((N_LANES, n))
    err = np.empty((N_LANES, n))
    err3 = np.empty((N_LANES, n))
    F = np.empty((7, n))
    p = np.empty((N_LANES, 5))
    case = np.zeros(N_LANES, dtype=np.int64)
    busy = np.zeros(N_LANES, dtype=np.bool_)
    fresh = np.zeros(N_LANES, dtype=np.bool_)  # the next attempt starts a new step
    go = np.zeros(N_LANES, dtype=np.bool_)  # the lane attempts a step in this round
    rejected = np.zeros(N_LANES, dtype=np.bool_)
    t = np.zeros(N_LANES)
    t_new = np.zeros(N_LANES)
    h = np.zeros(N_LANES)
    h_abs = np.zeros(N_LANES)
    min_step = np.zeros(N_LANES)
    j = np.zeros(N_LANES, dtype=np.int64)
    steps = np.zeros(N_LANES, dtype=np.int64)
    evals = np.zeros(N_LANES, dtype=np.int64)
    nxt = lo
    while True:
        # every idle lane takes the next active case
        n_busy = 0
        for lane in range(N_LANES):
            while not busy[lane] and nxt < hi:
                i = nxt
                nxt += 1
                if not active[i]:
                    status[i] = CODE_SKIP
                    continue
                for k in range(5):
                    p[lane, k] = params[i, k]
                code, h_first, ev = _start(i, lane, y0, p, ORDER, rtol, atol, t_bound,
                                           first_step, y, f, ytmp, K, scale, err, err3, out)
                if code != CODE_OK:
                    _finish(i, code, 0.0, ev, out, m, status, t_reached, nfev)
                    continue
                case[lane] = i
                busy[lane] = True
                fresh[lane] = True
                t[lane] = 0.0
                h_abs[lane] = h_first
                j[lane] = 1
                steps[lane] = 0
                evals[lane] = ev
            if busy[lane]:
                n_busy += 1
        if n_busy == 0:
            return
        # the step size of each lane's attempt (scipy RungeKutta._step_impl)
        for lane in range(N_LANES):
            go[lane] = False
            if not busy[lane]:
                continue
            if fresh[lane]:
                min_step[lane] = 10.0 * abs(np.nextafter(t[lane], np.inf) - t[lane])
                if h_abs[lane] < min_step[lane]:
                    h_abs[lane] = min_step[lane]
                rejected[lane] = False
                fresh[lane] = False
            steps[lane] += 1
            if steps[lane] > max_steps:
                _finish(case[lane], CODE_MAX_STEPS, t[lane], evals[lane], out, m, status,
                        t_reached, nfev)
                busy[lane] = False
                continue
            if h_abs[lane] < min_step[lane]:
                _finish(case[lane], CODE_STEP_SMALL, t[lane], evals[lane], out, m, status,
                        t_reached, nfev)
                busy[lane] = False
                continue
            tn = t[lane] + h_abs[lane]
            if tn > t_bound:
                tn = t_bound
            t_new[lane] = tn
            h[lane] = tn - t[lane]
            h_abs[lane] = abs(h[lane])
            for k in range(n):
                K[lane, 0, k] = f[lane, k]
            go[lane] = True
        # the stages, interleaved across lanes
        for s in range(1, n_stages + 1):
            for lane in range(N_LANES):
                if not go[lane]:
                    continue
                if s < n_stages:
                    for k in range(n):
                        acc = 0.0
                        for q in range(s):
                            acc += A[s, q] * K[lane, q, k]
                        ytmp[lane, k] = y[lane, k] + h[lane] * acc
                    ok = _rhs(ytmp, lane, p, K, s)
                else:
                    for k in range(n):
                        acc = 0.0
                        for q in range(n_stages):
                            acc += B[q] * K[lane, q, k]
                        y_new[lane, k] = y[lane, k] + h[lane] * acc
                    ok = _rhs(y_new, lane, p, K, n_stages)
                evals[lane] += 1
                if not ok:
                    _finish(case[lane], CODE_NONFINITE, t[lane], evals[lane], out, m, status,
                            t_reached, nfev)
                    busy[lane] = False
                    go[lane] = False
        # error norm, step-size control, acceptance and dense output, lane by lane
        for lane in range(N_LANES):
            if not go[lane]:
                continue
            # error weights in output units while rho > 1 m (see the module docstring)
            w = 1.0 / max(1.0, math.exp(max(y[lane, 0], y_new[lane, 0])))
            for k in range(n):
                scale[lane, k] = (atol + max(abs(y[lane, k]), abs(y_new[lane, k])) * rtol) * w
                acc = 0.0
                acc3 = 0.0
                for q in range(n_stages + 1):
                    acc += E[q] * K[lane, q, k]
                    acc3 += E3[q] * K[lane, q, k]
                err[lane, k] = acc / scale[lane, k]
                err3[lane, k] = acc3 / scale[lane, k]
            if DENSE == 0:
                error_norm = _rms(err, lane, n) * h_abs[lane]
            else:
                e5 = 0.0
                e3 = 0.0
                for k in range(n):
                    e5 += err[lane, k] * err[lane, k]
                    e3 += err3[lane, k] * err3[lane, k]
                if e5 == 0.0 and e3 == 0.0:
                    error_norm = 0.0
                else:
                    error_norm = h_abs[lane] * e5 / math.sqrt((e5 + 0.01 * e3) * n)
            if error_norm >= 1.0:
                h_abs[lane] *= max(0.2, 0.9 * error_norm ** error_exponent)
                rejected[lane] = True
                continue
            if error_norm == 0.0:
                factor = 10.0
            else:
                factor = min(10.0, 0.9 * error_norm ** error_exponent)
            if rejected[lane]:
                factor = min(1.0, factor)
            h_abs[lane] *= factor
            # accept
            fresh[lane] = True
            i = case[lane]
            t_old = t[lane]
            tl = t_new[lane]
            t[lane] = tl
            hl = h[lane]
            for k in range(n):
                y_old[lane, k] = y[lane, k]
                y[lane, k] = y_new[lane, k]
                f[lane, k] = K[lane, n_stages, k]
            jj = j[lane]
            if t_samples[jj] > tl:
                continue
            # dense output on (t_old, t]
            if t_samples[jj] == tl and (jj + 1 == m or t_samples[jj + 1] > tl):
                for k in range(n):
                    out[k, i, jj] = y[lane, k]
                jj += 1
            elif DENSE == 0:
                # RK45 layout: Q = h K^T P, y = y_old + Q (x, x^2, x^3, x^4), by Horner
                for k in range(n):
                    for r in range(N_DENSE):
                        acc = 0.0
                        for q in range(n_stages + 1):
                            acc += K[lane, q, k] * D[q, r]
                        F[r, k] = hl * acc
                inv_h = 1.0 / hl
                while jj < m and t_samples[jj] <= tl:
                    x = (t_samples[jj] - t_old) * inv_h
                    for k in range(n):
                        acc = F[N_DENSE - 1, k]
                        for r in range(N_DENSE - 2, -1, -1):
                            acc = acc * x + F[r, k]
                        out[k, i, jj] = y_old[lane, k] + acc * x
                    jj += 1
            else:
                # DOP853: three extra stages, then the 7th-order interpolant
                bad = False
                for s in range(n_stages + 1, n_ext):
                    for k in range(n):
                        acc = 0.0
                        for q in range(s):
                            acc += A[s, q] * K[lane, q, k]
                        ytmp[lane, k] = y_old[lane, k] + hl * acc
                    evals[lane] += 1
                    if not _rhs(ytmp, lane, p, K, s):
                        bad = True
                        break
                if bad:
                    _finish(i, CODE_NONFINITE, tl, evals[lane], out, m, status, t_reached,
                            nfev)
                    busy[lane] = False
                    continue
                for k in range(n):
                    dy = y[lane, k] - y_old[lane, k]
                    F[0, k] = dy
                    F[1, k] = hl * K[lane, 0, k] - dy
                    F[2, k] = 2.0 * dy - hl * (f[lane, k] + K[lane, 0, k])
                    for r in range(N_DENSE):
                        acc = 0.0
                        for q in range(n_ext):
                            acc += D[r, q] * K[lane, q, k]
                        F[3 + r, k] = hl * acc
                while jj < m and t_samples[jj] <= tl:
                    x = (t_samples[jj] - t_old) / hl
                    for k in range(n):
                        acc = 0.0
                        for r in range(6, -1, -1):
                            acc += F[r, k]
                            if (6 - r) % 2 == 0:
                                acc *= x
                            else:
                                acc *= 1.0 - x
                        out[k, i, jj] = acc + y_old[lane, k]
                    jj += 1
            j[lane] = jj
            if jj >= m:
                _finish(i, CODE_OK, tl, evals[lane], out, m, status, t_reached, nfev)
                busy[lane] = False


def _solve_chunk_py(y0, params, active, t_samples, rtol, atol, max_steps, first_step, out,
                    status, t_reached, nfev):
    _solve_range(0, y0.shape[0], y0, params, active, t_samples, rtol, atol, max_steps,
                 first_step, out, status, t_reached, nfev)


def _solve_chunk_parallel_py(y0, params, active, t_samples, rtol, atol, max_steps, first_step,
                             out, status, t_reached, nfev):
    n = y0.shape[0]
    n_blocks = (n + PARALLEL_BLOCK - 1) // PARALLEL_BLOCK
    for b in numba.prange(n_blocks):
        lo = b * PARALLEL_BLOCK
        _solve_range(lo, min(n, lo + PARALLEL_BLOCK), y0, params, active, t_samples, rtol,
                     atol, max_steps, first_step, out, status, t_reached, nfev)


def _specialize(func, namespace, suffix, **options):
    """Jit a copy of ``func`` whose globals are ``namespace`` (cached under its own name)."""
    clone = types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__)
    clone.__qualname__ = f"{func.__qualname__}_{suffix}"
    clone.__module__ = func.__module__
    return _jit(clone, **options)


def _build_kernels(method: str) -> dict:
    """Kernels of ``method``: its tableau bound as globals (compile-time constants)."""
    dense, order, n_stages, A, B, C, E, E3, D = _TABLEAUS[method]
    namespace = dict(globals())
    namespace.update(
        DENSE=dense, ORDER=order, N_STAGES=n_stages, N_EXT=A.shape[0],
        N_DENSE=D.shape[0] if dense == 1 else D.shape[1], A=A, B=B, C=C, E=E, E3=E3, D=D,
    )
    namespace["_solve_range"] = _specialize(_solve_range_py, namespace, method, cache=True)
    return {
        "serial": _specialize(_solve_chunk_py, namespace, method, cache=True),
        "parallel": _specialize(_solve_chunk_parallel_py, namespace, method, cache=True,
                                parallel=True),
    }


_KERNELS = {method: _build_kernels(method) for method in METHOD_CODES}


def _outputs_py(states, params, target, theta_shift, ok, cols):
    """All output columns from normalized states (jitted ``outputs_from_normalized``).

    ``cols`` rows: x, y, theta, v, accel, steer, rho, delta, gamma, V.
    """
    n_cases = states.shape[1]
    m = states.shape[2]
    for i in range(n_cases):
        if not ok[i]:
            continue
        k1, k2, k3, k4, L = params[i, 0], params[i, 1], params[i, 2], params[i, 3], params[i, 4]
        tgt = (target[i, 0], target[i, 1], target[i, 2])
        for j in range(m):
            bd = states[1, i, j]
            bz = states[2, i, j]
            bv = states[3, i, j]
            rho = np.exp(states[0, i, j])
            rho, delta, gamma, v = _normalized_to_polar(rho, bd, bz, bv, k1, k2)
            x, y, theta = _polar_to_cartesian(rho, delta, gamma, tgt)
            accel, varphi = _feedback_from_normalized(rho, bd, bz, bv, k1, k2, k3, k4, L)
            cols[0, i, j] = x
            cols[1, i, j] = y
            cols[2, i, j] = theta - theta_shift[i]
            cols[3, i, j] = v
            cols[4, i, j] = accel
            cols[5, i, j] = _steering_angle(varphi)
            cols[6, i, j] = rho
            cols[7, i, j] = delta
            cols[8, i, j] = gamma
            cols[9, i, j] = _clf(rho, bd, bz, bv)


_outputs = _jit(_outputs_py, cache=True)
_outputs_parallel = None  # built on first use (see _outputs_kernel)


def _outputs_parallel_py(states, params, target, theta_shift, ok, cols):
    for i in numba.prange(states.shape[1]):
        if ok[i]:
            _outputs(states[:, i:i + 1], params[i:i + 1], target[i:i + 1],
                     theta_shift[i:i + 1], ok[i:i + 1], cols[:, i:i + 1])


_outputs_parallel = _jit(_outputs_parallel_py, cache=True, parallel=True)

#: Output column order of the ``cols`` array of the output kernel.
OUTPUT_COLUMNS = tuple(c for c in TRAJECTORY_COLUMNS if c != "t")


# ---------------------------------------------------------------------------
# Summary metrics, compiled (same definitions as bikepark.metrics)
# ---------------------------------------------------------------------------

#: Row order of the ``out`` array of the summary kernel (:data:`metrics.SUMMARY_COLUMNS`).
SUMMARY_COLUMNS = metrics.SUMMARY_COLUMNS


def _summarize_py(t, x, y, theta, v, accel, steer, rho, delta, gamma, V, rate, theta_target,
                  rows, out, finite):
    """Summary metrics and finiteness of the rows ``rows`` of a chunk, in one pass each.

    The compiled twin of :func:`bikepark.metrics.summarize` (same thresholds, read
    from :mod:`bikepark.metrics`): ``out[k, i]`` is metric ``SUMMARY_COLUMNS[k]`` of
    row ``i`` (NaN for rows not in ``rows`` or not finite); ``finite[i]`` is true if
    every one of the ten columns of row ``i`` is finite.
    """
    m = t.shape[0]
    growth = np.empty(m)
    growth_rate = np.nan
    for i in range(x.shape[0]):
        finite[i] = False
        for k in range(out.shape[0]):
            out[k, i] = np.nan
        if not rows[i]:
            continue
        ok = True
        for j in range(m):
            if not (np.isfinite(x[i, j]) and np.isfinite(y[i, j]) and np.isfinite(theta[i, j])
                    and np.isfinite(v[i, j]) and np.isfinite(accel[i, j])
                    and np.isfinite(steer[i, j]) and np.isfinite(rho[i, j])
                    and np.isfinite(delta[i, j]) and np.isfinite(gamma[i, j])
                    and np.isfinite(V[i, j])):
                ok = False
                break
        if not ok:
            continue
        finite[i] = True
        last_bad_park = -1
        last_bad_rho = -1
        peak_steer = 0.0
        peak_accel = 0.0
        path = 0.0
        cusps = 0
        last_sign = 0
        V0 = V[i, 0]
        ratio_max = -np.inf
        if rate[i] != growth_rate:  # exp(2 lambda t), shared by the cases of one gain set
            growth_rate = rate[i]
            for j in range(m):
                growth[j] = np.exp(2.0 * growth_rate * t[j])
        for j in range(m):
            r = rho[i, j]
            vj = v[i, j]
            if not (r < PARK_RHO and abs(vj) < PARK_V
                    and abs(_wrap_angle(theta[i, j] - theta_target[i])) < PARK_THETA):
                last_bad_park = j
            if not r < RHO_PARKED:
                last_bad_rho = j
            a = abs(steer[i, j])
            if a > peak_steer:
                peak_steer = a
            a = abs(accel[i, j])
            if a > peak_accel:
                peak_accel = a
            if j > 0:
                path += 0.5 * (abs(vj) + abs(v[i, j - 1])) * (t[j] - t[j - 1])
            sign = 1 if vj > CUSP_HYSTERESIS else (-1 if vj < -CUSP_HYSTERESIS else 0)
            if sign != 0:
                if last_sign != 0 and sign != last_sign:
                    cusps += 1
                last_sign = sign
            ratio = V[i, j] * growth[j] / V0
            if np.isfinite(ratio) and ratio > ratio_max:
                ratio_max = ratio
        out[0, i] = x[i, m - 1]
        out[1, i] = y[i, m - 1]
        out[2, i] = theta[i, m - 1]
        out[3, i] = v[i, m - 1]
        out[4, i] = rho[i, m - 1]
        out[5, i] = t[last_bad_park + 1] if last_bad_park + 1 < m else np.nan
        out[6, i] = t[last_bad_rho + 1] if last_bad_rho + 1 < m else np.nan
        out[7, i] = peak_steer
        out[8, i] = peak_accel
        out[9, i] = path
        out[10, i] = cusps
        out[11, i] = V0
        out[12, i] = ratio_max if V0 > 0 else np.nan


_summarize_kernel = _jit(_summarize_py, cache=True)


def summarize(t, columns, rate, theta_target, rows=None):
    """:func:`bikepark.metrics.summarize` compiled, plus the rows' finiteness.

    Parameters
    ----------
    t : ndarray, shape (n_samples,)
        Times [s].
    columns : dict of str to ndarray, shape (n_cases, n_samples)
        The ten output columns :data:`OUTPUT_COLUMNS`.
    rate : array_like, shape (n_cases,)
        Theorem 1's lambda per case [1/s].
    theta_target : array_like, shape (n_cases,)
        Target heading theta* per case [rad].
    rows : array_like of bool, shape (n_cases,), optional
        Rows to summarize (default all); the others get NaN and ``finite`` false.

    Returns
    -------
    summary : dict of str to ndarray, shape (n_cases,)
        Keys :data:`bikepark.metrics.SUMMARY_COLUMNS` (``cusps`` as float); NaN
        for rows not summarized or not finite.
    finite : ndarray of bool, shape (n_cases,)
        Every column of the row is finite (false for rows not summarized).
    """
    n = len(rate)
    cols = [np.ascontiguousarray(columns[c], dtype=float).reshape(n, len(t))
            for c in OUTPUT_COLUMNS]
    rows = np.ones(n, dtype=np.bool_) if rows is None else np.asarray(rows, dtype=np.bool_)
    out = np.empty((len(SUMMARY_COLUMNS), n))
    finite = np.empty(n, dtype=np.bool_)
    _summarize_kernel(np.ascontiguousarray(t, dtype=float), *cols,
                      np.ascontiguousarray(rate, dtype=float),
                      np.ascontiguousarray(theta_target, dtype=float),
                      np.ascontiguousarray(rows), out, finite)
    return dict(zip(SUMMARY_COLUMNS, out, strict=True)), finite

# ---------------------------------------------------------------------------
# Python driver
# ---------------------------------------------------------------------------


def _resolve(method: str, rtol, atol):
    if method not in METHOD_CODES:
        raise ParameterError("method", method, f"one of {', '.join(METHOD_CODES)}")
    d_rtol, d_atol = DEFAULT_TOLERANCES[method]
    rtol = d_rtol if rtol is None else float(rtol)
    atol = d_atol if atol is None else float(atol)
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, value, f"{name} > 0 and finite")
    return rtol, atol


def _prepare_py(start, params, target, y0, theta_shift, kind):
    """Compiled :func:`bikepark.simulate.initial_state` over a chunk (same source:
    ``model.initial_polar`` and ``law.polar_to_normalized``); ``start`` rows are
    ``x0, y0, theta0, v0``."""
    for i in range(start.shape[0]):
        k, rho, delta, gamma, shift = _initial_polar(
            start[i, 0], start[i, 1], start[i, 2], start[i, 3],
            (target[i, 0], target[i, 1], target[i, 2]))
        kind[i] = k
        if k != model.KIND_EXCLUDED:
            theta_shift[i] = shift
        if k == model.KIND_RUN:
            _, bd, bz, bv = _polar_to_normalized(rho, delta, gamma, start[i, 3], params[i, 0],
                                                 params[i, 1])
            y0[i, 0] = math.log(rho)
            y0[i, 1] = bd
            y0[i, 2] = bz
            y0[i, 3] = bv


_prepare = _jit(_prepare_py, cache=True)
_KIND_NAMES = {model.KIND_RUN: "run", model.KIND_PARKED: "parked",
               model.KIND_EXCLUDED: "skipped"}


def prepare(cases: Sequence[Case]):
    """Initial states and parameters of a chunk, as arrays for the kernels.

    Returns
    -------
    y0 : ndarray, shape (n, 4)
        ``ln rho0, bar_delta0, bar_z0, bar_v0`` (NaN for parked/skipped cases).
    params : ndarray, shape (n, 5)
        ``k1, k2, k3, k4, L``.
    target : ndarray, shape (n, 3)
    theta_shift : ndarray, shape (n,)
    kind : list of str
        ``"run"``, ``"parked"`` or ``"skipped"``.
    message : list of str
        :func:`bikepark.simulate.initial_state`'s message for skipped cases.
    """
    n = len(cases)
    y0 = np.full((n, 4), np.nan)
    start = np.array([(c.x0, c.y0, c.theta0, c.v0) for c in cases], dtype=float).reshape(n, 4)
    params = np.array([(*c.gains.as_tuple(), c.wheelbase) for c in cases],
                      dtype=float).reshape(n, 5)
    target = np.array([c.target for c in cases], dtype=float).reshape(n, 3)
    theta_shift = np.zeros(n)
    codes = np.zeros(n, dtype=np.int64)
    if n:
        _prepare(start, params, target, y0, theta_shift, codes)
    kind = [_KIND_NAMES[int(k)] for k in codes]
    message = [excluded_message(c) if k == "skipped" else "" for c, k in zip(cases, kind,
                                                                              strict=True)]
    return y0, params, target, theta_shift, kind, message


def integrate_normalized(y0, params, t, active=None, method: str = DEFAULT_METHOD,
                         rtol: float | None = None, atol: float | None = None,
                         max_steps: int = DEFAULT_MAX_STEPS, parallel: bool = False,
                         first_step: float | None = DEFAULT_FIRST_STEP):
    """Integrate the normalized closed loop for many cases (the compiled core).

    Parameters
    ----------
    y0 : ndarray, shape (n, 4)
        Initial ``ln rho, bar_delta, bar_z, bar_v``.
    params : ndarray, shape (n, 5)
        ``k1, k2, k3, k4, L`` per case.
    t : ndarray, shape (m,)
        Sample times ``0 = t_0 < ... < t_{m-1} = T`` [s].
    active : ndarray of bool, shape (n,), optional
        Cases to integrate (others get code :data:`CODE_SKIP`).
    method : {"Tsit5", "RK45", "DOP853"}
    rtol, atol : float, optional
        Tolerances; :data:`DEFAULT_TOLERANCES` when omitted.
    max_steps : int
        Cap on attempted steps per case.
    parallel : bool
        Loop over cases with ``numba.prange`` (threads: ``numba.set_num_threads``).
    first_step : float or None
        Cap on the first step [s] (None: scipy's initial-step heuristic alone).

    Returns
    -------
    states : ndarray, shape (4, n, m)
        States at ``t`` (meaningful where ``code == CODE_OK``).
    code : ndarray of int64, shape (n,)
    t_reached : ndarray, shape (n,)
        Time reached when the integration stopped [s].
    nfev : ndarray of int64, shape (n,)
        Right-hand-side evaluations per case.
    """
    rtol, atol = _resolve(method, rtol, atol)
    y0 = np.ascontiguousarray(y0, dtype=float)
    params = np.ascontiguousarray(params, dtype=float)
    t = np.ascontiguousarray(t, dtype=float)
    n = y0.shape[0]
    if active is None:
        active = np.ones(n, dtype=np.bool_)
    active = np.ascontiguousarray(active, dtype=np.bool_)
    states = np.empty((4, n, len(t)))  # every sample of an ok case is written
    code = np.full(n, CODE_SKIP, dtype=np.int64)
    t_reached = np.zeros(n)
    nfev = np.zeros(n, dtype=np.int64)
    kernel = _KERNELS[method]["parallel" if parallel else "serial"]
    first = 0.0 if first_step is None else float(first_step)
    kernel(y0, params, active, t, rtol, atol, int(max_steps), first, states, code, t_reached,
           nfev)
    states[:, code != CODE_OK] = np.nan
    return states, code, t_reached, nfev


def outputs(states, params, target, theta_shift, ok, parallel: bool = False) -> np.ndarray:
    """Output columns :data:`OUTPUT_COLUMNS` from normalized states, shape (10, n, m).

    Compiled from the same law functions as
    :func:`bikepark.simulate.outputs_from_normalized`; rows with ``ok`` false are NaN.
    """
    ok = np.ascontiguousarray(ok, dtype=np.bool_)
    cols = np.empty((len(OUTPUT_COLUMNS),) + states.shape[1:])
    kernel = _outputs_parallel if parallel else _outputs
    kernel(states, np.ascontiguousarray(params), np.ascontiguousarray(target),
           np.ascontiguousarray(theta_shift, dtype=float), ok, cols)
    cols[:, ~ok] = np.nan
    return cols


def simulate_chunk_numba(cases: Sequence[Case], rtol: float | None = None,
                         atol: float | None = None, method: str = DEFAULT_METHOD,
                         max_steps: int = DEFAULT_MAX_STEPS,
                         parallel: bool = False) -> ChunkResult:
    """Simulate a chunk with the compiled engine (see module docstring).

    Parameters
    ----------
    cases : sequence of Case
        Cases sharing ``horizon`` and ``dt``.
    rtol, atol : float, optional
        Tolerances of ``method``; :data:`DEFAULT_TOLERANCES` when omitted.
    method : {"Tsit5", "RK45", "DOP853"}
        Runge-Kutta pair.
    max_steps : int
        Cap on attempted steps per case; a case that needs more fails.
    parallel : bool
        Use ``numba.prange`` threads over cases (the runner uses processes instead).

    Returns
    -------
    ChunkResult
        Same structure as :func:`bikepark.engines.simulate_chunk_scipy`.
    """
    t = check_chunk(cases)
    rtol, atol = _resolve(method, rtol, atol)
    n = len(cases)
    y0, params, target, theta_shift, kind, message = prepare(cases)
    active = np.array([k == "run" for k in kind], dtype=np.bool_)
    states, code, t_reached, _ = integrate_normalized(
        y0, params, t, active, method, rtol, atol, max_steps, parallel
    )
    ok = code == CODE_OK
    cols = outputs(states, params, target, theta_shift, ok, parallel)
    out = ChunkResult(t, dict(zip(OUTPUT_COLUMNS, cols, strict=True)), [STATUS_FAILED] * n,
                      ["not simulated"] * n)
    for i in range(n):
        if kind[i] == "skipped":
            out.status[i], out.message[i] = STATUS_SKIPPED, message[i]
        elif kind[i] == "parked":
            traj = parked_trajectory(cases[i])
            for name, row in out.columns.items():
                row[i] = traj[name]
            out.status[i], out.message[i] = STATUS_OK, ""
        elif ok[i]:
            out.status[i], out.message[i] = STATUS_OK, ""
        else:
            reason = _FAIL_REASONS[int(code[i])].format(max_steps=max_steps)
            out.status[i] = STATUS_FAILED
            out.message[i] = (f"SimulationError: integrator failed at t={t_reached[i]:.6g} "
                              f"({method}, rtol={rtol:g}, atol={atol:g}): {reason}")
    return out
