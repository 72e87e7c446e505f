"""Drive a waypoint loop in a world, lock-step: the world steps at its fixed step, the LiDAR scans at its
rate, Monte Carlo localization updates on each scan, and the controller steers by the MCL estimate (or by
the ground truth without localization). The summary is deterministic for a given seed."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.localization.mcl import MclConfig, MonteCarloLocalization, amcl_alphas, compose, pose_error
from pnav_sim.world.controller import WaypointController
from pnav_sim.world.layouts import Layout, Pose
from pnav_sim.world.lidar import Scan
from pnav_sim.world.recording import RunRecorder
from pnav_sim.world.world import World

MAX_SECONDS = 3600.0


@dataclass
class LoopResult:
    summary: dict[str, Any]
    trajectory: list[Pose] = field(default_factory=list)  # true pose at each scan
    scan_times_s: list[float] = field(default_factory=list)
    estimates: list[Pose] = field(default_factory=list)
    world: World | None = None
    mcl: MonteCarloLocalization | None = None


def mcl_for(world: World, *, max_particles: int, beams: int, seed: int) -> MonteCarloLocalization:
    config = MclConfig(
        max_particles=max_particles,
        beams=beams,
        range_max_m=world.lidar.range_max_m,
        laser_x_m=world.lidar.mount_x_m,
        odom_model="diff" if world.kinematics.kind == "differential" else "omni",
        alphas=amcl_alphas(world.profile),
        update_min_d_m=0.1,
        update_min_a_rad=0.1,
    )
    return MonteCarloLocalization(world.layout.grid, config, seed=seed)


def run_loop(
    layout: Layout,
    profile: Profile,
    *,
    seconds: float,
    seed: int = 0,
    people: int | None = None,
    localize: bool = True,
    max_particles: int = 500,
    beams: int = 60,
    record: str | Path | None = None,
) -> LoopResult:
    if not 0 < seconds <= MAX_SECONDS:
        raise PnavError(f"--seconds {seconds} is out of range", f"use 0 < seconds <= {MAX_SECONDS:g}")
    if len(layout.waypoints) < 2:
        raise PnavError(
            f"world {layout.name} has no waypoint loop",
            "use a built-in world (turtlebot3, office, warehouse)",
        )
    world = World(layout, profile, seed=seed, people=people)
    controller = WaypointController(world.kinematics, layout.waypoints)
    mcl: MonteCarloLocalization | None = None
    start_pose = world.true_pose
    if localize:
        mcl = mcl_for(world, max_particles=max_particles, beams=beams, seed=seed)
        mcl.initialise_gaussian(start_pose, 0.2, 0.1)  # an operator's "2D pose estimate"
    meter = JetsonMeter(
        profile,
        seed=seed,
        particles=max_particles if localize else None,
        beams=beams,
        scan_hz=world.lidar.rate_hz,
    )
    recorder: RunRecorder | None = None
    scan_period_s = 1.0 / world.lidar.rate_hz
    next_scan_s = scan_period_s
    last_scan_s = 0.0
    total_steps = round(seconds / world.step_s)
    result = LoopResult({}, world=world, mcl=mcl)
    position_errors: list[float] = []
    yaw_errors: list[float] = []
    steer_pose = start_pose
    last_scan: Scan | None = None
    try:
        recorder = RunRecorder(record, layout) if record is not None else None
        for _ in range(total_steps):
            world.set_wheel_speeds(controller.command(steer_pose, last_scan))
            world.step()
            steer_pose = mcl.estimate(world.odometry.pose).pose if mcl is not None else world.true_pose
            # Scans on the sensor's own schedule (any rate, each at the first step at or after it is due).
            if world.time_s < next_scan_s - 1e-9:
                continue
            next_scan_s += scan_period_s
            scan = world.scan()
            last_scan = scan
            result.scan_times_s.append(scan.timestamp_s)
            meter.step(scan.timestamp_s - last_scan_s)
            last_scan_s = scan.timestamp_s
            truth = world.true_pose
            result.trajectory.append(truth)
            estimate: Pose | None = None
            if mcl is not None:
                mcl.update(world.odometry.pose, scan)
                estimate = mcl.estimate(world.odometry.pose).pose
                result.estimates.append(estimate)
                position_error_m, yaw_error_rad = pose_error(estimate, truth)
                position_errors.append(position_error_m)
                yaw_errors.append(yaw_error_rad)
            if recorder is not None:
                recorder.log(
                    world.time_s,
                    truth,
                    scan,
                    world.people_circles(),
                    mcl.particles if mcl is not None else None,
                    estimate,
                )
        result.summary = _summary(
            world, controller, start_pose, seconds, seed, position_errors, yaw_errors, mcl
        )
        result.summary["lidar"] = {"rate_hz": world.lidar.rate_hz, "scans": len(result.scan_times_s)}
        result.summary["jetson"] = meter.summary()
    finally:
        if recorder is not None:
            recorder.close()
        meter.close()
    if recorder is not None:
        result.summary["recording"] = {"path": str(recorder.path), "frames": recorder.frames}
    return result


def _summary(
    world: World,
    controller: WaypointController,
    start_pose: Pose,
    seconds: float,
    seed: int,
    position_errors: list[float],
    yaw_errors: list[float],
    mcl: MonteCarloLocalization | None,
) -> dict[str, Any]:
    truth = world.true_pose
    odom_in_world = compose(start_pose, world.odometry.pose)
    drift_m, drift_rad = pose_error(odom_in_world, truth)
    summary: dict[str, Any] = {
        "world": world.layout.name,
        "robot": world.kinematics.kind,
        "seed": seed,
        "seconds": seconds,
        "steps": world.steps,
        "step_s": world.step_s,
        "people": int(world.people_circles().shape[0]),
        "distance_m": round(world.true_distance_m, 4),
        "odometry_distance_m": round(world.odometry.distance_m, 4),
        "mean_speed_m_s": round(world.true_distance_m / seconds, 4),
        "waypoints_reached": controller.reached,
        "loops": controller.loops,
        "final_pose": [round(value, 4) for value in truth],
        "odometry_drift": {"position_m": round(drift_m, 4), "yaw_rad": round(drift_rad, 4)},
        "wall_contact_s": round(world.wall_contact_steps * world.step_s, 3),
        "person_contact_s": round(world.person_contact_steps * world.step_s, 3),
    }
    if mcl is not None and position_errors:
        summary["localization"] = {
            "max_particles": mcl.max_particles,
            "beams": mcl.beams,
            "updates": mcl.updates,
            "position_error_mean_m": round(sum(position_errors) / len(position_errors), 4),
            "position_error_max_m": round(max(position_errors), 4),
            "yaw_error_mean_rad": round(sum(yaw_errors) / len(yaw_errors), 4),
            "yaw_error_max_rad": round(max(yaw_errors), 4),
            "confidence": round(min(mcl.estimate().confidence, 1e9), 2),
        }
    return summary


class JetsonMeter:
    """The virtual Jetson stepped in lock-step with the world under the navigation + detection load, with
    this run's AMCL settings; its default governors choose the clocks."""

    def __init__(self, profile: Profile, *, seed: int, particles: int | None, beams: int, scan_hz: float):
        """particles None: no localization runs (the robot steers by the ground truth), so no AMCL load."""
        from pnav_sim.jetson import VirtualJetson

        self.jetson = VirtualJetson(profile.section("jetson", required=False), seed=seed)
        if particles is None:
            self.tasks = replace(self.jetson.tasks, amcl_rate_hz=0.0)
        else:
            self.tasks = replace(
                self.jetson.tasks, amcl_rate_hz=scan_hz, amcl_particles=particles, amcl_beams=beams
            )
        self.amcl_latency_ms: list[float] = []

    def step(self, dt_s: float) -> None:
        self.jetson.step(dt_s, self.tasks)
        self.amcl_latency_ms.append(self.jetson.task_latency_ms("amcl"))

    def summary(self) -> dict[str, Any]:
        rails_mw = self.jetson.average_rail_power_mw()
        power_w = sum(rails_mw.values()) / 1000.0
        latencies = self.amcl_latency_ms or [self.jetson.mean_task_latency_ms("amcl")]
        summary: dict[str, Any] = {
            "cpu_mhz": self.jetson.cpu_mhz,
            "gpu_mhz": self.jetson.gpu_mhz,
            "rails_w": {name: round(mw / 1000.0, 3) for name, mw in rails_mw.items()},
            "power_w": round(power_w, 3),
            "energy_j": round(power_w * self.jetson.time_s, 2),
        }
        if self.tasks.amcl_rate_hz > 0.0:
            summary["amcl_latency_mean_ms"] = round(sum(latencies) / len(latencies), 3)
        return summary

    def close(self) -> None:
        self.jetson.close()
