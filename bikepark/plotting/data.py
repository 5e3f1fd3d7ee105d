"""What the figures and the report read off the cases table (``cases.parquet`` rows as a
DataFrame): the settings a group sweeps, the panels of a map, outcome counts and rates,
the park tolerances, the contenders of a comparison. Pure pandas and numpy, no
matplotlib: the plot modules draw what these functions return, and the report chooses its
pages by them.
"""

from __future__ import annotations

import math

import numpy as np

from .labels import START_DISPLAY, column_display, plain_text, value_text

#: Parameter columns that are not settings (the start, the noise stream, the bookkeeping).
NOT_SETTINGS = ("case_id", "group", "x0", "y0", "theta0", "v0", "sensing_seed", "status",
                "message", "lam", "loop")
#: A map over the start position needs at least this many positions (x0, y0) per panel.
MIN_MAP_POSITIONS = 4
#: Panels of one map page (the first ones are drawn); a realism run with more panels gets
#: the outcome shares per swept setting instead of its metric maps.
MAP_MAX_PANELS = 16
#: z of the Wilson score interval (95 %).
WILSON_Z = 1.959963984540054
#: Starts whose trajectories the comparison overlays, at most.
MAX_STARTS = 4
#: The column of the park tolerance's distance (``park_tolerance.rho`` of a case) [m].
PARK_RHO_COLUMN = "park_tolerance_rho"


# ---------------------------------------------------------------------------
# settings and sweeps
# ---------------------------------------------------------------------------


def setting_columns(cases) -> list[str]:
    """Parameter columns of the rows, in column order (the start, the noise stream, the
    bookkeeping and the summary metrics aside)."""
    from ..sim.metrics import SUMMARY_COLUMNS

    return [c for c in cases.columns if c not in NOT_SETTINGS and c not in SUMMARY_COLUMNS]


def distinct_values(series) -> list:
    """The distinct values of ``series`` in first-seen order, null (None or NaN) as one
    ``None``."""
    seen = []
    for v in series.tolist():
        key = None if v is None or (isinstance(v, float) and math.isnan(v)) else v
        if key not in seen:
            seen.append(key)
    return seen


def sorted_values(values) -> list:
    """Sorted values with ``None`` (no limit) last."""
    finite = sorted(v for v in values if v is not None)
    return finite + ([None] if None in values else [])


def swept_settings(cases) -> dict[str, list[str]]:
    """``group -> settings it sweeps`` (columns with more than one value in the group).

    A column equal row by row to one listed before it (``sensing_noise_y`` beside
    ``sensing_noise_x`` when a spec sweeps ``noise.position``) is one setting, not two,
    and is left out.
    """
    out = {}
    for group, sub in cases.groupby("group", sort=False):
        kept = []
        for c in setting_columns(cases):
            if len(distinct_values(sub[c])) > 1 and not any(
                    sub[c].equals(sub[k]) for k in kept):
                kept.append(c)
        out[group] = kept
    return out


def sweeps(cases) -> list:
    """``[(column, [(group, DataFrame), ...]), ...]``: for each swept setting the groups
    that sweep it (cases of other groups are not mixed in)."""
    by_column: dict[str, list] = {}
    swept = swept_settings(cases)
    for group, sub in cases.groupby("group", sort=False):
        for column in swept[group]:
            by_column.setdefault(column, []).append((group, sub))
    return list(by_column.items())


def rows_with(frame, column: str, value):
    """The rows of ``frame`` whose ``column`` is ``value`` (``None``: null)."""
    keys = frame[column].where(frame[column].notna(), None)
    return frame[keys.isna() if value is None else keys == value]


# ---------------------------------------------------------------------------
# maps over the start position
# ---------------------------------------------------------------------------


def _panel_title(group, keys, values) -> str:
    parts = []
    for k, v in zip(keys, values, strict=True):
        name, unit, scale = START_DISPLAY.get(k) or column_display(k)
        parts.append(f"{name} {value_text(None if v == 'none' else v, scale)}"
                     f"{' ' + unit if unit and v != 'none' else ''}")
    return f"{plain_text(group)}: " + ", ".join(parts)


def map_panels(cases):
    """Panels of a map over the start position: one per group and combination of its
    swept settings and of theta0 and v0 (only the start's position varies in a panel).

    Returns
    -------
    list of (str, DataFrame)
        Title and rows of each panel.
    """
    panels = []
    swept = swept_settings(cases)
    for group, sub in cases.groupby("group", sort=False):
        keys = [c for c in ("theta0", "v0")
                if c in sub.columns and len(distinct_values(sub[c])) > 1] + swept[group]
        if not keys:
            panels.append((plain_text(group), sub))
            continue
        frame = sub.copy()
        for k in keys:
            frame[k] = frame[k].astype(object).where(frame[k].notna(), "none")
        for values, part in frame.groupby(keys, sort=False, dropna=False):
            values = values if isinstance(values, tuple) else (values,)
            panels.append((_panel_title(group, keys, values), sub.loc[part.index]))
    return panels


def n_positions(cases) -> int:
    """Distinct start positions (x0, y0) of the rows."""
    return cases[["x0", "y0"]].drop_duplicates().shape[0]


def position_panels(cases):
    """The :func:`map_panels` with at least :data:`MIN_MAP_POSITIONS` start positions (the
    panels an outcome map draws)."""
    return [p for p in map_panels(cases) if n_positions(p[1]) >= MIN_MAP_POSITIONS]


def grid_groups(cases, min_positions: int = MIN_MAP_POSITIONS) -> list[str]:
    """Groups whose starts cover at least ``min_positions`` positions (x0, y0)."""
    return [str(g) for g, sub in cases.groupby("group", sort=False)
            if n_positions(sub) >= min_positions]


# ---------------------------------------------------------------------------
# outcomes
# ---------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % by default)."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def success_table(cases, column: str):
    """Per value of ``column``: cases, outcomes, success rate and its Wilson interval.

    Only non-excluded cases count; failed cases count as not successful.

    Returns
    -------
    DataFrame
        Columns ``value`` (``None`` for null: no limit, last), ``n, parked, not_parked,
        diverged, failed, rate, lo, hi, steer_saturated, accel_saturated`` (the last two:
        mean fraction of time saturated).
    """
    import pandas as pd

    rows = []
    sub = cases[cases["status"] != "excluded"]
    keys = sub[column].where(sub[column].notna(), None)
    for value in sorted_values(distinct_values(keys)):
        sel = rows_with(sub, column, value)
        n = len(sel)
        parked = int((sel["outcome"] == "parked").sum())
        lo, hi = wilson_interval(parked, n)
        rows.append({"value": value, "n": n, "parked": parked,
                     "not_parked": int((sel["outcome"] == "not_parked").sum()),
                     "diverged": int((sel["outcome"] == "diverged").sum()),
                     "failed": int((sel["status"] == "failed").sum()),
                     "rate": parked / n if n else math.nan, "lo": lo, "hi": hi,
                     "steer_saturated": float(sel["steer_saturated"].mean()),
                     "accel_saturated": float(sel["accel_saturated"].mean())})
    table = pd.DataFrame(rows)
    if len(table):  # keep None (no limit) as None, not NaN
        table["value"] = pd.Series([r["value"] for r in rows], dtype=object)
    return table


def outcome_shares(cases):
    """Per start position (x0, y0): the starts there (excluded ones aside) and how many
    parked, did not park, diverged or failed, over every other start coordinate and
    seed.

    Returns
    -------
    DataFrame
        Columns ``x0, y0, n, parked, not_parked, diverged, failed, share`` (``share`` =
        parked / n, NaN where every start is excluded).
    """
    import pandas as pd

    frame = cases.assign(
        _n=(cases["status"] != "excluded").astype(int),
        _parked=((cases["status"] == "ok") & (cases["outcome"] == "parked")).astype(int),
        _not_parked=((cases["status"] == "ok") & (cases["outcome"] == "not_parked"))
        .astype(int),
        _diverged=((cases["status"] == "ok") & (cases["outcome"] == "diverged")).astype(int),
        _failed=(cases["status"] == "failed").astype(int))
    agg = frame.groupby(["x0", "y0"], sort=True)[
        ["_n", "_parked", "_not_parked", "_diverged", "_failed"]].sum().reset_index()
    agg.columns = ["x0", "y0", "n", "parked", "not_parked", "diverged", "failed"]
    agg["share"] = pd.Series(np.where(agg["n"] > 0, agg["parked"] / agg["n"].where(
        agg["n"] > 0, 1), np.nan), index=agg.index)
    return agg


def park_tolerances(cases) -> dict[float, list[str]]:
    """The park tolerance's distances ``park_tolerance.rho`` [m] of the rows, smallest
    first, each with the groups (in run order) whose cases use it; empty where the rows
    lack the column (:data:`PARK_RHO_COLUMN`)."""
    if PARK_RHO_COLUMN not in cases:
        return {}
    out: dict[float, list[str]] = {}
    for group, rho in zip(cases["group"], cases[PARK_RHO_COLUMN], strict=True):
        if rho is None or not math.isfinite(rho):
            continue
        groups = out.setdefault(float(rho), [])
        if str(group) not in groups:
            groups.append(str(group))
    return dict(sorted(out.items()))


# ---------------------------------------------------------------------------
# comparisons of controllers
# ---------------------------------------------------------------------------


def plant_setting(cases):
    """``"ideal"`` or ``"realistic"`` per case (a Series): the plant's limits, lags and
    dead time, sampled control, or a controller wheelbase other than the plant's."""
    import pandas as pd

    realistic = pd.Series(False, index=cases.index)
    for col in ("plant_steer_limit", "plant_steer_rate_limit", "plant_accel_limit",
                "plant_accel_rate_limit", "sensing_sample_time"):
        if col in cases:
            realistic |= cases[col].notna()
    for col in ("plant_steer_lag", "plant_accel_lag", "plant_delay"):
        if col in cases:
            realistic |= cases[col].fillna(0.0) > 0.0
    if "plant_wheelbase" in cases and "wheelbase" in cases:
        realistic |= cases["plant_wheelbase"] != cases["wheelbase"]
    return realistic.map({False: "ideal", True: "realistic"})


def contenders(cases):
    """``[((controller, plant setting), DataFrame), ...]`` in first-seen order: a
    *contender* is a controller type on a plant setting (:func:`plant_setting`)."""
    keyed = cases.assign(_setting=plant_setting(cases))
    return [(key, sub.drop(columns="_setting"))
            for key, sub in keyed.groupby(["controller", "_setting"], sort=False)]


def is_comparison(cases) -> bool:
    """The run has more than one controller type."""
    return cases["controller"].nunique() > 1


def chosen_starts(cases, at_most: int = MAX_STARTS):
    """Starts ``(x0, y0, theta0, v0)`` run by every controller type, the first
    ``at_most`` in case order."""
    keys = list(zip(cases["x0"], cases["y0"], cases["theta0"], cases["v0"], strict=True))
    n_types = cases["controller"].nunique()
    seen: dict[tuple, set] = {}
    for key, controller in zip(keys, cases["controller"], strict=True):
        seen.setdefault(key, set()).add(controller)
    return [k for k, v in seen.items() if len(v) == n_types][:at_most]


def overlay_ids(cases, starts) -> list[str]:
    """Case ids of every contender at each of ``starts``."""
    sel = [tuple(r) for r in cases[["x0", "y0", "theta0", "v0"]].to_numpy()]
    return [cid for cid, key in zip(cases["case_id"], sel, strict=True) if key in starts]


# ---------------------------------------------------------------------------
# the car's body and the scene (docs/controllers.md, "the car's body and the scene")
# ---------------------------------------------------------------------------

#: Cases drawn with their scene on a page, at most.
MAX_SCENE_CASES = 8


def has_scene(cases) -> bool:
    """Some case has a scene: a slot or obstacles (and so a body)."""
    return "body_length" in cases and bool(cases["body_length"].notna().any()) and any(
        c.startswith("scene_") and cases[c].notna().any() for c in cases.columns)


def case_scene(row):
    """``(body, scene)`` of a ``cases.parquet`` row (a Series): the
    :class:`~bikepark.plant.body.Body` and the world-frame
    :class:`~bikepark.plant.scene.Scene` of :attr:`bikepark.sim.Case.scene`, rebuilt from
    its columns; ``(None, None)`` without them."""
    from ..plant.body import Body
    from ..plant.scene import Rectangle, Scene, Slot, slot_scene

    def value(name):
        v = row.get(name) if hasattr(row, "get") else getattr(row, name, None)
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    if value("body_length") is None:
        return None, None
    body = Body(value("body_length"), value("body_width"), value("body_rear_overhang"))
    obstacles = []
    k = 0
    while value(f"scene_obstacle{k}_x") is not None:
        obstacles.append(Rectangle(*(value(f"scene_obstacle{k}_{f}")
                                     for f in ("x", "y", "theta", "length", "width"))))
        k += 1
    target = (value("target_x"), value("target_y"), value("target_theta"))
    if value("scene_slot_length") is not None:
        slot = Slot(value("scene_slot_length"), value("scene_slot_curb_gap"))
        return body, slot_scene(body, target, slot, obstacles)
    return body, (Scene(tuple(obstacles)) if obstacles else None)


def clearance_series(body, scene, d) -> np.ndarray:
    """The clearance [m] of ``body`` to ``scene`` (eq. scene_clearance) at every sample of
    the trajectory ``d`` (columns ``x, y, theta``)."""
    return np.array([scene.clearance(body, x, y, th) for x, y, th in
                     zip(d["x"], d["y"], d["theta"], strict=True)])


def contact_point(body, scene, x, y, theta) -> tuple[float, float]:
    """Where the body at rear-axle pose ``(x, y, theta)`` is nearest to or deepest in the
    scene: of the body's corners and those of the nearest obstacle, the point deepest in
    the other (a point's signed distance to a rectangle or the curb, eq.
    geo_signed_distance with a rectangle of no size) [m]."""
    from ..plant.geometry import (
        halfplane_signed_distance,
        rectangle_corners,
        rectangle_signed_distance,
    )

    rect = body.rectangle(x, y, theta)
    corners = body.corners(x, y, theta)
    best, point = math.inf, (float(x), float(y))
    for ob in scene.obstacles:
        for px, py in corners:
            d = rectangle_signed_distance(px, py, 0.0, 0.0, 0.0, *ob.as_tuple())
            if d < best:
                best, point = d, (float(px), float(py))
        for px, py in rectangle_corners(*ob.as_tuple()):
            d = rectangle_signed_distance(px, py, 0.0, 0.0, 0.0, *rect)
            if d < best:
                best, point = d, (float(px), float(py))
    if scene.curb is not None:
        c = scene.curb
        for px, py in corners:
            d = halfplane_signed_distance(px, py, 0.0, 0.0, 0.0, c.x, c.y, c.psi)
            if d < best:
                best, point = d, (float(px), float(py))
    return point


def slot_lengths(cases):
    """The slot of each case in car lengths (``scene_slot_length / body_length``), a
    Series (NaN without a slot)."""
    return cases["scene_slot_length"] / cases["body_length"]


def shortest_slots(cases):
    """Per contender (:func:`contenders`): the shortest slot in which a case parked without
    contact, its start and its cusps; and how many cases parked and collided.

    Returns
    -------
    list of dict
        Keys ``controller, plant, cases, parked, collided, slot`` [car lengths] (NaN: it
        parked in none), ``slot_m`` [m], ``case_id``, ``x0, y0`` [m], ``cusps`` (of that
        case).
    """
    rows = []
    for (controller, where), sub in contenders(cases):
        ok = sub[sub["status"] == "ok"]
        parked = ok[ok["outcome"] == "parked"]
        row = {"controller": controller, "plant": where, "cases": len(sub),
               "parked": len(parked), "collided": int((ok["outcome"] == "collided").sum()),
               "slot": math.nan, "slot_m": math.nan, "case_id": None, "x0": math.nan,
               "y0": math.nan, "cusps": math.nan}
        if len(parked):
            factor = slot_lengths(parked)
            best = parked.loc[factor.sort_values(kind="stable").index[0]]
            row.update(slot=float(factor[best.name]), slot_m=float(best["scene_slot_length"]),
                       case_id=best["case_id"], x0=float(best["x0"]), y0=float(best["y0"]),
                       cusps=int(best["cusps"]))
        rows.append(row)
    return rows


def scene_cases(cases, at_most: int = MAX_SCENE_CASES) -> list[str]:
    """Case ids to draw with their scene, per contender: the case parked in the shortest
    slot (:func:`shortest_slots`), and the collided case (else its first case) in the slot
    nearest 1.6 car lengths (the driving-school rule's neighbourhood); at most
    ``at_most``."""
    chosen = []
    for (_, _), sub in contenders(cases):
        ok = sub[sub["status"] == "ok"]
        if not len(ok):
            continue
        best = shortest_slots(sub)[0]["case_id"]
        if best is not None:
            chosen.append(best)
        pool = ok[ok["outcome"] == "collided"]
        if not len(pool):
            pool = ok if best is None else pool
        if len(pool):
            if "scene_slot_length" in pool and pool["scene_slot_length"].notna().any():
                near = (slot_lengths(pool) - 1.6).abs().sort_values(kind="stable")
                chosen.append(pool.loc[near.index[0], "case_id"])
            else:
                chosen.append(pool["case_id"].iloc[0])
    return list(dict.fromkeys(chosen))[:at_most]
