"""The paper's tables computed from one case's run: power per rail, task latency, loop finish time,
localization error, TTC at 5 Hz and the power predictor's e2e accuracy; and the targets of issue 12.

Definitions (docs/experiment.md says why):
- The window of a run: from the first loop's start to the last loop's finish (or the run's end when the
  last loop did not finish). Power, TTC and the prediction are taken over it.
- Power (W): the mean of each rail's readings in the window. The Jetson's rails (GPU, CPU, SOC, VDDRQ,
  SYS5V) are the host's tegrastats readings, the motor rail the board's telemetry; the total is their sum
  (the paper's Total is the sum of its six rows).
- Latency (ms): the mean of the virtual Jetson's samples of each task over the run.
- Finish time (s): each finished loop's duration; average, minimum and maximum.
- Localization error: the mean over the scans in the window of the distance between the localization's
  estimate and the true pose, and of the absolute heading difference.
- TTC at 5 Hz: the agent's TTC sampled and held on a 5 Hz grid over the window, as the paper's 5 Hz
  recorder node saw it; average, minimum and maximum of the finite values (inf: nothing within the
  horizon, counted apart). The safety check uses every TTC the agent computed, not only the grid's.
- Prediction accuracy (%): the paper's 1 - mean |predicted - measured| / mean measured, over the control
  cycles in the window, predicted = the power model's motor power for the command sent, the drives'
  feedback and the command before it, plus its embedded power at the reported clocks; measured = the
  board's motor rail over that cycle plus the Jetson's rails.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pnav.agent.power_model import PowerModel
from pnav.agent.training import accuracy, motor_samples
from pnav.agent.types import FloatArray
from pnav_hil.experiment import paper
from pnav_hil.experiment.series import GroundTruth, Measured, Series

JETSON_RAILS = ("GPU", "CPU", "SOC", "VDDRQ", "SYS5V")
TTC_RATE_HZ = 5.0
# The JSON keys of the latency tasks (paper.TASKS order).
TASK_KEYS = {
    "AMCL": "amcl",
    "Local costmap": "local_costmap",
    "Local planner": "local_planner",
    "End-to-end": "end_to_end",
}


@dataclass(frozen=True)
class TtcStats:
    avg: float
    min: float
    max: float
    samples: int  # grid samples (5 Hz) with a TTC
    infinite: int  # of them, nothing within the horizon
    min_all: float  # the lowest TTC the agent computed in the window (every sample, not only the grid's)
    below_t_d: int  # agent samples below t_d

    def to_json(self) -> dict[str, Any]:
        return {
            "avg": _finite(self.avg),
            "min": _finite(self.min),
            "max": _finite(self.max),
            "samples": self.samples,
            "infinite": self.infinite,
            "min_all": _finite(self.min_all),
            "below_t_d": self.below_t_d,
        }


@dataclass(frozen=True)
class CaseResult:
    """One case's row of every table."""

    case: str
    power_w: Mapping[str, float]  # GPU, CPU, SOC, VDDRQ, SYS5V, motor, total
    latency_ms: Mapping[str, float]  # paper.TASKS
    finish_times_s: tuple[float, ...]
    localization_error: tuple[float, float]  # position m, orientation rad
    ttc: TtcStats
    t_d_s: float
    loops: int
    loops_completed: int
    prediction_accuracy_pct: float
    window_s: tuple[float, float]
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def finish_time(self) -> paper.Spread | None:
        times = self.finish_times_s
        if not times:
            return None
        return paper.Spread(sum(times) / len(times), min(times), max(times))

    def to_json(self) -> dict[str, Any]:
        spread = self.finish_time
        return {
            "power_w": {name: _round(value, 3) for name, value in self.power_w.items()},
            "latency_ms": {TASK_KEYS[name]: _round(value, 3) for name, value in self.latency_ms.items()},
            "finish_time_s": {
                "avg": None if spread is None else _round(spread.avg, 3),
                "min": None if spread is None else _round(spread.min, 3),
                "max": None if spread is None else _round(spread.max, 3),
                "loops": [_round(value, 3) for value in self.finish_times_s],
            },
            "localization_error": {
                "position_m": _round(self.localization_error[0], 4),
                "orientation_rad": _round(self.localization_error[1], 4),
            },
            "ttc_s": self.ttc.to_json(),
            "t_d_s": self.t_d_s,
            "loops": self.loops,
            "loops_completed": self.loops_completed,
            "prediction_accuracy": _round(self.prediction_accuracy_pct, 2),
            "window_s": [_round(value, 3) for value in self.window_s],
            **dict(self.extra),
        }


def _finite(value: float) -> float | None:
    return round(value, 3) if math.isfinite(value) else None


def _round(value: float, digits: int) -> float | None:
    return round(float(value), digits) if math.isfinite(value) else None


def run_window(truth: GroundTruth) -> tuple[float, float]:
    """(start, end) of the loops: the first start to the last finish, or to the run's end if unfinished."""
    if not truth.loops:
        end = (
            truth.end_s
            if math.isfinite(truth.end_s)
            else float(truth.scan_s[-1])
            if len(truth.scan_s)
            else 0.0
        )
        return (0.0, end)
    start = truth.loops[0].start_s
    last = truth.loops[-1].finish_s
    if last is None:
        last = truth.end_s if math.isfinite(truth.end_s) else float(truth.scan_s[-1])
    return (start, last)


def mean_in(series: Series, start_s: float, end_s: float) -> float:
    values = series.within(start_s, end_s).values
    values = values[np.isfinite(values)]
    return float(np.mean(values)) if len(values) else math.nan


def power_w(measured: Measured, start_s: float, end_s: float) -> dict[str, float]:
    """Mean power per rail over the window, and the total of the six."""
    rails = {rail: mean_in(measured.jetson_rail_w(rail), start_s, end_s) for rail in JETSON_RAILS}
    rails["motor"] = mean_in(measured.motor_w, start_s, end_s)
    rails["total"] = sum(rails.values())
    return rails


def latency_samples_ms(measured: Measured, truth: GroundTruth) -> dict[str, FloatArray]:
    """Each task's latency samples: the rig's (the virtual Jetson's), and end to end from the agent's bag
    where the rig gives none (scan stamp to the command the agent sent with it)."""
    samples = {task: np.asarray(truth.latency_ms.get(task, ()), dtype=np.float64) for task in paper.TASKS}
    if not len(samples["End-to-end"]):
        samples["End-to-end"] = measured.end_to_end_ms().values
    return {task: values[np.isfinite(values)] for task, values in samples.items()}


def latency_ms(samples: Mapping[str, FloatArray]) -> dict[str, float]:
    return {
        task: float(np.mean(samples[task])) if len(samples.get(task, ())) else math.nan
        for task in paper.TASKS
    }


def localization_error(truth: GroundTruth, start_s: float, end_s: float) -> tuple[float, float]:
    keep = (truth.scan_s >= start_s) & (truth.scan_s <= end_s)
    if not keep.any():
        return (math.nan, math.nan)
    estimate, true_pose = truth.estimate[keep], truth.true_pose[keep]
    position = np.hypot(estimate[:, 0] - true_pose[:, 0], estimate[:, 1] - true_pose[:, 1])
    heading = np.abs(
        np.arctan2(np.sin(estimate[:, 2] - true_pose[:, 2]), np.cos(estimate[:, 2] - true_pose[:, 2]))
    )
    return (float(np.mean(position)), float(np.mean(heading)))


def sample_and_hold(series: Series, start_s: float, end_s: float, rate_hz: float) -> FloatArray:
    """The series' newest value at each tick of a rate_hz grid over [start, end] (ticks before its first
    sample are left out)."""
    if not len(series) or end_s < start_s:
        return np.zeros(0)
    ticks = start_s + np.arange(math.floor((end_s - start_s) * rate_hz + 1e-9) + 1) / rate_hz
    index = np.searchsorted(series.t_s, ticks + 1e-9, side="right") - 1
    return np.asarray(series.values[index[index >= 0]], dtype=np.float64)


def ttc_stats(ttc: Series, start_s: float, end_s: float, t_d_s: float) -> TtcStats:
    grid = sample_and_hold(ttc, start_s, end_s, TTC_RATE_HZ)
    finite = grid[np.isfinite(grid)]
    raw = ttc.within(start_s, end_s).values
    return TtcStats(
        avg=float(np.mean(finite)) if len(finite) else math.inf,
        min=float(np.min(finite)) if len(finite) else math.inf,
        max=float(np.max(finite)) if len(finite) else math.inf,
        samples=len(grid),
        infinite=int(len(grid) - len(finite)),
        min_all=float(np.min(raw)) if len(raw) else math.nan,
        below_t_d=int(np.sum(raw < t_d_s)),
    )


def prediction_accuracy_pct(measured: Measured, model: PowerModel, start_s: float, end_s: float) -> float:
    samples = motor_samples(measured.recording, split_s=math.inf)
    keep = (samples.stamp_s >= start_s) & (samples.stamp_s <= end_s)
    keep &= np.isfinite(samples.jetson_w) & np.isfinite(samples.cpu_mhz) & np.isfinite(samples.gpu_mhz)
    samples = samples.select(keep)
    if not len(samples):
        return math.nan
    predicted = model.motor.predict_w(samples.commands, samples.previous, samples.feedback)
    predicted = predicted + model.embedded.total_w_array(samples.cpu_mhz, samples.gpu_mhz)
    return 100.0 * accuracy(samples.motor_w + samples.jetson_w, predicted)


def case_result(
    case: str,
    measured: Measured,
    truth: GroundTruth,
    *,
    loops: int,
    t_d_s: float,
    model: PowerModel | None,
    extra: Mapping[str, Any] | None = None,
) -> CaseResult:
    start_s, end_s = run_window(truth)
    finished = tuple(loop.duration_s for loop in truth.loops if loop.duration_s is not None)
    return CaseResult(
        case=case,
        power_w=power_w(measured, start_s, end_s),
        latency_ms=latency_ms(latency_samples_ms(measured, truth)),
        finish_times_s=tuple(float(value) for value in finished),
        localization_error=localization_error(truth, start_s, end_s),
        ttc=ttc_stats(measured.ttc_s, start_s, end_s, t_d_s),
        t_d_s=t_d_s,
        loops=loops,
        loops_completed=len(finished),
        prediction_accuracy_pct=(
            prediction_accuracy_pct(measured, model, start_s, end_s) if model is not None else math.nan
        ),
        window_s=(start_s, end_s),
        extra=dict(extra or {}),
    )


# ------------------------------------------------------------------------------------------- targets


def change_pct(value: float, reference: float) -> float:
    """(value - reference) / reference in %."""
    if not (math.isfinite(value) and math.isfinite(reference)) or reference == 0:
        return math.nan
    return 100.0 * (value - reference) / reference


@dataclass(frozen=True)
class TargetCheck:
    name: str
    target: str
    value: str
    paper: str
    met: bool | None  # None: cannot be judged (a case missing from the run)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "target": self.target,
            "value": self.value,
            "paper": self.paper,
            "met": self.met,
        }


def _pct(value: float) -> str:
    return f"{round(value, 1) + 0.0:+.1f} %" if math.isfinite(value) else "n/a"


def check_targets(
    results: Mapping[str, CaseResult], targets: paper.Targets = paper.TARGETS
) -> list[TargetCheck]:
    """Issue 12's targets: pNav against SP and SP+uDVFS of the same run, TTC and loops in every case."""
    checks: list[TargetCheck] = []
    pnav, sp, udvfs = results.get("pNav"), results.get("SP"), results.get("SP+uDVFS")

    def judged(condition: bool, *needed: object) -> bool | None:
        return None if any(item is None for item in needed) else condition

    def reduction(reference: CaseResult | None) -> float:
        if pnav is None or reference is None:
            return math.nan
        return -change_pct(pnav.power_w["total"], reference.power_w["total"])

    over_sp, over_udvfs = reduction(sp), reduction(udvfs)
    checks.append(
        TargetCheck(
            "pNav total power below SP",
            f">= {targets.power_reduction_over_sp_pct:g} %",
            f"{over_sp:.1f} %" if math.isfinite(over_sp) else "n/a",
            f"{paper.REDUCTION_OVER_SP_PCT} %",
            judged(over_sp >= targets.power_reduction_over_sp_pct, pnav, sp),
        )
    )
    checks.append(
        TargetCheck(
            "pNav total power below SP+uDVFS",
            f">= {targets.power_reduction_over_sp_udvfs_pct:g} %",
            f"{over_udvfs:.1f} %" if math.isfinite(over_udvfs) else "n/a",
            f"{paper.REDUCTION_OVER_SP_UDVFS_PCT} %",
            judged(over_udvfs >= targets.power_reduction_over_sp_udvfs_pct, pnav, udvfs),
        )
    )
    for task in paper.TASKS:
        change = change_pct(pnav.latency_ms[task], sp.latency_ms[task]) if pnav and sp else math.nan
        paper_change = change_pct(paper.LATENCY_MS[task]["pNav"], paper.LATENCY_MS[task]["SP"])
        checks.append(
            TargetCheck(
                f"pNav {task} latency vs SP",
                f"<= +{targets.latency_increase_max_pct:g} %",
                _pct(change),
                _pct(paper_change),
                judged(change <= targets.latency_increase_max_pct, pnav, sp),
            )
        )
    finish_pnav = pnav.finish_time if pnav else None
    finish_sp = sp.finish_time if sp else None
    change = change_pct(finish_pnav.avg, finish_sp.avg) if finish_pnav and finish_sp else math.nan
    checks.append(
        TargetCheck(
            "pNav loop finish time vs SP",
            f"<= +{targets.finish_time_increase_max_pct:g} %",
            _pct(change),
            _pct(change_pct(paper.FINISH_TIME_S["pNav"].avg, paper.FINISH_TIME_S["SP"].avg)),
            judged(change <= targets.finish_time_increase_max_pct, finish_pnav, finish_sp),
        )
    )
    for index, label in enumerate(("position", "orientation")):
        change = (
            change_pct(pnav.localization_error[index], sp.localization_error[index])
            if pnav and sp
            else math.nan
        )
        paper_change = change_pct(
            paper.LOCALIZATION_ERROR["pNav"][index], paper.LOCALIZATION_ERROR["SP"][index]
        )
        checks.append(
            TargetCheck(
                f"pNav localization error ({label}) vs SP",
                f"<= +{targets.localization_error_increase_max_pct:g} %",
                _pct(change),
                _pct(paper_change),
                judged(change <= targets.localization_error_increase_max_pct, pnav, sp),
            )
        )
    for name, result in results.items():
        lowest = result.ttc.min_all
        recorded = not math.isnan(lowest)
        checks.append(
            TargetCheck(
                f"{name} measured TTC never below t_d",
                f">= {result.t_d_s:g} s",
                f"min {lowest:.2f} s"
                if math.isfinite(lowest)
                else ("nothing within the horizon" if recorded else "no TTC recorded"),
                f"min {paper.TTC_S[name].min} s" if name in paper.TTC_S else "",
                result.ttc.below_t_d == 0 if recorded else None,
            )
        )
        checks.append(
            TargetCheck(
                f"{name} loops completed",
                f"{result.loops} of {result.loops}",
                f"{result.loops_completed} of {result.loops}",
                "5 of 5",
                result.loops_completed == result.loops,
            )
        )
    return checks


def power_reductions(results: Mapping[str, CaseResult]) -> dict[str, float]:
    """pNav's total power reduction (%) over each other case."""
    pnav = results.get("pNav")
    if pnav is None:
        return {}
    return {
        name: -change_pct(pnav.power_w["total"], result.power_w["total"])
        for name, result in results.items()
        if name != "pNav"
    }


def ordered(results: Mapping[str, CaseResult], names: Sequence[str] = paper.CASE_NAMES) -> list[CaseResult]:
    return [results[name] for name in names if name in results]
