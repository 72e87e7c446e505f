"""Rig speed: simulated seconds per wall second of the closed loop, with the firmware in simavr and without.

The agent (pNav policy) drives the TurtleBot down the office's first corridor for BENCH_SECONDS of
simulated time in the lock-step rig (the agent, the world, MCL, the virtual Jetson, the drives; and the
firmware in simavr, or no board at all). Also the CPU the whole run takes per simulated second (this
process and the harness, both cores), which a loaded machine does not inflate as it does wall time.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

from pnav_hil.rig import RigConfig
from pnav_hil.rig.run import power_model_for, run_rig

BENCH_SECONDS = 20.0


class BenchmarkError(RuntimeError):
    """A figure could not be measured: the benchmark fails instead of printing a placeholder."""


def cpu_s() -> float:
    times = os.times()
    return times.user + times.system + times.children_user + times.children_system


def measure(simavr: bool, model: Path) -> dict[str, float]:
    config = RigConfig(
        "turtlebot_waffle",
        "office",
        "pnav",
        seed=1,
        people=0,
        simavr=simavr,
        max_seconds=BENCH_SECONDS,
    )
    with tempfile.TemporaryDirectory(prefix="pnav-bench-rig-") as folder:
        cpu_before, wall_before = cpu_s(), time.monotonic()
        run = run_rig(config, Path(folder) / "run", power_model=model)
        wall, cpu = time.monotonic() - wall_before, cpu_s() - cpu_before
    if run.agent_error or run.end_s < BENCH_SECONDS - 0.5:
        raise BenchmarkError(f"the rig run ended early ({run.stop_reason}; {run.agent_error})")
    moved_m = sum(
        abs(b.true_pose[0] - a.true_pose[0]) for a, b in zip(run.scans, run.scans[1:], strict=False)
    )
    if moved_m < 1.0:
        raise BenchmarkError(
            f"the robot moved {moved_m:.2f} m in {BENCH_SECONDS:g} s: no closed loop to time"
        )
    return {"speed": run.end_s / wall, "cpu_per_s": cpu / run.end_s, "wall_s": wall}


def run() -> list[dict[str, Any]]:
    model = power_model_for("turtlebot_waffle")
    results: list[dict[str, Any]] = []
    for simavr, label, target in ((True, "with simavr", ">= 1.0"), (False, "without simavr", ">= 2.0")):
        figures = measure(simavr, model)
        results += [
            {
                "name": f"rig speed, lock-step, {label}",
                "value": figures["speed"],
                "unit": "sim s/wall s",
                "target": target,
                "note": f"pNav agent, TurtleBot in the office, {BENCH_SECONDS:g} s simulated in "
                f"{figures['wall_s']:.1f} s",
            },
            {
                "name": f"rig CPU per simulated second, {label}",
                "value": figures["cpu_per_s"],
                "unit": "CPU s/sim s",
                "note": "this process (rig and agent) and the harness",
            },
        ]
    return results
