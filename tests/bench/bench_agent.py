"""The agent's CPU: per step and per simulated second of a lock-step run on the real parts that assemble
here without the board (tests/agent/agent_rig.py): the virtual CiA 402 drives over canopen, the virtual
Jetson's sysfs tree (DVFS writes) and tegrastats lines, a Box2D world's scans and an AMCL stand-in's
particles, the planner, the monitors, the coordinator and the recording (a bag).

Times are the main thread's CPU time inside Agent.step(), less the time the inputs' poll spent in the
world (its ray casting is the robot's LiDAR, not the agent). Not counted: the CAN library's receiver thread
(frames in) and the board link (a LinkThread in real time; bench_host measures the link). The planner's
motor power predictor is an MLP of the profile's shape ([power_model] hidden_sizes) with seeded weights:
the deployed predictor's cost; its values are not a trained model's (the coordinator ranks the pairs with
the virtual Jetson's own rail model, a one-off cost at the start).
"""

from __future__ import annotations

import itertools
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "agent"))

from agent_rig import LockStepRig, open_hall, with_agent_keys

from pnav.agent.power_model import MOTOR_INPUTS, MlpMotorPowerModel, PowerModelConfig
from pnav.agent.runtime import Predictors
from pnav.profile import load_profile
from pnav_sim.jetson.export import ModelPowerPredictor

SIM_SECONDS = 20.0
# The agent's own glue (everything but the planner, the drives' control cycle and the recording, which have
# their own benchmarks) stays under 5 % of one core.
TARGET_REST_MS_PER_S = 50.0
RECORDS = (
    "power",
    "jetson",
    "jetson_clocks",
    "command",
    "drive_feedback",
    "scan",
    "odometry",
    "particles",
    "plan",
    "occupancy_map",
    "goals",
    "monitors",
    "decision",
    "event",
    "link_stats",
    "checkpoint",
)


def mlp_of_profile_shape(seed: int = 0) -> MlpMotorPowerModel:
    config = PowerModelConfig.from_profile(load_profile("donkey"))
    rng = np.random.default_rng(seed)
    sizes = [len(MOTOR_INPUTS), *config.hidden_sizes, 1]
    weights = tuple(rng.normal(0.0, 1.0 / np.sqrt(a), (a, b)) for a, b in itertools.pairwise(sizes))
    biases = tuple(np.zeros(b) for b in sizes[1:])
    return MlpMotorPowerModel(
        weights, biases, config.activation, np.zeros(len(MOTOR_INPUTS)), np.ones(len(MOTOR_INPUTS)), 10.0, 5.0
    )


class _Cpu:
    """Wraps a bound method, adding the main thread's CPU time each call takes to `seconds`."""

    def __init__(self, owner: Any, name: str) -> None:
        self.inner = getattr(owner, name)
        self.seconds = 0.0
        self.calls = 0
        setattr(owner, name, self)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        started = time.thread_time()
        try:
            return self.inner(*args, **kwargs)
        finally:
            self.seconds += time.thread_time() - started
            self.calls += 1


def _measure(policy: str) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="pnav-bench-agent-") as folder:
        tmp = Path(folder)
        profile = with_agent_keys(load_profile("donkey"), optional=["board"])
        rig = LockStepRig(profile, None, tmp=tmp, world=open_hall(), seed=7)
        try:
            inputs = rig.inputs()
            world = _Cpu(inputs, "poll")
            predictors = Predictors(mlp_of_profile_shape(), ModelPowerPredictor())
            agent = rig.agent(rig.options(policy, inputs=inputs, record=tmp / "bag", power_model=predictors))
            with agent:
                agent.step()  # the first step builds the planner from the map
                assert (
                    agent.planner is not None and agent.controller is not None and agent.recorder is not None
                )
                step = _Cpu(agent, "step")
                planner = _Cpu(agent.planner, "step")
                drives = _Cpu(agent.controller, "step")
                sinks = [_Cpu(sink, name) for sink in agent.recorder.sinks for name in RECORDS]
                start_s = rig.clock.now_s()
                agent.run(duration_s=SIM_SECONDS)
                simulated_s = rig.clock.now_s() - start_s
            if rig.record.max_wheel_rpm < 500.0 or step.calls < 0.9 * SIM_SECONDS / agent.config.period_s:
                raise RuntimeError(
                    f"bench agent ({policy}): {step.calls} steps, wheels at most "
                    f"{rig.record.max_wheel_rpm:.0f} RPM: the robot did not drive, nothing to measure"
                )
            recording = sum(sink.seconds for sink in sinks)
            own = step.seconds - world.seconds

            def per_s(seconds: float) -> float:
                return seconds / simulated_s * 1000.0

            return {
                "step_ms": own / step.calls * 1000.0,
                "per_s_ms": per_s(own),
                "planner_ms_per_s": per_s(planner.seconds),
                "drives_ms_per_s": per_s(drives.seconds),
                "recording_ms_per_s": per_s(recording),
                "rest_ms_per_s": per_s(own - planner.seconds - drives.seconds - recording),
                "planner_cycles": planner.calls,
                "steps": step.calls,
                "decisions": agent.status.decisions,
                "world_ms_per_s": per_s(world.seconds),
            }
        finally:
            rig.close()


def run() -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    for policy, label in (("pnav", "pNav"), ("udvfs", "SP+uDVFS")):
        figures = _measure(policy)
        results.append(
            {
                "name": f"agent CPU per step (mean), {label}",
                "value": figures["step_ms"],
                "unit": "ms",
                "note": f"{figures['steps']} steps of 20 ms, {figures['planner_cycles']} planner cycles, "
                f"{figures['decisions']} decisions in {SIM_SECONDS:g} s simulated (Donkey, open hall)",
            }
        )
        results.append(
            {
                "name": f"agent CPU per simulated second, {label}",
                "value": figures["per_s_ms"],
                "unit": "ms/s",
                "note": f"the world's LiDAR and particles, not counted: {figures['world_ms_per_s']:.0f} ms/s",
            }
        )
        for part, what in (
            ("planner", "the power-aware planner (DWA 20 x 5 x 20, costmaps)"),
            ("drives", "MotorController.step (4 RPDOs, feedback)"),
            ("recording", "the bag's records"),
        ):
            results.append(
                {
                    "name": f"  of which {part}, {label}",
                    "value": figures[f"{part}_ms_per_s"],
                    "unit": "ms/s",
                    "note": what,
                }
            )
        results.append(
            {
                "name": f"  of which the rest (monitors, coordinator, DVFS, inputs), {label}",
                "value": figures["rest_ms_per_s"],
                "unit": "ms/s",
                "target": f"<= {TARGET_REST_MS_PER_S:g}",
            }
        )
    return results


if __name__ == "__main__":
    for row in run():
        print(row)
