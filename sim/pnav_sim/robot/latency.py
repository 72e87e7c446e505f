"""The compute-latency model of the virtual robot: what runs on its Jetson, and how late each output of
its stack reaches the agent at the clocks the Jetson runs.

The robot's software (the paper's ROS stack: AMCL, the local costmap, the detector) runs on the virtual
Jetson. Each output is stamped with the time of the data it comes from (a ROS header stamp) and reaches the
agent that task's latency later, the latency the virtual Jetson gives at its current clocks and load
(jittered, seeded): low clocks make the outputs late in simulated time.

- particle clouds: AMCL's update of the scan (task `amcl`);
- scans: as the local costmap holds them, after its update (task `costmap`): the planner's costmap and the
  collision predictor see an obstacle that much after the LiDAR did;
- detections: YOLO's run on a camera frame (task `detector`); the detector's period follows yolo_wait.
The local planner's latency (task `planner`) is the agent's own planner, which runs in the agent: the rig
records it as ground truth and loads the Jetson with it, but adds no delay to the agent's commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from pnav.errors import PnavError
from pnav_sim.jetson import TaskSet, VirtualJetson
from pnav_sim.localization.mcl import MAX_PARTICLES, MIN_PARTICLES
from pnav_sim.robot.events import NavigationSettings

OUTPUT_TASKS = {"particles": "amcl", "scan": "costmap", "detections": "detector"}
# The navigation stack's knobs (TurtleBot3's AMCL launch file: 3000 particles, 180 beams; YOLO back to
# back) until the agent sets them.
DEFAULT_MAX_PARTICLES = 3000
DEFAULT_AMCL_BEAMS = 180
DEFAULT_YOLO_WAIT_MS = 0.0
MAX_YOLO_WAIT_MS = 10000.0
MAX_CONTROLLER_FREQUENCY_HZ = 100.0


@dataclass(frozen=True)
class StackSettings:
    """What the robot's stack runs with now (NavigationSettings with every value filled in)."""

    max_particles: int = DEFAULT_MAX_PARTICLES
    amcl_beams: int = DEFAULT_AMCL_BEAMS
    yolo_wait_ms: float = DEFAULT_YOLO_WAIT_MS
    controller_frequency_hz: float = 20.0

    def merged(self, settings: NavigationSettings, lidar_beams: int) -> StackSettings:
        """The given settings where they fit this robot; PnavError naming the first value out of its range
        (then nothing is applied)."""
        merged = replace(
            self,
            max_particles=settings.max_particles,
            amcl_beams=settings.amcl_beams,
            yolo_wait_ms=float(settings.yolo_wait_ms),
            controller_frequency_hz=float(settings.controller_frequency_hz),
        )
        checks: list[tuple[str, float, float, float]] = [
            ("max_particles", merged.max_particles, MIN_PARTICLES, MAX_PARTICLES),
            ("amcl_beams", merged.amcl_beams, 1, lidar_beams),
            ("yolo_wait_ms", merged.yolo_wait_ms, 0.0, MAX_YOLO_WAIT_MS),
            ("controller_frequency_hz", merged.controller_frequency_hz, 1.0, MAX_CONTROLLER_FREQUENCY_HZ),
        ]
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise PnavError(
                    f"navigation setting {name} = {value!r} is out of range",
                    f"use {low:g}..{high:g} (the robot's localization, detector and LiDAR take no more)",
                )
        return merged


def task_set(
    settings: StackSettings,
    *,
    lidar_rate_hz: float,
    lidar_on: bool,
    camera_on: bool,
    base: TaskSet,
) -> TaskSet:
    """The Jetson's task set for these settings: AMCL and the costmap run on every scan while the LiDAR is
    powered, the detector while the camera is."""
    scan_hz = lidar_rate_hz if lidar_on else 0.0
    return replace(
        base,
        amcl_rate_hz=scan_hz,
        amcl_particles=settings.max_particles,
        amcl_beams=settings.amcl_beams,
        costmap_rate_hz=scan_hz,
        controller_frequency_hz=settings.controller_frequency_hz,
        detector_rate_hz=base.detector_rate_hz if camera_on else 0.0,
        yolo_wait_ms=settings.yolo_wait_ms,
    )


class ComputeLatency:
    """How late each output reaches the agent, from the virtual Jetson's task latencies now."""

    def __init__(self, jetson: VirtualJetson) -> None:
        self.jetson = jetson

    def delay_s(self, output: str) -> float:
        task = OUTPUT_TASKS.get(output)
        if task is None:
            raise KeyError(f"unknown output {output!r}; use one of {', '.join(OUTPUT_TASKS)}")
        return self.jetson.task_latency_ms(task) / 1000.0

    def detector_period_s(self) -> float:
        """The detector's period at the clocks and yolo_wait now (inf while it does not run)."""
        rate_hz = self.jetson.load.tasks["detector"].rate_hz
        return 1.0 / rate_hz if rate_hz > 0.0 else math.inf

    def latencies_ms(self) -> dict[str, float]:
        """Every task's latest latency (ms), as the virtual Jetson produced it."""
        return {
            task: self.jetson.task_latency_ms(task) for task in ("amcl", "costmap", "planner", "detector")
        }
