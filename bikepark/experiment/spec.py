"""Experiment specs: YAML in, frozen dataclasses and cases out.

A spec names an experiment and its groups of cases::

    name: paper
    wheelbase: 4.5                      # the controller's L [m]
    target: {x: 0.0, y: 0.0, theta: 0.0}
    horizon: 20.0                       # T [s]
    dt: 0.01                            # output step [s]
    options: {engine: scipy, chunk_size: 64}   # optional
    cases:
      forward:
        gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
        initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}

A group gives its controller either as ``gains`` (the paper's law) or as
``controller: {type: <name>, <parameter>: ...}`` (:data:`bikepark.controllers.CONTROLLERS`).
Optional sections, at the top level or per group (a group's section replaces the top
level's): ``plant`` (the true car: :data:`bikepark.plant.PLANT_FIELDS`), ``sensing``
(``sample_time``, ``noise: {x, y, theta, v}`` or ``{position, theta, v}``, ``seed``) and
``park_tolerance`` (``rho, theta, v``). Their semantics are in ``docs/realism.md``.

Every numeric field of ``initial``, ``gains``/``controller``, ``plant`` and ``sensing``
is a *sweep*: a number, a non-empty list of distinct numbers, or
``{linspace: [start, stop, num]}``; angles may be given as ``{degrees: <sweep>}``; a
limit that may be absent takes ``null`` (also inside a list). A group expands to the
Cartesian product of its sweeps. A group may override ``wheelbase``, ``target``,
``horizon`` and ``dt``; each must be given at the top level or in every group (no silent
defaults).

``options`` (all optional, validated by :class:`Options`): ``engine``, ``rtol``,
``atol``, ``chunk_size``, ``trajectory_columns``, and the resource limits
``max_cases``, ``max_samples``, ``max_linspace`` (:data:`LIMITS`). The spec file itself
may be at most :data:`MAX_SPEC_BYTES` bytes (environment ``BIKEPARK_MAX_SPEC_BYTES``).

Cases are enumerated lazily, group by group in product order (:meth:`Spec.case_at`,
:meth:`Spec.iter_cases`): no list of all cases is ever built, so memory does not grow
with the number of cases.

Errors are :class:`SpecError`: one line naming the file, the key path (e.g.
``cases.forward.gains.k2``), the value and the rule, with a "did you mean" for
misspelled keys.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from ..controllers import CONTROLLERS, DEFAULT_CONTROLLER
from ..errors import BikeparkError, ParameterError, short_repr
from ..plant import PLANT_FIELDS, Plant
from ..sim import engines
from ..sim.case import (
    DEFAULT_PARK_TOLERANCE,
    NOISE_CHANNELS,
    Case,
    ParkTolerance,
    Sensing,
)
from ..sim.trajectory import OUTPUT_COLUMNS

#: Cases per chunk (work unit) when the spec does not say.
DEFAULT_CHUNK_SIZE = 64
#: Largest spec file read [bytes]; raise it with the environment variable
#: ``BIKEPARK_MAX_SPEC_BYTES``. Every limit and its default: docs/robustness.md.
MAX_SPEC_BYTES = 1_048_576
MAX_SPEC_BYTES_ENV = "BIKEPARK_MAX_SPEC_BYTES"
#: Resource limits a spec may raise under ``options`` (name -> default): cases in the
#: spec, samples per case (``horizon / dt + 1``) and values of one ``linspace``
#: (docs/robustness.md: what each bounds and how to raise it).
LIMITS = {"max_cases": 2_000_000, "max_samples": 200_000, "max_linspace": 1_000_000}
#: A chunk holds at most this many samples over all its cases (its trajectories are in
#: memory at once: about 100 bytes per sample).
MAX_CHUNK_SAMPLES = 5_000_000

TOP_KEYS = ("name", "description", "wheelbase", "target", "horizon", "dt", "plant",
            "sensing", "park_tolerance", "options", "cases")
GROUP_KEYS = ("controller", "gains", "initial", "wheelbase", "target", "horizon", "dt",
              "plant", "sensing", "park_tolerance")
OVERRIDABLE = ("wheelbase", "target", "horizon", "dt")
SECTIONS = ("plant", "sensing", "park_tolerance")
GAIN_KEYS = ("k1", "k2", "k3", "k4")
INITIAL_KEYS = ("x", "y", "theta", "v")
TARGET_KEYS = ("x", "y", "theta")
SENSING_KEYS = ("sample_time", "noise", "seed")
#: Keys of ``sensing.noise``: the channels, and ``position`` (one sweep for the standard
#: deviations of ``x`` and ``y`` together, which then take the same value in every case).
NOISE_KEYS = (*NOISE_CHANNELS, "position")
PARK_KEYS = ("rho", "theta", "v")
OPTION_KEYS = ("engine", "rtol", "atol", "chunk_size", "trajectory_columns", *LIMITS)
#: Trajectory columns a spec may choose to store (``t`` is always stored).
STORABLE_COLUMNS = OUTPUT_COLUMNS
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_NAME_RULE = ("must be a non-empty string of letters, digits, '_', '-', '.' (it names "
              "files and labels)")

#: Plant fields: (rule of each value, an angle, may be null).
_PLANT_RULES = {
    "wheelbase": ("> 0", False, False),
    "steer_limit": ("> 0", True, True),
    "steer_rate_limit": ("> 0", True, True),
    "steer_lag": (">= 0", False, False),
    "accel_limit": ("> 0", False, True),
    "accel_rate_limit": ("> 0", False, True),
    "accel_lag": (">= 0", False, False),
    "delay": (">= 0", False, False),
}


class SpecError(BikeparkError, ValueError):
    """A spec is malformed; the message is one line naming file, key path, value and rule."""


# ---------------------------------------------------------------------------
# YAML loading: safe, duplicate keys rejected, YAML 1.2 floats such as 1e-3
# ---------------------------------------------------------------------------

def _loader_class():
    import yaml

    class StrictLoader(yaml.SafeLoader):
        """SafeLoader that rejects duplicate and non-scalar keys and reads ``1e-3`` as a
        float."""

    def construct_mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = {}
        for key_node, _ in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(
                    None, None, "a key must be a plain value, not a list or a mapping",
                    key_node.start_mark)
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                mark = key_node.start_mark
                raise yaml.constructor.ConstructorError(
                    None, None,
                    f"duplicate key {short_repr(key)} (first at line {seen[key] + 1}); "
                    "a later value would silently overwrite the first",
                    mark,
                )
            seen[key] = key_node.start_mark.line
        return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)

    StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 construct_mapping)
    # PyYAML follows YAML 1.1, where "1e-3" (no dot) is a string; YAML 1.2 says float.
    StrictLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return StrictLoader


def parse_yaml(text: str, source: str = "<string>"):
    """Parse YAML text with :func:`yaml.safe_load` semantics, rejecting duplicate keys.

    Raises
    ------
    SpecError
        ``"<source>:<line>:<column>: YAML syntax error: <problem>"``, or a one-line
        error for documents nested too deeply to read.
    """
    import yaml

    try:
        return yaml.load(text, Loader=_loader_class())  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        problem = " ".join(str(exc.problem or exc.context or "invalid YAML").split())
        raise SpecError(f"{where}: YAML syntax error: {problem}") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"{source}: YAML error: {' '.join(str(exc).split())[:200]}") from None
    except RecursionError:
        raise SpecError(f"{source}: the document is nested too deeply to read") from None
    except (ValueError, IndexError, TypeError, AttributeError, KeyError,
            OverflowError) as exc:
        # PyYAML's constructors fail on some malformed tagged scalars with plain Python
        # errors (``!!float`` or ``!!int`` with an empty value, ``!!timestamp x``).
        raise SpecError(f"{source}: YAML error: a value cannot be read "
                        f"({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") \
            from None


# ---------------------------------------------------------------------------
# The spec as frozen dataclasses
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Options:
    """Run options, validated at construction (:class:`SpecError` naming the option).

    ``trajectory_columns`` is ``None`` (every column) or a tuple of names of
    :data:`STORABLE_COLUMNS`, in that canonical order. ``limits`` holds the resource
    limits of :data:`LIMITS` (defaults filled in).
    """

    engine: str = engines.DEFAULT_ENGINE
    rtol: float | None = None
    atol: float | None = None
    chunk_size: int = DEFAULT_CHUNK_SIZE
    trajectory_columns: tuple[str, ...] | None = None
    limits: tuple[tuple[str, int], ...] = tuple(LIMITS.items())
    source: str = field(default="<string>", compare=False)

    def __post_init__(self) -> None:
        ctx = _Ctx(self.source)
        if not isinstance(self.engine, str) or self.engine not in engines.ENGINES:
            raise ctx.error("options.engine",
                            f"must be one of {', '.join(engines.ENGINES)}"
                            f"{_hint(self.engine, engines.ENGINES)}", self.engine)
        for key in ("rtol", "atol"):
            value = getattr(self, key)
            if value is not None:
                v = _number(ctx, value, f"options.{key}")
                if not v > 0:
                    raise ctx.error(f"options.{key}",
                                    f"{key} > 0 (or null for the engine default)", v)
                object.__setattr__(self, key, v)
        cs = self.chunk_size
        if isinstance(cs, bool) or not isinstance(cs, int) or cs < 1:
            raise ctx.error("options.chunk_size", "must be an integer >= 1", cs)
        limits = dict(LIMITS)
        for key, value in dict(self.limits).items():
            if key not in LIMITS:
                raise ctx.error(f"options.{key}", f"unknown limit{_hint(key, LIMITS)}",
                                show_value=False)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ctx.error(f"options.{key}", "must be an integer >= 1", value)
            limits[key] = value
        object.__setattr__(self, "limits", tuple(limits.items()))

    def limit(self, name: str) -> int:
        return dict(self.limits)[name]

    def canonical(self) -> dict:
        """The options that shape the results (the limits do not): hashed with the spec."""
        out = {"engine": self.engine, "rtol": self.rtol, "atol": self.atol,
               "chunk_size": self.chunk_size}
        if self.trajectory_columns is not None:
            out["trajectory_columns"] = list(self.trajectory_columns)
        return out


@dataclass(frozen=True)
class Axis:
    """One swept field of a group: its key path and its values, in sweep order."""

    path: str
    values: tuple


@dataclass(frozen=True)
class Group:
    """One group of cases: the Cartesian product of its sweeps.

    Attributes
    ----------
    name : str
        Group name (the key under ``cases``).
    controller : str
        Controller type (a key of :data:`bikepark.controllers.CONTROLLERS`).
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    horizon, dt : float
        T and output step [s].
    park_tolerance : ParkTolerance
    axes : tuple of Axis
        ``controller.<parameter>``, ``plant.<field>``, ``sensing.<field>`` (noise as
        ``sensing.noise.<channel>``) and ``initial.<x|y|theta|v>``, in product order
        (the first varies slowest).
    """

    name: str
    controller: str
    target: tuple[float, float, float]
    horizon: float
    dt: float
    park_tolerance: ParkTolerance
    axes: tuple[Axis, ...]

    def __len__(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    def values(self, prefix: str) -> dict[str, tuple]:
        """``{field: values}`` of the axes under ``prefix`` (e.g. ``"controller"``)."""
        n = len(prefix) + 1
        return {a.path[n:]: a.values for a in self.axes if a.path.startswith(prefix + ".")}

    def chosen_at(self, k: int) -> dict:
        """``{axis path: value}`` of the ``k``-th case of the product (mixed-radix
        decoding, no list built)."""
        chosen = {}
        for axis in reversed(self.axes):
            k, r = divmod(k, len(axis.values))
            chosen[axis.path] = axis.values[r]
        return chosen

    def case_at(self, k: int) -> Case:
        """The ``k``-th case of the product (mixed-radix decoding, no list built)."""
        return self._build(self.chosen_at(k))

    def case_with(self, k: int, controller: dict) -> Case:
        """The ``k``-th case of the product with some controller parameters replaced
        (``{parameter: value}``; what a tuner's candidate changes)."""
        chosen = self.chosen_at(k)
        chosen.update({f"controller.{name}": v for name, v in controller.items()})
        return self._build(chosen)

    def _build(self, chosen: dict) -> Case:
        ctype = CONTROLLERS[self.controller]
        controller = ctype.params(**{p.name: chosen[f"controller.{p.name}"]
                                     for p in ctype.parameters})
        plant = {f: chosen[f"plant.{f}"] for f in PLANT_FIELDS if f"plant.{f}" in chosen}
        plant.setdefault("wheelbase", controller.wheelbase)
        if "sensing.noise.position" in chosen:
            chosen = dict(chosen)
            chosen["sensing.noise.x"] = chosen["sensing.noise.y"] = \
                chosen["sensing.noise.position"]
        noise = tuple(chosen.get(f"sensing.noise.{c}", 0.0) for c in NOISE_CHANNELS)
        sensing = Sensing(chosen.get("sensing.sample_time"), noise,
                          chosen.get("sensing.seed", 0))
        return Case(chosen["initial.x"], chosen["initial.y"], chosen["initial.theta"],
                    chosen["initial.v"], controller, Plant(**plant), self.target,
                    self.horizon, self.dt, sensing, self.park_tolerance)

    def cases(self) -> Iterator[Case]:
        """Every case of the product, in product order."""
        for k in range(len(self)):
            yield self.case_at(k)

    def canonical(self) -> dict:
        return {
            "controller": self.controller,
            "target": dict(zip(TARGET_KEYS, self.target, strict=True)),
            "horizon": self.horizon, "dt": self.dt,
            "park_tolerance": self.park_tolerance.canonical(),
            "sweeps": {a.path: list(a.values) for a in self.axes},
        }


@dataclass(frozen=True)
class CaseSpec:
    """One expanded case: its id, its group and the :class:`~bikepark.sim.Case`."""

    case_id: str
    group: str
    case: Case


@dataclass(frozen=True)
class Spec:
    """A validated experiment spec.

    Attributes
    ----------
    name : str
        Experiment name (default run directory ``runs/<name>``).
    groups : tuple of Group
        In file order.
    options : Options
    source : str
        File the spec came from (for messages; not part of the hash).
    description : str
    """

    name: str
    groups: tuple[Group, ...]
    options: Options = field(default_factory=Options)
    source: str = field(default="<string>", compare=False)
    description: str = ""

    def canonical(self) -> dict:
        """The spec with every default filled in and every sweep expanded to a list."""
        return {
            "name": self.name, "description": self.description,
            "options": self.options.canonical(),
            "groups": {g.name: g.canonical() for g in self.groups},
        }

    @property
    def hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`canonical` without the
        description (rewording it does not make a run directory another spec's)."""
        content = {k: v for k, v in self.canonical().items() if k != "description"}
        return hashlib.sha256(_canonical_json(content).encode()).hexdigest()

    @property
    def n_cases(self) -> int:
        return sum(len(g) for g in self.groups)

    @property
    def controller_types(self) -> tuple[str, ...]:
        """The controller types of the groups, in registry order."""
        used = {g.controller for g in self.groups}
        return tuple(c for c in CONTROLLERS if c in used)

    @property
    def realistic(self) -> bool:
        """Some case has a non-ideal plant (limits, lags, dead time, another wheelbase than
        its controller's) or sampled control: the run stores the commanded inputs beside
        the applied ones."""
        defaults = {f.name: f.default for f in fields(Plant) if f.name != "wheelbase"}
        for g in self.groups:
            plant = g.values("plant")
            if any(v != defaults[name] for name, values in plant.items()
                   if name != "wheelbase" for v in values):
                return True
            wheelbases = set(plant.get("wheelbase", ()))
            if wheelbases and not (len(wheelbases) == 1
                                   and wheelbases == set(g.values("controller")["wheelbase"])):
                return True
            if any(v is not None for v in g.values("sensing").get("sample_time", ())):
                return True
        return False

    def case_at(self, index: int) -> CaseSpec:
        """The ``index``-th case of the spec (groups in file order, each in product order)."""
        for g in self.groups:
            if index < len(g):
                case = g.case_at(index)
                return CaseSpec(case_id(g.name, case), g.name, case)
            index -= len(g)
        raise IndexError(index)

    def iter_cases(self, start: int = 0, stop: int | None = None) -> Iterator[CaseSpec]:
        """Cases ``start .. stop-1`` in spec order, built one at a time."""
        stop = self.n_cases if stop is None else min(stop, self.n_cases)
        offset = 0
        for g in self.groups:
            size = len(g)
            lo, hi = max(start - offset, 0), min(stop - offset, size)
            for k in range(lo, hi):
                case = g.case_at(k)
                yield CaseSpec(case_id(g.name, case), g.name, case)
            offset += size
            if offset >= stop:
                return

    def n_chunks(self) -> int:
        return -(-self.n_cases // self.options.chunk_size)

    def chunk(self, index: int) -> list[CaseSpec]:
        """Chunk ``index``: consecutive cases of :meth:`iter_cases`, never derived from the
        worker count (so the stored tables do not depend on it)."""
        size = self.options.chunk_size
        return list(self.iter_cases(index * size, (index + 1) * size))

    def with_options(self, **changes) -> Spec:
        """A copy with some options replaced (e.g. the CLI's ``--engine``), validated."""
        opts = replace(self.options, **changes)
        return replace(self, options=opts)


def _canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_id(group: str, case: Case) -> str:
    """Deterministic id of a case: 16 hex digits of the SHA-256 of its group and its
    canonical form (:meth:`bikepark.sim.Case.canonical`).

    Floats are hashed exactly (``float.hex``), so the id depends only on the values, not
    on how the spec wrote them; the group name is included so equal cases in two groups
    stay distinct rows.
    """
    def exact(obj):
        if isinstance(obj, float):
            return (obj + 0.0).hex()
        if isinstance(obj, dict):
            return {k: exact(v) for k, v in obj.items()}
        return obj

    key = group + "|" + _canonical_json(exact(case.canonical()))
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def expand(spec: Spec) -> list[CaseSpec]:
    """Every case of ``spec`` in spec order (small specs and tests; the runner streams)."""
    return list(spec.iter_cases())


# ---------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------


class _Ctx:
    """Builds one-line messages ``<file>: <path> = <value>: <rule>``."""

    def __init__(self, source: str):
        self.source = source

    def error(self, path: str, rule: str, value=None, show_value: bool = True) -> SpecError:
        if show_value:
            return SpecError(f"{self.source}: {path} = {_show(value)}: {rule}")
        return SpecError(f"{self.source}: {path}: {rule}")


def _show(value) -> str:
    return json.dumps(value) if isinstance(value, str) and len(value) < 60 else \
        short_repr(value)


def _hint(key, allowed) -> str:
    close = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _key(key) -> str:
    """A key as it appears in a key path: plain keys as they are, others quoted and
    escaped (a key with a newline or a control character stays on one line)."""
    text = str(key)
    return text if _PLAIN_KEY.match(text) else json.dumps(text)[:40]


def _join(path: str, key: str) -> str:
    return f"{path}.{_key(key)}" if path else _key(key)


def _check_keys(ctx: _Ctx, mapping, path: str, allowed, required=()) -> None:
    where = path or "top level"
    if not isinstance(mapping, dict):
        raise ctx.error(path or "<document>", "must be a mapping (key: value)", mapping)
    for key in mapping:
        if not isinstance(key, str):
            raise ctx.error(where, f"keys must be strings, found {short_repr(key)}",
                            show_value=False)
        if key not in allowed:
            raise ctx.error(_join(path, key), f"unknown key{_hint(key, allowed)} (allowed: "
                            f"{', '.join(allowed)})", show_value=False)
    for key in required:
        if key not in mapping:
            raise ctx.error(_join(path, key), "missing (required)", show_value=False)


def _number(ctx: _Ctx, value, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ctx.error(path, "must be a number", value)
    try:
        value = float(value)
    except OverflowError:
        raise ctx.error(path, "must be finite (out of the float range)", value) from None
    if not math.isfinite(value):
        raise ctx.error(path, "must be finite", value)
    return value + 0.0


def _sweep(ctx: _Ctx, value, path: str, angle: bool = False, nullable: bool = False,
           max_linspace: int = LIMITS["max_linspace"]) -> tuple:
    """A number, a non-empty list of distinct numbers, ``{linspace: [a, b, n]}`` or
    (angles only) ``{degrees: <sweep>}``; ``null`` where ``nullable``."""
    if value is None and nullable:
        return (None,)
    if isinstance(value, dict):
        if len(value) != 1:
            raise ctx.error(path, "a mapping here holds exactly one key, linspace"
                            + (" or degrees" if angle else ""), value)
        (key, arg), = value.items()
        allowed = ("linspace", "degrees") if angle else ("linspace",)
        if key not in allowed:
            raise ctx.error(_join(path, str(key)), f"unknown key{_hint(key, allowed)} "
                            f"(allowed: {', '.join(allowed)})", show_value=False)
        if key == "degrees":
            inner = _sweep(ctx, arg, _join(path, key), nullable=nullable,
                           max_linspace=max_linspace)
            values = tuple(None if v is None else math.radians(v) + 0.0 for v in inner)
        else:
            values = _linspace(ctx, arg, _join(path, key), max_linspace)
    elif isinstance(value, list):
        if not value:
            raise ctx.error(path, "empty grid: a list needs at least one value", value)
        values = tuple(None if (v is None and nullable) else _number(ctx, v, f"{path}[{i}]")
                       for i, v in enumerate(value))
    else:
        if isinstance(value, bool) or not isinstance(value, int | float):
            rule = "must be a number, a list of numbers or {linspace: [start, stop, num]}"
            if angle:
                rule += " or {degrees: ...}"
            if nullable:
                rule += " or null (none)"
            raise ctx.error(path, rule, value)
        values = (_number(ctx, value, path),)
    if len(set(values)) != len(values):
        raise ctx.error(path, "values of a sweep must be distinct (after conversion)",
                        list(values))
    return values


def _linspace(ctx: _Ctx, arg, path: str, max_linspace: int) -> tuple[float, ...]:
    if not isinstance(arg, list) or len(arg) != 3:
        raise ctx.error(path, "must be a list [start, stop, num]", arg)
    start = _number(ctx, arg[0], f"{path}[0]")
    stop = _number(ctx, arg[1], f"{path}[1]")
    num = arg[2]
    if isinstance(num, bool) or not isinstance(num, int):
        raise ctx.error(f"{path}[2]", "num must be an integer", num)
    if num < 1:
        raise ctx.error(f"{path}[2]", "empty grid: num >= 1", num)
    if num > max_linspace:
        raise ctx.error(f"{path}[2]", f"num <= {max_linspace} (options.max_linspace raises "
                        "the limit)", num)
    if num > 1 and start == stop:
        raise ctx.error(path, "start == stop with num > 1 gives repeated values", arg)
    if num == 1:
        return (start,)
    step = (stop - start) / (num - 1)
    if not math.isfinite(step):
        raise ctx.error(path, "stop - start must be finite", arg)
    values = [start + i * step for i in range(num - 1)] + [stop]
    return tuple(v + 0.0 for v in values)


def _target(ctx: _Ctx, value, path: str) -> tuple[float, float, float]:
    _check_keys(ctx, value, path, TARGET_KEYS, required=TARGET_KEYS)
    out = []
    for k in TARGET_KEYS:
        v = value[k]
        if k == "theta" and isinstance(v, dict):
            vals = _sweep(ctx, v, _join(path, k), angle=True)
            if len(vals) != 1:
                raise ctx.error(_join(path, k), "a target holds one value, not a sweep", v)
            out.append(vals[0])
        else:
            out.append(_number(ctx, v, _join(path, k)))
    return tuple(out)


def _positive(ctx: _Ctx, value, path: str, rule: str) -> float:
    v = _number(ctx, value, path)
    if not v > 0:
        raise ctx.error(path, rule, v)
    return v


def _options(ctx: _Ctx, value) -> Options:
    if value is None:
        return Options(source=ctx.source)
    _check_keys(ctx, value, "options", OPTION_KEYS)
    kw = {k: value[k] for k in ("engine", "rtol", "atol", "chunk_size") if k in value}
    for k in ("rtol", "atol"):
        if kw.get(k, 0) is None:
            del kw[k]
    if "trajectory_columns" in value:
        kw["trajectory_columns"] = _trajectory_columns(ctx, value["trajectory_columns"])
    kw["limits"] = tuple((k, value[k]) for k in LIMITS if k in value)
    return Options(**kw, source=ctx.source)


def _trajectory_columns(ctx: _Ctx, value) -> tuple[str, ...]:
    path = "options.trajectory_columns"
    rule = f"must be a non-empty list of distinct names from {', '.join(STORABLE_COLUMNS)}"
    if not isinstance(value, list) or not value:
        raise ctx.error(path, rule, value)
    for k, name in enumerate(value):
        if not isinstance(name, str) or name not in STORABLE_COLUMNS:
            why = ("t is always stored" if name == "t"
                   else f"unknown column{_hint(name, STORABLE_COLUMNS)}")
            raise ctx.error(f"{path}[{k}]", f"{why} ({rule})", name)
    if len(set(value)) != len(value):
        raise ctx.error(path, rule + " (found a duplicate)", value)
    return tuple(c for c in STORABLE_COLUMNS if c in value)


def _checked_sweep(ctx, value, path, rule_of, angle=False, nullable=False, max_linspace=None):
    """A sweep whose every value passes ``rule_of(v)`` (None or a rule to report)."""
    values = _sweep(ctx, value, path, angle=angle, nullable=nullable,
                    max_linspace=max_linspace or LIMITS["max_linspace"])
    for v in values:
        if v is None:
            continue
        rule = rule_of(v)
        if rule:
            raise ctx.error(path, rule, v)
    return values


def _controller_axes(ctx, value, path, wheelbase, max_linspace) -> tuple[str, list[Axis]]:
    """The controller type and its parameter sweeps (``gains`` means the paper's law)."""
    if path.endswith(".gains"):
        ctype = CONTROLLERS[DEFAULT_CONTROLLER]
        _check_keys(ctx, value, path, GAIN_KEYS, required=GAIN_KEYS)
        given = dict(value)
    else:
        if not isinstance(value, dict):
            raise ctx.error(path, "must be a mapping {type: <name>, <parameter>: ...}", value)
        if "type" not in value:
            raise ctx.error(_join(path, "type"), "missing (required): one of "
                            f"{', '.join(CONTROLLERS)}", show_value=False)
        name = value["type"]
        if not isinstance(name, str) or name not in CONTROLLERS:
            raise ctx.error(_join(path, "type"), f"unknown controller{_hint(name, CONTROLLERS)} "
                            f"(known: {', '.join(CONTROLLERS)})", name)
        ctype = CONTROLLERS[name]
        try:
            ctype.check_available()
        except BikeparkError as exc:  # an optional package: one line, before any work
            raise ctx.error(_join(path, "type"), str(exc), name) from None
        names = ("type", *(p.name for p in ctype.parameters))
        _check_keys(ctx, value, path, names)
        given = {k: v for k, v in value.items() if k != "type"}
    axes = []
    for p in ctype.parameters:
        ppath = _join(path, p.name)
        if p.name in given:
            raw = given[p.name]
        elif p.name == "wheelbase":
            raw, ppath = wheelbase
        elif p.required:
            raise ctx.error(ppath, f"missing (required by {ctype.name})", show_value=False)
        else:
            raw = p.default

        def rule_of(v, p=p):
            try:
                p.check(v)
            except ParameterError as exc:
                return f"must satisfy {exc.rule}"
            return None

        axes.append(Axis(f"controller.{p.name}",
                         _checked_sweep(ctx, raw, ppath, rule_of, angle=p.angle,
                                        max_linspace=max_linspace)))
    return ctype.name, axes


def _plant_axes(ctx, value, path, max_linspace) -> list[Axis]:
    if value is None:
        return []
    _check_keys(ctx, value, path, PLANT_FIELDS)
    axes = []
    for name in PLANT_FIELDS:
        if name not in value:
            continue
        rule, angle, nullable = _PLANT_RULES[name]

        def rule_of(v, name=name, rule=rule, nullable=nullable):
            if rule == "> 0" and not v > 0:
                return f"{name} > 0" + (" (or null for none)" if nullable else "")
            if rule == ">= 0" and not v >= 0:
                return f"{name} >= 0"
            if name == "steer_limit" and not v < math.pi / 2:
                return "steer_limit < 90 degrees: phi lives in (-90, 90) degrees"
            return None

        axes.append(Axis(f"plant.{name}", _checked_sweep(
            ctx, value[name], _join(path, name), rule_of, angle, nullable, max_linspace)))
    return axes


def _sensing_axes(ctx, value, path, max_linspace) -> list[Axis]:
    if value is None:
        return []
    _check_keys(ctx, value, path, SENSING_KEYS)
    axes = []
    if "sample_time" in value:
        axes.append(Axis("sensing.sample_time", _checked_sweep(
            ctx, value["sample_time"], _join(path, "sample_time"),
            lambda v: None if v > 0 else "sample_time > 0 (or null: continuous)",
            nullable=True, max_linspace=max_linspace)))
    if "noise" in value:
        npath = _join(path, "noise")
        _check_keys(ctx, value["noise"], npath, NOISE_KEYS)
        both = [ch for ch in ("x", "y") if ch in value["noise"]]
        if "position" in value["noise"] and both:
            raise ctx.error(_join(npath, both[0]), "position sets the std of x and y; give "
                            "either position or x and y", value["noise"][both[0]])
        for ch in NOISE_KEYS:
            if ch in value["noise"]:
                axes.append(Axis(f"sensing.noise.{ch}", _checked_sweep(
                    ctx, value["noise"][ch], _join(npath, ch),
                    lambda v: None if v >= 0 else "a noise std >= 0", angle=(ch == "theta"),
                    max_linspace=max_linspace)))
    if "seed" in value:
        seeds = value["seed"]
        spath = _join(path, "seed")
        items = seeds if isinstance(seeds, list) else [seeds]
        if not items:
            raise ctx.error(spath, "empty grid: a list needs at least one value", seeds)
        for v in items:
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
                raise ctx.error(spath, "a seed is an integer in [0, 2**63), or a list of them",
                                v)
        if len(set(items)) != len(items):
            raise ctx.error(spath, "values of a sweep must be distinct", items)
        axes.append(Axis("sensing.seed", tuple(items)))
    return axes


def _park_tolerance(ctx, value, path) -> ParkTolerance:
    if value is None:
        return DEFAULT_PARK_TOLERANCE
    _check_keys(ctx, value, path, PARK_KEYS, required=PARK_KEYS)
    kw = {}
    for k in PARK_KEYS:
        vals = _sweep(ctx, value[k], _join(path, k), angle=(k == "theta"))
        if len(vals) != 1:
            raise ctx.error(_join(path, k), "a tolerance holds one value, not a sweep",
                            value[k])
        if not vals[0] > 0:
            raise ctx.error(_join(path, k), f"{k} > 0", vals[0])
        kw[k] = vals[0]
    return ParkTolerance(**kw)


def _time_grid(ctx: _Ctx, horizon_at, dt_at, options: Options) -> tuple[float, float]:
    """Horizon T and output step dt [s], each given as ``(value, key path)``: positive,
    T a multiple of dt, within the sample limits."""
    horizon = _positive(ctx, *horizon_at, "horizon T > 0")
    dt_value, dt_path = dt_at
    dt = _positive(ctx, dt_value, dt_path, "dt > 0")
    if dt > horizon:
        raise ctx.error(dt_path, f"dt <= horizon ({horizon:g})", dt)
    ratio = horizon / dt
    max_samples = options.limit("max_samples")
    if not ratio + 1 <= max_samples:
        raise ctx.error(dt_path, f"horizon / dt + 1 = {ratio + 1:.4g} samples per case exceeds "
                        f"the limit {max_samples} (options.max_samples raises it)", dt)
    steps = round(ratio)
    if abs(steps * dt - horizon) > 1e-9 * horizon:
        raise ctx.error(dt_path, f"horizon ({horizon:g}) must be a multiple of dt", dt)
    if options.chunk_size * (steps + 1) > MAX_CHUNK_SAMPLES:
        raise ctx.error("options.chunk_size", f"chunk_size x samples per case = "
                        f"{options.chunk_size * (steps + 1)} exceeds {MAX_CHUNK_SAMPLES} (a "
                        "chunk's trajectories are in memory at once); lower chunk_size",
                        options.chunk_size)
    return horizon, dt


def _group(ctx: _Ctx, name: str, value, top: dict, options: Options) -> Group:
    path = f"cases.{name}"
    _check_keys(ctx, value, path, GROUP_KEYS, required=("initial",))
    if ("gains" in value) == ("controller" in value):
        raise ctx.error(path, "give the controller as either 'gains' (the paper's law) or "
                        "'controller: {type: ...}', exactly one of them", show_value=False)
    merged = {}
    for key in OVERRIDABLE:
        if key in value:
            merged[key] = (value[key], _join(path, key))
        elif key in top:
            merged[key] = (top[key], key)
        else:
            raise ctx.error(_join(path, key), "missing: give it at the top level or in the "
                            "group", show_value=False)
    max_linspace = options.limit("max_linspace")
    _positive(ctx, *merged["wheelbase"], "wheelbase L > 0")
    horizon, dt = _time_grid(ctx, merged["horizon"], merged["dt"], options)
    target = _target(ctx, *merged["target"])
    sections = {}
    for key in SECTIONS:
        if key in value:
            sections[key] = (value[key], _join(path, key))
        else:
            sections[key] = (top.get(key), key)

    cpath = _join(path, "gains" if "gains" in value else "controller")
    controller, axes = _controller_axes(ctx, value.get("gains", value.get("controller")),
                                        cpath, merged["wheelbase"], max_linspace)
    axes += _plant_axes(ctx, *sections["plant"], max_linspace)
    axes += _sensing_axes(ctx, *sections["sensing"], max_linspace)
    park = _park_tolerance(ctx, *sections["park_tolerance"])
    ipath = _join(path, "initial")
    _check_keys(ctx, value["initial"], ipath, INITIAL_KEYS, required=INITIAL_KEYS)
    axes += [Axis(f"initial.{k}", _sweep(ctx, value["initial"][k], _join(ipath, k),
                                         angle=(k == "theta"), max_linspace=max_linspace))
             for k in INITIAL_KEYS]
    group = Group(name, controller, target, horizon, dt, park, tuple(axes))
    _check_combinations(ctx, group, sections["plant"][1], sections["sensing"][1])
    return group


def _check_combinations(ctx: _Ctx, group: Group, plant_path: str, sensing_path: str) -> None:
    """Build one case per combination of the plant and sensing sweeps (the start does
    not matter here), so a combination bikepark cannot integrate is a spec error."""
    import itertools

    fixed = [a for a in group.axes if not a.path.startswith(("plant.", "sensing."))]
    varied = [a for a in group.axes if a.path.startswith(("plant.", "sensing."))]
    base = {a.path: a.values[0] for a in fixed}
    combos = itertools.product(*(a.values for a in varied))
    for n, values in enumerate(combos):
        if n >= 10_000:
            break
        chosen = dict(base)
        chosen.update({a.path: v for a, v in zip(varied, values, strict=True)})
        try:
            group._build(chosen)
        except ParameterError as exc:
            field = exc.name.split(".")[0]
            where = (_join(sensing_path, field) if field in SENSING_KEYS
                     else _join(plant_path, field))
            raise ctx.error(where, exc.rule, exc.value) from None


def parse_spec(data, source: str = "<string>") -> Spec:
    """Validate a parsed YAML document and build a :class:`Spec`.

    Raises
    ------
    SpecError
    """
    ctx = _Ctx(source)
    if data is None:
        raise SpecError(f"{source}: the file is empty; a spec needs at least 'name' and "
                        "'cases'")
    _check_keys(ctx, data, "", TOP_KEYS, required=("name", "cases"))
    name = data["name"]
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ctx.error("name", _NAME_RULE + " (it names the run directory)", name)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description", "must be a string", description)
    options = _options(ctx, data.get("options"))
    cases = data["cases"]
    if not isinstance(cases, dict) or not cases:
        raise ctx.error("cases", "must be a non-empty mapping of group name to group", cases)
    top = {k: data[k] for k in (*OVERRIDABLE, *SECTIONS) if k in data}
    groups = []
    for gname, gvalue in cases.items():
        if not isinstance(gname, str) or not _NAME_RE.match(gname):
            raise ctx.error("cases", f"group name {short_repr(gname)} {_NAME_RULE}",
                            show_value=False)
        groups.append(_group(ctx, gname, gvalue, top, options))
    spec = Spec(name, tuple(groups), options, source, description)
    max_cases = options.limit("max_cases")
    if spec.n_cases > max_cases:
        raise ctx.error("cases", f"the spec expands to {spec.n_cases} cases, more than the "
                        f"limit {max_cases} (options.max_cases raises it)", show_value=False)
    return spec


def loads_spec(text: str, source: str = "<string>") -> Spec:
    """Parse and validate a spec given as YAML text."""
    return parse_spec(parse_yaml(text, source), source)


def max_spec_bytes() -> int:
    """:data:`MAX_SPEC_BYTES`, or the environment's ``BIKEPARK_MAX_SPEC_BYTES``."""
    raw = os.environ.get(MAX_SPEC_BYTES_ENV)
    if raw is None:
        return MAX_SPEC_BYTES
    try:
        value = int(raw)
    except ValueError:
        raise SpecError(f"{MAX_SPEC_BYTES_ENV} = {short_repr(raw)}: must be an integer "
                        "number of bytes") from None
    return value


def load_spec(path) -> Spec:
    """Read, parse and validate the spec file at ``path``.

    Raises
    ------
    SpecError
        On a missing, unreadable or oversized file, a YAML syntax error or an invalid spec.
    """
    text, source = read_spec_text(path)
    return loads_spec(text, source)


def read_spec_text(path) -> tuple[str, str]:
    """The text of the spec file at ``path`` and its name for messages (size limit,
    UTF-8), as :func:`load_spec` reads it.

    Raises
    ------
    SpecError
        On a missing, unreadable, oversized or non-UTF-8 file.
    """
    path = Path(path)
    source = str(path)
    limit = max_spec_bytes()
    try:
        with open(path, "rb") as fh:
            data = fh.read(limit + 1)
    except FileNotFoundError:
        raise SpecError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{source}: is a directory, not a spec file") from None
    except OSError as exc:
        raise SpecError(f"{source}: cannot read: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise SpecError(f"{source}: larger than {limit} bytes, the limit of a spec file "
                        f"(the environment variable {MAX_SPEC_BYTES_ENV} raises it)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{source}: not UTF-8 text ({exc.reason} at byte {exc.start})") \
            from None
    return text, source
