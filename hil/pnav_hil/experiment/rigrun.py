"""One case through the rig (pnav_hil.rig): the agent's code unchanged in lock-step with the Box2D world,
the real firmware in simavr, the virtual drives and the virtual Jetson; what the rig knows (its
RobotTruth) turned into the ground truth the tables read beside the agent's bag."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pnav_hil.experiment.faults import FAULT_AT_S
from pnav_hil.experiment.series import GroundTruth, Loop, Series

if TYPE_CHECKING:
    from pnav_hil.experiment.cases import Case
    from pnav_hil.experiment.runner import CaseRun, ExperimentOptions

# The virtual Jetson's task names (pnav_sim.jetson.TASKS) of the paper's latency rows.
LATENCY_TASKS = {"AMCL": "amcl", "Local costmap": "costmap", "Local planner": "planner"}


def ground_truth(
    robot_truth: Any, loops: int, faults: Sequence[str] = (), end_s: float = math.nan
) -> GroundTruth:
    """The rig's RobotTruth (scans: stamp, true pose, estimate, true TTC; jetson: latencies per step; loops)
    as GroundTruth. Scans before the localization's first estimate are left out; loops beyond the `loops`
    asked for (the one the tracker opens when the last finishes) are not counted."""
    scans = [scan for scan in robot_truth.scans if scan.estimate is not None]
    scan_s = np.array([scan.stamp_s for scan in scans], dtype=np.float64)
    true_pose = np.array([scan.true_pose for scan in scans], dtype=np.float64).reshape(-1, 3)
    estimate = np.array([scan.estimate for scan in scans], dtype=np.float64).reshape(-1, 3)
    every_scan = robot_truth.scans
    true_ttc = Series(
        np.array([scan.stamp_s for scan in every_scan], dtype=np.float64),
        np.array([scan.ttc_s for scan in every_scan], dtype=np.float64),
    )
    latency = {
        row: np.array(
            [step.latencies_ms[task] for step in robot_truth.jetson if task in step.latencies_ms],
            dtype=np.float64,
        )
        for row, task in LATENCY_TASKS.items()
    }
    kept = tuple(Loop(loop.start_s, loop.finish_s) for loop in robot_truth.loops[:loops])
    last_s = float(true_ttc.t_s[-1]) if len(true_ttc) else math.nan
    return GroundTruth(
        scan_s=scan_s,
        true_pose=true_pose,
        estimate=estimate,
        loops=kept,
        latency_ms=latency,
        true_ttc=true_ttc,
        faults=tuple(faults),
        end_s=end_s if math.isfinite(end_s) else last_s,
    )


def power_model_path(profile_name: str) -> Path:
    """The rig's trained power predictor of the profile (trained once from the virtual robot's profiling
    run and cached under the build folder): the agent's in the pNav cases, and the one whose e2e accuracy
    the report judges in every case."""
    from pnav_hil.rig.run import power_model_for

    return Path(power_model_for(profile_name))


def prepare(options: ExperimentOptions) -> None:
    """What every case shares, done once before they run (side by side they would train it twice)."""
    power_model_path(options.world.profile_name)


def rig_faults(options: ExperimentOptions) -> tuple[Any, ...]:
    from pnav_hil.rig.faults import FaultSpec

    if options.fault is None:
        return ()
    return (FaultSpec(options.fault.name, at_s=FAULT_AT_S),)


def run_case_in_rig(options: ExperimentOptions, case: Case, out_dir: Path) -> CaseRun:
    """One case: `pnav rig`'s run (lock-step, the agent's code in the loop) into out_dir."""
    from pnav.agent.power_model import load_power_model
    from pnav_hil.experiment.runner import CaseRun
    from pnav_hil.rig.assembly import RigConfig
    from pnav_hil.rig.run import run_rig

    world = options.world
    model_path = power_model_path(world.profile_name)
    config = RigConfig(
        profile=world.profile_name,
        world=world.spec,
        policy=case.policy,
        loops=options.loops,
        seed=options.seed,
        waypoints=tuple(world.waypoints),
        faults=rig_faults(options),
        max_seconds=options.max_seconds,
    )
    run = run_rig(config, out_dir, power_model=model_path)
    notes = [f"the run ended: {run.stop_reason}"]
    if run.agent_error:
        notes.append(f"the agent stopped with an error: {run.agent_error}")
    truth = ground_truth(run, options.loops, [record.name for record in run.faults], run.end_s)
    return CaseRun(
        case=case,
        bag=out_dir / run.bag if run.bag is not None else out_dir / "agent-bag",
        rrd=None if run.rrd is None else out_dir / run.rrd,
        truth=truth,
        model=load_power_model(model_path, world.profile_name),
        notes=tuple(notes),
    )
