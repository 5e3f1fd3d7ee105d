"""Simulation: cases (:mod:`.case`), trajectories (:mod:`.trajectory`), the reference
simulator (:mod:`.reference`), summary metrics (:mod:`.metrics`) and the batch engines
(:mod:`.engines`). Knows nothing of YAML, Parquet, matplotlib or click."""

from .case import DEFAULT_PARK_TOLERANCE, Case, ParkTolerance, Sensing, paper_cases
from .trajectory import TRAJECTORY_COLUMNS, Trajectory

__all__ = ["DEFAULT_PARK_TOLERANCE", "TRAJECTORY_COLUMNS", "Case", "ParkTolerance", "Sensing",
           "Trajectory", "paper_cases"]
