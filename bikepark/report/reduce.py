"""Reductions of a run for its pages, in pandas and numpy (no matplotlib): one streaming
pass over the trajectory parts (:func:`scan_trajectories`), the quantile bands over cases
(:func:`trajectory_band`), and which cases the pages show (:func:`extreme_cases`,
:func:`representative_cases`, :func:`ordered_cases`).

Memory: trajectories are read one part file at a time with only the needed columns
(:func:`bikepark.iotools.rundir.iter_parts`); the bands keep, per case, only a thinned
time grid of at most :data:`BAND_TIMES` samples.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..iotools.rundir import Run, iter_parts
from ..plotting.labels import MAP_METRICS, gains_label, is_paper_run

#: Maximum number of thinned sample times per case kept for the bands.
BAND_TIMES = 400
#: Band sets: one per gain set when there are at most this many gain sets.
BAND_MAX_SETS = 4
#: Quantile levels of the bands, and their column names.
QUANTILES = {"q0": 0.0, "q05": 0.05, "q25": 0.25, "q50": 0.5, "q75": 0.75, "q95": 0.95,
             "q100": 1.0}
#: Trajectory extrema per case (computed while streaming the parts) [m].
EXTREMA_COLUMNS = ("x_min", "x_max", "y_min", "y_max")


def band_times(cases) -> np.ndarray:
    """Thinned common time grid of the bands [s].

    Every ``stride``-th sample time of the run when all cases share ``dt``
    (``stride`` chosen so that at most :data:`BAND_TIMES` remain, the last sample of
    the longest horizon always included), else a uniform grid of
    :data:`BAND_TIMES` points on ``[0, max horizon]``.
    """
    horizon = float(cases["horizon"].max())
    dts = np.unique(cases["dt"].to_numpy(dtype=float))
    if len(dts) == 1:
        n = int(round(horizon / dts[0])) + 1
        stride = max(1, math.ceil((n - 1) / (BAND_TIMES - 1)))
        idx = np.arange(0, n, stride)
        if idx[-1] != n - 1:
            idx = np.append(idx, n - 1)
        return idx * dts[0]
    return np.linspace(0.0, horizon, BAND_TIMES)


def _sample(t, f, tp):
    """``f`` sampled at ``tp``: exact values at sample times, linear in between,
    NaN outside ``[t[0], t[-1]]``."""
    idx = np.clip(np.searchsorted(t, tp), 0, len(t) - 1)
    exact = np.abs(t[idx] - tp) <= 1e-9 * max(1.0, abs(t[-1]))
    with np.errstate(invalid="ignore"):
        out = np.where(exact, f[idx], np.interp(tp, t, f))
    out[(tp < t[0] - 1e-12) | (tp > t[-1] * (1 + 1e-12) + 1e-12)] = np.nan
    return out


@dataclass
class Scan:
    """What one pass over the trajectory parts collects.

    Attributes
    ----------
    t : ndarray, shape (n_times,)
        Band time grid [s] (:func:`band_times`).
    case_ids : list of str
        Cases seen, in stored order.
    log_v_ratio, log_rho : ndarray, shape (n_cases, n_times)
        ``log10(V(t)/V(0))`` and ``log10 rho(t)`` on ``t`` (NaN where undefined).
    extrema : DataFrame
        ``case_id, x_min, x_max, y_min, y_max`` per case seen.
    kept : DataFrame
        Full trajectories (all columns) of the cases asked for.
    """

    t: np.ndarray
    case_ids: list
    log_v_ratio: np.ndarray
    log_rho: np.ndarray
    extrema: object
    kept: object


def scan_trajectories(run: Run, keep_ids=()) -> Scan:
    """One streaming pass over the trajectory parts (one part in memory at a time).

    Parameters
    ----------
    run : Run
    keep_ids : iterable of str
        Cases whose full trajectories are kept (for the trajectory figures).

    Returns
    -------
    Scan
    """
    import pandas as pd
    import pyarrow.parquet as pq

    tp = band_times(run.cases)
    keep = set(keep_ids)
    ids, lv, lr, ext, kept = [], [], [], [], []
    cols = ["t", "x", "y", "rho", "V"]
    for part_index, (case_ids, bounds, d) in enumerate(iter_parts(run, cols)):
        for cid, lo, hi in zip(case_ids, bounds[:-1], bounds[1:], strict=True):
            t = d["t"][lo:hi]
            V = d["V"][lo:hi]
            rho = d["rho"][lo:hi]
            x, y = d["x"][lo:hi], d["y"][lo:hi]
            ids.append(cid)
            with np.errstate(divide="ignore", invalid="ignore"):
                if np.isfinite(V[0]) and V[0] > 0:
                    lv.append(_sample(t, np.log10(V / V[0]), tp))
                else:
                    lv.append(np.full(len(tp), np.nan))
                if np.isfinite(rho[0]) and rho[0] > 0:
                    lr.append(_sample(t, np.log10(rho), tp))
                else:
                    lr.append(np.full(len(tp), np.nan))
            finite = np.isfinite(x) & np.isfinite(y)
            if finite.any():
                ext.append((cid, float(x[finite].min()), float(x[finite].max()),
                            float(y[finite].min()), float(y[finite].max())))
            else:
                ext.append((cid, math.nan, math.nan, math.nan, math.nan))
        wanted = keep.intersection(case_ids)
        if wanted:
            table = pq.read_table(run.parts[part_index],
                                  columns=list(run.trajectory_columns)).to_pandas()
            kept.append(table[table["case_id"].isin(wanted)])
    n = len(tp)
    extrema = pd.DataFrame(ext, columns=["case_id", *EXTREMA_COLUMNS])
    kept_df = (pd.concat(kept, ignore_index=True) if kept
               else pd.DataFrame(columns=list(run.trajectory_columns)))
    return Scan(tp, ids, np.array(lv).reshape(-1, n), np.array(lr).reshape(-1, n),
                extrema, kept_df)


def band_sets(cases):
    """Label of each case's band set: its gain set when the run has at most
    :data:`BAND_MAX_SETS` of them, else ``"all cases"``.

    Returns
    -------
    dict of str to str
        ``case_id -> set label``.
    """
    gains = [c for c in ("k1", "k2", "k3", "k4") if c in cases] or ["controller"]
    keys = cases[gains].drop_duplicates()
    if len(keys) > BAND_MAX_SETS:
        return dict.fromkeys(cases["case_id"], "all cases")
    return {r.case_id: gains_label(r) for r in cases.itertuples()}


def trajectory_band(run: Run, scan: Scan | None = None):
    """Quantile bands over cases of ``log10(V/V0)``, ``log10(V e^{2 lambda t}/V0)``
    and ``log10 rho`` on the thinned grid, per band set (:func:`band_sets`).

    Only ``ok`` cases with ``V(0) > 0`` enter. Computed from a streaming
    :func:`scan_trajectories` pass.

    Returns
    -------
    DataFrame
        Columns ``quantity`` (``"V_ratio"``, ``"bound_ratio"``, ``"rho"``), ``set``,
        ``lam`` and ``lam_max`` (smallest and largest lambda of the set [1/s]), ``n``
        (cases), ``t`` [s] and the log10 quantiles over cases named in :data:`QUANTILES`.
    """
    import pandas as pd

    if scan is None:
        scan = scan_trajectories(run)
    cases = run.cases.set_index("case_id")
    sets = band_sets(run.cases)
    ids = np.array(scan.case_ids, dtype=object)
    status = cases.loc[ids, "status"].to_numpy() if len(ids) else np.array([])
    rate = cases.loc[ids, "lam"].to_numpy(dtype=float) if len(ids) else np.array([])
    set_of = np.array([sets[c] for c in ids], dtype=object)
    frames = []
    tp = scan.t
    order = list(dict.fromkeys(sets[c] for c in run.cases["case_id"]))
    for name in order:
        sel = (set_of == name) & (status == "ok")
        if not sel.any():
            continue
        lv = scan.log_v_ratio[sel]
        lb = lv + 2.0 * rate[sel, None] * tp[None, :] / math.log(10.0)
        lr = scan.log_rho[sel]
        for quantity, arr in (("V_ratio", lv), ("bound_ratio", lb), ("rho", lr)):
            valid = np.isfinite(arr).any(axis=1)
            sub = arr[valid]
            frame = {"quantity": quantity, "set": name,
                     "lam": float(rate[sel].min()), "lam_max": float(rate[sel].max()),
                     "n": int(valid.sum()), "t": tp}
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns
                q = (np.nanquantile(sub, list(QUANTILES.values()), axis=0)
                     if len(sub) else np.full((len(QUANTILES), len(tp)), np.nan))
            for k, row in zip(QUANTILES, q, strict=True):
                frame[k] = row
            frames.append(pd.DataFrame(frame))
    if not frames:
        return pd.DataFrame(columns=["quantity", "set", "lam", "lam_max", "n", "t",
                                     *QUANTILES])
    return pd.concat(frames, ignore_index=True)


def extreme_cases(cases, per_metric: int = 1) -> list[str]:
    """Ids of the extreme ``ok`` cases: the largest of each map metric, the longest
    parking time, unparked cases first; in a stable order."""
    ok = cases[cases["status"] == "ok"]
    chosen: list[str] = []
    unparked = ok[ok["t_park"].isna()]
    chosen += unparked["case_id"].head(per_metric).tolist()
    for metric in MAP_METRICS:
        top = ok.sort_values([metric, "case_id"], ascending=[False, True],
                             na_position="last", kind="stable")
        chosen += top["case_id"].head(per_metric).tolist()
    return list(dict.fromkeys(chosen))


def ordered_cases(cases):
    """The cases in display order: the paper's (forward y0 = +1, -1, reverse y0 = +1,
    -1) for the paper's benchmark, else by case_id."""
    if not is_paper_run(cases):
        return cases
    key = [(r.v0 != 0, -r.y0) for r in cases.itertuples()]
    order = sorted(range(len(cases)), key=lambda i: key[i])
    return cases.iloc[order].reset_index(drop=True)


def representative_cases(cases, at_most: int = 6) -> list[str]:
    """Ids of a few ``ok`` cases of the Cartesian loop that show each outcome, at most
    ``at_most``: the outcomes (diverged, not parked, parked) take turns, each giving the
    first case of its next group (groups in run order), so every outcome present is
    shown and the first groups come first."""
    ok = cases[(cases["status"] == "ok") & (cases["loop"] == "cartesian")]
    queues = [[sub["case_id"].iloc[0] for _, sub in
               ok[ok["outcome"] == outcome].groupby("group", sort=False)]
              for outcome in ("diverged", "not_parked", "parked")]
    chosen = []
    while len(chosen) < at_most and any(queues):
        for queue in queues:
            if queue and len(chosen) < at_most:
                chosen.append(queue.pop(0))
    return chosen
