"""Runs the experiment: every case on the same world, loop and seed through the rig, then the tables, the
figures and the report.

Output folder (--out DIR):
  DIR/report.md, DIR/report.json         the paper's tables, this run beside the paper
  DIR/figures/*.png                      power per rail, timelines, TTC, latencies, the world and its loop
  DIR/<case>/...   the agent's MCAP bag (a rosbag2 folder) and rerun recording of each case
  DIR/<case>/...                         whatever else the rig writes for that case
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pnav.agent.power_model import PowerModel
from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_hil.experiment.cases import Case
from pnav_hil.experiment.faults import FAULT_AT_S, Fault, judge
from pnav_hil.experiment.figures import CaseData, write_figures
from pnav_hil.experiment.report import Report, comparison_text, json_text, markdown
from pnav_hil.experiment.series import GroundTruth, Measured, read_measured
from pnav_hil.experiment.tables import CaseResult, case_result
from pnav_hil.experiment.worlds import WorldChoice

MAX_LOOPS = 100
MAX_JOBS = 4
REPORT_MD = "report.md"
REPORT_JSON = "report.json"
FIGURES_DIR = "figures"


@dataclass(frozen=True)
class ExperimentOptions:
    cases: tuple[Case, ...]
    loops: int
    world: WorldChoice
    seed: int
    out_dir: Path
    fault: Fault | None = None
    command: str = "pnav experiment"
    max_seconds: float | None = None  # each case's time limit (None: the rig's, from the loop's length)
    jobs: int = 1  # cases run at once, each in its own process (a case is one lock-step run: the same
    # result whatever runs beside it)


@dataclass(frozen=True)
class CaseRun:
    """What the rig hands back for one case: the agent's recordings and the ground truth."""

    case: Case
    bag: Path
    rrd: Path | None
    truth: GroundTruth
    model: PowerModel | None  # the power model the agent ran with (the e2e accuracy is judged on it)
    notes: tuple[str, ...] = ()


RunCase = Callable[[ExperimentOptions, Case, Path], CaseRun]


@dataclass
class ExperimentResult:
    report: Report
    results: dict[str, CaseResult]
    measured: dict[str, Measured] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)


def check_jobs(jobs: int) -> int:
    if not 1 <= jobs <= MAX_JOBS:
        raise PnavError(f"--jobs {jobs} is out of range", f"give 1..{MAX_JOBS} (cases run at once)")
    return jobs


def check_loops(loops: int) -> int:
    if not 1 <= loops <= MAX_LOOPS:
        raise PnavError(f"--loops {loops} is out of range", f"give 1..{MAX_LOOPS} loops")
    return loops


def prepare_out_dir(out_dir: Path, cases: Sequence[Case]) -> Path:
    """Creates the folder (and its parents) and checks it can be written and holds no earlier experiment."""
    if out_dir.exists() and not out_dir.is_dir():
        raise PnavError(f"--out {out_dir} is a file", "give a folder for the report")
    earlier = [out_dir / REPORT_JSON, *(out_dir / case.slug for case in cases)]
    found = [path.name for path in earlier if path.exists()]
    if found:
        raise PnavError(
            f"--out {out_dir} holds an earlier experiment ({', '.join(found)})",
            "give a new folder with --out, or remove that one",
        )
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".pnav-experiment-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise PnavError(
            f"--out {out_dir} cannot be written ({error.strerror or error})", "give a writable folder"
        ) from None
    return out_dir


def motor_rail(profile: Profile) -> str:
    return profile.section("power_model").get_str("motor_rail")


def t_d_s(profile: Profile) -> float:
    return profile.section("coordinator").get_float("t_d_s")


def run_experiment(
    options: ExperimentOptions,
    run_case: RunCase | None = None,
    progress: Callable[[str], None] = print,
) -> ExperimentResult:
    """Every case through the rig (run_case; the real rig by default), then tables, figures and report."""
    if run_case is None:
        from pnav_hil.experiment.rigrun import prepare, run_case_in_rig

        prepare(options)
        run_case = run_case_in_rig
    profile = options.world.profile
    rail = motor_rail(profile)
    threshold_s = t_d_s(profile)
    results: dict[str, CaseResult] = {}
    measured: dict[str, Measured] = {}
    figures_data: list[CaseData] = []
    files: dict[str, dict[str, str]] = {}
    notes: list[str] = []
    wall: dict[str, float] = {}
    for run, wall_s in _run_cases(options, run_case, progress):
        case = run.case
        wall[case.name] = wall_s
        reading = read_measured(run.bag, rail)
        extra: dict[str, object] = {
            "events": [list(event) for event in reading.events],
            "link": dict(reading.link_counters),
            "faults": list(run.truth.faults),
        }
        if options.fault is not None:
            checks = judge(options.fault, reading, run.truth, at_s=FAULT_AT_S, t_d_s=threshold_s)
            extra["fault_checks"] = [check.to_json() for check in checks]
        result = case_result(
            case.name,
            reading,
            run.truth,
            loops=options.loops,
            t_d_s=threshold_s,
            model=run.model,
            extra=extra,
        )
        results[case.name] = result
        measured[case.name] = reading
        figures_data.append(CaseData(case.slug, result, reading, run.truth))
        files[case.name] = {
            "bag": str(run.bag.relative_to(options.out_dir)),
            "rrd": "" if run.rrd is None else str(run.rrd.relative_to(options.out_dir)),
        }
        notes += [f"{case.name}: {note}" for note in run.notes]
        total = result.power_w["total"]
        progress(
            f"experiment: {case.name} done: {result.loops_completed}/{options.loops} loops, {total:.2f} W"
            if math.isfinite(total)
            else f"experiment: {case.name} done: no power readings"
        )
    figures = write_figures(figures_data, options.out_dir / FIGURES_DIR)
    figures = [(f"{FIGURES_DIR}/{name}", caption) for name, caption in figures]
    figures.insert(
        0, (f"{FIGURES_DIR}/world.png", f"{options.world.name}: the waypoint loop and the start pose")
    )
    write_world_figure(options.world, options.out_dir / FIGURES_DIR / "world.png")
    report = Report(
        world=options.world,
        seed=options.seed,
        loops=options.loops,
        results=results,
        command=options.command,
        files=files,
        figures=figures,
        fault=None if options.fault is None else options.fault.name,
        notes=tuple(notes),
    )
    (options.out_dir / REPORT_MD).write_text(markdown(report), encoding="utf-8")
    (options.out_dir / REPORT_JSON).write_text(json_text(report), encoding="utf-8")
    return ExperimentResult(report, results, measured, wall)


def _timed(run_case: RunCase, options: ExperimentOptions, case: Case) -> tuple[CaseRun, float]:
    started = time.monotonic()
    run = run_case(options, case, options.out_dir / case.slug)
    return run, time.monotonic() - started


def _run_cases(
    options: ExperimentOptions, run_case: RunCase, progress: Callable[[str], None]
) -> list[tuple[CaseRun, float]]:
    """Every case's run with its wall time, in the order of options.cases; options.jobs at once."""
    for case in options.cases:
        progress(f"experiment: {case.name} ({case.description}), {options.loops} loop(s)")
    if options.jobs == 1 or len(options.cases) == 1:
        return [_timed(run_case, options, case) for case in options.cases]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")  # no threads or ptys of this process carried over
    with ProcessPoolExecutor(max_workers=options.jobs, mp_context=context) as pool:
        futures = [pool.submit(_timed, run_case, options, case) for case in options.cases]
        return [future.result() for future in futures]


def write_world_figure(world: WorldChoice, path: Path) -> None:
    from pnav_sim.render import Scene, render_png

    path.parent.mkdir(parents=True, exist_ok=True)
    scene = Scene(
        robot_pose=world.layout.start_pose,
        waypoints=world.waypoints,
        title=f"{world.name}: {world.profile_name}, loop {world.waypoints_source}",
    )
    render_png(world.layout, path, scene)


def summary(result: ExperimentResult) -> str:
    return comparison_text(result.report)
