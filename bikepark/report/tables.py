"""The report's tables and text blocks, formatted as strings for its text pages
(:func:`bikepark.plotting.text.plot_text_page` prints cells as given): the cases, the
outcomes per group, the controllers compared, Theorem 1's certificate, the spec.
"""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np

from ..plotting.data import contenders, wilson_interval
from ..plotting.labels import case_label
from ..sim import metrics as sim_metrics


def fmt(v, digits=4) -> str:
    """A number for a table cell: ``"–"`` for None, NaN or infinity, integers as they
    are, others to ``digits`` significant digits."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{v:.{digits}g}"


def case_table(cases):
    """The cases formatted for the summary table (strings, units in headers)."""
    import pandas as pd

    from ..controllers import DEFAULT_CONTROLLER, known

    keys = known(DEFAULT_CONTROLLER).shorthand
    rows = []
    for r in cases.itertuples():
        name = getattr(r, "controller", DEFAULT_CONTROLLER)
        ctype = known(name)
        shorthand = ctype.shorthand if ctype is not None else ()
        rows.append({
            "case": case_label(r, with_gains=False)[:44],
            ", ".join(keys): (", ".join(f"{getattr(r, k):g}" for k in shorthand)
                              if shorthand else name),
            "status": r.status,
            "t_park [s]": fmt(r.t_park),
            "|φ| max [°]": fmt(math.degrees(r.peak_abs_steer)
                                if math.isfinite(r.peak_abs_steer) else math.nan, 3),
            "|a| max [m/s²]": fmt(r.peak_abs_accel, 3),
            "path [m]": fmt(r.path_length, 3),
            "cusps": fmt(r.cusps if r.cusps == r.cusps else math.nan),
            "max V/bound − 1": ("–" if not math.isfinite(r.bound_ratio)
                                else f"{r.bound_ratio - 1.0:.1e}"),
        })
    return pd.DataFrame(rows)


def spec_text(manifest, max_lines=34):
    spec = manifest.get("spec") if isinstance(manifest, dict) else None
    if spec is None:
        return "(no manifest.json spec)"
    try:
        import yaml

        text = yaml.safe_dump(spec, sort_keys=False, default_flow_style=None, width=95)
    except Exception:
        text = json.dumps(spec, indent=1)
    lines = text.rstrip().splitlines()
    if len(lines) > max_lines:
        lines = lines[:max_lines] + [f"... ({len(lines) - max_lines} more lines)"]
    return "\n".join(line[:110] for line in lines)


def certificate_lines(cases) -> list[str]:
    """The run page's lines on Theorem 1's certificate for ``cases`` (a DataFrame of
    cases.parquet; ``docs/numerics.md``, "Theorem 1's certificate"): the level it is
    certified down to, the worst ratio and the cases over the bound."""
    ratio = cases["bound_ratio"]
    if not ratio.notna().any():
        return ["Theorem 1     : does not apply to these cases (its columns are null)"]
    tol = sim_metrics.BOUND_TOLERANCE
    worst = ratio.max()
    viol = int((ratio > 1 + tol).sum())
    until = cases["certified_until"].dropna()
    lines = [f"Theorem 1     : V(t) <= V(0) exp(-2 λ t), certified down to V/V0 = "
             f"{sim_metrics.CERTIFIED_V_RATIO:.0e} (certified_until: median "
             f"{until.median():.4g} s)",
             f"                max over cases of V / bound − 1 = {worst - 1:.2e}; "
             f"{viol} of {int(ratio.notna().sum())} case(s) exceed the bound by more than "
             f"{tol:g}"]
    return lines


def outcome_overview(cases):
    """Counts and rates per group, formatted for the summary pages (strings)."""
    import pandas as pd

    rows = []
    for group, sub in cases.groupby("group", sort=False):
        ok = sub[sub["status"] == "ok"]
        n = int((sub["status"] != "excluded").sum())
        parked = int((ok["outcome"] == "parked").sum())
        lo, hi = wilson_interval(parked, n)
        t_park = ok.loc[ok["outcome"] == "parked", "t_park"]
        rows.append({
            "group": str(group)[:28], "cases": str(len(sub)),
            "parked": str(parked), "not parked": str(int((ok["outcome"] == "not_parked")
                                                          .sum())),
            "diverged": str(int((ok["outcome"] == "diverged").sum())),
            **_collided_cell(cases, ok),
            "failed": str(int((sub["status"] == "failed").sum())),
            "success [95% CI]": (f"{parked / n:.0%} [{lo:.0%}, {hi:.0%}]" if n else "–"),
            "t_park med [s]": f"{t_park.median():.3g}" if len(t_park) else "–",
            "|φ| max [°]": f"{math.degrees(ok['peak_abs_steer'].max()):.3g}" if len(ok)
            else "–",
            "steer sat.": f"{ok['steer_saturated'].mean():.0%}" if len(ok) else "–",
        })
    return pd.DataFrame(rows)


def _collided_cell(cases, ok) -> dict:
    """``{"collided": count}`` where some case of the run collided, else nothing (a run
    without a scene keeps its columns)."""
    if not (cases["outcome"] == "collided").any():
        return {}
    return {"collided": str(int((ok["outcome"] == "collided").sum()))}


def comparison_table(cases):
    """One row per contender: outcomes, t_park, path, cusps, peaks, saturation, compute.

    Returns
    -------
    DataFrame of str
        Formatted cells (the report prints them as given).
    """
    import pandas as pd

    rows = []
    for (controller, where), sub in contenders(cases):
        ok = sub[sub["status"] == "ok"]
        n = int((sub["status"] != "excluded").sum())
        parked = ok[ok["outcome"] == "parked"]
        t_park = parked["t_park"].to_numpy(dtype=float)

        def med(col, scale=1.0, frame=ok):
            vals = frame[col].to_numpy(dtype=float) * scale
            return float(np.median(vals)) if len(vals) else math.nan

        rows.append({
            "controller": controller, "plant": where, "cases": str(n),
            "parked": f"{len(parked)} ({len(parked) / n:.0%})" if n else "–",
            "not parked": str(int((ok["outcome"] == "not_parked").sum())),
            "diverged": str(int((ok["outcome"] == "diverged").sum())),
            **_collided_cell(cases, ok),
            "failed": str(int((sub["status"] == "failed").sum())),
            "t_park med/p90 [s]": (f"{np.median(t_park):.3g} / {np.quantile(t_park, 0.9):.3g}"
                                   if len(t_park) else "–"),
            "path [m]": fmt(med("path_length"), 3),
            "cusps": fmt(med("cusps"), 3),
            "|φ| [°]": fmt(med("peak_abs_steer", 180 / math.pi), 3),
            "|φ'| [°/s]": fmt(med("peak_abs_steer_rate", 180 / math.pi), 3),
            "|a| [m/s²]": fmt(med("peak_abs_accel"), 3),
            "|jerk| [m/s³]": fmt(med("peak_abs_jerk"), 3),
            "steer sat.": f"{ok['steer_saturated'].mean():.0%}" if len(ok) else "–",
            "compute [ms]": fmt(med("compute_time", 1e3), 3),
        })
    return pd.DataFrame(rows)


#: What the report says of the controllers and the scene (docs/controllers.md).
SCENE_AWARENESS = (
    "optimal plans in the scene: its constraints keep the body clear of the parked cars\n"
    "and the curb. reeds_shepp is scene-blind: rsplan plans the shortest path of the\n"
    "empty plane, and its collisions are reported as they are. The paper's law and\n"
    "aicardi know nothing of obstacles: feedback laws of the pose alone.")


def slot_table(cases):
    """One row per contender: the shortest slot parked in without contact
    (:func:`bikepark.plotting.data.shortest_slots`), its start and cusps, and the counts.

    Returns
    -------
    DataFrame of str
    """
    import pandas as pd

    from ..plotting.data import shortest_slots

    rows = []
    for r in shortest_slots(cases):
        found = r["case_id"] is not None
        rows.append({
            "controller": r["controller"], "plant": r["plant"], "cases": str(r["cases"]),
            "parked": str(r["parked"]), "collided": str(r["collided"]),
            "shortest slot [L]": f"{r['slot']:.2f}" if found else "none",
            "[m]": f"{r['slot_m']:.3g}" if found else "–",
            "from (x0, y0) [m]": f"({r['x0']:g}, {r['y0']:g})" if found else "–",
            "cusps": str(r["cusps"]) if found else "–",
        })
    return pd.DataFrame(rows)


def one_move_text(cases) -> str:
    """Blackburn's one-move minimum slot (eq. park_blackburn,
    :func:`bikepark.planning.parking.one_move_min_slot`) for the run's body and wheelbase
    at each steering limit of its plants, with the turning radius used and the source."""
    from ..planning.parking import one_move_min_slot
    from ..plotting.data import case_scene

    first = cases[cases["body_length"].notna()].iloc[0]
    body, _ = case_scene(first)
    lines = []
    pairs = cases[["plant_wheelbase", "plant_steer_limit"]].dropna().drop_duplicates()
    for wheelbase, steer in pairs.itertuples(index=False):
        slot = one_move_min_slot(body, float(wheelbase), float(steer))
        radius = wheelbase / math.tan(steer)
        lines.append(f"{slot:.3g} m = {slot / body.length:.3g} L for the body "
                     f"{body.length:g} x {body.width:g} m (rear overhang "
                     f"{body.rear_overhang:g} m), L = {wheelbase:g} m, steering limit "
                     f"{math.degrees(steer):.3g} deg: turning radius R = L / tan(phi_max) "
                     f"= {radius:.3g} m (the rear axle centre's)")
    if not lines:
        lines.append("no plant of the run has a steering limit: no finite turning radius")
    lines.append("Source: S. R. Blackburn, \"The Geometry of Perfect Parking\", Royal "
                 "Holloway, University of London, 2009, eq. (1): one reverse arc at full "
                 "lock, then straight (docs/optimal.md, \"parking in a scene\").")
    return "\n".join(textwrap.fill(line, 100) for line in lines)
