"""Experiment specs: YAML in, frozen dataclasses and cases out.

A spec names an experiment and its groups of cases::

    name: paper
    wheelbase: 4.5                      # L [m]
    target: {x: 0.0, y: 0.0, theta: 0.0}
    horizon: 20.0                       # T [s]
    dt: 0.01                            # output step [s]
    options: {engine: scipy, chunk_size: 64}   # optional
    cases:
      forward:
        gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
        initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}

Every field of ``initial`` (``x, y`` [m], ``theta`` [rad], ``v`` [m/s]) and of
``gains`` (``k1..k4``) is a *sweep*: a number, a non-empty list of distinct
numbers, or ``{linspace: [start, stop, num]}``. Angles (``initial.theta``,
``target.theta``) may also be given in degrees as ``{degrees: <sweep>}``. A
group expands to the Cartesian product of its fields. A group may override
``wheelbase``, ``target``, ``horizon`` and ``dt``; each of these must be given
at the top level or in every group (no silent defaults).

``options`` (all optional): ``engine`` (one of :data:`bikepark.engines.ENGINES`,
default :data:`bikepark.engines.DEFAULT_ENGINE`), ``rtol`` and ``atol`` (default
``null``: the engine's own tolerances), ``chunk_size`` (cases per work unit,
default :data:`DEFAULT_CHUNK_SIZE`; fixed, never derived from the worker count,
so results do not depend on it), ``trajectory_columns`` (the columns of
``trajectories.parquet`` besides ``case_id`` and ``t``, a non-empty list of names from
:data:`STORABLE_COLUMNS`; default: all of them). Storing fewer columns is for large
sweeps where the writer dominates; the summaries are computed from every column
either way.

Errors are :class:`SpecError`: one line naming the file, the key path (e.g.
``cases.forward.gains.k2``), the value and the rule, with a "did you mean" for
misspelled keys.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from . import engines, law
from .errors import BikeparkError, ParameterError
from .simulate import TRAJECTORY_COLUMNS, Case

#: Cases per chunk (work unit) when the spec does not say.
DEFAULT_CHUNK_SIZE = 64

TOP_KEYS = ("name", "description", "wheelbase", "target", "horizon", "dt", "options", "cases")
GROUP_KEYS = ("gains", "initial", "wheelbase", "target", "horizon", "dt")
OVERRIDABLE = ("wheelbase", "target", "horizon", "dt")
GAIN_KEYS = ("k1", "k2", "k3", "k4")
INITIAL_KEYS = ("x", "y", "theta", "v")
TARGET_KEYS = ("x", "y", "theta")
OPTION_KEYS = ("engine", "rtol", "atol", "chunk_size", "trajectory_columns")
#: Trajectory columns a spec may choose to store (``t`` is always stored).
STORABLE_COLUMNS = tuple(c for c in TRAJECTORY_COLUMNS if c != "t")
ANGLE_PATHS = ("initial.theta", "target.theta")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class SpecError(BikeparkError, ValueError):
    """A spec is malformed; the message is one line naming file, key path, value and rule."""


# ---------------------------------------------------------------------------
# YAML loading: safe, duplicate keys rejected, YAML 1.2 floats such as 1e-3
# ---------------------------------------------------------------------------

def _loader_class():
    import yaml

    class StrictLoader(yaml.SafeLoader):
        """SafeLoader that rejects duplicate keys and reads ``1e-3`` as a float."""

    def construct_mapping(loader, node, deep=False):
        loader.flatten_mapping(node)
        seen = {}
        for key_node, _ in node.value:
            key = loader.construct_object(key_node, deep=deep)
            if key in seen:
                mark = key_node.start_mark
                raise yaml.constructor.ConstructorError(
                    None, None,
                    f"duplicate key {key!r} (first at line {seen[key] + 1}); "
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
        ``"<source>:<line>:<column>: YAML syntax error: <problem>"``.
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
        raise SpecError(f"{source}: YAML error: {' '.join(str(exc).split())}") from None


# ---------------------------------------------------------------------------
# The spec as frozen dataclasses
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Options:
    """Run options: engine, tolerances, chunk size, stored trajectory columns.

    ``trajectory_columns`` is ``None`` (every column) or a tuple of names of
    :data:`STORABLE_COLUMNS`, in that canonical order.
    """

    engine: str = engines.DEFAULT_ENGINE
    rtol: float | None = None
    atol: float | None = None
    chunk_size: int = DEFAULT_CHUNK_SIZE
    trajectory_columns: tuple[str, ...] | None = None

    def normalized(self) -> dict:
        out = {"engine": self.engine, "rtol": self.rtol, "atol": self.atol,
               "chunk_size": self.chunk_size}
        # only when set, so the hash (and resume) of specs without it is unchanged
        if self.trajectory_columns is not None:
            out["trajectory_columns"] = list(self.trajectory_columns)
        return out


@dataclass(frozen=True)
class Group:
    """One group of cases: the Cartesian product of its sweeps.

    Attributes
    ----------
    name : str
        Group name (the key under ``cases``).
    wheelbase : float
        L [m].
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    horizon, dt : float
        T and output step [s].
    gains : tuple of (str, tuple of float)
        Sweep values of ``k1..k4`` in that order.
    initial : tuple of (str, tuple of float)
        Sweep values of ``x, y`` [m], ``theta`` [rad], ``v`` [m/s] in that order.
    """

    name: str
    wheelbase: float
    target: tuple[float, float, float]
    horizon: float
    dt: float
    gains: tuple[tuple[str, tuple[float, ...]], ...]
    initial: tuple[tuple[str, tuple[float, ...]], ...]

    def gain_sets(self) -> list[law.Gains]:
        """Every gain set of the sweep, in product order (k1 slowest)."""
        return [law.Gains(*ks) for ks in itertools.product(*(v for _, v in self.gains))]

    def initial_conditions(self) -> list[tuple[float, float, float, float]]:
        """Every ``(x0, y0, theta0, v0)`` of the sweep, in product order."""
        return list(itertools.product(*(v for _, v in self.initial)))

    def __len__(self) -> int:
        return math.prod(len(v) for _, v in self.gains + self.initial)

    def normalized(self) -> dict:
        return {
            "wheelbase": self.wheelbase,
            "target": dict(zip(TARGET_KEYS, self.target, strict=True)),
            "horizon": self.horizon, "dt": self.dt,
            "gains": {k: list(v) for k, v in self.gains},
            "initial": {k: list(v) for k, v in self.initial},
        }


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

    def normalized(self) -> dict:
        """The spec with every default filled in and every sweep expanded to a list."""
        return {
            "name": self.name, "description": self.description,
            "options": self.options.normalized(),
            "groups": {g.name: g.normalized() for g in self.groups},
        }

    @property
    def hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON of :meth:`normalized` without the
        description (rewording it does not make a run directory another spec's)."""
        content = {k: v for k, v in self.normalized().items() if k != "description"}
        return hashlib.sha256(_canonical_json(content).encode()).hexdigest()

    @property
    def n_cases(self) -> int:
        return sum(len(g) for g in self.groups)

    def with_options(self, **changes) -> Spec:
        """A copy with some options replaced (e.g. the CLI's ``--engine``)."""
        opts = replace(self.options, **changes)
        _check_options(opts, self.source)
        return replace(self, options=opts)


@dataclass(frozen=True)
class CaseSpec:
    """One expanded case: its id, its group and the :class:`~bikepark.simulate.Case`."""

    case_id: str
    group: str
    case: Case


def _canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_id(group: str, case: Case) -> str:
    """Deterministic id of a case: 16 hex digits of a SHA-256 of its group and parameters.

    The parameters are hashed exactly (``float.hex``), so the id depends only on
    the values, not on how the spec wrote them; the group name is included so
    equal cases in two groups stay distinct rows.
    """
    values = (case.x0, case.y0, case.theta0, case.v0, *case.gains.as_tuple(),
              case.wheelbase, *case.target, case.horizon, case.dt)
    key = group + "|" + ",".join(float(v + 0.0).hex() for v in values)
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def expand(spec: Spec) -> list[CaseSpec]:
    """Every case of ``spec``, sorted by ``case_id``.

    Raises
    ------
    SpecError
        If two cases get the same id (cannot happen for a validated spec unless
        two groups' names collide, which YAML already forbids).
    """
    out = []
    for g in spec.groups:
        for gains in g.gain_sets():
            for x0, y0, th0, v0 in g.initial_conditions():
                case = Case(x0, y0, th0, v0, gains, g.wheelbase, g.target, g.horizon, g.dt)
                out.append(CaseSpec(case_id(g.name, case), g.name, case))
    out.sort(key=lambda c: c.case_id)
    for a, b in itertools.pairwise(out):
        if a.case_id == b.case_id:  # pragma: no cover (sweeps are distinct by validation)
            raise SpecError(f"{spec.source}: cases.{a.group}: duplicate case {a.case}")
    return out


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
    text = json.dumps(value) if isinstance(value, str) else repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else str(key)


def _check_keys(ctx: _Ctx, mapping, path: str, allowed, required=()) -> None:
    where = path or "top level"
    if not isinstance(mapping, dict):
        raise ctx.error(path or "<document>", "must be a mapping (key: value)", mapping)
    for key in mapping:
        if not isinstance(key, str):
            raise ctx.error(where, f"keys must be strings, found {key!r}", show_value=False)
        if key not in allowed:
            close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ctx.error(_join(path, key), f"unknown key{hint} (allowed: "
                            f"{', '.join(allowed)})", show_value=False)
    for key in required:
        if key not in mapping:
            raise ctx.error(_join(path, key), "missing (required)", show_value=False)


def _number(ctx: _Ctx, value, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ctx.error(path, "must be a number", value)
    value = float(value)
    if not math.isfinite(value):
        raise ctx.error(path, "must be finite", value)
    return value


def _sweep(ctx: _Ctx, value, path: str, angle: bool = False) -> tuple[float, ...]:
    """A number, a non-empty list of distinct numbers, ``{linspace: [a, b, n]}``
    or (angles only) ``{degrees: <sweep>}``."""
    if isinstance(value, dict):
        if len(value) != 1:
            raise ctx.error(path, "a mapping here holds exactly one key, linspace"
                            + (" or degrees" if angle else ""), value)
        (key, arg), = value.items()
        allowed = ("linspace", "degrees") if angle else ("linspace",)
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ctx.error(_join(path, str(key)), f"unknown key{hint} (allowed: "
                            f"{', '.join(allowed)})", show_value=False)
        if key == "degrees":
            return tuple(math.radians(v) for v in _sweep(ctx, arg, _join(path, key)))
        return _linspace(ctx, arg, _join(path, key))
    if isinstance(value, list):
        if not value:
            raise ctx.error(path, "empty grid: a list needs at least one value", value)
        values = tuple(_number(ctx, v, f"{path}[{i}]") for i, v in enumerate(value))
    else:
        if isinstance(value, bool) or not isinstance(value, int | float):
            rule = "must be a number, a list of numbers or {linspace: [start, stop, num]}"
            if angle:
                rule += " or {degrees: ...}"
            raise ctx.error(path, rule, value)
        values = (_number(ctx, value, path),)
    if len(set(values)) != len(values):
        raise ctx.error(path, "values of a sweep must be distinct", list(values))
    return values


def _linspace(ctx: _Ctx, arg, path: str) -> tuple[float, ...]:
    if not isinstance(arg, list) or len(arg) != 3:
        raise ctx.error(path, "must be a list [start, stop, num]", arg)
    start = _number(ctx, arg[0], f"{path}[0]")
    stop = _number(ctx, arg[1], f"{path}[1]")
    num = arg[2]
    if isinstance(num, bool) or not isinstance(num, int):
        raise ctx.error(f"{path}[2]", "num must be an integer", num)
    if num < 1:
        raise ctx.error(f"{path}[2]", "empty grid: num >= 1", num)
    if num > 1 and start == stop:
        raise ctx.error(path, "start == stop with num > 1 gives repeated values", arg)
    if num == 1:
        return (start,)
    step = (stop - start) / (num - 1)
    values = [start + i * step for i in range(num - 1)] + [stop]
    return tuple(v + 0.0 for v in values)


def _gain_rule(ctx: _Ctx, name: str, value: float, path: str) -> None:
    try:
        law.Gains(**{k: (value if k == name else 2.0) for k in GAIN_KEYS})
    except ParameterError as exc:
        raise ctx.error(path, f"must satisfy {exc.rule}", value) from None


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


def _check_options(opts: Options, source: str) -> None:
    ctx = _Ctx(source)
    if opts.engine not in engines.ENGINES:
        close = difflib.get_close_matches(str(opts.engine), engines.ENGINES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ctx.error("options.engine", f"must be one of {', '.join(engines.ENGINES)}{hint}",
                        opts.engine)


def _options(ctx: _Ctx, value) -> Options:
    if value is None:
        return Options()
    _check_keys(ctx, value, "options", OPTION_KEYS)
    kw = {}
    if "engine" in value:
        eng = value["engine"]
        if not isinstance(eng, str) or eng not in engines.ENGINES:
            close = difflib.get_close_matches(str(eng), engines.ENGINES, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ctx.error("options.engine",
                            f"must be one of {', '.join(engines.ENGINES)}{hint}", eng)
        kw["engine"] = eng
    for key in ("rtol", "atol"):
        if key in value and value[key] is not None:
            kw[key] = _positive(ctx, value[key], f"options.{key}",
                                f"{key} > 0 (or null for the engine default)")
    if "chunk_size" in value:
        cs = value["chunk_size"]
        if isinstance(cs, bool) or not isinstance(cs, int) or cs < 1:
            raise ctx.error("options.chunk_size", "must be an integer >= 1", cs)
        kw["chunk_size"] = cs
    if "trajectory_columns" in value:
        kw["trajectory_columns"] = _trajectory_columns(ctx, value["trajectory_columns"])
    return Options(**kw)


def _trajectory_columns(ctx: _Ctx, value) -> tuple[str, ...]:
    path = "options.trajectory_columns"
    rule = f"must be a non-empty list of distinct names from {', '.join(STORABLE_COLUMNS)}"
    if not isinstance(value, list) or not value:
        raise ctx.error(path, rule, value)
    for k, name in enumerate(value):
        if not isinstance(name, str) or name not in STORABLE_COLUMNS:
            close = difflib.get_close_matches(str(name), STORABLE_COLUMNS, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            why = "t is always stored" if name == "t" else f"unknown column{hint}"
            raise ctx.error(f"{path}[{k}]", f"{why} ({rule})", name)
    if len(set(value)) != len(value):
        raise ctx.error(path, rule + " (found a duplicate)", value)
    return tuple(c for c in STORABLE_COLUMNS if c in value)


def _group(ctx: _Ctx, name: str, value, top: dict) -> Group:
    path = f"cases.{name}"
    _check_keys(ctx, value, path, GROUP_KEYS, required=("gains", "initial"))
    merged = {}
    for key in OVERRIDABLE:
        if key in value:
            merged[key] = (value[key], _join(path, key))
        elif key in top:
            merged[key] = (top[key], key)
        else:
            raise ctx.error(_join(path, key), "missing: give it at the top level or in the "
                            "group", show_value=False)
    wheelbase = _positive(ctx, *merged["wheelbase"], "wheelbase L > 0")
    horizon = _positive(ctx, *merged["horizon"], "horizon T > 0")
    dt_value, dt_path = merged["dt"]
    dt = _positive(ctx, dt_value, dt_path, "dt > 0")
    if dt > horizon:
        raise ctx.error(dt_path, f"dt <= horizon ({horizon:g})", dt)
    steps = round(horizon / dt)
    if abs(steps * dt - horizon) > 1e-9 * horizon:
        raise ctx.error(dt_path, f"horizon ({horizon:g}) must be a multiple of dt", dt)
    target = _target(ctx, *merged["target"])

    gpath = _join(path, "gains")
    _check_keys(ctx, value["gains"], gpath, GAIN_KEYS, required=GAIN_KEYS)
    gains = []
    for k in GAIN_KEYS:
        vals = _sweep(ctx, value["gains"][k], _join(gpath, k))
        for v in vals:
            _gain_rule(ctx, k, v, _join(gpath, k))
        gains.append((k, vals))
    ipath = _join(path, "initial")
    _check_keys(ctx, value["initial"], ipath, INITIAL_KEYS, required=INITIAL_KEYS)
    initial = tuple(
        (k, _sweep(ctx, value["initial"][k], _join(ipath, k), angle=(k == "theta")))
        for k in INITIAL_KEYS
    )
    return Group(name, wheelbase, target, horizon, dt, tuple(gains), initial)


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
        raise ctx.error("name", "must be a non-empty string of letters, digits, '_', '-', "
                        "'.' (it names the run directory)", name)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description", "must be a string", description)
    options = _options(ctx, data.get("options"))
    cases = data["cases"]
    if not isinstance(cases, dict) or not cases:
        raise ctx.error("cases", "must be a non-empty mapping of group name to group", cases)
    top = {k: data[k] for k in OVERRIDABLE if k in data}
    groups = []
    for gname, gvalue in cases.items():
        if not isinstance(gname, str) or not gname:
            raise ctx.error("cases", f"group names must be non-empty strings, found {gname!r}",
                            show_value=False)
        groups.append(_group(ctx, gname, gvalue, top))
    return Spec(name, tuple(groups), options, source, description)


def loads_spec(text: str, source: str = "<string>") -> Spec:
    """Parse and validate a spec given as YAML text."""
    return parse_spec(parse_yaml(text, source), source)


def load_spec(path) -> Spec:
    """Read, parse and validate the spec file at ``path``.

    Raises
    ------
    SpecError
        On a missing or unreadable file, a YAML syntax error or an invalid spec.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError(f"{source}: no such file") from None
    except IsADirectoryError:
        raise SpecError(f"{source}: is a directory, not a spec file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"{source}: cannot read: {exc}") from None
    return loads_spec(text, source)
