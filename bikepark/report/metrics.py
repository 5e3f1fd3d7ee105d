"""``metrics.json``: a run's headline numbers (:func:`headline_metrics`), written with
sorted keys (:func:`write_metrics`), read back (:func:`read_metrics`), compared in CI
against the committed golden file (:func:`check_metrics`) and printed as a table by
``bikepark report`` (:func:`headline_table`); a tune's headline numbers
(:func:`tune_metrics`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ..iotools import durable
from ..iotools.rundir import Run
from ..plotting.labels import case_label
from ..sim.engines.base import STATUSES
from .errors import ReportError
from .reduce import EXTREMA_COLUMNS, scan_trajectories

#: cases.parquet columns copied into metrics.json per case.
HEADLINE_COLUMNS = ("x_final", "y_final", "theta_final", "v_final", "rho_final",
                    "peak_abs_steer", "peak_abs_accel", "t_park", "t_rho", "path_length",
                    "cusps")
#: Default tolerances of :func:`check_metrics` (see there).
METRICS_RTOL = 1e-6
METRICS_ATOL = 1e-6
METRICS_SCHEMA = 3
#: Runs up to this many cases list every case in ``metrics.json``; larger ones (sweeps)
#: give per-group outcome counts only, so the committed file stays small.
METRICS_MAX_CASES = 500
#: Cases up to which :func:`headline_table` lists every case.
HEADLINE_TABLE_MAX_CASES = 8


def _json_float(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def headline_metrics(run: Run, extrema=None) -> dict:
    """The run's headline numbers (``metrics.json``).

    Per group: the counts of statuses and outcomes. Per case (keyed by ``case_id``, for
    runs of at most :data:`METRICS_MAX_CASES` cases): a label, the initial condition and
    gains, status, :data:`HEADLINE_COLUMNS` from ``cases.parquet`` and the trajectory
    extrema :data:`EXTREMA_COLUMNS` [m] (``null`` when the run stored no
    trajectories). NaN (e.g. ``t_park`` of a car not parked) is written as ``null``.

    Parameters
    ----------
    run : Run
    extrema : DataFrame, optional
        From :func:`scan_trajectories`; computed if omitted.

    Returns
    -------
    dict
    """
    groups = {}
    for name, sub in run.cases.groupby("group", sort=True):
        counts = {f"status:{k}": int(v) for k, v in sub["status"].value_counts().items()}
        counts.update({f"outcome:{k}": int(v)
                       for k, v in sub["outcome"].dropna().value_counts().items()})
        groups[str(name)] = dict(sorted(counts.items()))
    out = {}
    listed = len(run.cases) <= METRICS_MAX_CASES
    if extrema is None and listed:
        extrema = scan_trajectories(run).extrema
    ext = extrema.set_index("case_id") if listed and len(extrema) else None
    for row in (run.cases.itertuples() if listed else ()):
        entry = {"label": case_label(row, escape=False), "group": row.group, "status": row.status}
        for c in ("x0", "y0", "theta0", "v0", "k1", "k2", "k3", "k4", "wheelbase", "dt"):
            entry[c] = _json_float(getattr(row, c, None))  # null: not this run's parameter
        for c in HEADLINE_COLUMNS:
            v = getattr(row, c)
            entry[c] = (None if v is None or (isinstance(v, float) and math.isnan(v))
                        else int(v)) if c == "cusps" else _json_float(v)
        for c in EXTREMA_COLUMNS:
            entry[c] = (_json_float(ext.at[row.case_id, c])
                        if ext is not None and row.case_id in ext.index else None)
        out[row.case_id] = entry
    counts = run.cases["status"].value_counts()
    return {
        "schema": METRICS_SCHEMA,
        "run": run.name,
        "spec_hash": run.manifest.get("spec_hash") if isinstance(run.manifest, dict) else None,
        "n_cases": len(run.cases),
        "status": {s: int(counts.get(s, 0)) for s in STATUSES},
        "tolerance": {"rtol": METRICS_RTOL, "atol": METRICS_ATOL,
                      "t_park": "atol + one sample (dt)", "cusps": "exact",
                      "groups": "exact"},
        "groups": groups,
        "cases": out,
    }


def write_json(data: dict, path) -> Path:
    """Write ``data`` to ``path`` as ``metrics.json`` is written: sorted keys, 2-space
    indent, no NaN, a final newline."""
    path = Path(path)
    text = json.dumps(data, indent=2, sort_keys=True, allow_nan=False)
    durable.write_text(text + "\n", path)  # atomic: never a partial file
    return path


def write_metrics(run: Run, path, extrema=None) -> Path:
    """Write :func:`headline_metrics` to ``path`` (:func:`write_json`)."""
    return write_json(headline_metrics(run, extrema), path)


def headline_table(metrics: dict) -> str:
    """A plain-text table of :func:`headline_metrics`, one line per case.

    Columns: label, final ``x, y`` [m], ``theta`` [rad], ``v`` [m/s], peak
    ``|steer|`` [deg], peak ``|accel|`` [m/s^2], ``t_rho`` (time after which rho
    stays within the park tolerance) [s] and ``t_park`` [s]. Empty for runs of more than
    :data:`HEADLINE_TABLE_MAX_CASES` cases.
    """
    cases = metrics.get("cases") or {}
    if not cases or len(cases) > HEADLINE_TABLE_MAX_CASES:
        return ""

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    head = (f"{'case':<34} {'x(T)':>10} {'y(T)':>10} {'theta(T)':>10} {'v(T)':>10} "
            f"{'|steer|max':>10} {'|a|max':>9} {'t_rho':>9} {'t_park':>7}")
    units = (f"{'':<34} {'[m]':>10} {'[m]':>10} {'[rad]':>10} {'[m/s]':>10} "
             f"{'[deg]':>10} {'[m/s2]':>9} {'[s]':>9} {'[s]':>7}")
    lines = [head, units]
    for _, c in sorted(cases.items(), key=lambda kv: kv[1]["label"]):
        steer = None if c["peak_abs_steer"] is None else math.degrees(c["peak_abs_steer"])
        lines.append(
            f"{c['label'].split(';')[0][:34]:<34} {num(c['x_final'], '10.2e')} "
            f"{num(c['y_final'], '10.2e')} {num(c['theta_final'], '10.2e')} "
            f"{num(c['v_final'], '10.2e')} {num(steer, '10.2f')} "
            f"{num(c['peak_abs_accel'], '9.3f')} {num(c['t_rho'], '9.2f')} "
            f"{num(c['t_park'], '7.2f')}"
        )
    return "\n".join(lines)


def read_metrics(path) -> dict:
    """Read a ``metrics.json`` written by :func:`write_metrics`."""
    return _load_metrics(path, "the")


def _load_metrics(obj, what):
    if isinstance(obj, dict):
        return obj
    path = Path(obj)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{what} metrics file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{what} metrics file {str(path)!r} is not valid JSON: {exc}") from None


def check_metrics(new, committed, rtol: float = METRICS_RTOL, atol: float = METRICS_ATOL):
    """Compare headline metrics against the committed ones.

    A number passes if ``|new - old| <= atol + rtol |old|``; sample times
    (``t_park``) get one sample ``dt`` more; ``cusps`` and ``status`` must be
    equal; ``null`` must match ``null``. Cases are matched by ``case_id``.

    Parameters
    ----------
    new, committed : dict or path
        :func:`headline_metrics` dicts or ``metrics.json`` paths.
    rtol, atol : float
        Relative [-] and absolute [unit of the quantity] tolerances.

    Returns
    -------
    list of str
        One line per difference; empty if the metrics agree.
    """
    new = _load_metrics(new, "new")
    old = _load_metrics(committed, "committed")
    problems = []
    if new.get("schema") != old.get("schema"):
        problems.append(f"schema: {new.get('schema')!r} != committed {old.get('schema')!r}")
    ng, og = new.get("groups", {}), old.get("groups", {})
    for name in sorted(set(ng) | set(og)):
        if ng.get(name) != og.get(name):
            problems.append(f"group {name}: counts {ng.get(name)} != committed {og.get(name)}")
    nc, oc = new.get("cases", {}), old.get("cases", {})
    for cid in sorted(set(oc) - set(nc)):
        problems.append(f"case {cid} ({oc[cid].get('label')}): missing from the new metrics")
    for cid in sorted(set(nc) - set(oc)):
        problems.append(f"case {cid} ({nc[cid].get('label')}): not in the committed metrics")
    for cid in sorted(set(nc) & set(oc)):
        a, b = nc[cid], oc[cid]
        label = b.get("label", cid)
        if a.get("status") != b.get("status"):
            problems.append(f"case {cid} ({label}): status {a.get('status')!r} != "
                            f"committed {b.get('status')!r}")
        for key in (*HEADLINE_COLUMNS, *EXTREMA_COLUMNS):
            va, vb = a.get(key), b.get(key)
            if va is None or vb is None:
                if (va is None) != (vb is None):
                    problems.append(f"case {cid} ({label}): {key} = {va!r}, committed {vb!r}")
                continue
            if key == "cusps":
                ok = va == vb
                tol = 0.0
            else:
                tol = atol + rtol * abs(vb)
                if key == "t_park":
                    tol += float(b.get("dt") or 0.0)
                ok = abs(va - vb) <= tol
            if not ok:
                problems.append(f"case {cid} ({label}): {key} = {va!r}, committed {vb!r} "
                                f"(|diff| = {abs(va - vb):.3g} > tolerance {tol:.3g})")
    return problems


def tune_metrics(tune_run) -> dict:
    """Headline numbers of a tune (``metrics.json``)."""
    m = tune_run.manifest
    return {"schema": METRICS_SCHEMA, "kind": "tune", "run": tune_run.name,
            "spec_hash": m.get("spec_hash"),
            "result": {k: m["result"][k] for k in ("feasible", "winner", "winner_score",
                                                   "comparison", "generations_run",
                                                   "evaluations")}}
