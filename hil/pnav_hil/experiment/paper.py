"""The pNav paper's evaluation figures (its Tables power-comparison, latency, finish times, error
comparison, time to collision and power_stats) and the targets of issue 12 that the experiment checks
its own figures against.

Every number here is the paper's, never this project's: the report prints them beside what the rig
measured so that a reader sees both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

CASE_NAMES = ("SP", "SP+uDVFS", "pNav+uDVFS", "pNav")
RAILS = ("GPU", "CPU", "SOC", "VDDRQ", "SYS5V", "Motor")
TASKS = ("AMCL", "Local costmap", "Local planner", "End-to-end")

# Power (W) per rail and case, and their total (the sum of the six rails).
POWER_W: Mapping[str, Mapping[str, float]] = {
    "GPU": {"SP": 15.19, "SP+uDVFS": 10.3, "pNav+uDVFS": 5.8, "pNav": 2.22},
    "CPU": {"SP": 8.92, "SP+uDVFS": 8.6, "pNav+uDVFS": 9.2, "pNav": 7.72},
    "SOC": {"SP": 5.24, "SP+uDVFS": 4.7, "pNav+uDVFS": 4.2, "pNav": 3.85},
    "VDDRQ": {"SP": 2.87, "SP+uDVFS": 2.6, "pNav+uDVFS": 2.0, "pNav": 1.66},
    "SYS5V": {"SP": 4.89, "SP+uDVFS": 4.7, "pNav+uDVFS": 4.4, "pNav": 4.24},
    "Motor": {"SP": 23.3, "SP+uDVFS": 23.3, "pNav+uDVFS": 17.7, "pNav": 17.7},
    "Total": {"SP": 60.41, "SP+uDVFS": 54.2, "pNav+uDVFS": 43.3, "pNav": 37.38},
}
# pNav's total power reduction over SP and over SP+uDVFS (%).
REDUCTION_OVER_SP_PCT = 38.1
REDUCTION_OVER_SP_UDVFS_PCT = 31.03

LATENCY_MS: Mapping[str, Mapping[str, float]] = {
    "AMCL": {"SP": 40.608, "SP+uDVFS": 39.154, "pNav+uDVFS": 40.638, "pNav": 38.470},
    "Local costmap": {"SP": 101.043, "SP+uDVFS": 101.094, "pNav+uDVFS": 104.016, "pNav": 99.300},
    "Local planner": {"SP": 565.647, "SP+uDVFS": 604.053, "pNav+uDVFS": 573.911, "pNav": 628.375},
    "End-to-end": {"SP": 101.420, "SP+uDVFS": 102.134, "pNav+uDVFS": 100.746, "pNav": 103.176},
}


@dataclass(frozen=True)
class Spread:
    """An average with its minimum and maximum."""

    avg: float
    min: float
    max: float


FINISH_TIME_S: Mapping[str, Spread] = {
    "SP": Spread(22.64, 18.41, 25.34),
    "SP+uDVFS": Spread(21.92, 18.09, 33.54),
    "pNav+uDVFS": Spread(22.80, 17.98, 25.92),
    "pNav": Spread(20.50, 16.47, 24.14),
}
# Localization error: position (m), orientation (rad).
LOCALIZATION_ERROR: Mapping[str, tuple[float, float]] = {
    "SP": (0.100, 0.063),
    "SP+uDVFS": (0.095, 0.078),
    "pNav+uDVFS": (0.107, 0.103),
    "pNav": (0.082, 0.039),
}
TTC_S: Mapping[str, Spread] = {
    "SP": Spread(6.25, 1.84, 12.98),
    "SP+uDVFS": Spread(6.44, 2.61, 11.60),
    "pNav+uDVFS": Spread(6.22, 1.42, 13.24),
    "pNav": Spread(6.21, 0.71, 13.42),
}
# The e2e power predictor's accuracy (%): the paper's six motion classes (spin and straight at 1000, 1500
# and 2000 RPM) range from 95.56 % to 96.86 %; its headline is "> 96 %".
PREDICTION_ACCURACY_PCT_RANGE = (95.56, 96.86)
PREDICTION_ACCURACY_HEADLINE_PCT = 96.0


@dataclass(frozen=True)
class Targets:
    """Issue 12's targets for this project's pNav (relative to SP and SP+uDVFS of the same run)."""

    power_reduction_over_sp_pct: float = 40.0
    power_reduction_over_sp_udvfs_pct: float = 33.0
    latency_increase_max_pct: float = 6.0
    finish_time_increase_max_pct: float = 6.0
    localization_error_increase_max_pct: float = 2.0


TARGETS = Targets()
