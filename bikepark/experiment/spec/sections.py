"""The sections a run spec and a tune spec share: the head (name, description,
options), the time grid, the controller's parameters, ``plant``, ``sensing``,
``park_tolerance``, and the check that every combination can be integrated.

The keys and rules of ``plant``, ``sensing`` and ``park_tolerance`` and of each
controller's parameters are those of their :class:`~bikepark.params.Parameter` records
(:data:`bikepark.plant.PLANT_PARAMETERS`, :mod:`bikepark.sim.case`,
:func:`bikepark.controllers.lookup`): a swept value takes degrees where the record
is an angle and ``null`` where it may be absent, and must satisfy the record's rule.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

from ... import controllers
from ...controllers import DEFAULT_CONTROLLER
from ...errors import BikeparkError, ParameterError
from ...iotools.schema import REQUIRED_CASE_COLUMNS
from ...plant import PLANT_FIELDS, PLANT_PARAMETERS
from ...plant.body import BODY_PARAMETERS
from ...plant.scene import RECTANGLE_PARAMETERS, SLOT_PARAMETERS
from ...sim import engines
from ...sim.case import (
    DEFAULT_PARK_TOLERANCE,
    NOISE_CHANNELS,
    NOISE_PARAMETERS,
    PARK_TOLERANCE_PARAMETERS,
    SAMPLE_TIME,
    SEED,
    ParkTolerance,
)
from ...sim.trajectory import OUTPUT_COLUMNS
from .toolkit import MAX_LINSPACE, Context, SpecError, hint, join

#: Cases per chunk (work unit) when the spec does not say.
DEFAULT_CHUNK_SIZE = 64
#: Resource limits a spec may raise under ``options`` (name -> default): cases in the
#: spec, samples per case (``horizon / dt + 1``), values of one ``linspace``, samples
#: of a planner's plan (bounded before it is made), and a tune's scenarios and
#: candidates per generation (docs/robustness.md: what each bounds and how to raise it).
LIMITS = {"max_cases": 2_000_000, "max_samples": 200_000, "max_linspace": MAX_LINSPACE,
          "max_plan_samples": 200_000, "max_scenarios": 10_000, "max_candidates": 10_000}
#: The limits a run spec takes under ``options``.
RUN_LIMITS = ("max_cases", "max_samples", "max_linspace", "max_plan_samples")
#: The limits a tune spec takes under ``options``.
TUNE_LIMITS = ("max_samples", "max_linspace", "max_plan_samples", "max_scenarios",
               "max_candidates")
#: A chunk holds at most this many samples over all its cases (its trajectories are in
#: memory at once: about 100 bytes per sample).
MAX_CHUNK_SAMPLES = 5_000_000

#: Keys a group may override (each given at the top level or in every group).
OVERRIDABLE = ("wheelbase", "target", "horizon", "dt")
#: Sections given at the top level or per group (a group's replaces the top level's).
SECTIONS = ("plant", "sensing", "park_tolerance", "scene")
#: The top-level keys every spec language has (a run spec adds ``cases``, a tune spec
#: ``tune``).
HEAD_KEYS = ("name", "description", *OVERRIDABLE, *SECTIONS, "options")
INITIAL_KEYS = ("x", "y", "theta", "v")
SENSING_KEYS = (SAMPLE_TIME.name, "noise", SEED.name)
#: Keys of ``sensing.noise``: the channels, and ``position`` (one sweep for the standard
#: deviations of ``x`` and ``y`` together, which then take the same value in every case).
NOISE_KEYS = (*NOISE_CHANNELS, "position")
PARK_KEYS = tuple(p.name for p in PARK_TOLERANCE_PARAMETERS)
#: The keys of a ``plant`` section: the car's fields and its ``body``.
PLANT_KEYS = (*PLANT_FIELDS, "body")
#: The keys of a ``scene`` section (docs/controllers.md, "the car's body and the scene").
SCENE_KEYS = ("slot", "obstacles")
#: Obstacles a scene may hold.
MAX_OBSTACLES = 64
#: The options besides the limits (:data:`RUN_LIMITS`, :data:`TUNE_LIMITS`).
OPTION_KEYS = ("engine", "rtol", "atol", "chunk_size", "trajectory_columns")
#: Trajectory columns a spec may choose to store (``t`` is always stored).
STORABLE_COLUMNS = OUTPUT_COLUMNS

_NOISE = dict(zip(NOISE_CHANNELS, NOISE_PARAMETERS, strict=True))
_NOISE["position"] = _NOISE["x"]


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
        ctx = Context(self.source)
        if not isinstance(self.engine, str) or self.engine not in engines.ENGINES:
            raise ctx.error("options.engine",
                            f"must be one of {', '.join(engines.ENGINES)}"
                            f"{hint(self.engine, engines.ENGINES)}", self.engine)
        for key in ("rtol", "atol"):
            value = getattr(self, key)
            if value is not None:
                v = ctx.number(value, f"options.{key}")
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
                raise ctx.error(f"options.{key}", f"unknown limit{hint(key, LIMITS)}",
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


# ---------------------------------------------------------------------------
# The head and the options
# ---------------------------------------------------------------------------


def parse_head(ctx: Context, data, keys, required, empty: str, names: str,
               limits=RUN_LIMITS) -> tuple[str, str, Options]:
    """``(name, description, options)`` of a spec document whose top-level keys are
    ``keys`` and whose options take the limits ``limits``; ``empty`` says what an empty
    file lacks, ``names`` what the name names."""
    if data is None:
        raise SpecError(f"{ctx.source}: the file is empty; {empty}")
    ctx.check_keys(data, "", keys, required=required)
    name = ctx.name(data["name"], "name", names)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.error("description", "must be a string", description)
    return name, description, parse_options(ctx, data.get("options"), limits)


def parse_options(ctx: Context, value, limits=RUN_LIMITS) -> Options:
    """The ``options`` section (absent: the defaults), with the limits ``limits``."""
    if value is None:
        return Options(source=ctx.source)
    ctx.check_keys(value, "options", (*OPTION_KEYS, *limits))
    kw = {k: value[k] for k in ("engine", "rtol", "atol", "chunk_size") if k in value}
    for k in ("rtol", "atol"):
        if kw.get(k, 0) is None:
            del kw[k]
    if "trajectory_columns" in value:
        kw["trajectory_columns"] = _trajectory_columns(ctx, value["trajectory_columns"])
    kw["limits"] = tuple((k, value[k]) for k in LIMITS if k in value)
    return Options(**kw, source=ctx.source)


def _trajectory_columns(ctx: Context, value) -> tuple[str, ...]:
    path = "options.trajectory_columns"
    rule = f"must be a non-empty list of distinct names from {', '.join(STORABLE_COLUMNS)}"
    if not isinstance(value, list) or not value:
        raise ctx.error(path, rule, value)
    for k, name in enumerate(value):
        if not isinstance(name, str) or name not in STORABLE_COLUMNS:
            why = ("t is always stored" if name == "t"
                   else f"unknown column{hint(name, STORABLE_COLUMNS)}")
            raise ctx.error(f"{path}[{k}]", f"{why} ({rule})", name)
    if len(set(value)) != len(value):
        raise ctx.error(path, rule + " (found a duplicate)", value)
    return tuple(c for c in STORABLE_COLUMNS if c in value)


def time_grid(ctx: Context, horizon_at, dt_at, options: Options) -> tuple[float, float]:
    """Horizon T and output step dt [s], each given as ``(value, key path)``: positive,
    T a multiple of dt, within the sample limits."""
    horizon = ctx.positive(*horizon_at, "horizon T > 0")
    dt_value, dt_path = dt_at
    dt = ctx.positive(dt_value, dt_path, "dt > 0")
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


def check_plans(ctx: Context, path: str, ctype, values: dict, plant: dict, starts: dict,
                target, options: Options, at_once: int, at_once_path: str) -> None:
    """The samples of a planner's plans, bounded before any plan is made
    (:meth:`~bikepark.controllers.ControllerType.plan_bound`, from the farthest start of
    ``starts`` and every value of ``values`` and ``plant``): at most
    ``options.max_plan_samples``, and ``at_once`` plans (a chunk's, held in memory
    together) at most :data:`MAX_CHUNK_SAMPLES` samples (``at_once_path`` is its key).
    """
    far = math.hypot(max(abs(x - target[0]) for x in starts["x"]),
                     max(abs(y - target[1]) for y in starts["y"]))
    bound = ctype.plan_bound(values, plant, far)
    if bound is None:
        return
    samples, why = bound
    limit = options.limit("max_plan_samples")
    if not samples <= limit:
        raise ctx.error(path, f"a plan of {ctype.name} may hold up to {samples:.4g} samples "
                        f"({why}), more than the limit {limit} (options.max_plan_samples "
                        "raises it)", show_value=False)
    if not at_once * samples <= MAX_CHUNK_SAMPLES:
        raise ctx.error(at_once_path, f"{at_once} plans of up to {samples:.4g} samples are "
                        f"in memory at once, {at_once * samples:.4g} samples, more than "
                        f"{MAX_CHUNK_SAMPLES}; lower it", at_once)


# ---------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------


def controller_type(ctx: Context, name, path: str, engine: str | None = None):
    """The controller ``name`` (an installed name, with a "did you mean", or a
    ``"package.module:attribute"`` reference), its optional packages checked and, for a
    plugin on an engine that compiles (``engine``), its functions compiled, before any
    work: each failure one line naming the plugin, the function and the reason."""
    if not (isinstance(name, str) and controllers.is_reference(name)):
        ctx.choice(name, path, controllers.installed(), "controller")
    try:
        ctype = controllers.lookup(name)
        clash = [p.name for p in ctype.parameters if p.name in REQUIRED_CASE_COLUMNS]
        if clash:
            raise BikeparkError(f"controller {name!r}: its parameter(s) {', '.join(clash)} "
                                "would overwrite columns of cases.parquet; rename them")
        ctype.check_available()
        if engine is not None:
            engines.check_controller(engine, ctype)
    except BikeparkError as exc:  # an optional package, a plugin: one line, before any work
        raise ctx.error(path, str(exc), show_value=False) from None
    return ctype


def controller_axes(ctx: Context, value, path: str, wheelbase,
                    max_linspace: int, engine: str | None = None) -> tuple[str, list[Axis]]:
    """The controller (the spec's name of it: what a worker looks up) and its parameter
    sweeps (``gains`` means :data:`~bikepark.controllers.DEFAULT_CONTROLLER`, whose
    ``shorthand`` names its keys); ``wheelbase`` is ``(value, key path)`` of the spec's
    L, the default of a controller's ``wheelbase``; ``engine`` as
    :func:`controller_type`."""
    if path.endswith(".gains"):
        name = DEFAULT_CONTROLLER
        ctype = controllers.lookup(name)
        ctx.check_keys(value, path, ctype.shorthand, required=ctype.shorthand)
        given = dict(value)
    else:
        if not isinstance(value, dict):
            raise ctx.error(path, "must be a mapping {type: <name>, <parameter>: ...}", value)
        if "type" not in value:
            raise ctx.error(join(path, "type"), "missing (required): one of "
                            f"{', '.join(controllers.installed())}, or "
                            "\"package.module:attribute\"", show_value=False)
        name = value["type"]
        ctype = controller_type(ctx, name, join(path, "type"), engine)
        ctx.check_keys(value, path, ("type", *(p.name for p in ctype.parameters)))
        given = {k: v for k, v in value.items() if k != "type"}
    axes = []
    for p in ctype.parameters:
        ppath = join(path, p.name)
        if p.name in given:
            raw = given[p.name]
        elif p.name == "wheelbase":
            raw, ppath = wheelbase
        elif p.required:
            raise ctx.error(ppath, f"missing (required by {ctype.name})", show_value=False)
        else:
            raw = p.default
        axes.append(Axis(f"controller.{p.name}",
                         ctx.parameter_sweep(raw, ppath, p, max_linspace)))
    return name, axes


# ---------------------------------------------------------------------------
# The plant, the sensing, the park tolerance
# ---------------------------------------------------------------------------


def plant_axes(ctx: Context, value, path: str, max_linspace: int) -> list[Axis]:
    """The sweeps of a ``plant`` section (its keys: :data:`PLANT_KEYS`; ``body`` holds
    the records of :data:`bikepark.plant.body.BODY_PARAMETERS`, all required)."""
    if value is None:
        return []
    ctx.check_keys(value, path, PLANT_KEYS)
    axes = [Axis(f"plant.{p.name}",
                 ctx.parameter_sweep(value[p.name], join(path, p.name), p, max_linspace))
            for p in PLANT_PARAMETERS if p.name in value]
    if "body" in value:
        axes += _record_axes(ctx, value["body"], join(path, "body"), "plant.body",
                             BODY_PARAMETERS, max_linspace)
    return axes


def _record_axes(ctx: Context, value, path: str, prefix: str, records,
                 max_linspace: int) -> list[Axis]:
    """The sweeps of a mapping holding every record of ``records`` (axes
    ``<prefix>.<name>``)."""
    names = tuple(p.name for p in records)
    ctx.check_keys(value, path, names, required=tuple(p.name for p in records if p.required))
    return [Axis(f"{prefix}.{p.name}",
                 ctx.parameter_sweep(value[p.name], join(path, p.name), p, max_linspace))
            for p in records if p.name in value]


def scene_axes(ctx: Context, value, path: str, max_linspace: int) -> list[Axis]:
    """The sweeps of a ``scene`` section: ``slot`` (:data:`SLOT_PARAMETERS`, axes
    ``scene.slot.<key>``) and ``obstacles``, a list of rectangles
    (:data:`RECTANGLE_PARAMETERS`, axes ``scene.obstacles.<k>.<key>``)."""
    if value is None:
        return []
    ctx.check_keys(value, path, SCENE_KEYS)
    if not value:
        raise ctx.error(path, "an empty scene: give slot or obstacles", value)
    axes = []
    if "slot" in value:
        axes += _record_axes(ctx, value["slot"], join(path, "slot"), "scene.slot",
                             SLOT_PARAMETERS, max_linspace)
    if "obstacles" in value:
        obstacles = value["obstacles"]
        opath = join(path, "obstacles")
        if not isinstance(obstacles, list) or not 0 < len(obstacles) <= MAX_OBSTACLES:
            raise ctx.error(opath, f"must be a list of 1 to {MAX_OBSTACLES} rectangles "
                            "{x, y, theta, length, width}", obstacles)
        for k, ob in enumerate(obstacles):
            axes += _record_axes(ctx, ob, f"{opath}[{k}]", f"scene.obstacles.{k}",
                                 RECTANGLE_PARAMETERS, max_linspace)
    return axes


def check_scene(ctx: Context, axes, scene_path: str) -> None:
    """A scene needs the car's body: one line naming ``scene_path`` if the axes hold a
    scene and no ``plant.body``."""
    paths = [a.path for a in axes]
    if any(p.startswith("scene.") for p in paths) and not any(
            p.startswith("plant.body.") for p in paths):
        raise ctx.error(scene_path, "a scene needs the car's body: give plant.body "
                        "{length, width, rear_overhang} [m] where the scene is given",
                        show_value=False)


def sensing_axes(ctx: Context, value, path: str, max_linspace: int) -> list[Axis]:
    """The sweeps of a ``sensing`` section (sample time, noise per channel, seeds)."""
    if value is None:
        return []
    ctx.check_keys(value, path, SENSING_KEYS)
    axes = []
    if SAMPLE_TIME.name in value:
        axes.append(Axis(f"sensing.{SAMPLE_TIME.name}", ctx.parameter_sweep(
            value[SAMPLE_TIME.name], join(path, SAMPLE_TIME.name), SAMPLE_TIME,
            max_linspace)))
    if "noise" in value:
        npath = join(path, "noise")
        noise = value["noise"]
        ctx.check_keys(noise, npath, NOISE_KEYS)
        both = [ch for ch in ("x", "y") if ch in noise]
        if "position" in noise and both:
            raise ctx.error(join(npath, both[0]), "position sets the std of x and y; give "
                            "either position or x and y", noise[both[0]])
        axes += [Axis(f"sensing.noise.{ch}", ctx.parameter_sweep(
            noise[ch], join(npath, ch), _NOISE[ch], max_linspace))
            for ch in NOISE_KEYS if ch in noise]
    if SEED.name in value:
        seeds = value[SEED.name]
        spath = join(path, SEED.name)
        items = seeds if isinstance(seeds, list) else [seeds]
        if not items:
            raise ctx.error(spath, "empty grid: a list needs at least one value", seeds)
        for v in items:
            ctx.check_parameter(v, spath, SEED)
        if len(set(items)) != len(items):
            raise ctx.error(spath, "values of a sweep must be distinct", items)
        axes.append(Axis(f"sensing.{SEED.name}", tuple(items)))
    return axes


def park_tolerance(ctx: Context, value, path: str, max_linspace: int,
                   sweeps: bool = True) -> tuple[ParkTolerance, list[Axis]]:
    """A ``park_tolerance`` section: the tolerance of its first values (a key not given
    takes its record's default) and the axes of the swept keys (``park_tolerance.<key>``,
    in record order; a tune spec passes ``sweeps=False``: one value per key)."""
    if value is None:
        return DEFAULT_PARK_TOLERANCE, []
    ctx.check_keys(value, path, PARK_KEYS)
    first, axes = {}, []
    for p in PARK_TOLERANCE_PARAMETERS:
        if p.name not in value:
            continue
        kpath = join(path, p.name)
        values = ctx.parameter_sweep(value[p.name], kpath, p, max_linspace)
        if len(values) > 1:
            if not sweeps:
                raise ctx.error(kpath, "a tune's park tolerance holds one value per key "
                                "(it says what the objective counts as parked)", value[p.name])
            axes.append(Axis(f"park_tolerance.{p.name}", values))
        first[p.name] = values[0]
    return ParkTolerance(**first), axes


def realism(ctx: Context, sections: dict, max_linspace: int,
            park_sweeps: bool = True) -> tuple[list[Axis], ParkTolerance]:
    """The sweeps of the ``plant``, ``sensing``, ``park_tolerance`` and ``scene`` sections
    (in that product order) and the park tolerance of the first values, each section given as
    ``(value, key path)`` in ``sections``."""
    axes = plant_axes(ctx, *sections["plant"], max_linspace)
    axes += sensing_axes(ctx, *sections["sensing"], max_linspace)
    park, park_axes = park_tolerance(ctx, *sections["park_tolerance"], max_linspace,
                                     park_sweeps)
    scene = scene_axes(ctx, *sections["scene"], max_linspace)
    check_scene(ctx, axes + scene, sections["scene"][1])
    return axes + park_axes + scene, park


def check_combinations(ctx: Context, group, plant_path: str, sensing_path: str) -> None:
    """Build one case per combination of the plant and sensing sweeps of ``group`` (the
    start does not matter here), so a combination bikepark cannot integrate is a spec
    error naming the key under ``plant_path`` or ``sensing_path``."""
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
            group.build(chosen)
        except ParameterError as exc:
            key = exc.name.split(".")[0]
            where = (join(sensing_path, key) if key in SENSING_KEYS
                     else join(plant_path, key))
            raise ctx.error(where, exc.rule, exc.value) from None


__all__ = ["DEFAULT_CHUNK_SIZE", "HEAD_KEYS", "INITIAL_KEYS", "LIMITS",
           "MAX_CHUNK_SAMPLES", "NOISE_KEYS", "OPTION_KEYS", "OVERRIDABLE", "PARK_KEYS",
           "PLANT_KEYS", "SCENE_KEYS",
           "RUN_LIMITS", "SECTIONS", "SENSING_KEYS", "STORABLE_COLUMNS", "TUNE_LIMITS",
           "Axis", "Options", "check_combinations", "check_plans", "controller_axes",
           "controller_type", "park_tolerance", "parse_head", "parse_options", "plant_axes",
           "realism", "scene_axes", "sensing_axes", "time_grid"]
