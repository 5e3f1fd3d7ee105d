"""Tests of bikepark.report: run-directory reading, streaming bands, metrics.json,
byte-reproducible rendering and the ``bikepark report`` command.

Run directories are written here in the documented format (data contract) from
:func:`bikepark.simulate.simulate` by :func:`write_run`, independently of the runner.
"""

from __future__ import annotations

import hashlib
import json
import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from bikepark import law, metrics, report, simulate
from bikepark.cli import main
from bikepark.simulate import TRAJECTORY_COLUMNS, Case

PARAMS = ("x0", "y0", "theta0", "v0", "k1", "k2", "k3", "k4", "wheelbase",
          "target_x", "target_y", "target_theta", "horizon", "dt", "rate")


def _case_id(group: str, c: Case) -> str:
    key = repr((group, c.x0, c.y0, c.theta0, c.v0, c.gains.as_tuple(), c.wheelbase,
                c.target, c.horizon, c.dt))
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def write_run(path, cases, chunk: int = 2, fail=()):
    """Write a run directory in the data-contract format.

    Parameters
    ----------
    path : Path
    cases : list of (group, Case)
    chunk : int
        Cases per trajectory part file.
    fail : iterable of int
        Indices (into ``cases``) to store as ``failed`` (NaN trajectory rows).
    """
    path.mkdir(parents=True, exist_ok=True)
    rows = sorted(((_case_id(g, c), g, c) for g, c in cases), key=lambda r: r[0])
    fail_ids = {_case_id(*cases[i]) for i in fail}
    records, trajs = [], []
    for cid, group, c in rows:
        status, message = "ok", ""
        try:
            tr = simulate.simulate(c).columns
        except simulate.ExcludedSetError as exc:
            status, message = "skipped", str(exc)
            tr = None
        if cid in fail_ids:
            status, message = "failed", "forced failure (test)"
            tr = None
        if tr is None:
            tr = {k: np.full(c.n_samples, np.nan) for k in TRAJECTORY_COLUMNS}
            tr["t"] = c.times
        stacked = {k: tr[k][None, :] for k in TRAJECTORY_COLUMNS}
        summ = metrics.summarize(c.times, stacked, [c.gains.rate], [c.target[2]])
        rec = {"case_id": cid, "group": group}
        vals = (c.x0, c.y0, c.theta0, c.v0, *c.gains.as_tuple(), c.wheelbase, *c.target,
                c.horizon, c.dt, c.gains.rate)
        rec.update(dict(zip(PARAMS, vals, strict=True)))
        rec.update(status=status, message=message)
        for k in metrics.SUMMARY_COLUMNS:
            v = summ[k][0]
            rec[k] = int(v) if k == "cusps" else float(v)
        if status != "ok":
            for k in metrics.SUMMARY_COLUMNS:
                rec[k] = 0 if k == "cusps" else math.nan
        records.append(rec)
        trajs.append(pd.DataFrame({"case_id": cid, **{k: tr[k] for k in TRAJECTORY_COLUMNS}}))
    pd.DataFrame(records).to_parquet(path / "cases.parquet", index=False)
    tdir = path / "trajectories.parquet"
    tdir.mkdir(exist_ok=True)
    for i in range(0, len(trajs), chunk):
        df = pd.concat(trajs[i:i + chunk], ignore_index=True)
        pq.write_table(pa.Table.from_pandas(df, preserve_index=False),
                       tdir / f"part-{i // chunk:06d}.parquet", compression="zstd")
    manifest = {"spec": {"name": path.name, "groups": sorted({g for g, _ in cases})},
                "spec_hash": "test", "counts": {"cases": len(rows)}}
    (path / "manifest.json").write_text(json.dumps(manifest))
    return path


def paper_run(path, horizon=20.0, dt=0.05):
    return write_run(path, [("paper", c) for c in
                            simulate.paper_cases(horizon=horizon, dt=dt).values()])


def grid_run(path, fail=(1,)):
    """A 3 x 3 grid at two headings (one on the target: skipped) and two gain sets."""
    cases = []
    for gains in (law.Gains(0.6, 1.4, 1.0, 2.0), law.Gains(1.2, 1.5, 0.4, 0.8)):
        for theta0 in (0.0, math.pi / 2):
            for x0 in (-2.0, 0.0, 2.0):
                for y0 in (-2.0, 0.0, 2.0):
                    cases.append(("grid", Case(x0, y0, theta0, 0.0, gains, 4.5,
                                               (0.0, 0.0, 0.0), 4.0, 0.1)))
    return write_run(path, cases, chunk=5, fail=fail)


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    return paper_run(tmp_path_factory.mktemp("runs") / "paper")


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory):
    return grid_run(tmp_path_factory.mktemp("runs") / "grid")
