"""What the planner tests share: the sim's map and scans in the agent's types, the sim's motor physics as the
planner's motor power predictor, and a lock-step loop driving the virtual robot with the planner.

The motor power predictor here is pnav_sim.motor_model.DriveTrainModel (the physics the MLP of
pnav.agent learns from), wrapped in the MotorPowerPredictor interface: a real model, not a stand-in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pnav.agent.planner import OccupancyMap, PlannerOutput, PlannerStatus, PowerAwarePlanner
from pnav.agent.planner.costmap import LocalCostmap
from pnav.agent.planner.path import PathTrack
from pnav.agent.types import FloatArray, LaserScan
from pnav.geometry import Pose2D, Twist
from pnav_sim.motor_model import DriveTrainModel
from pnav_sim.world import Layout, World
from pnav_sim.world.lidar import Scan
from pnav_sim.world.mapfile import OccupancyGrid


def occupancy_map_of(grid: OccupancyGrid) -> OccupancyMap:
    """The sim's grid as the agent receives a map: OccupancyGrid int8 cells (100 occupied, 0 free)."""
    data = np.where(grid.occupied, 100, 0).astype(np.int8).reshape(-1)
    return OccupancyMap.from_int8(
        data, grid.width_cells, grid.height_cells, grid.resolution_m, grid.origin_x_m, grid.origin_y_m
    )


def laser_scan_of(scan: Scan) -> LaserScan:
    return LaserScan(
        stamp_s=scan.timestamp_s,
        angle_min_rad=scan.angle_min_rad,
        angle_increment_rad=scan.angle_increment_rad,
        ranges_m=scan.ranges_m,
        range_min_m=scan.range_min_m,
        range_max_m=scan.range_max_m,
    )


def pose_of(world: World) -> Pose2D:
    return Pose2D(*world.true_pose)


class DriveTrainPowerPredictor:
    """MotorPowerPredictor over the sim's drive-train physics: the motors' electrical power at each command,
    accelerating from the feedback twist to it over one control period."""

    def __init__(self, model: DriveTrainModel, period_s: float) -> None:
        self.model = model
        self.period_s = period_s
        self.calls = 0

    def predict_w(self, commands: FloatArray, previous: FloatArray, feedback: FloatArray) -> FloatArray:
        self.calls += 1
        kinematics = self.model.kinematics
        start = np.asarray(
            kinematics.twist_to_motor_rpm(Twist(*(float(value) for value in np.ravel(feedback)[:3])))
        )
        power = np.empty(len(commands))
        for index, (vx, vy, wz) in enumerate(np.asarray(commands, dtype=np.float64).tolist()):
            rpm = np.asarray(kinematics.twist_to_motor_rpm(Twist(vx, vy, wz)))
            accel = (rpm - start) / self.period_s
            power[index] = sum(state.power_w for state in self.model.motors(rpm.tolist(), accel.tolist()))
        return power


@dataclass
class DriveLog:
    outputs: list[PlannerOutput] = field(default_factory=list)
    poses: list[Pose2D] = field(default_factory=list)
    reached: list[float] = field(default_factory=list)  # simulated time each goal was reached
    motor_energy_j: float = 0.0
    failed_reason: str = ""

    @property
    def statuses(self) -> set[PlannerStatus]:
        return {output.status for output in self.outputs}


def drive(
    world: World,
    planner: PowerAwarePlanner,
    goals: list[Pose2D],
    *,
    max_seconds: float,
    power_model: DriveTrainModel | None = None,
    on_output: Callable[[World, PlannerOutput], None] | None = None,
) -> DriveLog:
    """Drives the robot to each goal in turn, lock-step: the planner runs at its controller frequency, the
    LiDAR scans at its rate, the world steps in between. Stops at the last goal, a failure or max_seconds
    of simulated time. The true pose stands in for the localization (the planner is under test, not MCL).
    power_model, when given, integrates the motors' power at the commanded wheel speeds; on_output sees the
    world and each cycle's output (a test changes the world there: someone leaves)."""
    log = DriveLog()
    scan: LaserScan | None = None
    scan_period_s = 1.0 / world.lidar.rate_hz
    next_scan_s = 0.0
    next_cycle_s = 0.0
    goal_index = 0
    planner.set_goal(world.time_s, goals[0])
    max_steps = math.ceil(max_seconds / world.step_s)
    for _ in range(max_steps):
        now = world.time_s
        if now >= next_scan_s - 1e-9:
            scan = laser_scan_of(world.scan())
            next_scan_s += scan_period_s
        if now >= next_cycle_s - 1e-9:
            next_cycle_s += planner.settings.period_s
            twist = world.kinematics.twist(world.wheel_rad_s)
            output = planner.step(now, pose_of(world), twist, scan)
            log.outputs.append(output)
            log.poses.append(pose_of(world))
            if on_output is not None:
                on_output(world, output)
            if output.status is PlannerStatus.GOAL_REACHED:
                log.reached.append(now)
                goal_index += 1
                if goal_index == len(goals):
                    break
                planner.set_goal(now, goals[goal_index])
                output = planner.step(now, pose_of(world), twist, scan)
            if output.status is PlannerStatus.FAILED:
                log.failed_reason = output.reason
                break
            world.set_wheel_speeds(world.kinematics.wheel_speeds(output.command.twist))
        if power_model is not None:
            motor_rpm = world.kinematics.motor_rpm(world.wheel_rad_s)
            log.motor_energy_j += power_model.total_power_w(motor_rpm) * world.step_s
        world.step()
    return log


@dataclass
class Scene:
    """One DWA decision's inputs from the virtual world: the robot's pose, the local costmap built from
    its LiDAR scan, and a straight plan to a goal."""

    world: World
    pose: Pose2D
    costmap: LocalCostmap
    track: PathTrack


def scene(world: World, goal_xy: tuple[float, float], size_m: float = 4.0, cap_m: float = 1.0) -> Scene:
    pose = pose_of(world)
    costmap = LocalCostmap(size_m, 0.05, cap_m)
    costmap.update(laser_scan_of(world.scan()), Pose2D(*world.lidar_pose()), pose.x_m, pose.y_m)
    points = np.linspace(0.0, 1.0, 50)
    track = PathTrack.from_points(
        pose.x_m + points * (goal_xy[0] - pose.x_m), pose.y_m + points * (goal_xy[1] - pose.y_m)
    )
    return Scene(world, pose, costmap, track)


def distance_to_walls_m(layout: Layout, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
    """Exact distance from points to the layout's wall segments (the physics' geometry, not a grid)."""
    ax, ay, bx, by = (column[None, :] for column in layout.segments.T)
    px, py = np.ravel(x_m)[:, None], np.ravel(y_m)[:, None]
    ex, ey = bx - ax, by - ay
    t = np.clip(((px - ax) * ex + (py - ay) * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0.0, 1.0)
    distance: FloatArray = np.hypot(ax + t * ex - px, ay + t * ey - py).min(axis=1)
    return distance.reshape(np.shape(x_m))
