"""The virtual robot as its agent meets it: the Box2D world and body, its LiDAR and wheel odometry, Monte
Carlo localization playing AMCL, the camera and the detector, and the virtual Jetson they all run on.

    robot = VirtualRobot(RobotConfig(load_layout("turtlebot3"), load_profile("turtlebot_waffle"), seed=1))
    robot.start()                       # the map and the goals go out
    robot.step(motor_rpm)               # one world step; motor_rpm: what the drives turn (wheel order)
    SimRobotInputs(robot.channel)       # the agent's RobotInputs on it

Each step the world moves by the wheels' speeds; the sensors sample on their own schedules (LiDAR at its
rate, odometry at ODOMETRY_RATE_HZ, camera frames at the camera's rate, the detector back to back as its
period allows); the Jetson steps every JETSON_STEP_S with the task set the agent's settings imply. Every
output goes into the channel stamped with its data's time and held until it reaches the agent
(pnav_sim.robot.latency). The ground truth (true pose, MCL's estimate and the true TTC per scan, the
Jetson's clocks, rails and latencies, the loops) stays in `truth`, on this side of the channel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

import numpy as np

from pnav.agent.collision import CollisionConfig, CollisionPredictor
from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.profile import Profile
from pnav_sim.jetson import VirtualJetson
from pnav_sim.localization.mcl import MonteCarloLocalization
from pnav_sim.profiling import TEGRASTATS_EPOCH
from pnav_sim.robot.channel import RobotChannel
from pnav_sim.robot.detector import Detector
from pnav_sim.robot.events import CameraFrame, Detections, Goals, MapUpdate
from pnav_sim.robot.latency import ComputeLatency, StackSettings, task_set
from pnav_sim.world.layouts import Layout, Point, Pose
from pnav_sim.world.lidar import Scan
from pnav_sim.world.loop import mcl_for
from pnav_sim.world.mapfile import OccupancyGrid
from pnav_sim.world.world import World

ODOMETRY_RATE_HZ = 50.0
JETSON_STEP_S = 0.05
TEGRASTATS_INTERVAL_S = 0.1
# The operator's "2D pose estimate" at the start: AMCL's initial spread around the true start pose.
INITIAL_SPREAD_M = 0.2
INITIAL_SPREAD_RAD = 0.1
# A waypoint counts as reached (ground truth) when the true pose comes this close: the planner's goal
# tolerance plus what localization may be off by.
REACH_MARGIN_M = 0.1
# The first loop starts when the robot first moves this far.
MOVED_M = 0.01
EPSILON_S = 1e-9


def occupancy_map(grid: OccupancyGrid) -> OccupancyMap:
    """The world's grid as the agent receives a map (nav_msgs/OccupancyGrid cells: 100 occupied, 0 free)."""
    data = np.where(grid.occupied, 100, 0).astype(np.int8).reshape(-1)
    return OccupancyMap.from_int8(
        data, grid.width_cells, grid.height_cells, grid.resolution_m, grid.origin_x_m, grid.origin_y_m
    )


def laser_scan(scan: Scan, stamp_s: float) -> LaserScan:
    return LaserScan(
        stamp_s=stamp_s,
        angle_min_rad=scan.angle_min_rad,
        angle_increment_rad=scan.angle_increment_rad,
        ranges_m=scan.ranges_m,
        range_min_m=scan.range_min_m,
        range_max_m=scan.range_max_m,
    )


def loop_goals(waypoints: Sequence[Point], start: Pose, tolerance_m: float) -> tuple[Point, ...]:
    """The waypoints in the order the robot drives them: a loop that starts where the robot stands starts
    with its second waypoint and ends back at the first."""
    if len(waypoints) < 2:
        raise PnavError(f"a loop of {len(waypoints)} waypoint(s)", "give at least two waypoints")
    first = waypoints[0]
    if math.hypot(first[0] - start[0], first[1] - start[1]) <= tolerance_m:
        return (*waypoints[1:], first)
    return tuple(waypoints)


@dataclass(frozen=True)
class ScanTruth:
    """At one scan: the true pose, MCL's estimate (None before its first update) and the true TTC (the
    agent's own definitions on a noise-free scan and the body's true twist; inf: none within the horizon)."""

    stamp_s: float
    true_pose: Pose
    estimate: Pose | None
    ttc_s: float
    ttc_window_s: float


@dataclass(frozen=True)
class JetsonTruth:
    """One Jetson step: clocks, rails and the task latencies it produced."""

    stamp_s: float
    cpu_mhz: float
    gpu_mhz: float
    rails_mw: dict[str, float]
    latencies_ms: dict[str, float]


@dataclass
class LoopTruth:
    index: int
    start_s: float
    finish_s: float | None = None
    reached_s: list[float] = field(default_factory=list)


@dataclass
class RobotTruth:
    scans: list[ScanTruth] = field(default_factory=list)
    jetson: list[JetsonTruth] = field(default_factory=list)
    loops: list[LoopTruth] = field(default_factory=list)


@dataclass(frozen=True)
class RobotConfig:
    layout: Layout
    profile: Profile
    seed: int = 0
    people: int | None = None
    waypoints: tuple[Point, ...] | None = None  # None: the layout's loop
    start_pose: Pose | None = None  # None: the layout's
    jetson_root: Path | None = None  # None: a private temporary sysfs tree


class LoopTracker:
    """Loops as the ground truth sees them: waypoints reached by the true pose, in order."""

    def __init__(self, goals: tuple[Point, ...], tolerance_m: float) -> None:
        self.goals = goals
        self.tolerance_m = tolerance_m
        self.loops: list[LoopTruth] = []
        self._next = 0

    def update(self, now_s: float, xy: tuple[float, float], moved_m: float) -> None:
        if not self.loops:
            if moved_m < MOVED_M:
                return
            self.loops.append(LoopTruth(0, now_s))
        goal = self.goals[self._next]
        if math.hypot(goal[0] - xy[0], goal[1] - xy[1]) > self.tolerance_m:
            return
        loop = self.loops[-1]
        loop.reached_s.append(now_s)
        self._next += 1
        if self._next == len(self.goals):
            loop.finish_s = now_s
            self._next = 0
            self.loops.append(LoopTruth(loop.index + 1, now_s))

    @property
    def completed(self) -> int:
        return sum(1 for loop in self.loops if loop.finish_s is not None)


class VirtualRobot:
    def __init__(self, config: RobotConfig) -> None:
        self.config = config
        profile = config.profile
        streams = np.random.SeedSequence(config.seed).spawn(3)
        self.world = World(
            config.layout, profile, seed=config.seed, people=config.people, start_pose=config.start_pose
        )
        world = self.world
        controller_hz = profile.section("planner").get_float("controller_frequency_hz", 20.0)
        tolerance_m = profile.section("planner").get_float("xy_goal_tolerance_m", 0.2)
        settings = StackSettings(controller_frequency_hz=controller_hz)
        self.channel = RobotChannel(world.lidar.beams, settings)
        self._applied = settings
        mcl_seed = int(np.random.default_rng(streams[0]).integers(0, 2**31))
        self.mcl: MonteCarloLocalization = mcl_for(
            world, max_particles=settings.max_particles, beams=settings.amcl_beams, seed=mcl_seed
        )
        self.mcl.initialise_gaussian(world.true_pose, INITIAL_SPREAD_M, INITIAL_SPREAD_RAD)
        self.detector = Detector(world.camera, config.layout.segments, np.random.default_rng(streams[1]))
        jetson_seed = int(np.random.default_rng(streams[2]).integers(0, 2**31))
        self.jetson = VirtualJetson(
            profile.section("jetson", required=False), seed=jetson_seed, sysfs_root=config.jetson_root
        )
        self._base_tasks = self.jetson.tasks
        self.latency = ComputeLatency(self.jetson)
        self.collision = CollisionPredictor(CollisionConfig.from_profile(profile))
        waypoints = config.waypoints if config.waypoints is not None else config.layout.waypoints
        self.goals = loop_goals(waypoints, world.true_pose, tolerance_m)
        self.loop_tracker = LoopTracker(self.goals, tolerance_m + REACH_MARGIN_M)
        self.truth = RobotTruth(loops=self.loop_tracker.loops)
        self.lidar_on = True
        self.camera_on = True
        self.tegrastats_lines: list[tuple[float, str]] = []  # (stamp_s, line) not yet taken by the rig
        step_s = world.step_s
        self._next_scan_s = 1.0 / world.lidar.rate_hz
        self._next_odometry_s = 0.0
        self._next_frame_s = 0.0
        self._next_detection_s = 0.0
        self._next_jetson_s = JETSON_STEP_S
        self._next_tegrastats_s = 0.0
        self._last_jetson_s = 0.0
        self._last_frame: tuple[float, Pose, np.ndarray] | None = None
        self._step_s = step_s
        self._steps = 0
        self._jetson_step(0.0)

    # -- time ---------------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time: whole world steps since the start (no rounding drift)."""
        return self._steps * self._step_s

    @property
    def step_s(self) -> float:
        return self._step_s

    def start(self) -> None:
        """The map, AMCL's initial particles (the operator's pose estimate) and the goals go out at once, as
        map_server, AMCL and the mission do when a robot starts."""
        now = self.time_s
        self.channel.put(now, MapUpdate(now, occupancy_map(self.config.layout.grid)))
        self.channel.put(now, self._cloud(now))
        self.channel.put(now, Goals(now, tuple(Pose2D(x, y, 0.0) for x, y in self.goals), loop=True))

    def _cloud(self, now: float) -> ParticleCloud:
        particles = self.mcl.particles
        return ParticleCloud(
            now,
            particles[:, 0].copy(),
            particles[:, 1].copy(),
            particles[:, 2].copy(),
            self.mcl.weights.copy(),
        )

    def set_power(self, *, lidar: bool, camera: bool) -> None:
        """Whether the LiDAR and the camera are powered (their relays): unpowered they produce nothing."""
        self.lidar_on = lidar
        self.camera_on = camera

    def step(self, motor_rpm: Sequence[float]) -> None:
        """One world step with the wheels at motor_rpm (motor shaft RPM, forward positive, the kinematics'
        wheel order), then every sensor and task that is due."""
        world = self.world
        world.set_motor_rpm(motor_rpm)
        world.step()
        self._steps += 1
        now = self.time_s
        self._apply_settings()
        if now >= self._next_jetson_s - EPSILON_S:
            self._next_jetson_s += JETSON_STEP_S
            self._jetson_step(now)
        if now >= self._next_tegrastats_s - EPSILON_S:
            self._next_tegrastats_s += TEGRASTATS_INTERVAL_S
            stamp = TEGRASTATS_EPOCH + timedelta(seconds=round(now, 6))
            self.tegrastats_lines.append((now, self.jetson.tegrastats_line(stamp)))
        if now >= self._next_odometry_s - EPSILON_S:
            self._next_odometry_s += 1.0 / ODOMETRY_RATE_HZ
            self._odometry(now)
        if now >= self._next_scan_s - EPSILON_S:
            self._next_scan_s += 1.0 / world.lidar.rate_hz
            if self.lidar_on:
                self._scan(now)
        if now >= self._next_frame_s - EPSILON_S:
            self._next_frame_s += 1.0 / world.camera.rate_hz
            if self.camera_on:
                self._frame(now)
        if now >= self._next_detection_s - EPSILON_S:
            self._detect(now)
        x, y, _ = world.true_pose
        self.loop_tracker.update(now, (x, y), world.true_distance_m)

    # -- parts --------------------------------------------------------------------------------------
    def _apply_settings(self) -> None:
        settings = self.channel.settings
        if settings == self._applied:
            return
        if settings.max_particles != self._applied.max_particles:
            self.mcl.set_max_particles(settings.max_particles)
        if settings.amcl_beams != self._applied.amcl_beams:
            self.mcl.set_beams(settings.amcl_beams)
        self._applied = settings

    def _jetson_step(self, now: float) -> None:
        tasks = task_set(
            self._applied,
            lidar_rate_hz=self.world.lidar.rate_hz,
            lidar_on=self.lidar_on,
            camera_on=self.camera_on,
            base=self._base_tasks,
        )
        state = self.jetson.step(now - self._last_jetson_s, tasks)
        self._last_jetson_s = now
        self.truth.jetson.append(
            JetsonTruth(
                now, self.jetson.cpu_mhz, state.gpu_mhz, dict(state.rails_mw), dict(state.latencies_ms)
            )
        )

    def _odometry(self, now: float) -> None:
        world = self.world
        twist = world.kinematics.twist(world.wheel_rad_s)
        self.channel.put(now, Odometry(now, Pose2D(*world.odometry.pose), twist))

    def true_twist(self) -> Twist:
        """The body's velocity in its own frame, as Box2D moves it (slip included)."""
        body = self.world.robot
        yaw = float(body.angle)
        vx, vy = float(body.linearVelocity[0]), float(body.linearVelocity[1])
        return Twist(
            vx * math.cos(yaw) + vy * math.sin(yaw),
            -vx * math.sin(yaw) + vy * math.cos(yaw),
            float(body.angularVelocity),
        )

    def _scan(self, now: float) -> None:
        world = self.world
        scan = world.scan()
        odom = world.odometry.pose
        if self.mcl.update(odom, scan):
            self.channel.put(now + self.latency.delay_s("particles"), self._cloud(now))
        self.channel.put(now + self.latency.delay_s("scan"), laser_scan(scan, now))
        truth = world.true_pose
        exact = self.collision.update(laser_scan(world.scan(noise=False), now), self.true_twist())
        estimate = self.mcl.estimate(odom).pose if self.mcl.updates else None
        self.truth.scans.append(ScanTruth(now, truth, estimate, exact.ttc_s, exact.ttc_window_s))

    def _frame(self, now: float) -> None:
        self._last_frame = (now, self.world.camera_pose(), self.world.people_circles())
        self.channel.put(now, CameraFrame(now))

    def _detect(self, now: float) -> None:
        """YOLO takes the newest frame, runs for its latency and starts again after its period."""
        period_s = self.latency.detector_period_s()
        if not math.isfinite(period_s) or self._last_frame is None or not self.camera_on:
            self._next_detection_s = now + self._step_s
            return
        self._next_detection_s = now + period_s
        frame_s, camera_pose, people = self._last_frame
        found = self.detector.detect(camera_pose, people)
        self.channel.put(now + self.latency.delay_s("detections"), Detections(frame_s, found))

    # -- fault knobs on the world -------------------------------------------------------------------
    def person_ahead(self, distance_m: float) -> tuple[float, float]:
        """Where a point distance_m straight ahead of the robot is now."""
        x, y, yaw = self.world.true_pose
        return (x + distance_m * math.cos(yaw), y + distance_m * math.sin(yaw))

    def close(self) -> None:
        self.jetson.close()
