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
``controller: {type: <name>, <parameter>: ...}``, ``<name>`` an installed controller or a
``"package.module:attribute"`` (:func:`bikepark.controllers.lookup`).
Optional sections, at the top level or per group (a group's section replaces the top
level's): ``plant`` (the true car: :data:`bikepark.plant.PLANT_PARAMETERS`), ``sensing``
(``sample_time``, ``noise: {x, y, theta, v}`` or ``{position, theta, v}``, ``seed``) and
``park_tolerance`` (``rho, theta, v``, each optional: a key not given takes its default,
1 cm, 1 degree, 1 cm/s). Their semantics are in ``docs/realism.md``. ``plant`` may hold
the car's ``body: {length, width, rear_overhang}`` and ``scene`` a parking ``slot:
{length, curb_gap}`` and ``obstacles: [{x, y, theta, length, width}, ...]``
(``docs/controllers.md``, "the car's body and the scene"); a scene needs a body.

Every numeric field of ``initial``, ``gains``/``controller``, ``plant``, ``sensing``,
``park_tolerance`` and ``scene`` is a *sweep*: a number, a non-empty list of distinct numbers, or
``{linspace: [start, stop, num]}``; angles may be given as ``{degrees: <sweep>}``; a
limit that may be absent takes ``null`` (also inside a list). A group expands to the
Cartesian product of its sweeps. A group may override ``wheelbase``, ``target``,
``horizon`` and ``dt``; each must be given at the top level or in every group (no silent
defaults).

``options`` (all optional, validated by :class:`~.sections.Options`): ``engine``,
``rtol``, ``atol``, ``chunk_size``, ``trajectory_columns``, and the resource limits
``max_cases``, ``max_samples``, ``max_linspace``, ``max_plan_samples``
(:data:`~.sections.RUN_LIMITS`; a planner's plans are bounded before any is made,
:func:`~.sections.check_plans`). The spec
file itself may be at most :data:`~.loading.MAX_SPEC_BYTES` bytes (environment
``BIKEPARK_MAX_SPEC_BYTES``).

Cases are enumerated lazily, group by group in product order (:meth:`Spec.case_at`,
:meth:`Spec.iter_cases`): no list of all cases is ever built, so memory does not grow
with the number of cases.

Errors are :class:`~.toolkit.SpecError`: one line naming the file, the key path (e.g.
``cases.forward.gains.k2``), the value and the rule, with a "did you mean" for
misspelled keys (:mod:`.toolkit`).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field, replace

from ...controllers import lookup
from ...errors import short_repr
from ...plant import PLANT_FIELDS, PLANT_PARAMETERS, Plant
from ...plant.body import Body
from ...plant.scene import Rectangle, Slot
from ...sim.case import NOISE_CHANNELS, Case, ParkTolerance, Sensing
from .loading import parse_yaml, read_spec_text
from .sections import (
    HEAD_KEYS,
    INITIAL_KEYS,
    OVERRIDABLE,
    SECTIONS,
    Axis,
    Options,
    check_combinations,
    check_plans,
    controller_axes,
    parse_head,
    realism,
    time_grid,
)
from .toolkit import NAME_RE, NAME_RULE, TARGET_KEYS, Context, canonical_json, join

TOP_KEYS = (*HEAD_KEYS, "cases")
#: The axes of a swept park tolerance key: ``park_tolerance.<key>``.
PARK_PREFIX = "park_tolerance."
GROUP_KEYS = ("controller", "gains", "initial", "wheelbase", "target", "horizon", "dt",
              "plant", "sensing", "park_tolerance", "scene")


@dataclass(frozen=True)
class Group:
    """One group of cases: the Cartesian product of its sweeps.

    Attributes
    ----------
    name : str
        Group name (the key under ``cases``).
    controller : str
        The spec's name of the controller type (installed, or
        ``"package.module:attribute"``; :func:`bikepark.controllers.lookup`).
    target : tuple of float
        ``(x*, y*, theta*)`` [m, m, rad].
    horizon, dt : float
        T and output step [s].
    park_tolerance : ParkTolerance
        The park tolerance; a swept key takes its first value here and its values in
        ``axes``.
    axes : tuple of Axis
        ``controller.<parameter>``, ``plant.<field>``, ``sensing.<field>`` (noise as
        ``sensing.noise.<channel>``), the swept keys of the park tolerance
        (``park_tolerance.<key>``) and ``initial.<x|y|theta|v>``, in product order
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
        return self.build(self.chosen_at(k))

    def case_with(self, k: int, controller: dict) -> Case:
        """The ``k``-th case of the product with some controller parameters replaced
        (``{parameter: value}``; what a tuner's candidate changes)."""
        chosen = self.chosen_at(k)
        chosen.update({f"controller.{name}": v for name, v in controller.items()})
        return self.build(chosen)

    def build(self, chosen: dict) -> Case:
        """The case of ``{axis path: value}`` (every axis of the group given)."""
        ctype = lookup(self.controller)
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
        park = self.park_tolerance
        swept = {path[len(PARK_PREFIX):]: v for path, v in chosen.items()
                 if path.startswith(PARK_PREFIX)}
        if swept:
            park = replace(park, **swept)
        return Case(chosen["initial.x"], chosen["initial.y"], chosen["initial.theta"],
                    chosen["initial.v"], controller, Plant(**plant), self.target,
                    self.horizon, self.dt, sensing, park, **scene_of(chosen))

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


def scene_of(chosen: dict) -> dict:
    """The ``body``, ``slot`` and ``obstacles`` of a :class:`~bikepark.sim.Case` from
    ``{axis path: value}`` (``plant.body.<key>``, ``scene.slot.<key>``,
    ``scene.obstacles.<k>.<key>``); empty where there are none."""
    def record(prefix):
        n = len(prefix)
        return {path[n:]: v for path, v in chosen.items() if path.startswith(prefix)}

    out = {}
    body = record("plant.body.")
    if body:
        out["body"] = Body(**body)
    slot = record("scene.slot.")
    if slot:
        out["slot"] = Slot(**slot)
    obstacles = record("scene.obstacles.")
    if obstacles:
        rows: dict[int, dict] = {}
        for key, v in obstacles.items():
            k, name = key.split(".")
            rows.setdefault(int(k), {})[name] = v
        out["obstacles"] = tuple(Rectangle(**rows[k]) for k in sorted(rows))
    return out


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
        return hashlib.sha256(canonical_json(content).encode()).hexdigest()

    @property
    def n_cases(self) -> int:
        return sum(len(g) for g in self.groups)

    @property
    def controller_types(self) -> tuple[str, ...]:
        """The controller types of the groups (their spec names), first seen first."""
        return tuple(dict.fromkeys(g.controller for g in self.groups))

    @property
    def realistic(self) -> bool:
        """Some case has a non-ideal plant (limits, lags, dead time, another wheelbase than
        its controller's) or sampled control: the run stores the commanded inputs beside
        the applied ones."""
        defaults = {p.name: p.default for p in PLANT_PARAMETERS if p.name != "wheelbase"}
        for g in self.groups:
            plant = {k: v for k, v in g.values("plant").items() if k in defaults
                     or k == "wheelbase"}  # not the body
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

    key = group + "|" + canonical_json(exact(case.canonical()))
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def expand(spec: Spec) -> list[CaseSpec]:
    """Every case of ``spec`` in spec order (small specs and tests; the runner streams)."""
    return list(spec.iter_cases())


# ---------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------


def _group(ctx: Context, name: str, value, top: dict, options: Options) -> Group:
    path = f"cases.{name}"
    ctx.check_keys(value, path, GROUP_KEYS, required=("initial",))
    if ("gains" in value) == ("controller" in value):
        raise ctx.error(path, "give the controller as either 'gains' (the paper's law) or "
                        "'controller: {type: ...}', exactly one of them", show_value=False)
    merged = {}
    for key in OVERRIDABLE:
        if key in value:
            merged[key] = (value[key], join(path, key))
        elif key in top:
            merged[key] = (top[key], key)
        else:
            raise ctx.error(join(path, key), "missing: give it at the top level or in the "
                            "group", show_value=False)
    max_linspace = options.limit("max_linspace")
    ctx.positive(*merged["wheelbase"], "wheelbase L > 0")
    horizon, dt = time_grid(ctx, merged["horizon"], merged["dt"], options)
    target = ctx.target(*merged["target"])
    sections = {}
    for key in SECTIONS:
        if key in value:
            sections[key] = (value[key], join(path, key))
        else:
            sections[key] = (top.get(key), key)

    cpath = join(path, "gains" if "gains" in value else "controller")
    controller, axes = controller_axes(ctx, value.get("gains", value.get("controller")),
                                        cpath, merged["wheelbase"], max_linspace,
                                        options.engine)
    more, park = realism(ctx, sections, max_linspace)
    axes += more
    ipath = join(path, "initial")
    ctx.check_keys(value["initial"], ipath, INITIAL_KEYS, required=INITIAL_KEYS)
    axes += [Axis(f"initial.{k}", ctx.sweep(value["initial"][k], join(ipath, k),
                                            angle=(k == "theta"), max_linspace=max_linspace))
             for k in INITIAL_KEYS]
    group = Group(name, controller, target, horizon, dt, park, tuple(axes))
    check_combinations(ctx, group, sections["plant"][1], sections["sensing"][1])
    check_plans(ctx, cpath, lookup(controller), group.values("controller"),
                group.values("plant"), group.values("initial"), target, options,
                options.chunk_size, "options.chunk_size")
    return group


def parse_spec(data, source: str = "<string>") -> Spec:
    """Validate a parsed YAML document and build a :class:`Spec`.

    Raises
    ------
    SpecError
    """
    ctx = Context(source)
    name, description, options = parse_head(
        ctx, data, TOP_KEYS, ("name", "cases"),
        "a spec needs at least 'name' and 'cases'", "the run directory")
    cases = data["cases"]
    if not isinstance(cases, dict) or not cases:
        raise ctx.error("cases", "must be a non-empty mapping of group name to group", cases)
    top = {k: data[k] for k in (*OVERRIDABLE, *SECTIONS) if k in data}
    groups = []
    for gname, gvalue in cases.items():
        if not isinstance(gname, str) or not NAME_RE.match(gname):
            raise ctx.error("cases", f"group name {short_repr(gname)} {NAME_RULE}",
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


def load_spec(path) -> Spec:
    """Read, parse and validate the spec file at ``path``.

    Raises
    ------
    SpecError
        On a missing, unreadable or oversized file, a YAML syntax error or an invalid spec.
    """
    text, source = read_spec_text(path)
    return loads_spec(text, source)


__all__ = ["GROUP_KEYS", "TOP_KEYS", "CaseSpec", "Group", "Spec", "case_id", "expand",
           "load_spec", "loads_spec", "parse_spec"]
