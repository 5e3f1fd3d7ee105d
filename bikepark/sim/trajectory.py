"""A sampled closed-loop trajectory and the columns it holds.

The columns (documented in ``docs/data.md``) are :data:`TRAJECTORY_COLUMNS`:
``t`` [s], ``x, y`` [m], ``theta`` [rad] (continuous), ``v`` [m/s], the applied
inputs ``accel`` a [m/s^2] and ``steer`` phi [rad], the commanded ones ``accel_cmd``
and ``steer_cmd`` (equal to the applied ones on the ideal plant under continuous
control), ``rho`` [m], ``delta`` [rad] (continuous), ``gamma`` [rad] and ``V`` [-]
(the controller's CLF, NaN for a controller without one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Every trajectory column, in order.
TRAJECTORY_COLUMNS = (
    "t", "x", "y", "theta", "v", "accel", "steer", "accel_cmd", "steer_cmd",
    "rho", "delta", "gamma", "V",
)
#: The commanded inputs: stored only by runs where some case's plant or sensing is not
#: ideal (elsewhere they equal ``accel`` and ``steer``).
COMMAND_COLUMNS = ("accel_cmd", "steer_cmd")
#: The columns an ideal run stores (no commanded inputs).
IDEAL_COLUMNS = tuple(c for c in TRAJECTORY_COLUMNS if c not in COMMAND_COLUMNS)
#: Every column but ``t``: what engines compute per case and sample.
OUTPUT_COLUMNS = TRAJECTORY_COLUMNS[1:]


@dataclass
class Trajectory:
    """A sampled closed-loop trajectory: one numpy array per column.

    Columns are :data:`TRAJECTORY_COLUMNS` (see the module docstring). A case that
    diverged stops early: every column then ends at the last sample before it stopped.
    """

    columns: dict[str, np.ndarray]
    #: The case stopped past a divergence bound (its columns end there).
    diverged: bool = False
    #: Wall time the controller spent planning the case [s] (0: no planning).
    plan_time: float = 0.0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __len__(self) -> int:
        return len(self.columns["t"])

    def to_pandas(self):
        """The trajectory as a :class:`pandas.DataFrame` (pandas imported lazily)."""
        import pandas as pd

        return pd.DataFrame({c: self.columns[c] for c in TRAJECTORY_COLUMNS})


def parked_columns(t, x, y, theta) -> dict[str, np.ndarray]:
    """Output columns of a car that starts parked at ``(x, y, theta)``: it stays put."""
    zeros = np.zeros_like(t)
    cols = {c: zeros for c in OUTPUT_COLUMNS}
    cols.update(x=zeros + x, y=zeros + y, theta=zeros + theta)
    return cols
