"""The experiment's report: report.md (the paper's tables, each cell "this run (the paper)"), report.json
(the same figures for scripts) and the comparison table printed at the end of a run.

report.json: {"world", "robot", "seed", "loops", "waypoints", "waypoints_source", "cases": {name: {...}},
"reductions_pct", "targets": [...], "files": {...}}, each case with power_w (per rail and total),
latency_ms, finish_time_s, localization_error (position_m, orientation_rad), ttc_s (avg, min, max), t_d_s,
loops, loops_completed, prediction_accuracy (%). Numbers that could not be measured are null. Nothing in
either file depends on the wall clock or on where the output folder is: the same seed gives the same bytes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from pnav_hil.experiment import paper
from pnav_hil.experiment.tables import (
    JETSON_RAILS,
    CaseResult,
    TargetCheck,
    change_pct,
    check_targets,
    ordered,
    power_reductions,
)
from pnav_hil.experiment.worlds import WorldChoice

RAIL_ROWS = (*((rail, rail) for rail in JETSON_RAILS), ("Motor", "motor"), ("Total", "total"))


@dataclass(frozen=True)
class Report:
    """Everything the report files say about one experiment."""

    world: WorldChoice
    seed: int
    loops: int
    results: Mapping[str, CaseResult]
    command: str
    files: Mapping[str, Mapping[str, str]] = field(default_factory=dict)  # case -> {bag, rrd}
    figures: Sequence[tuple[str, str]] = ()  # (relative path, caption)
    fault: str | None = None
    notes: Sequence[str] = ()

    @property
    def targets(self) -> list[TargetCheck]:
        return check_targets(self.results)


def _number(value: float | None, digits: int) -> str:
    if value is None or not math.isfinite(value):
        return "n/a" if value is None or math.isnan(value) else "inf"
    return f"{value:.{digits}f}"


def _cell(value: float | None, reference: float | None, digits: int) -> str:
    """ "this run (the paper)"; the paper's part left out where it has no figure."""
    if reference is None:
        return _number(value, digits)
    return f"{_number(value, digits)} ({reference:.{digits}f})"


def _percent_cell(value: float, reference: float | None) -> str:
    text = "n/a" if not math.isfinite(value) else f"{round(value, 1) + 0.0:.1f} %"  # no "-0.0"
    return text if reference is None else f"{text} ({reference:.1f} %)"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def power_table(results: Mapping[str, CaseResult]) -> str:
    cases = ordered(results)
    header = ["Power (W)", *(case.case for case in cases)]
    comparisons = [name for name in ("SP", "SP+uDVFS") if name in results and "pNav" in results]
    header += [f"pNav below {name}" for name in comparisons]
    rows = []
    for label, key in RAIL_ROWS:
        row = [label]
        row += [_cell(case.power_w[key], paper.POWER_W[label].get(case.case), 2) for case in cases]
        for name in comparisons:
            reduction = -change_pct(results["pNav"].power_w[key], results[name].power_w[key])
            paper_reduction = -change_pct(paper.POWER_W[label]["pNav"], paper.POWER_W[label][name])
            row.append(_percent_cell(reduction, paper_reduction))
        rows.append(row)
    return table(header, rows)


def latency_table(results: Mapping[str, CaseResult]) -> str:
    cases = ordered(results)
    header = ["Latency (ms)", *(case.case for case in cases)]
    with_change = "SP" in results and "pNav" in results
    if with_change:
        header.append("pNav vs SP")
    rows = []
    for task in paper.TASKS:
        row = [
            task,
            *(_cell(case.latency_ms[task], paper.LATENCY_MS[task].get(case.case), 1) for case in cases),
        ]
        if with_change:
            change = change_pct(results["pNav"].latency_ms[task], results["SP"].latency_ms[task])
            paper_change = change_pct(paper.LATENCY_MS[task]["pNav"], paper.LATENCY_MS[task]["SP"])
            row.append(f"{_signed(change)} ({_signed(paper_change)})")
        rows.append(row)
    return table(header, rows)


def _signed(value: float) -> str:
    return f"{round(value, 1) + 0.0:+.1f} %" if math.isfinite(value) else "n/a"


def finish_table(results: Mapping[str, CaseResult]) -> str:
    rows = []
    for case in ordered(results):
        spread, reference = case.finish_time, paper.FINISH_TIME_S.get(case.case)
        rows.append(
            [
                case.case,
                _cell(spread.avg if spread else None, reference.avg if reference else None, 2),
                _cell(spread.min if spread else None, reference.min if reference else None, 2),
                _cell(spread.max if spread else None, reference.max if reference else None, 2),
                f"{case.loops_completed} of {case.loops}",
            ]
        )
    return table(["Loop finish time (s)", "average", "min", "max", "loops completed"], rows)


def localization_table(results: Mapping[str, CaseResult]) -> str:
    rows = []
    for case in ordered(results):
        reference = paper.LOCALIZATION_ERROR.get(case.case)
        rows.append(
            [
                case.case,
                _cell(case.localization_error[0], reference[0] if reference else None, 3),
                _cell(case.localization_error[1], reference[1] if reference else None, 3),
            ]
        )
    return table(["Localization error", "position (m)", "orientation (rad)"], rows)


def ttc_table(results: Mapping[str, CaseResult]) -> str:
    rows = []
    for case in ordered(results):
        reference, ttc = paper.TTC_S.get(case.case), case.ttc
        rows.append(
            [
                case.case,
                _cell(ttc.avg, reference.avg if reference else None, 2),
                _cell(ttc.min, reference.min if reference else None, 2),
                _cell(ttc.max, reference.max if reference else None, 2),
                _number(ttc.min_all, 2),
                f"{case.t_d_s:g}",
                f"{ttc.infinite} of {ttc.samples}",
            ]
        )
    header = ["TTC (s) at 5 Hz", "average", "min", "max", "min of every sample", "t_d", "nothing in horizon"]
    return table(header, rows)


def accuracy_table(results: Mapping[str, CaseResult]) -> str:
    low, high = paper.PREDICTION_ACCURACY_PCT_RANGE
    rows = [
        [case.case, f"{_number(case.prediction_accuracy_pct, 2)} ({low:.2f} .. {high:.2f})"]
        for case in ordered(results)
    ]
    return table(["Power predictor", "e2e accuracy (%)"], rows)


def fault_table(results: Mapping[str, CaseResult]) -> str:
    """Per case, whether the run ended in the fault's defined state (pnav_hil.experiment.faults.judge)."""
    rows = [
        [case.case, str(check["name"]), "yes" if check["met"] else "**no**", str(check["detail"])]
        for case in ordered(results)
        for check in case.extra.get("fault_checks", ())
    ]
    return table(["Case", "after the fault", "met", "what the run shows"], rows)


def targets_table(checks: Sequence[TargetCheck]) -> str:
    rows = [
        [
            check.name,
            check.target,
            check.value,
            check.paper,
            {True: "yes", False: "**no**", None: "n/a"}[check.met],
        ]
        for check in checks
    ]
    return table(["Target", "required", "this run", "paper", "met"], rows)


def comparison_text(report: Report) -> str:
    """What a run prints: the power table, the navigation figures and the targets."""
    results = report.results
    navigation = table(
        ["Case", "e2e latency (ms)", "finish time avg (s)", "position error (m)", "TTC min (s)", "loops"],
        [
            [
                case.case,
                _cell(case.latency_ms["End-to-end"], paper.LATENCY_MS["End-to-end"].get(case.case), 1),
                _cell(
                    case.finish_time.avg if case.finish_time else None,
                    paper.FINISH_TIME_S[case.case].avg if case.case in paper.FINISH_TIME_S else None,
                    2,
                ),
                _cell(case.localization_error[0], paper.LOCALIZATION_ERROR[case.case][0], 3),
                f"{_number(case.ttc.min_all, 2)} (t_d {case.t_d_s:g})",
                f"{case.loops_completed}/{case.loops}",
            ]
            for case in ordered(results)
        ],
    )
    met = [check for check in report.targets if check.met is not None]
    summary = f"targets met: {sum(1 for check in met if check.met)} of {len(met)}"
    return "\n\n".join(
        [
            f"{report.world.name} ({report.world.profile_name}), seed {report.seed}, "
            f"{report.loops} loop(s) per case; each cell: this run (the paper)",
            power_table(results),
            navigation,
            targets_table(report.targets),
            summary,
        ]
    )


def markdown(report: Report) -> str:
    world = report.world
    points = ", ".join(f"({x:g}, {y:g})" for x, y in world.waypoints)
    source = {
        "world": "the world's own loop",
        "file": f"read from {world.waypoints_file}",
        "chosen": "chosen through the map's free space (no --waypoints given)",
    }[world.waypoints_source]
    parts = [
        f"# pNav experiment: {world.name}, {world.profile_name}",
        f"`{report.command}`",
        f"World `{world.spec}`, robot profile `{world.profile_name}`, seed {report.seed}, "
        f"{report.loops} loop(s) per case, the same seed for every case"
        f"{'' if report.fault is None else f', fault `{report.fault}`'}. "
        "Each cell is this run's figure with the paper's in brackets (its TurtleBot Waffle in Gazebo, five "
        "loops). Power is what the host measured: the motor rail from the PDMS board's telemetry (the "
        "firmware in simavr), the Jetson's rails from tegrastats lines of the virtual Jetson, both as the "
        "agent recorded them; latencies, loop times and localization error are the rig's ground truth.",
        f"Waypoints ({source}): {points}; start pose "
        f"({', '.join(f'{value:g}' for value in world.layout.start_pose)}).",
        "## Power",
        power_table(report.results),
        "## Task latency",
        latency_table(report.results),
        "## Loop finish time",
        finish_table(report.results),
        "## Localization error",
        localization_table(report.results),
        "## Time to collision",
        ttc_table(report.results),
        "## Power predictor",
        accuracy_table(report.results),
        "## Targets (issue 12)",
        targets_table(report.targets),
    ]
    if report.fault is not None:
        parts += [f"## Fault: {report.fault}", fault_table(report.results)]
    if report.notes:
        parts += ["## Notes", "\n".join(f"- {note}" for note in report.notes)]
    if report.figures:
        parts.append("## Figures")
        parts += [f"![{caption}]({path})\n\n{caption}" for path, caption in report.figures]
    if report.files:
        parts.append("## Recordings")
        parts.append(
            table(
                ["Case", "MCAP bag", "rerun recording"],
                [
                    [name, f"`{files.get('bag', '')}`", f"`{files.get('rrd', '')}`"]
                    for name, files in report.files.items()
                ],
            )
        )
    return "\n\n".join(parts) + "\n"


def report_json(report: Report) -> dict[str, Any]:
    return {
        "world": report.world.name,
        "robot": report.world.profile_name,
        "seed": report.seed,
        "loops": report.loops,
        "fault": report.fault,
        "waypoints": [[x, y] for x, y in report.world.waypoints],
        "waypoints_source": report.world.waypoints_source,
        "world_spec": report.world.to_json(),
        "cases": {case.case: case.to_json() for case in ordered(report.results)},
        "reductions_pct": {name: _rounded(value) for name, value in power_reductions(report.results).items()},
        "targets": [check.to_json() for check in report.targets],
        "paper": {
            "power_w": paper.POWER_W,
            "latency_ms": paper.LATENCY_MS,
            "reduction_over_sp_pct": paper.REDUCTION_OVER_SP_PCT,
            "reduction_over_sp_udvfs_pct": paper.REDUCTION_OVER_SP_UDVFS_PCT,
        },
        "files": {name: dict(files) for name, files in report.files.items()},
        "figures": [path for path, _ in report.figures],
    }


def _rounded(value: float) -> float | None:
    return round(value, 2) if math.isfinite(value) else None


def json_text(report: Report) -> str:
    return json.dumps(report_json(report), indent=2, allow_nan=False) + "\n"
