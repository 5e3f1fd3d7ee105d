"""Controllers: the interface (:mod:`.base`), its implementations, and the registry.

A spec names a controller type in one of two ways, and both reach the same
:class:`~.base.ControllerType` (:func:`lookup`):

- ``NAME``: an entry point of the group :data:`ENTRY_POINT_GROUP` of any installed
  distribution (read with :mod:`importlib.metadata`) whose object is a ``ControllerType``.
  bikepark's own four register this way, in its ``pyproject.toml``: ``polar_bicycle``
  (:mod:`.polar_bicycle`, the paper's law), ``aicardi``, ``reeds_shepp``, ``optimal``;
- ``"package.module:attribute"``: a ``ControllerType`` object in an importable module
  (``docs/plugins.md``).

:data:`CONTROLLERS` maps every installed name to its type (loaded when asked for).
Imports numpy and the plant only (a plugin's module imports what it imports).
"""

from __future__ import annotations

import importlib
import inspect
import math
from collections.abc import Iterator, Mapping

from ..errors import PluginError
from .aicardi import Aicardi
from .base import (
    SIGNATURES,
    STATE_SLOTS,
    ControllerParams,
    ControllerType,
    Parameter,
    indices,
    made_types,
    type_of,
)
from .optimal import Optimal
from .polar_bicycle import PolarBicycle
from .reeds_shepp import ReedsShepp

#: The entry-point group under which a distribution registers controller types.
ENTRY_POINT_GROUP = "bikepark.controllers"

#: The controller of a spec group that gives ``gains`` and no ``controller``, and of a
#: tune spec without ``tune.controller`` (its ``shorthand`` names the ``gains`` keys).
DEFAULT_CONTROLLER = "polar_bicycle"

_LOADED: dict[str, ControllerType] = {}


def installed() -> dict[str, object]:
    """The entry points of :data:`ENTRY_POINT_GROUP` by name: bikepark's own first (the
    default first), then the others by name (a name registered twice keeps its first)."""
    from importlib.metadata import entry_points

    found: dict[str, object] = {}
    eps = list(entry_points(group=ENTRY_POINT_GROUP))
    own = sorted((ep for ep in eps if _distribution(ep) == "bikepark"),
                 key=lambda ep: (ep.name != DEFAULT_CONTROLLER, ep.name))
    others = sorted((ep for ep in eps if _distribution(ep) != "bikepark"),
                    key=lambda ep: ep.name)
    for ep in own + others:
        found.setdefault(ep.name, ep)
    return found


def _distribution(ep) -> str:
    dist = getattr(ep, "dist", None)
    return "" if dist is None else (dist.metadata["Name"] or "")


def distribution(name: str) -> str:
    """``"<distribution> <version>"`` of the installed controller ``name`` ("" if it is
    not an entry point)."""
    ep = installed().get(name)
    dist = None if ep is None else getattr(ep, "dist", None)
    return "" if dist is None else f"{dist.metadata['Name']} {dist.version}"


def is_reference(name: str) -> bool:
    """True if ``name`` is a ``"package.module:attribute"`` reference."""
    return ":" in name


def lookup(name: str) -> ControllerType:
    """The controller type of a spec's ``controller.type``: an installed name or a
    ``"package.module:attribute"`` reference (cached per process), its interface checked
    (:func:`check_interface`).

    Raises
    ------
    PluginError
        One line: the module or the attribute is missing, the module does not import
        (a syntax error, an exception), the object is not a ``ControllerType``, or it
        breaks the interface.
    KeyError
        ``name`` is neither a reference nor installed.
    """
    if name in _LOADED:
        return _LOADED[name]
    if is_reference(name):
        module_name, _, attr = name.partition(":")
        module = _import(name, module_name)
        if not attr or not hasattr(module, attr):
            raise PluginError(f"controller {name!r}: module {module_name!r} has no attribute "
                              f"{attr!r}")
        ctype = getattr(module, attr)
    else:
        ep = installed().get(name)
        if ep is None:
            raise KeyError(name)
        module_name, _, attr = ep.value.partition(":")
        _import(name, module_name)
        try:
            ctype = ep.load()
        except Exception as exc:
            raise PluginError(f"controller {name!r} (entry point {ep.value}): "
                              f"{type(exc).__name__}: {exc}") from None
    if not isinstance(ctype, ControllerType):
        raise PluginError(f"controller {name!r}: is a {type(ctype).__name__}, not a "
                          "bikepark.controllers.ControllerType")
    if not is_reference(name) and ctype.name != name:
        raise PluginError(f"controller {name!r}: the entry point loads the type named "
                          f"{ctype.name!r}; register it under that name")
    check_interface(name, ctype)
    _LOADED[name] = ctype
    return ctype


def _import(name: str, module_name: str):
    try:
        return importlib.import_module(module_name)
    except SyntaxError as exc:
        raise PluginError(f"controller {name!r}: syntax error in {exc.filename}, line "
                          f"{exc.lineno}: {exc.msg}") from None
    except ModuleNotFoundError as exc:
        raise PluginError(f"controller {name!r}: no module named {exc.name!r} (is it on "
                          "PYTHONPATH, or installed?)") from None
    except Exception as exc:
        raise PluginError(f"controller {name!r}: importing {module_name!r} raised "
                          f"{type(exc).__name__}: {exc}") from None


def check_interface(name: str, ctype: ControllerType) -> None:
    """The interface of :mod:`.base` in pure Python (no compiling): ``N_STATES`` and
    ``STATE_NAMES``, and each function of :data:`~.base.SIGNATURES` with its positional
    arguments.

    Raises
    ------
    PluginError
        Naming the plugin, the function and what is wrong.
    """
    funcs = ctype.functions
    where = f"controller {name!r}: {getattr(funcs, '__name__', funcs)!s}"
    n = getattr(funcs, "N_STATES", None)
    if isinstance(n, bool) or not isinstance(n, int) or not 0 <= n <= STATE_SLOTS:
        raise PluginError(f"{where}.N_STATES must be an integer from 0 to {STATE_SLOTS}, "
                          f"not {n!r}")
    names = getattr(funcs, "STATE_NAMES", None)
    if not isinstance(names, tuple) or len(names) != n:
        raise PluginError(f"{where}.STATE_NAMES must be a tuple of N_STATES ({n}) names, "
                          f"not {names!r}")
    for fname, args in SIGNATURES.items():
        func = getattr(funcs, fname, None)
        if not inspect.isfunction(func):
            raise PluginError(f"{where}.{fname} is missing (a function "
                              f"{fname}({', '.join(args)}) is required)")
        params = list(inspect.signature(func).parameters.values())
        positional = [p for p in params if p.kind in (p.POSITIONAL_ONLY,
                                                      p.POSITIONAL_OR_KEYWORD)]
        if len(positional) != len(args) or len(params) != len(positional):
            got = ", ".join(p.name for p in params)
            raise PluginError(f"{where}.{fname} takes ({got}); the interface calls it "
                              f"with {len(args)} positional arguments ({', '.join(args)})")


class _Registry(Mapping):
    """Every installed controller type by name (entry points, loaded when asked for)."""

    def __getitem__(self, name: str) -> ControllerType:
        if not isinstance(name, str) or is_reference(name):
            raise KeyError(name)
        return lookup(name)

    def __iter__(self) -> Iterator[str]:
        return iter(installed())

    def __len__(self) -> int:
        return len(installed())

    def __contains__(self, name) -> bool:
        return isinstance(name, str) and name in installed()


#: Every installed controller type, by the name a spec gives it (a read-only mapping).
CONTROLLERS: Mapping[str, ControllerType] = _Registry()


def describe() -> str:
    """Every installed controller type, the distribution it comes from, its parameters,
    units, defaults and rules, as text (what ``bikepark controllers`` prints)."""
    lines = []
    for name in installed():
        try:
            ctype = lookup(name)
        except Exception as exc:  # one broken plugin does not hide the others
            lines.append(f"{name}: cannot be loaded ({distribution(name)}): {exc}")
            continue
        lines.append(f"{name}: {ctype.summary} (from {distribution(name)})")
        if ctype.shorthand:
            lines.append(f"  (also a group's 'gains: {{{', '.join(ctype.shorthand)}}}' "
                         "without 'controller')" if name == DEFAULT_CONTROLLER else
                         f"  (gains shorthand: {', '.join(ctype.shorthand)})")
        for p in ctype.parameters:
            if p.name == "wheelbase":
                default = "the spec's wheelbase"
            elif p.required:
                default = "required"
            elif p.angle:
                default = f"{p.default:g} ({math.degrees(p.default):g} degrees)"
            else:
                default = f"{p.default:g}"
            lines.append(f"  {p.name:<14} [{p.unit}]  default {default}; {p.rule()}: {p.doc}")
    lines.append('A spec may also name a type in a module as "package.module:attribute" '
                 "(docs/plugins.md).")
    return "\n".join(lines)


def known(name: str) -> ControllerType | None:
    """The type named ``name`` if it is installed or this process has made it (a
    plugin's module imported), else None; never raises (what a report labels with)."""
    for ctype in made_types():
        if ctype.name == name:
            return ctype
    try:
        return lookup(name) if name in installed() else None
    except Exception:  # a broken plugin labels by its name
        return None


def controller_type(params: ControllerParams) -> ControllerType:
    """The type of a parameter object (its dataclass's; else its ``TYPE`` installed)."""
    try:
        return type_of(params)
    except LookupError:
        return lookup(params.TYPE)


__all__ = ["CONTROLLERS", "DEFAULT_CONTROLLER", "ENTRY_POINT_GROUP", "STATE_SLOTS", "Aicardi",
           "ControllerParams", "ControllerType", "Optimal", "Parameter", "PolarBicycle",
           "ReedsShepp", "check_interface", "controller_type", "describe", "distribution",
           "indices", "installed", "is_reference", "known", "lookup"]
