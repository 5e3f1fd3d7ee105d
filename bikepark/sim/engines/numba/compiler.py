"""Compile the numerical core with numba from its own bytecode: no formula is retyped.

:func:`compiled` rebuilds a Python function of bikepark (the law, the plant, a
controller, the metrics) from its own code object with :class:`types.FunctionType`, in
a namespace where ``np`` and ``math`` are the modules, integer and float module
constants keep their values, numpy arrays among them are numba's global arrays (frozen
into the machine code as constants: tables computed once at import), and every other
global name that is a bikepark function is
its compiled version (compiled first, recursively); then it wraps the clone in
:func:`numba.njit`. What numba compiles is therefore the very bytecode that numpy runs.
A global name that is none of these is an error: the kernels would no longer be
compiled from one source.
"""

from __future__ import annotations

import dis
import math
import types

import numpy as np

from .cache import jit

_COMPILED: dict[object, object] = {}


def _is_attribute_only(code, name: str) -> bool:
    """True if ``name`` is only ever used as an attribute (``np.sin``) in ``code``."""
    for ins in dis.get_instructions(code):
        if ins.argval == name and ins.opname in ("LOAD_GLOBAL", "LOAD_NAME"):
            return False
    return True


def _global_value(func, name):
    glob = func.__globals__
    if name in glob:
        return glob[name]
    builtins = glob.get("__builtins__")
    if isinstance(builtins, dict):
        return builtins.get(name, None)
    return getattr(builtins, name, None)


def _is_bikepark_function(value) -> bool:
    return (isinstance(value, types.FunctionType)
            and (value.__module__ or "").startswith("bikepark."))


def compiled(func, inline: bool = True, bindings: dict | None = None, tag: str = "",
             refcount: bool = True):
    """The numba dispatcher of ``func``, compiled from ``func``'s own bytecode.

    Parameters
    ----------
    func : function
        A function of a bikepark module whose globals are numpy (``np``), ``math``,
        numeric constants, numpy arrays (read-only tables), builtins numba knows
        (``abs``, ``min``, ``range``, ...) and other such functions.
    inline : bool
        ``inline="always"``: numba inlines it into its callers at IR level, so LLVM
        shares the subexpressions of the law across functions.
    bindings : dict, optional
        Global names of ``func`` bound to other values (functions are compiled in turn):
        how a closed-loop hook gets the functions of one controller type.
    tag : str
        Appended to the compiled copy's name, so copies with different ``bindings`` keep
        apart in the compile cache (required with ``bindings``).
    refcount : bool
        False: compiled without numba's reference counting (NRT), for a function that
        allocates nothing and keeps no array beyond its call (its callers own the
        arrays). Each array passed to an inlined helper otherwise costs an atomic
        increment and decrement: a tenth of the sampled kernel's per-case loop.

    Returns
    -------
    numba.core.registry.CPUDispatcher
    """
    bindings = bindings or {}
    if bindings and not tag:
        raise ValueError("compiled(): bindings need a tag")
    key = (func, inline, tag, refcount)
    if key in _COMPILED:
        return _COMPILED[key]
    code = func.__code__
    namespace: dict[str, object] = {"np": np, "math": math}
    for name in code.co_names:
        if name in namespace or _is_attribute_only(code, name):
            continue
        value = bindings[name] if name in bindings else _global_value(func, name)
        if hasattr(value, "py_func") and hasattr(value, "compile"):  # a numba dispatcher
            namespace[name] = value
        elif _is_bikepark_function(value):
            namespace[name] = compiled(value, inline=True)
        elif type(value) in (int, float, bool) or value is None:
            namespace[name] = value
        elif isinstance(value, np.ndarray):  # a table: a compile-time constant
            namespace[name] = value
        elif isinstance(value, types.BuiltinFunctionType) and name in __builtins__:
            continue  # abs, min, max, range, ...: numba's own
        elif name in ("range", "abs", "min", "max", "len", "float", "int", "bool"):
            continue
        else:
            raise RuntimeError(
                f"{func.__module__}.{func.__qualname__} uses the global {name!r} "
                f"({type(value).__name__}), which cannot be compiled from one source (import "
                "functions and constants by name, not through their module)")
    clone = types.FunctionType(code, namespace, func.__name__, func.__defaults__,
                               func.__closure__)
    clone.__qualname__ = f"{func.__qualname__}_{tag}" if tag else func.__qualname__
    if not refcount:  # its own cache entry
        clone.__qualname__ += "_norefcount"
    clone.__module__ = func.__module__
    clone.__doc__ = func.__doc__
    options = {} if refcount else {"_nrt": False}
    dispatcher = (jit(clone, inline="always", **options) if inline
                  else jit(clone, **options))
    _COMPILED[key] = dispatcher
    return dispatcher


def specialize(func, namespace: dict, suffix: str, **options):
    """Jit a copy of ``func`` whose globals are ``namespace`` (cached under its own name).

    The kernels of the integrator are written once and bound per model and per
    Runge-Kutta method this way: the model's hooks and the tableau become compile-time
    constants of the copy.
    """
    clone = types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__)
    clone.__qualname__ = f"{func.__qualname__}_{suffix}"
    clone.__module__ = func.__module__
    return jit(clone, **options)
