"""Shared helpers and specs of the test suite (golden data lives in tests/data/)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bikepark.controllers import PolarBicycle
from bikepark.sim.case import Case

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"

#: The paper's gain sets (Sec. V), by hand from the paper.
FORWARD = (0.6, 1.4, 1.0, 2.0)
REVERSE = (1.2, 1.5, 0.4, 0.8)
STATE = ("x", "y", "theta", "v")

#: A small spec of the paper's law (two groups, four cases).
SMALL_SPEC = """\
name: t
wheelbase: 4.5
target: {x: 0.0, y: 0.0, theta: 0.0}
horizon: 2.0
dt: 0.1
cases:
  forward:
    gains: {k1: 0.6, k2: 1.4, k3: 1.0, k4: 2.0}
    initial: {x: 0.0, y: [1.0, -1.0], theta: 0.0, v: 0.0}
"""


def law(gains=FORWARD, wheelbase: float = 4.5) -> PolarBicycle:
    """The paper's law with ``gains`` (k1..k4) and wheelbase L [m]."""
    return PolarBicycle(*gains, wheelbase)


def case(x0, y0, theta0, v0, gains=FORWARD, wheelbase=4.5, target=(0.0, 0.0, 0.0),
         horizon=20.0, dt=0.01, **kw) -> Case:
    """A case of the paper's law on the ideal plant (unless ``plant=`` says otherwise)."""
    return Case(x0, y0, theta0, v0, law(gains, wheelbase), target=target, horizon=horizon,
                dt=dt, **kw)


def winding_sample(n=12, seed=7, horizon=20.0, dt=0.05):
    """Seeded starts, many behind or beside the car, both gain sets, v0 != 0."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gains = FORWARD if i % 2 == 0 else REVERSE
        out.append(case(float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)),
                        float(rng.choice([-np.pi, -np.pi / 2, np.pi / 2, np.pi])),
                        float(rng.uniform(-2, 2)), gains, horizon=horizon, dt=dt))
    return out


def engine_sample(n: int = 16, seed: int = 6, horizon: float = 20.0, dt: float = 0.01):
    """Seeded sample for the engines: winding starts (theta0 = +-pi), targets behind the
    car, v0 != 0, forward and reverse gains, a non-zero target pose."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        gains = FORWARD if i % 2 == 0 else REVERSE
        theta0 = (math.pi, -math.pi, 0.0, rng.uniform(-math.pi, math.pi))[i % 4]
        x0 = rng.uniform(0.5, 5.0) if i % 3 == 0 else rng.uniform(-5.0, 5.0)  # behind: x0 > 0
        y0 = rng.uniform(-5.0, 5.0)
        v0 = 0.0 if i % 4 == 1 else rng.uniform(-3.0, 3.0)
        target = (0.0, 0.0, 0.0) if i % 5 else (0.5, -0.3, 0.4)
        out.append(case(x0, y0, theta0, v0, gains, 4.5, target, horizon, dt))
    return out


@pytest.fixture
def small_spec_file(tmp_path):
    path = tmp_path / "t.yaml"
    path.write_text(SMALL_SPEC)
    return path
