"""Which pages a run's report gets, in PDF order, and how they are built
(:func:`build_figures`).

* ``summary``: the spec, counts by status, a table of the cases (or the extremes);
* for a run with a scene (``docs/controllers.md``, "the car's body and the scene"):
  ``slot_table`` (with slots: per controller and plant the shortest slot it parked in
  without contact, its cusps, beside the closed-form one-move minimum),
  ``scene_trajectories`` (paths in their scenes, the body along them, the contact point)
  and ``run_clearance`` (clearance against time), of a few cases per contender;
* for runs with cases on the Cartesian loop (``docs/realism.md``): ``outcomes`` (counts
  and success rates per group);
* for a run with several controller types (:mod:`bikepark.plotting.comparison`):
  ``compare_table`` (one row per controller and plant setting), ``compare_trajectories``
  (overlaid paths from the starts every controller ran) and ``compare_pareto`` (t_park
  against peak steering); the outcome maps of the groups side by side are
  ``realism_outcome_map``;
* ``fig2_trajectories``, ``fig3_theta_v``, ``fig4_inputs``: the paper's Figs. 2-4,
  drawn for every case when the run has at most :data:`PAPER_MAX_CASES` cases;
  for larger runs ``run_extremes`` draws the trajectories of the extreme cases;
* ``run_clf`` (V(t) against Theorem 1's bound ``V(0) exp(-2 lambda t)``; only where
  Theorem 1 applies, cases with ``lam``) and ``run_rho`` (rho(t) and the park
  tolerance): per case for small runs, quantile bands over cases otherwise;
* for runs with cases on the Cartesian loop: ``realism_success`` (success rate against
  each swept setting), ``realism_saturation`` and ``realism_saturation_accel`` (time
  saturated), ``realism_outcome_map`` (outcomes over the start position; with more than
  :data:`~bikepark.plotting.data.MAP_MAX_PANELS` panels, the share of starts that park per
  position, one page per swept setting, ``realism_outcome_map_<setting>``, in place of the
  metric maps) and ``realism_inputs`` (commanded against applied inputs of representative
  cases). Such runs get no trajectory extremes or bands when large: their limited cases
  are often chaotic, and the report presents their outcomes, not their paths;
* ``run_maps_<metric>``: maps over (x0, y0) of the summary metrics (grid runs);
* ``analysis_<table>`` and ``pole_map`` pages from ``RUN/analysis/`` if present.

Maps use ``cases.parquet`` only; the trajectory pages read what one streaming pass over
the parts kept (:func:`bikepark.report.reduce.scan_trajectories`).
"""

from __future__ import annotations

import textwrap

import numpy as np

from ..iotools.rundir import Run
from ..plotting.data import (
    MAP_MAX_PANELS,
    MIN_MAP_POSITIONS,
    chosen_starts,
    grid_groups,
    has_scene,
    is_comparison,
    map_panels,
    overlay_ids,
    park_tolerances,
    position_panels,
    scene_cases,
    swept_settings,
)
from ..plotting.labels import MAP_METRICS
from ..sim.engines.base import STATUSES
from .errors import ReportError
from .reduce import (
    extreme_cases,
    ordered_cases,
    representative_cases,
    scan_trajectories,
    trajectory_band,
)
from .tables import (
    SCENE_AWARENESS,
    case_table,
    certificate_lines,
    comparison_table,
    fmt,
    one_move_text,
    outcome_overview,
    slot_table,
    spec_text,
)

#: The names of the pages a run's report may get (``<name>.png``), and the prefixes of
#: the names made from a metric, a setting or an analysis table (the module docstring
#: lists them); :func:`bikepark.report.render.report_files` goes by them.
PAGE_NAMES = ("summary", "outcomes", "slot_table", "scene_trajectories", "run_clearance",
              "compare_table", "compare_trajectories",
              "compare_pareto", "fig2_trajectories", "fig3_theta_v", "fig4_inputs",
              "run_clf", "run_rho", "run_extremes", "realism_success", "realism_saturation",
              "realism_saturation_accel", "realism_outcome_map", "realism_inputs",
              "pole_map")
PAGE_PREFIXES = ("run_maps_", "realism_outcome_map_", "analysis_")

#: Runs with at most this many cases get the paper's figures with every case drawn.
PAPER_MAX_CASES = 8
#: Cases shown in the summary table before it switches to the extremes.
TABLE_MAX_CASES = 20


def short_name(column: str) -> str:
    """A setting's column without its section prefix (``plant_delay`` -> ``delay``), for
    page names."""
    for prefix in ("plant_", "sensing_"):
        if column.startswith(prefix):
            return column[len(prefix):]
    return column


def build_figures(run: Run):
    """All report pages, in PDF order, as ``(name, Figure)`` pairs.

    Runs with cases on the Cartesian loop (a plant with limits, sampled control, another
    wheelbase) also get the outcome pages (:mod:`bikepark.plotting.outcomes`); Theorem 1's
    pages appear only where it applies (cases with ``lam``).

    Returns
    -------
    pages : list of (str, Figure)
    scan : Scan
        The streaming pass (its extrema feed ``metrics.json``).
    """
    cases = run.cases
    starts = chosen_starts(cases) if is_comparison(cases) else []
    small = len(cases) <= PAPER_MAX_CASES
    realistic = bool((cases["loop"] == "cartesian").any())
    representative = representative_cases(cases) if realistic else []
    keep = cases["case_id"].tolist() if small else extreme_cases(cases)
    drawn = scene_cases(cases) if has_scene(cases) else []
    keep = list(dict.fromkeys(keep + representative + overlay_ids(cases, starts) + drawn))
    scan = scan_trajectories(run, keep_ids=keep)
    pages = [("summary", summary_figure(run))]
    if realistic:
        pages.append(("outcomes", _outcomes_page(run)))
    if drawn:
        pages.extend(_scene_pages(run, scan, drawn))
    if is_comparison(cases):
        pages.extend(_comparison_pages(run, scan, starts))
    if scan.case_ids:
        pages.extend(_trajectory_pages(run, scan, small, realistic))
    if realistic:
        pages.extend(_realism_pages(run, scan, representative))
    pages.extend(_map_pages(cases, realistic))
    pages.extend(analysis_pages(run))
    return pages, scan


def is_page_name(name: str) -> bool:
    """``name`` is one a run's report gives a page (:data:`PAGE_NAMES`,
    :data:`PAGE_PREFIXES`)."""
    return name in PAGE_NAMES or name.startswith(PAGE_PREFIXES)


def _scene_pages(run: Run, scan, drawn):
    """``slot_table`` (a run with slots), ``scene_trajectories`` and ``run_clearance``
    of the cases ``drawn`` (:func:`~bikepark.plotting.data.scene_cases`)."""
    from ..plotting import scene as S
    from ..plotting.text import plot_text_page

    cases = run.cases
    pages = []
    if "scene_slot_length" in cases and cases["scene_slot_length"].notna().any():
        blocks = [("Per controller and plant: the shortest slot in which a case parked "
                   "without contact, and its cusps", slot_table(cases))]
        blocks.append(("The closed-form one-move minimum", one_move_text(cases)))
        blocks.append(("Who knows the scene", SCENE_AWARENESS))
        pages.append(("slot_table", plot_text_page(f"Parking slot: {run.name}", blocks,
                                                   figsize=(11.69, 8.27))))
    traj = dict(tuple(scan.kept.groupby("case_id", sort=False))) if scan.case_ids else {}
    sel = cases.set_index("case_id").loc[drawn].reset_index()
    pages.append(("scene_trajectories", S.plot_scene_trajectories(sel, traj)))
    pages.append(("run_clearance", S.plot_clearance(sel, traj)))
    return pages


def _outcomes_page(run: Run):
    from ..plotting.text import plot_text_page

    return plot_text_page(f"Outcomes by group: {run.name}",
                          [("Outcomes", outcome_overview(run.cases))], figsize=(11.69, 8.27))


def _comparison_pages(run: Run, scan, starts):
    """``compare_table``, ``compare_trajectories`` (with trajectories and common starts)
    and ``compare_pareto``."""
    from ..plotting import comparison as C
    from ..plotting.text import plot_text_page

    cases = run.cases
    pages = [("compare_table", plot_text_page(
        f"Controllers compared: {run.name}",
        [("One row per controller and plant (peaks, path, cusps, compute: medians over "
          "the simulated cases; compute is wall time, machine-dependent)",
          comparison_table(cases))], figsize=(16.5, 8.27)))]
    if scan.case_ids and starts:
        traj = dict(tuple(scan.kept.groupby("case_id", sort=False)))
        pages.append(("compare_trajectories",
                      C.plot_overlaid_trajectories(cases, traj, starts)))
    pages.append(("compare_pareto", C.plot_time_against_steering(cases)))
    return pages


def _trajectory_pages(run: Run, scan, small: bool, realistic: bool):
    """The paper's figures of every case of a small run; the extremes and the bands of a
    large one (not of a realistic one)."""
    from ..plotting import figures as F

    cases = run.cases
    certified = bool(cases["lam"].notna().any())
    pages = []
    if small:
        sel = ordered_cases(cases)
        traj = scan.kept
        pages.append(("fig2_trajectories", F.plot_trajectories(sel, traj)))
        pages.append(("fig3_theta_v", F.plot_theta_v(sel, traj)))
        pages.append(("fig4_inputs", F.plot_inputs(sel, traj)))
        if certified:
            pages.append(("run_clf", F.plot_clf(sel, traj)))
        pages.append(("run_rho", F.plot_rho(sel, traj)))
    elif not realistic:
        ext = cases.set_index("case_id").loc[extreme_cases(cases)].reset_index()
        pages.append(("run_extremes", F.plot_trajectories(
            ext, scan.kept, outline_instants=2,
            title=f"Trajectories of the extreme cases ({len(ext)} of {len(cases)})")))
        band = trajectory_band(run, scan)
        if certified:
            pages.append(("run_clf", F.plot_clf_band(band)))
        pages.append(("run_rho", F.plot_rho_band(band, tolerances=park_tolerances(cases))))
    return pages


def _realism_pages(run: Run, scan, representative):
    """Success and saturation against the swept settings, the outcome map(s), and the
    commanded against applied inputs of the ``representative`` cases."""
    from ..plotting import outcomes as O

    cases = run.cases
    pages = []
    swept = swept_settings(cases)
    if any(swept.values()):
        pages.append(("realism_success", O.plot_success_curves(cases)))
        pages.append(("realism_saturation", O.plot_success_curves(
            cases, quantity="steer_saturated")))
        if cases["plant_accel_limit"].notna().any():
            pages.append(("realism_saturation_accel", O.plot_success_curves(
                cases, quantity="accel_saturated")))
    panels = position_panels(cases)
    if 0 < len(panels) <= MAP_MAX_PANELS:
        pages.append(("realism_outcome_map", O.plot_outcome_map(cases)))
    elif panels:  # many panels: the share parked per position, page by setting
        grid = grid_groups(cases)
        if any(not swept[g] for g in grid):
            pages.append(("realism_outcome_map", O.plot_outcome_shares(cases)))
        for column in dict.fromkeys(c for g in grid for c in swept[g]):
            pages.append((f"realism_outcome_map_{short_name(column)}",
                          O.plot_outcome_shares(cases, column)))
    if representative and scan.case_ids and {"steer_cmd", "accel_cmd"} <= set(scan.kept):
        rep = cases.set_index("case_id").loc[representative].reset_index()
        pages.append(("realism_inputs", O.plot_inputs_commanded_applied(rep, scan.kept)))
    return pages


def _map_pages(cases, realistic: bool):
    """``run_maps_<metric>`` where a panel has :data:`MIN_MAP_POSITIONS` cases or more,
    unless a realistic run has more than :data:`MAP_MAX_PANELS` panels (it gets the
    outcome shares instead)."""
    from ..plotting.maps import plot_map

    panels = map_panels(cases)
    if not any(len(sub) >= MIN_MAP_POSITIONS for _, sub in panels) or (
            realistic and len(panels) > MAP_MAX_PANELS):
        return []
    return [(f"run_maps_{metric}", plot_map(cases, metric)) for metric in MAP_METRICS]


def summary_figure(run: Run):
    """The summary page: spec, counts by status, cases or extremes."""
    import pandas as pd

    from ..plotting.text import plot_text_page

    cases = run.cases
    counts = cases["status"].value_counts()
    m = run.manifest if isinstance(run.manifest, dict) else {}
    info = [f"run directory : {run.path.name}", f"cases         : {len(cases)}"]
    # no wall times or dates: re-running the same spec must give the same report
    for key in ("source", "format", "spec_hash", "status", "versions"):
        if key in m:
            v = m[key]
            v = ", ".join(f"{a}={b}" for a, b in v.items()) if isinstance(v, dict) else v
            lines = textwrap.wrap(str(v), 76, break_on_hyphens=False) or [""]
            info.append(f"{key:<14}: {lines[0]}")
            info.extend(f"{'':16}{rest}" for rest in lines[1:])
    status = pd.DataFrame({
        "status": list(STATUSES),
        "cases": [int(counts.get(s, 0)) for s in STATUSES],
    })
    bad = cases[cases["status"] != "ok"]
    info.extend(certificate_lines(cases))
    blocks = [("Run", "\n".join(info)), ("Cases by status", status)]
    if len(cases) <= TABLE_MAX_CASES:
        blocks.append(("Cases", case_table(ordered_cases(cases))))
    else:
        ids = extreme_cases(cases)
        ext = cases.set_index("case_id").loc[ids].reset_index()
        blocks.append(("Extreme cases (largest of each metric; unparked first)",
                       case_table(ext)))
    if len(bad):
        lines = [f"{r.case_id[:12]} {r.status:<8} {str(r.message)[:74]}"
                 for r in bad.head(8).itertuples()]
        if len(bad) > 8:
            lines.append(f"... and {len(bad) - 8} more")
        blocks.append(("Failed and excluded cases", "\n".join(lines)))
    blocks.append(("Spec (canonical, from manifest.json)", spec_text(m)))
    return plot_text_page(f"bikepark run report: {run.name}", blocks)


def analysis_cells(table):
    """The cells of an analysis table as its page prints them: numbers to 5 significant
    digits, other values cut at 28 characters. In a table with a ``resolution`` column
    (``crosscheck.csv``) every number of a row is :func:`bikepark.analysis.bounded` by
    the row's resolution: below it, only the bound is reproducible from machine to
    machine."""
    from ..analysis import bounded

    def number(v, resolution):
        if not isinstance(v, (float, np.floating)):
            return str(v)[:28]
        return fmt(v, 5) if resolution is None else bounded(v, resolution)

    resolutions = table["resolution"] if "resolution" in table.columns else [None] * len(table)
    rows = [[number(v, res) for v in row]
            for row, res in zip(table.itertuples(index=False), resolutions, strict=True)]
    return type(table)(rows, columns=table.columns, index=table.index)


def analysis_pages(run: Run):
    """``(name, Figure)`` pages for the CSV tables and pole map in ``RUN/analysis``."""
    import matplotlib.image as mpimg
    import pandas as pd

    from ..plotting.text import plot_image, plot_text_page

    adir = run.path / "analysis"
    if not adir.is_dir():
        return []
    pages = []
    for csv in sorted(adir.glob("*.csv")):
        try:
            df = pd.read_csv(csv)
        except Exception as exc:
            raise ReportError(f"analysis table {str(csv)!r} is unreadable: {exc}") from None
        cells = analysis_cells(df.head(40))
        more = f" (first 40 of {len(df)} rows)" if len(df) > 40 else ""
        pages.append((f"analysis_{csv.stem}",
                      plot_text_page(f"Analysis: {csv.name}{more}",
                                     [(f"{csv.name}", cells)], figsize=(11.69, 8.27))))
    for png in sorted(adir.glob("*.png")):
        pages.append((png.stem if png.stem == "pole_map" else f"analysis_{png.stem}",
                      plot_image(mpimg.imread(png), f"Analysis: {png.name}")))
    return pages
