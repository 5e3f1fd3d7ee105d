"""Tables, Markdown summary and pole map of ``bikepark analyze``.

:func:`analyze_spec` loads a run spec, analyzes every gain set of every group
with :func:`bikepark.analysis.analyze` (only the gains and the wheelbase
of the spec matter) and writes, into the output directory:

``eigenvalues.csv``
    ``group, k1, k2, k3, k4, wheelbase, index, real, imag, wn, zeta, source``:
    one row per eigenvalue of the range-normalized loop's Jacobian at the
    origin, ``source`` = ``linearize`` (:func:`control.linearize`) or
    ``analytic`` (the hand Jacobian, ``docs/linearization.md``); ``wn`` [rad/s]
    and ``zeta`` [-] from :func:`control.damp`.
``rates.csv``
    ``group, k1..k4, wheelbase, lam, slowest_eigenvalue, fitted,
    fitted_over_lam, fit_t0, fit_t1, fit_points, fit_rms, below_guarantee,
    jacobian_error`` (rates in 1/s).
``controllability.csv``
    ``group, wheelbase, operating_point, x, y, theta, v, accel, steer, rank,
    n_states, controllable, sigma_min``.
``crosscheck.csv``
    ``case, x, y, theta, v, worst, tolerance, resolution, ok``: largest state difference
    between python-control's ``input_output_response`` and
    :func:`bikepark.sim.reference.simulate` on the paper's four cases, the tolerance it
    must stay below, and the resolution below which it is the integrations' own error
    (:data:`bikepark.analysis.CROSS_CHECK_RESOLUTION`: the summary and the report show
    such a difference as that bound, :func:`bikepark.analysis.bounded`).
``analysis.md``
    A Markdown summary of the above.
``pole_map.png``
    :func:`bikepark.plotting.poles.plot_pole_map`.

Everything written is deterministic (no dates, fixed float formatting).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import analysis

EIGENVALUE_COLUMNS = ("group", "k1", "k2", "k3", "k4", "wheelbase", "index", "real", "imag",
                      "wn", "zeta", "source")
RATE_COLUMNS = ("group", "k1", "k2", "k3", "k4", "wheelbase", "lam", "slowest_eigenvalue",
                "fitted", "fitted_over_lam", "fit_t0", "fit_t1", "fit_points", "fit_rms",
                "below_guarantee", "jacobian_error")
CONTROLLABILITY_COLUMNS = ("group", "wheelbase", "operating_point", "x", "y", "theta", "v",
                           "accel", "steer", "rank", "n_states", "controllable", "sigma_min")
CROSSCHECK_COLUMNS = ("case", "x", "y", "theta", "v", "worst", "tolerance", "resolution",
                      "ok")

#: State error allowed between the python-control loop and bikepark's simulator.
CROSS_CHECK_TOLERANCE = 1e-5

FILES = ("eigenvalues.csv", "rates.csv", "controllability.csv", "crosscheck.csv", "analysis.md",
         "pole_map.png")


def _fmt(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _gain_fields(g: analysis.GainSetAnalysis) -> dict:
    k1, k2, k3, k4 = g.controller.gains()
    return {"group": g.group, "k1": k1, "k2": k2, "k3": k3, "k4": k4,
            "wheelbase": g.controller.wheelbase}


def eigenvalue_rows(result: analysis.Analysis) -> list[dict]:
    """Rows of ``eigenvalues.csv`` (see module docstring)."""
    rows = []
    for g in result.gain_sets:
        base = _gain_fields(g)
        for i, (ev, wn, zeta) in enumerate(zip(g.eig_linearize, g.wn, g.zeta, strict=True)):
            rows.append({**base, "index": i, "real": float(ev.real), "imag": float(ev.imag),
                         "wn": float(wn), "zeta": float(zeta), "source": "linearize"})
        for i, ev in enumerate(g.eig_analytic):
            wn = abs(ev)
            rows.append({**base, "index": i, "real": float(ev.real), "imag": float(ev.imag),
                         "wn": float(wn), "zeta": float(-ev.real / wn), "source": "analytic"})
    return rows


def rate_rows(result: analysis.Analysis) -> list[dict]:
    """Rows of ``rates.csv`` (see module docstring)."""
    rows = []
    for g in result.gain_sets:
        r = g.rates
        rows.append({
            **_gain_fields(g), "lam": r.lam,
            "slowest_eigenvalue": r.slowest_eigenvalue, "fitted": r.fitted,
            "fitted_over_lam": r.fitted / r.lam, "fit_t0": r.fit_t0,
            "fit_t1": r.fit_t1, "fit_points": r.fit_points, "fit_rms": r.fit_rms,
            "below_guarantee": r.below_guarantee, "jacobian_error": g.jacobian_error,
        })
    return rows


def controllability_rows(result: analysis.Analysis) -> list[dict]:
    """Rows of ``controllability.csv`` (see module docstring)."""
    rows = []
    for group, wheelbase, c in result.controllability:
        x, y, theta, v = c.state
        accel, steer = c.inputs
        rows.append({
            "group": group, "wheelbase": wheelbase, "operating_point": c.operating_point,
            "x": x, "y": y, "theta": theta, "v": v, "accel": accel, "steer": steer,
            "rank": c.rank, "n_states": c.A.shape[0], "controllable": c.controllable,
            "sigma_min": float(c.singular_values[-1]),
        })
    return rows


def crosscheck_rows(checks: list[analysis.CrossCheck]) -> list[dict]:
    """Rows of ``crosscheck.csv`` (see module docstring)."""
    return [{"case": c.label, **c.max_error, "worst": c.worst,
             "tolerance": CROSS_CHECK_TOLERANCE,
             "resolution": analysis.CROSS_CHECK_RESOLUTION,
             "ok": c.worst < CROSS_CHECK_TOLERANCE}
            for c in checks]


def write_csv(path: Path, columns, rows) -> None:
    """Write ``rows`` (dicts) with header ``columns``; floats as ``repr``."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_fmt(row[c]) for c in columns])


def _complex(ev: complex) -> str:
    if ev.imag == 0:
        return f"{ev.real:.6g}"
    return f"{ev.real:.6g} {'+' if ev.imag > 0 else '-'} {abs(ev.imag):.6g}i"


def markdown(result: analysis.Analysis, checks: list[analysis.CrossCheck]) -> str:
    """The Markdown summary ``analysis.md``."""
    out = [f"# Analysis of spec `{result.name}`", ""]
    out += [
        "Range-normalized closed loop (eq. polar_bicycle_singular with eqs. varphi_thm, "
        "steering_1, hat_a_thm) linearized at its origin with `control.linearize` "
        f"(forward differences, eps = {analysis.LINEARIZE_EPS:g}) and by hand "
        "(`docs/linearization.md`):",
        "",
        "    A = [[-k1, 0, 0, 0], [0, -k1 (k2-1), k1, 0], [0, -k1, -k3, 0], [0, 0, 0, -k4]]",
        "",
        "(the wheelbase does not enter). Rates in 1/s: Theorem 1's "
        "`lambda = min(k1, k1 (k2-1), k3, k4)`; the slowest eigenvalue's decay rate "
        "`sigma = -max Re(eig A)`; the rate fitted to `ln |Theta|_S` (eq. metric_S) over the "
        "tail of a simulated trajectory from (x, y, theta, v) = "
        f"{analysis.REFERENCE_INITIAL} to the origin, over a horizon "
        f"`T = min(ln({analysis.FIT_DECAY_FACTOR:g}) / sigma, {analysis.FIT_MAX_K1_T:g} / k1)`, "
        "using the last "
        f"{analysis.FIT_FRACTION:g} of it where `|Theta|_S > {analysis.FIT_FLOOR:g}`. "
        f"A fitted rate below `(1 - {analysis.RATE_FLAG_RTOL:g}) lambda` is flagged.",
        "",
        "## Eigenvalues and rates",
        "",
        "| group | k1 | k2 | k3 | k4 | L [m] | eigenvalues (linearize) | max abs(A_lin - A_hand) "
        "| lambda | sigma | fitted | flag |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    flagged = 0
    for g in result.gain_sets:
        r = g.rates
        flagged += r.below_guarantee
        eigs = ", ".join(_complex(ev) for ev in g.eig_linearize)
        k1, k2, k3, k4 = g.controller.gains()
        out.append(
            f"| {g.group} | {k1:g} | {k2:g} | {k3:g} | {k4:g} | {g.controller.wheelbase:g} | "
            f"{eigs} | "
            f"{g.jacobian_error:.1e} | {r.lam:.4g} | {r.slowest_eigenvalue:.4g} | "
            f"{r.fitted:.4g} | {'BELOW GUARANTEE' if r.below_guarantee else 'ok'} |"
        )
    out += ["", f"{flagged} of {len(result.gain_sets)} gain sets have a fitted rate below "
            "Theorem 1's guarantee.", ""]
    out += [
        "## Damping (`control.damp`, linearize)", "",
        "| group | k1 | k2 | k3 | k4 | pole | wn [rad/s] | zeta |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g in result.gain_sets:
        k1, k2, k3, k4 = g.controller.gains()
        for ev, wn, zeta in zip(g.eig_linearize, g.wn, g.zeta, strict=True):
            out.append(f"| {g.group} | {k1:g} | {k2:g} | {k3:g} | {k4:g} | {_complex(ev)} | "
                       f"{wn:.6g} | {zeta:.6g} |")
    out += [
        "", "## Brockett's obstruction: controllability of the Cartesian plant", "",
        "`control.linearize` of eq. bicycle_cartesian (states x, y, theta, v; inputs accel, "
        "steer) at an operating point, rank of `control.ctrb(A, B)`. At rest the steering "
        "input has no effect and the linearization is not controllable: no smooth feedback "
        "stabilizes the pose through its linearization, and Brockett's condition rules out "
        "any continuous time-invariant feedback. Along a straight-line motion "
        "(v = 1 m/s, a = 0, phi = 0; the Jacobian does not depend on x, y, so it is constant "
        "along the motion) the rank is full.", "",
        "| group | L [m] | operating point | (x, y, theta, v) | (accel, steer) | rank | "
        "smallest singular value |",
        "|---|---|---|---|---|---|---|",
    ]
    for group, wheelbase, c in result.controllability:
        out.append(f"| {group} | {wheelbase:g} | {c.operating_point} | "
                   f"{tuple(float(s) for s in c.state)} | {tuple(float(s) for s in c.inputs)} | "
                   f"{c.rank} of {c.A.shape[0]} | {c.singular_values[-1]:.3g} |")
    out += [
        "", "## Cross-check: python-control closed loop against `bikepark.sim.reference`", "",
        "Plant and law (`nlsys`, the law carrying the continuous polar angle delta as its "
        "state) interconnected by signal name, simulated with `control.input_output_response` "
        f"(DOP853, rtol {analysis.CROSS_CHECK_RTOL:g}, atol {analysis.CROSS_CHECK_ATOL:g}), "
        "against `bikepark.sim.reference.simulate` (normalized path) on the paper's four "
        "cases: maximum "
        f"absolute state difference over the horizon (tolerance {CROSS_CHECK_TOLERANCE:g}; "
        f"below {analysis.CROSS_CHECK_RESOLUTION:g} it is the two integrations' own error, "
        "shown as that bound).", "",
        "| case | x [m] | y [m] | theta [rad] | v [m/s] | ok |", "|---|---|---|---|---|---|",
    ]
    for c in checks:
        e = [analysis.bounded(c.max_error[name]) for name in ("x", "y", "theta", "v")]
        out.append(f"| {c.label} | {' | '.join(e)} | "
                   f"{'yes' if c.worst < CROSS_CHECK_TOLERANCE else 'NO'} |")
    out += ["", "![pole map](pole_map.png)", ""]
    return "\n".join(out)


def save_png(fig, path: Path) -> None:
    """Save ``fig`` as a PNG without metadata that would vary (no software string, no date)."""
    import matplotlib as mpl

    from .plotting.style import STYLE

    with mpl.rc_context(STYLE):
        fig.savefig(path, dpi=150, metadata={"Software": None})


@dataclass(frozen=True)
class AnalysisOutput:
    """Where :func:`write_analysis` wrote, and what it found."""

    out_dir: Path
    result: analysis.Analysis
    checks: list[analysis.CrossCheck]

    def summary(self) -> str:
        n = len(self.result.gain_sets)
        flagged = sum(g.rates.below_guarantee for g in self.result.gain_sets)
        worst = max((c.worst for c in self.checks), default=float("nan"))
        return (f"analyzed {n} gain set(s): {flagged} fitted rate(s) below Theorem 1's "
                f"guarantee; python-control cross-check max state error "
                f"{analysis.bounded(worst)}; "
                f"wrote {self.out_dir}")


def write_analysis(result: analysis.Analysis, out_dir, checks=None) -> AnalysisOutput:
    """Write the files of :data:`FILES` into ``out_dir`` (created if missing).

    ``checks`` defaults to
    :func:`bikepark.analysis.cross_check_paper_cases`.
    """
    import pandas as pd

    from .plotting.poles import plot_pole_map

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if checks is None:
        checks = analysis.cross_check_paper_cases()
    eig = eigenvalue_rows(result)
    rates = rate_rows(result)
    write_csv(out / "eigenvalues.csv", EIGENVALUE_COLUMNS, eig)
    write_csv(out / "rates.csv", RATE_COLUMNS, rates)
    write_csv(out / "controllability.csv", CONTROLLABILITY_COLUMNS, controllability_rows(result))
    write_csv(out / "crosscheck.csv", CROSSCHECK_COLUMNS, crosscheck_rows(checks))
    (out / "analysis.md").write_text(markdown(result, checks), encoding="utf-8")
    fig = plot_pole_map(pd.DataFrame(eig, columns=EIGENVALUE_COLUMNS),
                        pd.DataFrame(rates, columns=RATE_COLUMNS))
    save_png(fig, out / "pole_map.png")
    return AnalysisOutput(out, result, list(checks))


def spec_items(spec) -> list[tuple[str, object]]:
    """``(group, PolarBicycle)`` of every gain set of every group of ``spec`` whose
    controller type has the range-normalized loop (the paper's closed loop: its first
    parameters are the law's, :data:`~bikepark.controllers.base.NORMALIZED_PARAMETERS`;
    in sweep order; other controllers have no normalized loop to linearize)."""
    import itertools

    from .controllers import PolarBicycle, lookup
    from .controllers.base import NORMALIZED_PARAMETERS

    items = []
    for g in spec.groups:
        if not lookup(g.controller).normalized:
            continue
        values = g.values("controller")
        names = NORMALIZED_PARAMETERS
        for combo in itertools.product(*(values[n] for n in names)):
            items.append((g.name, PolarBicycle(**dict(zip(names, combo, strict=True)))))
    return items


def analyze_spec(path, out_dir=None) -> AnalysisOutput:
    """Load the run spec at ``path``, analyze its gain sets, write the outputs.

    Parameters
    ----------
    path : str or Path
        A run spec (see :mod:`bikepark.experiment.spec`); only the gains and the
        wheelbase of the paper's law matter.
    out_dir : str or Path, optional
        Output directory; default ``runs/<name>/analysis``.

    Raises
    ------
    bikepark.experiment.spec.SpecError, bikepark.errors.ParameterError
        Bad spec or gains (same errors as ``bikepark run``), or a spec without a group
        of the paper's law (nothing to analyze).
    bikepark.errors.OutputError, bikepark.errors.StorageError
        The output folder cannot be written, or the file system failed while writing.
    """
    from .controllers import PolarBicycle
    from .errors import ParameterError
    from .experiment import spec as spec_mod
    from .experiment.workdir import check_output_dir, write_error

    spec = spec_mod.load_spec(path)
    items = spec_items(spec)
    if not items:
        raise spec_mod.SpecError(
            f"{spec.source}: cases: no group runs the paper's law (gains, or controller "
            f"type {PolarBicycle.TYPE}, or a type with its range-normalized loop), the only "
            "law analyze linearizes; the groups run "
            f"{', '.join(spec.controller_types)}")
    try:
        for group, controller in items:  # cheap: refuse bad gains before any output
            analysis.check_gain_set(group, controller)
    except ParameterError as exc:
        raise spec_mod.SpecError(f"{spec.source}: {exc}") from None
    out = check_output_dir(out_dir or Path("runs") / spec.name / "analysis",
                           "analysis folder")
    try:
        result = analysis.analyze(spec.name, items)
    except ParameterError as exc:
        raise spec_mod.SpecError(f"{spec.source}: {exc}") from None
    try:
        return write_analysis(result, out)
    except OSError as exc:
        raise write_error(exc, out, "the analysis is incomplete") from None
