"""The optimizer of ``bikepark tune``: differential evolution over the worker pool, one
generation per batch, stored as it completes; the winner compared with the reference
gain sets on every scenario; ``best.yaml``, the winner as a run spec.

**Optimizer.** :func:`scipy.optimize.differential_evolution` with the settings of
:data:`~bikepark.experiment.spec.tune.DE_SETTINGS` and a map over the worker pool as
``workers`` (:class:`_GenerationMap`), so each generation is one batch and the result
does not depend on the worker count.

**Tune directory** (:mod:`bikepark.iotools.rundir`, format ``TUNE_FORMAT``): the
candidates of each generation are stored as the generation completes; a rerun replays
the stored generations through the optimizer (their energies read back, bit for bit,
instead of simulated) and continues, so a resumed tune equals an uninterrupted one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ... import interrupts
from ...controllers import lookup
from ...errors import BikeparkError
from ...iotools import durable, rundir, tunedir
from ...iotools.rundir import RunDirError
from ...iotools.schema import TUNE_FORMAT
from ...progress import Progress, ProgressEvent, check_progress
from ...sim import engines, metrics
from ..executors import capped_workers, make_executor
from ..spec.sections import INITIAL_KEYS
from ..spec.toolkit import TARGET_KEYS
from ..spec.tune import DE_SETTINGS, TuneSpec, scenario_name
from ..workdir import claim, holding, identity, short_path, storage_error, versions
from .evaluate import KEPT_METRICS, SCORE_COLUMNS, CandidateTask, evaluate_task, score


class TuneError(BikeparkError):
    """A tune cannot run (its directory, a resume that does not match)."""


@dataclass(frozen=True)
class GenerationInfo:
    """Where the tune stands after one generation: the ``info`` of its
    :class:`~bikepark.progress.ProgressEvent`.

    Parameters
    ----------
    generation : int
        The generation that ended (0: the initial population).
    generations : int
        The budget's last generation.
    evaluated : int
        Candidates of this generation.
    best_energy : float
        Smallest energy so far.
    best_objective : float or None
        Best feasible objective so far [s]; None: no candidate feasible yet.
    n_feasible : int
        Feasible candidates so far.
    best_violation : float
        Smallest constraint violation so far [-].
    replayed : bool
        The generation was read back from the tune directory (a resume), not simulated.
    """

    generation: int
    generations: int
    evaluated: int
    best_energy: float
    best_objective: float | None
    n_feasible: int
    best_violation: float
    replayed: bool


class _GenerationMap:
    """The ``workers`` map given to differential evolution: one call is one generation.

    A stored generation is replayed (its energies read back after checking that the
    optimizer proposes exactly the stored coordinates); a new one is evaluated over the
    executor and stored before the optimizer sees its energies.
    """

    def __init__(self, spec, executor, out_dir, stored, progress, ident):
        self.spec, self.executor, self.out_dir = spec, executor, Path(out_dir)
        self.stored = stored
        self.identity = ident
        self.progress = progress
        self.generation = 0
        self.tables = []
        self.computed = 0
        self._best = (math.inf, None, 0, math.inf)  # energy, feasible objective, n, violation

    def __call__(self, func, population):
        z = np.array(list(population), dtype=float).reshape(-1, len(self.spec.bounds))
        g = self.generation
        replayed = g < len(self.stored)
        if replayed:
            table = self.stored[g]
            old = np.column_stack([table.column(f"z_{b.name}").to_numpy()
                                   for b in self.spec.bounds])
            if old.shape != z.shape or not np.array_equal(old, z):
                raise TuneError(
                    f"{self.out_dir}: stored generation {g} is not what the optimizer "
                    "proposes now (another scipy version?); use --force to start over")
        else:
            table = self._evaluate(g, z)
            interrupts.check()  # a stop signal a library swallowed while it was evaluated
            tunedir.write_generation(table, self.out_dir, g, self.identity)
            self.computed += 1
        self.tables.append(table)
        self.generation += 1
        self._report(g, table, replayed)
        return table.column("energy").to_numpy().tolist()

    def _evaluate(self, g, z):
        spec = self.spec
        params = [spec.params(row) for row in z]
        tasks = [CandidateTask(i, spec, tuple(p.items()), spec.train)
                 for i, p in enumerate(params)]
        reports = sorted(self.executor.map_chunks(evaluate_task, tasks),
                         key=lambda r: r.index)
        scores = [score(spec, r) for r in reports]
        cols = {"generation": np.full(len(z), g, dtype=np.int64),
                "member": np.arange(len(z), dtype=np.int64)}
        for j, b in enumerate(spec.bounds):
            cols[f"z_{b.name}"] = z[:, j].copy()
        for b in spec.bounds:
            cols[b.name] = np.array([p[b.name] for p in params])
        for c in SCORE_COLUMNS:
            dtype = bool if c == "feasible" else (np.int64 if c.startswith("n_") else float)
            cols[c] = np.array([s[c] for s in scores], dtype=dtype)
        return tunedir.columns_table(cols)

    def _report(self, g, table, replayed):
        energy = table.column("energy").to_numpy()
        feasible = table.column("feasible").to_numpy(zero_copy_only=False)
        objective = table.column("objective").to_numpy()
        violation = table.column("violation").to_numpy()
        best_e, best_obj, n_feas, best_v = self._best
        if feasible.any():
            f_best = float(objective[feasible].min())
            best_obj = f_best if best_obj is None else min(best_obj, f_best)
        self._best = (min(best_e, float(energy.min())), best_obj,
                      n_feas + int(feasible.sum()), min(best_v, float(violation.min())))
        info = GenerationInfo(g, self.spec.generations, len(energy), *self._best, replayed)
        self.progress(ProgressEvent(g + 1, self.spec.generations + 1, "generations",
                                    info=info))


@dataclass
class TuneResult:
    """Outcome of :func:`tune`."""

    out_dir: Path
    feasible: bool
    winner: dict
    winner_score: dict
    holdout: dict | None
    generations_run: int
    generations_computed: int
    evaluations: int
    message: str
    wall_time: float
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The end-of-tune paragraph."""
        params = ", ".join(f"{k} = {v:.4g}" for k, v in self.winner.items())
        s = self.winner_score
        if self.feasible:
            head = (f"winner {params}: objective {s['objective']:.4g} s, success rate "
                    f"{s['success_rate']:.0%} on the training scenarios")
        else:
            head = (f"INFEASIBLE: no candidate meets the constraints; the closest ({params}) "
                    f"misses them by {s['violation']:.3g} (relative), success rate "
                    f"{s['success_rate']:.0%}, objective {s['objective']:.4g} s")
        hold = ""
        if self.holdout:
            hold = (f"; holdout: success rate {self.holdout['success_rate']:.0%}, objective "
                    f"{self.holdout['objective']:.4g} s on {self.holdout['n']} scenarios")
        reuse = (f" ({self.generations_run - self.generations_computed} generation(s) "
                 "replayed from an earlier tune)" if self.generations_computed
                 < self.generations_run else "")
        return (f"{head}{hold}. {self.generations_run} generations, {self.evaluations} "
                f"candidates in {self.wall_time:.0f} s{reuse} ({self.message}). Results in "
                f"{self.out_dir / rundir.TUNING}, the winner as a run spec in "
                f"{self.out_dir / rundir.BEST_SPEC}.")


def _refuse_other(out_dir: Path):
    """What :func:`~..workdir.claim` says of another manifest in a tune directory."""
    def refuse(manifest: dict) -> None:
        what = ("a tune of a different spec" if manifest.get("format") == TUNE_FORMAT
                else "a run directory of `bikepark run`")
        raise RunDirError(f"{out_dir}: holds {what}; use --force to overwrite it or --out "
                          "for another directory")
    return refuse


def reference_sets(spec: TuneSpec) -> dict[str, dict]:
    """Parameter sets the winner is compared with: the controller type's ``references``
    (the paper's two gain sets, for the paper's law), each completed by the spec's fixed
    parameters (its wheelbase); none for a type without them."""
    ctype = lookup(spec.controller)
    return {label: {**spec.fixed(), **values} for label, values in ctype.references}


def best_spec_text(spec: TuneSpec, params: dict, scenarios, note: str) -> str:
    """``best.yaml``: a `bikepark run` spec of ``params`` on ``scenarios``, one group per
    scenario (named as in the tune, so its cases get the tune's case ids)."""
    import yaml

    g = spec.scenarios
    controller = {"type": spec.controller,
                  **{k: v for k, v in {**spec.fixed(), **params}.items()}}
    cases = {}
    for k in scenarios:
        chosen = g.chosen_at(k)
        group = {"controller": controller}
        plant = {a.path[6:]: chosen[a.path] for a in g.axes if a.path.startswith("plant.")}
        if plant:
            group["plant"] = plant
        sensing: dict = {}
        for a in g.axes:
            if a.path.startswith("sensing.noise."):
                sensing.setdefault("noise", {})[a.path[14:]] = chosen[a.path]
            elif a.path.startswith("sensing."):
                sensing[a.path[8:]] = chosen[a.path]
        if sensing:
            group["sensing"] = sensing
        group["initial"] = {k2: chosen[f"initial.{k2}"] for k2 in INITIAL_KEYS}
        cases[scenario_name(k)] = group
    opts = spec.options.canonical()
    doc = {
        "name": f"{spec.name}-best",
        "description": note,
        "wheelbase": controller["wheelbase"],
        "target": dict(zip(TARGET_KEYS, g.target, strict=True)),
        "horizon": g.horizon, "dt": g.dt,
        "park_tolerance": g.park_tolerance.canonical(),
        "options": {k: v for k, v in opts.items() if v is not None},
        "cases": cases,
    }
    head = (f"# Written by `bikepark tune` ({spec.name}): {note}\n"
            "# Run it with `bikepark run best.yaml`.\n")
    return head + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)


def _split_stats(spec: TuneSpec, outcome, status, values) -> dict:
    parked = outcome == metrics.OUTCOME_PARKED
    return {"n": int(len(outcome)), "n_parked": int(parked.sum()),
            "n_diverged": int((outcome == metrics.OUTCOME_DIVERGED).sum()),
            "n_failed": int(sum(s != engines.STATUS_OK for s in status)),
            "success_rate": float(parked.mean()) if len(outcome) else math.nan,
            "objective": spec.objective.of(np.where(parked, values, np.nan))
            if len(outcome) else math.nan}


def _comparison(spec: TuneSpec, executor, winner: dict) -> tuple[object, dict]:
    """The winner and the reference sets on every scenario: the table and per-split
    statistics."""
    sets = {"winner": {**spec.fixed(), **winner}, **reference_sets(spec)}
    everything = tuple(range(len(spec.scenarios)))
    tasks = [CandidateTask(i, spec, tuple(p.items()), everything)
             for i, p in enumerate(sets.values())]
    reports = sorted(executor.map_chunks(evaluate_task, tasks), key=lambda r: r.index)
    hold = set(spec.holdout)
    cols: dict[str, list] = {c: [] for c in ("gains", "scenario", "split", "x0", "y0",
                                             "theta0", "v0")}
    params = [p.name for p in lookup(spec.controller).parameters]
    for p in params:
        cols[p] = []
    cols["status"] = []
    for m in KEPT_METRICS:
        cols[m] = []
    stats = {}
    for (label, p), report in zip(sets.items(), reports, strict=True):
        for k in everything:
            chosen = spec.scenarios.chosen_at(k)
            cols["gains"].append(label)
            cols["scenario"].append(scenario_name(k))
            cols["split"].append("holdout" if k in hold else "train")
            for c in INITIAL_KEYS:
                cols[f"{c}0"].append(chosen[f"initial.{c}"])
            for name in params:
                cols[name].append(p[name])
            cols["status"].append(report.status[k])
            for m in KEPT_METRICS:
                v = report.summary[m][k]
                cols[m].append(metrics.OUTCOMES[int(v)] if m == "outcome" and np.isfinite(v)
                               else (None if m == "outcome" else float(v)))
        outcome = report.summary["outcome"]
        values = report.summary[spec.objective.minimize]
        status = np.array(report.status)
        stats[label] = {}
        for split, idx in (("train", list(spec.train)), ("holdout", list(spec.holdout))):
            if idx:
                stats[label][split] = _split_stats(spec, outcome[idx], status[idx],
                                                   values[idx])
    return tunedir.columns_table(cols), stats


def _json_safe(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return _json_safe(float(obj))
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def tune(spec: TuneSpec, out_dir, workers: int = 2, *, force: bool = False,
         progress: Progress | None = None, executor=None) -> TuneResult:
    """Tune ``spec``'s parameters into the tune directory ``out_dir`` (resumable).

    Parameters
    ----------
    spec : TuneSpec
    out_dir : path-like
        Tune directory (created); a tune of the same spec there is resumed.
    workers : int
        Worker processes (1: in this process); capped at the available cores.
    force : bool
        Overwrite another spec's tune or run (bikepark's own files only).
    progress : callable, optional
        Called with a :class:`~bikepark.progress.ProgressEvent` of generations before
        the first and after each generation (``info``: its :class:`GenerationInfo`);
        see :mod:`bikepark.progress`.
    executor : optional
        An executor (:mod:`bikepark.experiment.executors`) instead of a local pool of
        ``workers``.

    Returns
    -------
    TuneResult

    Raises
    ------
    RunDirError
        If ``out_dir`` cannot be used.
    TuneError
        If the stored generations do not replay.
    RunInterrupted
        On Ctrl-C; the completed generations are kept for a resume.
    """
    check_progress(progress)
    t0 = time.monotonic()
    out_dir = Path(out_dir)

    def kept():
        k = tunedir.count_generations(out_dir)
        return k, spec.generations + 1, f"{k} generation(s) are"

    # Ctrl-C (SIGTERM, SIGHUP) at any point, and a write the file system refuses, keep
    # every complete generation and end in one line (docs/robustness.md).
    try:
        with holding(out_dir, "tune directory", kept):
            return _locked_tune(spec, out_dir, workers, force, progress, executor, t0)
    except OSError as exc:
        raise storage_error(exc, out_dir, kept()[2]) from None


def _locked_tune(spec: TuneSpec, out_dir: Path, workers, force, progress, executor,
                 t0) -> TuneResult:
    from scipy.optimize import differential_evolution

    notes = []
    spec_hash = spec.hash
    claim(out_dir, spec_hash, force, TUNE_FORMAT, "tune", _refuse_other(out_dir))
    rundir.remove_temporaries(out_dir)
    ident = identity(TUNE_FORMAT, spec_hash, spec.options)
    stored = tunedir.read_generations(out_dir, ident)  # may refuse: before any write
    base = {"format": TUNE_FORMAT, "kind": "tune", "spec_hash": spec_hash,
            "spec": spec.canonical(), "source": spec.source,
            "versions": versions(spec.options.engine)}
    try:
        durable.write_json(_json_safe({**base, "status": "running"}), out_dir / rundir.MANIFEST)
    except OSError as exc:
        raise RunDirError(f"{short_path(out_dir)}: cannot write the manifest "
                          f"({exc.strerror or exc})") from None
    own = executor is None
    if own:
        executor = make_executor(capped_workers(workers, notes),
                                 warm_engine=spec.options.engine, keep_alive=True)
    mapper = _GenerationMap(spec, executor, out_dir, stored, progress or _ignore, ident)
    stopped = True
    try:
        mapper.progress(ProgressEvent(0, spec.generations + 1, "generations"))
        integer = [b.integer for b in spec.bounds]
        res = differential_evolution(
            _not_called, [b.search for b in spec.bounds], maxiter=spec.generations,
            popsize=spec.population, rng=spec.seed, workers=mapper, **DE_SETTINGS,
            **({"integrality": integer} if any(integer) else {}))
        import pyarrow as pa

        tuning = pa.concat_tables(mapper.tables)
        best = int(np.argmin(tuning.column("energy").to_numpy()))
        row = {c: tuning.column(c)[best].as_py() for c in tuning.column_names}
        winner = {b.name: row[b.name] for b in spec.bounds}
        comparison, stats = _comparison(spec, executor, winner)
        interrupts.check()
        stopped = False
    finally:
        if own and hasattr(executor, "close"):
            executor.close(wait=not stopped)  # interrupted or failed: workers stop now
    result = TuneResult(out_dir, bool(row["feasible"]), winner,
                        {c: row[c] for c in SCORE_COLUMNS}, stats["winner"].get("holdout"),
                        len(mapper.tables), mapper.computed, tuning.num_rows,
                        str(res.message), time.monotonic() - t0, notes)
    _write_results(spec, out_dir, base, result, row, tuning, comparison, stats)
    return result


def _write_results(spec: TuneSpec, out_dir: Path, base: dict, result: TuneResult, row: dict,
                   tuning, comparison, stats: dict) -> None:
    """The tables, ``best.yaml`` (the winner on the holdout, else the training
    scenarios) and the complete manifest, made durable."""
    hold_idx = spec.holdout or spec.train
    split = "holdout" if spec.holdout else "training"
    note = (f"the winner ({'feasible' if row['feasible'] else 'INFEASIBLE'}, generation "
            f"{row['generation']}, member {row['member']}) on the {len(hold_idx)} "
            f"{split} scenarios")
    tunedir.write_tune_tables(out_dir, tuning, comparison)
    durable.write_text(best_spec_text(spec, result.winner, hold_idx, note),
                      out_dir / rundir.BEST_SPEC)
    manifest = {
        **base, "status": "complete",
        "result": {"feasible": result.feasible, "winner": result.winner,
                   "winner_generation": row["generation"], "winner_member": row["member"],
                   "winner_score": result.winner_score, "comparison": stats,
                   "generations_run": result.generations_run,
                   "evaluations": result.evaluations, "message": result.message,
                   "n_train": len(spec.train), "n_holdout": len(spec.holdout)},
        "files": {"tuning": rundir.TUNING, "comparison": rundir.COMPARISON,
                  "best_spec": rundir.BEST_SPEC},
        "timing": {"wall_time_s": round(result.wall_time, 3),
                   "generations_computed": result.generations_computed},
    }
    durable.write_json(_json_safe(manifest), out_dir / rundir.MANIFEST)
    rundir.sync_run_dirs(out_dir)


def _ignore(event: ProgressEvent) -> None:
    """The progress of a caller that asks for none."""


def _not_called(x):  # pragma: no cover (the workers map evaluates candidates)
    raise AssertionError("candidates are evaluated by the generation map")

__all__ = ["GenerationInfo", "TuneError", "TuneResult", "best_spec_text", "reference_sets",
           "tune"]
