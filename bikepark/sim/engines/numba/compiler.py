"""Compile the numerical core with numba from its own bytecode: no formula is retyped.

:func:`compiled` rebuilds a Python function (of bikepark: the law, the plant, a
controller, the metrics; or of a plugin's module: its controller and the helpers it
calls) from its own code object with :class:`types.FunctionType`, in a namespace where
numpy and ``math`` are the modules (under any name), integer and float module constants
keep their values, numpy arrays among them are numba's global arrays (frozen into the
machine code as constants: tables computed once at import), every other global name
that is a Python function is its compiled version (compiled first, recursively, from its
own module), and a module other than numpy and ``math`` (``polar_bicycle.output``) is a
namespace of the compiled versions of the attributes used; then it wraps the clone in
:func:`numba.njit`. What numba compiles is therefore the very bytecode that numpy runs.
A global name that is none of these is an error: the kernels would no longer be
compiled from one source.

Each dispatcher knows the source files outside bikepark's numerical core it was
compiled from (its own and those of every function it calls, :func:`sources_of`); the
compile cache's stamp includes them (:mod:`.cache`), so an edit of a plugin recompiles
what calls it.
"""

from __future__ import annotations

import dis
import inspect
import math
import os
import types

import numpy as np

from .cache import EXTRA_SOURCES, core_sources, jit

_COMPILED: dict[object, object] = {}

#: The builtins numba compiles itself.
BUILTINS = ("range", "abs", "min", "max", "len", "float", "int", "bool")

_CORE: frozenset | None = None


def sources_of(value) -> frozenset:
    """The source files outside the numerical core a dispatcher (or a function) was
    compiled from."""
    return getattr(value, EXTRA_SOURCES, frozenset())


def _own_source(func) -> frozenset:
    """``func``'s file if it is outside the numerical core (whose files every stamp
    holds), else nothing."""
    global _CORE
    if _CORE is None:
        _CORE = frozenset(str(p) for p in core_sources())
    try:
        path = inspect.getsourcefile(func) or inspect.getfile(func)
    except TypeError:
        return frozenset()
    path = os.path.realpath(path)
    return frozenset() if path in _CORE else frozenset([path])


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


def _module_attributes(code, name: str) -> list[str]:
    """The attributes read off the global ``name`` in ``code`` (``name.attr``)."""
    attrs = []
    previous = None
    for ins in dis.get_instructions(code):
        if (previous is not None and previous.opname == "LOAD_GLOBAL"
                and previous.argval == name
                and ins.opname in ("LOAD_ATTR", "LOAD_METHOD")):
            attrs.append(ins.argval)
        previous = ins
    return attrs


def _where(func) -> str:
    return f"{func.__module__}.{func.__qualname__}"


def compiled(func, inline: bool = True, bindings: dict | None = None, tag: str = "",
             refcount: bool = True):
    """The numba dispatcher of ``func``, compiled from ``func``'s own bytecode.

    Parameters
    ----------
    func : function
        A function whose globals are numpy, ``math``, numeric constants, numpy arrays
        (read-only tables), builtins numba knows (``abs``, ``min``, ``range``, ...),
        other such functions and modules of them (``module.function``).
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
    key = (func, inline, tag, refcount,
           tuple((name, id(value)) for name, value in sorted(bindings.items())))
    if key in _COMPILED:
        return _COMPILED[key]
    code = func.__code__
    namespace: dict[str, object] = {"np": np, "math": math}
    sources = set(_own_source(func))
    for name in code.co_names:
        if name in namespace or _is_attribute_only(code, name):
            continue
        value = bindings[name] if name in bindings else _global_value(func, name)
        converted = _convert(func, name, value, code)
        if converted is _BUILTIN:
            continue
        namespace[name] = converted
        sources |= _sources_in(converted)
    clone = types.FunctionType(code, namespace, func.__name__, func.__defaults__,
                               func.__closure__)
    clone.__qualname__ = f"{func.__qualname__}_{tag}" if tag else func.__qualname__
    if not refcount:  # its own cache entry
        clone.__qualname__ += "_norefcount"
    clone.__module__ = func.__module__
    clone.__doc__ = func.__doc__
    setattr(clone, EXTRA_SOURCES, frozenset(sources))
    options = {} if refcount else {"_nrt": False}
    dispatcher = (jit(clone, inline="always", **options) if inline
                  else jit(clone, **options))
    setattr(dispatcher, EXTRA_SOURCES, frozenset(sources))
    _COMPILED[key] = dispatcher
    return dispatcher


_BUILTIN = object()


def _sources_in(value) -> frozenset:
    if isinstance(value, types.ModuleType):
        out: set = set()
        for item in vars(value).values():
            out |= sources_of(item)
        return frozenset(out)
    return sources_of(value)


def _convert(func, name: str, value, code):
    """What the global ``name`` of ``func`` (value ``value``) is in the clone's
    namespace (:data:`_BUILTIN`: numba's own)."""
    if hasattr(value, "py_func") and hasattr(value, "compile"):  # a numba dispatcher
        return value
    if isinstance(value, types.FunctionType):
        return compiled(value, inline=True)
    if type(value) in (int, float, bool) or value is None:
        return value
    if isinstance(value, np.ndarray):  # a table: a compile-time constant
        return value
    if value is np or value is math:
        return value
    if isinstance(value, types.ModuleType):  # polar_bicycle.output: a namespace
        proxy = types.ModuleType(f"{value.__name__}_compiled")
        for attr in _module_attributes(code, name):
            if not hasattr(value, attr):
                raise RuntimeError(f"{_where(func)} uses {name}.{attr}, which "
                                   f"{value.__name__} does not define")
            item = getattr(value, attr)
            converted = _convert(func, f"{name}.{attr}", item, code)
            if converted is _BUILTIN or isinstance(converted, types.ModuleType):
                raise RuntimeError(f"{_where(func)} uses {name}.{attr} "
                                   f"({type(item).__name__}), which cannot be compiled")
            setattr(proxy, attr, converted)
        return proxy
    if isinstance(value, types.BuiltinFunctionType) and name in __builtins__:
        return _BUILTIN  # abs, min, max, range, ...: numba's own
    if name in BUILTINS:
        return _BUILTIN
    raise RuntimeError(
        f"{_where(func)} uses the global {name!r} ({type(value).__name__}), which cannot "
        "be compiled from one source (use numbers, numpy arrays, numpy, math and "
        "functions of the same kind)")


def specialize(func, namespace: dict, suffix: str, **options):
    """Jit a copy of ``func`` whose globals are ``namespace`` (cached under its own name).

    The kernels of the integrator are written once and bound per model and per
    Runge-Kutta method this way: the model's hooks and the tableau become compile-time
    constants of the copy.
    """
    clone = types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__)
    clone.__qualname__ = f"{func.__qualname__}_{suffix}"
    clone.__module__ = func.__module__
    sources = frozenset().union(*(sources_of(v) for v in namespace.values()))
    setattr(clone, EXTRA_SOURCES, sources)
    dispatcher = jit(clone, **options)
    setattr(dispatcher, EXTRA_SOURCES, sources)
    return dispatcher
