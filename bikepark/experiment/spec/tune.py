"""The tune spec: what ``bikepark tune`` optimizes, over which scenarios, under which
constraints and budget (the optimizer itself: :mod:`bikepark.experiment.tuning`).

A tune spec is a run spec without ``cases`` and with a ``tune`` section::

    name: tune_example
    wheelbase: 2.7                       # the law's L [m]
    target: {x: 0.0, y: 0.0, theta: 0.0}
    horizon: 30.0                        # T [s]
    dt: 0.1                              # output step [s]
    plant: {steer_limit: {degrees: 35}}  # plant, sensing, park_tolerance as in a run spec
    tune:
      controller: polar_bicycle          # optional; default the paper's law
      parameters:                        # a bound {range: [low, high], log: bool} or a fixed value
        k1: {range: [0.05, 5], log: true}
        k2: {range: [1.01, 6]}
        k3: 1.0
        k4: 2.0
      starts: {x: {linspace: [-6, 6, 3]}, y: [-3, 3], theta: 0.0, v: 0.0}   # sweeps
      objective: {minimize: t_park, statistic: mean, penalty: 60.0}
      constraints: {peak_abs_steer: {degrees: 35}, success_rate: 0.95}   # optional
      method: differential_evolution     # optional (the only method)
      budget: {generations: 30, population: 8}
      seed: 1
      holdout: {fraction: 0.25}          # optional; default 0 (no holdout)

**Scenarios.** The Cartesian product of the ``plant`` and ``sensing`` sweeps and the
``starts`` sweeps, in the product order of a run spec's group; scenario ``k`` is named
``s<k>`` (4 digits). ``holdout.fraction`` of them, drawn with ``seed``, are kept out of
the tuning and used to validate the winner; the others are the *training* scenarios.

**Objective** (one number per candidate, over the training scenarios): the cost of a
scenario is its ``minimize`` metric (``t_park`` or ``t_rho`` [s],
:data:`OBJECTIVES`) where it parked, else ``penalty`` [s] (``not_parked``,
``diverged`` or ``failed``; default :data:`DEFAULT_PENALTY_FACTOR` x the horizon);
``statistic`` is the ``mean``, the 90th percentile ``p90`` (numpy's linear
interpolation) or the ``max`` of the costs.

**Constraints** (:data:`CONSTRAINTS`): ``peak_abs_steer``, ``peak_abs_steer_cmd`` [rad,
or ``{degrees: ...}``] and ``peak_abs_accel`` [m/s^2] bound the largest value over the
training scenarios; ``success_rate`` [-] bounds the fraction parked from below. A
candidate's *violation* is the sum over constraints of the relative shortfall
(``(value - limit) / limit`` above a maximum, ``(limit - value) / limit`` below a
minimum); it is feasible when the violation is 0. The optimizer minimizes the *energy*
``objective`` if feasible, else ``penalty (2 + violation) + TIE_WEIGHT (objective +
penalty miss)``, where ``miss`` is the mean over the training scenarios of the distance
left (``rho_final / (rho_final + rho0)`` in [0, 1), 0 where parked, 1 where failed): every feasible
candidate beats every infeasible one, infeasible ones compare by violation first (Deb's
feasibility rule as one number, so each candidate costs one evaluation) and, between
nearly equal violations, by how close they came to parking (so a population that parks
nowhere still has a direction). ``TIE_WEIGHT`` (0.01) keeps that term below one step of
the success rate for up to 50 training scenarios.

**Optimizer.** :func:`scipy.optimize.differential_evolution` over the tuned parameters
(in ``log10`` where ``log: true``; an integer parameter, such as ``optimal``'s
``n_intervals``, through scipy's ``integrality``, so every candidate holds an integer),
seeded with ``seed``, ``polish=False`` (the objective
is piecewise constant), ``updating="deferred"`` and a map over the worker pool as
``workers``, so each generation is one batch and the result does not depend on the
worker count. Settings not in the spec are fixed here (:data:`DE_SETTINGS`):
``popsize = budget.population`` (members = population x tuned parameters, at least 5:
scipy's rule),
``maxiter = budget.generations`` (generation 0 is the initial population), ``tol = atol
= 0`` (it stops early only when every member has the same energy).

**Limits** (docs/robustness.md; ``options`` takes :data:`~.sections.TUNE_LIMITS`): at
most ``max_scenarios`` scenarios, ``max_candidates`` candidates per generation
(:func:`members`), training scenarios x samples per case at most
:data:`~.sections.MAX_CHUNK_SAMPLES` (a candidate simulates them at once), and a
planner's plans bounded over every tuned range (:func:`~.sections.check_plans`), each
refused in one line before any work. The park tolerance holds one value per key.

The energy of a candidate is computed by :func:`bikepark.experiment.tuning.score`; the
optimizer, the tune directory and its resume are :func:`bikepark.experiment.tuning.tune`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from ...controllers import DEFAULT_CONTROLLER
from ...errors import ParameterError
from .loading import parse_yaml, read_spec_text
from .run import CaseSpec, Group, case_id
from .sections import (
    HEAD_KEYS,
    INITIAL_KEYS,
    MAX_CHUNK_SAMPLES,
    OVERRIDABLE,
    SECTIONS,
    TUNE_LIMITS,
    Axis,
    Options,
    check_combinations,
    check_plans,
    controller_type,
    parse_head,
    realism,
    time_grid,
)
from .toolkit import Context, canonical_json, hint, join, spec_rule

TOP_KEYS = (*HEAD_KEYS, "tune")
TUNE_KEYS = ("controller", "parameters", "starts", "objective", "constraints", "method",
             "budget", "seed", "holdout")
TUNE_REQUIRED = ("parameters", "starts", "objective", "budget", "seed")
BOUND_KEYS = ("range", "log")
OBJECTIVE_KEYS = ("minimize", "statistic", "penalty")
#: Metrics a tune may minimize (times [s], null where the case did not get there).
OBJECTIVES = ("t_park", "t_rho")
STATISTICS = ("mean", "p90", "max")
#: Default penalty of a scenario that did not park: this factor times the horizon [s].
DEFAULT_PENALTY_FACTOR = 2.0
#: Constraints: name -> (kind, the value may be given in degrees). ``max``: the largest
#: value of the summary metric over the training scenarios is at most the limit;
#: ``min``: the success rate (fraction parked) is at least the limit.
CONSTRAINTS = {"peak_abs_steer": ("max", True), "peak_abs_steer_cmd": ("max", True),
               "peak_abs_accel": ("max", False), "success_rate": ("min", False)}
METHODS = ("differential_evolution",)
BUDGET_KEYS = ("generations", "population")
HOLDOUT_KEYS = ("fraction",)
#: Settings of :func:`scipy.optimize.differential_evolution` that the spec does not set
#: (hashed with the spec: another setting is another tune).
DE_SETTINGS = {"strategy": "best1bin", "mutation": (0.5, 1.0), "recombination": 0.7,
               "init": "latinhypercube", "tol": 0.0, "atol": 0.0, "polish": False,
               "updating": "deferred"}


# ---------------------------------------------------------------------------
# The spec as frozen dataclasses
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Bound:
    """One tuned parameter: ``low < value < high`` (``log``: searched in log10;
    ``integer``: an integer parameter, which the optimizer proposes as integers, on a
    linear scale)."""

    name: str
    low: float
    high: float
    log: bool
    integer: bool = False

    @property
    def search(self) -> tuple[float, float]:
        """Bounds of the optimizer's coordinate (log10 of the value where ``log``)."""
        return (math.log10(self.low), math.log10(self.high)) if self.log \
            else (self.low, self.high)

    def value(self, z: float) -> float:
        """The parameter value at optimizer coordinate ``z``, within ``[low, high]``."""
        v = 10.0 ** z if self.log else z
        return float(min(max(v, self.low), self.high))


@dataclass(frozen=True)
class Objective:
    """What a candidate minimizes: ``statistic`` of the per-scenario costs ``minimize``
    [s] (``penalty`` [s] where a scenario did not park)."""

    minimize: str
    statistic: str
    penalty: float

    def of(self, values: np.ndarray) -> float:
        """The objective of per-scenario metric values (NaN: not reached -> penalty)."""
        cost = np.where(np.isfinite(values), values, self.penalty)
        if self.statistic == "mean":
            return float(np.mean(cost))
        if self.statistic == "p90":
            return float(np.quantile(cost, 0.9))
        return float(np.max(cost))


@dataclass(frozen=True)
class Constraint:
    """A bound on a candidate's ``name`` (:data:`CONSTRAINTS`): at most or at least
    ``limit`` [rad, m/s^2 or -]."""

    name: str
    limit: float

    @property
    def kind(self) -> str:
        return CONSTRAINTS[self.name][0]

    def shortfall(self, value: float) -> float:
        """Relative violation (0 when met)."""
        if not math.isfinite(value):
            return 1.0
        gap = value - self.limit if self.kind == "max" else self.limit - value
        return max(0.0, gap / self.limit)


@dataclass(frozen=True)
class TuneSpec:
    """A validated tune spec (see the module docstring).

    Attributes
    ----------
    name : str
    scenarios : Group
        Group ``tune`` of the scenario product; its controller axes hold the fixed
        parameters (a tuned one holds its lower bound, replaced per candidate).
    bounds : tuple of Bound
        The tuned parameters, in the controller's parameter order.
    objective : Objective
    constraints : tuple of Constraint
    generations, population, seed : int
    holdout : tuple of int
        Scenario indices kept out of the tuning (sorted).
    train : tuple of int
        The training scenarios (sorted).
    options : Options
    """

    name: str
    scenarios: Group
    bounds: tuple[Bound, ...]
    objective: Objective
    constraints: tuple[Constraint, ...]
    generations: int
    population: int
    seed: int
    holdout_fraction: float
    holdout: tuple[int, ...]
    train: tuple[int, ...]
    options: Options
    method: str = "differential_evolution"
    source: str = field(default="<string>", compare=False)
    description: str = ""

    @property
    def controller(self) -> str:
        return self.scenarios.controller

    def fixed(self) -> dict[str, float]:
        """The controller parameters not tuned, ``{name: value}``."""
        tuned = {b.name for b in self.bounds}
        return {name: values[0] for name, values in self.scenarios.values("controller").items()
                if name not in tuned}

    def params(self, z) -> dict[str, float]:
        """Tuned parameter values at the optimizer's coordinates ``z``."""
        return {b.name: b.value(float(v)) for b, v in zip(self.bounds, z, strict=True)}

    def case_specs(self, params: dict, scenarios) -> list[CaseSpec]:
        """The cases of ``scenarios`` (indices) with controller parameters ``params``;
        case ids as a run of ``best.yaml`` gives them (group = scenario name)."""
        out = []
        for k in scenarios:
            case = self.scenarios.case_with(k, params)
            name = scenario_name(k)
            out.append(CaseSpec(case_id(name, case), name, case))
        return out

    def canonical(self) -> dict:
        return {
            "name": self.name, "description": self.description,
            "options": self.options.canonical(),
            "scenarios": self.scenarios.canonical(),
            "tune": {
                "controller": self.controller, "method": self.method,
                "parameters": {b.name: {"range": [b.low, b.high], "log": b.log}
                               for b in self.bounds},
                "fixed": self.fixed(),
                "objective": {"minimize": self.objective.minimize,
                              "statistic": self.objective.statistic,
                              "penalty": self.objective.penalty},
                "constraints": {c.name: c.limit for c in self.constraints},
                "budget": {"generations": self.generations, "population": self.population},
                "seed": self.seed, "holdout": {"fraction": self.holdout_fraction},
                "de_settings": {k: list(v) if isinstance(v, tuple) else v
                                for k, v in DE_SETTINGS.items()},
            },
        }

    @property
    def hash(self) -> str:
        """SHA-256 (hex) of the canonical JSON without the description."""
        content = {k: v for k, v in self.canonical().items() if k != "description"}
        return hashlib.sha256(canonical_json(content).encode()).hexdigest()


def scenario_name(k: int) -> str:
    """Name of scenario ``k`` (its group name in ``best.yaml``)."""
    return f"s{k:04d}"


# ---------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------


def _bounds(ctx: Context, value, ctype) -> tuple[list[Bound], dict]:
    """The tuned parameters (bounds) and the fixed ones (``{name: (value, key path)}``)."""
    path = "tune.parameters"
    names = [p.name for p in ctype.parameters]
    if not isinstance(value, dict) or not value:
        raise ctx.error(path, "must be a non-empty mapping of parameter to "
                        "{range: [low, high], log: bool} or a fixed value", value)
    for key in value:
        if key not in names:
            raise ctx.error(join(path, str(key)), f"unknown parameter of {ctype.name}"
                            f"{hint(key, names)} (known: {', '.join(names)})",
                            show_value=False)
    bounds, fixed = [], {}
    for p in ctype.parameters:
        if p.name not in value:
            continue
        ppath = join(path, p.name)
        item = value[p.name]
        if not isinstance(item, dict):
            values = ctx.sweep(item, ppath, angle=p.angle)
            if len(values) != 1:
                raise ctx.error(ppath, "a fixed parameter holds one value (tune it with "
                                "{range: [low, high]})", item)
            fixed[p.name] = (item, ppath)
            continue
        bounds.append(_bound(ctx, item, ppath, p))
    if not bounds:
        raise ctx.error(path, "tunes nothing: give at least one parameter as "
                        "{range: [low, high]}", show_value=False)
    return bounds, fixed


def _bound(ctx: Context, item, ppath: str, p) -> Bound:
    """``{range: [low, high], log: bool}`` of the parameter record ``p``."""
    ctx.check_keys(item, ppath, BOUND_KEYS, required=("range",))
    rng = item["range"]
    rpath = join(ppath, "range")
    if not isinstance(rng, list) or len(rng) != 2:
        raise ctx.error(rpath, "must be a list [low, high]", rng)
    low, high = (ctx.number(v, f"{rpath}[{i}]") for i, v in enumerate(rng))
    if not low < high:
        raise ctx.error(rpath, "low < high", rng)
    for end, v in (("low", low), ("high", high)):
        try:
            p.check(v)
        except ParameterError:
            raise ctx.error(rpath, f"the range must lie where {spec_rule(p)} holds "
                            f"({end} = {v:g})", rng) from None
    log = item.get("log", False)
    if not isinstance(log, bool):
        raise ctx.error(join(ppath, "log"), "must be true or false", log)
    if log and not low > 0:
        raise ctx.error(rpath, "a log-scale range needs low > 0", rng)
    if log and p.integer:
        raise ctx.error(join(ppath, "log"), f"{p.name} is an integer, searched on a linear "
                        "scale: drop 'log'", log)
    return Bound(p.name, low, high, log, p.integer)


def _objective(ctx: Context, value, horizon) -> Objective:
    path = "tune.objective"
    ctx.check_keys(value, path, OBJECTIVE_KEYS, required=("minimize", "statistic"))
    name = ctx.choice(value["minimize"], join(path, "minimize"), OBJECTIVES, "objective")
    stat = ctx.choice(value["statistic"], join(path, "statistic"), STATISTICS, "statistic")
    if "penalty" in value:
        penalty = ctx.positive(value["penalty"], join(path, "penalty"), "penalty > 0 [s]")
        if not penalty >= horizon:
            raise ctx.error(join(path, "penalty"), f"penalty >= the horizon ({horizon:g} s): "
                            "a scenario that did not park must cost more than any that did",
                            penalty)
    else:
        penalty = DEFAULT_PENALTY_FACTOR * horizon
    return Objective(name, stat, penalty)


def _constraints(ctx: Context, value) -> tuple[Constraint, ...]:
    path = "tune.constraints"
    if value is None:
        return ()
    ctx.check_keys(value, path, tuple(CONSTRAINTS))
    out = []
    for name, (kind, angle) in CONSTRAINTS.items():
        if name not in value:
            continue
        cpath = join(path, name)
        values = ctx.sweep(value[name], cpath, angle=angle)
        if len(values) != 1:
            raise ctx.error(cpath, "a constraint holds one value", value[name])
        limit = values[0]
        if kind == "min" and not 0 < limit <= 1:
            raise ctx.error(cpath, "a success rate in (0, 1]", limit)
        if kind == "max" and not limit > 0:
            raise ctx.error(cpath, f"{name} > 0", limit)
        out.append(Constraint(name, limit))
    return tuple(out)


def parse_tune_spec(data, source: str = "<string>") -> TuneSpec:
    """Validate a parsed YAML document and build a :class:`TuneSpec`.

    Raises
    ------
    SpecError
        One line naming the file, the key path, the value and the rule.
    """
    ctx = Context(source)
    name, description, options = parse_head(
        ctx, data, TOP_KEYS, ("name", "tune"), "a tune spec needs 'name' and 'tune'",
        "the tune directory", TUNE_LIMITS)
    for key in OVERRIDABLE:
        if key not in data:
            raise ctx.error(key, "missing (required)", show_value=False)
    t = data["tune"]
    ctx.check_keys(t, "tune", TUNE_KEYS, required=TUNE_REQUIRED)
    cname = t.get("controller", DEFAULT_CONTROLLER)
    ctype = controller_type(ctx, cname, "tune.controller", options.engine)
    method = ctx.choice(t.get("method", METHODS[0]), "tune.method", METHODS, "method")
    max_linspace = options.limit("max_linspace")
    wheelbase = ctx.positive(data["wheelbase"], "wheelbase", "wheelbase L > 0")
    horizon, dt = time_grid(ctx, (data["horizon"], "horizon"), (data["dt"], "dt"), options)
    target = ctx.target(data["target"], "target")
    bounds, fixed = _bounds(ctx, t["parameters"], ctype)
    axes = _controller_axes(ctx, ctype, bounds, fixed, wheelbase)
    sections = {key: (data.get(key), key) for key in SECTIONS}
    more, park = realism(ctx, sections, max_linspace, park_sweeps=False)
    axes += more
    spath = "tune.starts"
    ctx.check_keys(t["starts"], spath, INITIAL_KEYS, required=INITIAL_KEYS)
    starts = [Axis(f"initial.{k}", ctx.sweep(t["starts"][k], join(spath, k),
                                             angle=(k == "theta"), max_linspace=max_linspace))
              for k in INITIAL_KEYS]
    for x in starts[0].values:
        for y in starts[1].values:
            if x == target[0] and y == target[1]:
                raise ctx.error(spath, f"the start ({x:g}, {y:g}) is the target's position, "
                                "where the law is undefined or the car already parked; "
                                "leave it out", show_value=False)
    group = Group("tune", cname, target, horizon, dt, park, tuple(axes + starts))
    check_combinations(ctx, group, "plant", "sensing")
    objective = _objective(ctx, t["objective"], horizon)
    constraints = _constraints(ctx, t.get("constraints"))
    budget = t["budget"]
    ctx.check_keys(budget, "tune.budget", BUDGET_KEYS, required=BUDGET_KEYS)
    generations = ctx.integer(budget["generations"], "tune.budget.generations", 1)
    population = ctx.integer(budget["population"], "tune.budget.population", 2)
    candidates = members(population, len(bounds))
    if candidates > options.limit("max_candidates"):
        raise ctx.error("tune.budget.population", f"{candidates} candidates per generation "
                        f"(population x {len(bounds)} tuned parameter(s)), more than the "
                        f"limit {options.limit('max_candidates')} (options.max_candidates "
                        "raises it)", population)
    seed = ctx.integer(t["seed"], "tune.seed", 0, 2**63)
    fraction, holdout, train = _split(ctx, t, len(group), seed, options)
    samples = len(train) * (round(horizon / dt) + 1)
    if samples > MAX_CHUNK_SAMPLES:
        raise ctx.error(spath, f"a candidate simulates its {len(train)} training scenarios "
                        f"at once: {samples} samples (scenarios x samples per case), more "
                        f"than {MAX_CHUNK_SAMPLES}; fewer starts or a larger dt",
                        show_value=False)
    ranges = {**group.values("controller"), **{b.name: (b.low, b.high) for b in bounds}}
    check_plans(ctx, "tune.parameters", ctype, ranges, group.values("plant"),
                group.values("initial"), target, options, len(train), spath)
    return TuneSpec(name, group, tuple(bounds), objective, constraints, generations,
                    population, seed, fraction, holdout, train, options, method, source,
                    description)


def members(population: int, n_tuned: int) -> int:
    """Candidates per generation of differential evolution: ``population`` times the
    tuned parameters, at least 5 (scipy's rule)."""
    return max(5, population * n_tuned)


def _controller_axes(ctx: Context, ctype, bounds, fixed, wheelbase) -> list[Axis]:
    """One value per controller parameter: a tuned one its lower bound (replaced per
    candidate), a fixed one its value, the others the spec's wheelbase or defaults."""
    tuned = {b.name: b for b in bounds}
    axes = []
    for p in ctype.parameters:
        if p.name in tuned:
            value, ppath = tuned[p.name].low, f"tune.parameters.{p.name}"
        elif p.name in fixed:
            value, ppath = fixed[p.name]
        elif p.name == "wheelbase":
            value, ppath = wheelbase, "wheelbase"
        elif p.required:
            raise ctx.error(f"tune.parameters.{p.name}", f"missing (required by "
                            f"{ctype.name}): a range or a fixed value", show_value=False)
        else:
            value, ppath = p.default, f"tune.parameters.{p.name}"
        v = ctx.sweep(value, ppath, angle=p.angle)[0]
        ctx.check_parameter(v, ppath, p)
        axes.append(Axis(f"controller.{p.name}", (v,)))
    return axes


def _split(ctx: Context, t: dict, n: int, seed: int,
           options) -> tuple[float, tuple[int, ...], tuple[int, ...]]:
    """``(fraction, holdout, train)`` of the ``tune`` section ``t``: the scenarios held
    out (drawn with ``seed``) and the training ones, each sorted."""
    fraction = 0.0
    if "holdout" in t:
        ctx.check_keys(t["holdout"], "tune.holdout", HOLDOUT_KEYS, required=HOLDOUT_KEYS)
        fraction = ctx.number(t["holdout"]["fraction"], "tune.holdout.fraction")
        if not 0 <= fraction < 1:
            raise ctx.error("tune.holdout.fraction", "0 <= fraction < 1", fraction)
    if n > options.limit("max_scenarios"):
        raise ctx.error("tune.starts", f"{n} scenarios (starts x plant x sensing sweeps), "
                        f"more than the limit {options.limit('max_scenarios')} "
                        "(options.max_scenarios raises it)", show_value=False)
    n_hold = int(round(fraction * n))
    if n_hold >= n:
        raise ctx.error("tune.holdout.fraction", f"holds out all {n} scenarios; keep at "
                        "least one to tune on", fraction)
    order = np.random.default_rng(np.random.SeedSequence([seed, 1])).permutation(n)
    return (fraction, tuple(sorted(int(k) for k in order[:n_hold])),
            tuple(sorted(int(k) for k in order[n_hold:])))


def loads_tune_spec(text: str, source: str = "<string>") -> TuneSpec:
    """Parse and validate a tune spec given as YAML text."""
    return parse_tune_spec(parse_yaml(text, source), source)


def load_tune_spec(path) -> TuneSpec:
    """Read, parse and validate the tune spec file at ``path`` (:class:`SpecError`)."""
    text, source = read_spec_text(path)
    return loads_tune_spec(text, source)


__all__ = ["BOUND_KEYS", "BUDGET_KEYS", "CONSTRAINTS", "DEFAULT_PENALTY_FACTOR", "DE_SETTINGS",
           "HOLDOUT_KEYS", "METHODS", "OBJECTIVES", "OBJECTIVE_KEYS", "STATISTICS",
           "TUNE_KEYS", "TUNE_REQUIRED", "Bound", "Constraint", "Objective", "TuneSpec",
           "load_tune_spec", "loads_tune_spec", "members", "parse_tune_spec",
           "scenario_name"]
