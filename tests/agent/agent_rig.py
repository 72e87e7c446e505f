"""What the agent's lock-step tests share: one simulated time line through real parts, and a robot stack.

- The real firmware in simavr behind its pty (pnav_hil.VirtualBoard), its motor rail fed with the drives'
  bus current and its compute rail with the virtual Jetson's power; relays cut their rail.
- The virtual CiA 402 drives on a python-can `virtual` bus (pnav_sim.drives: DriveBank), which the agent's
  MotorController drives through canopen exactly as on the robot.
- The virtual Jetson (pnav_sim.jetson.VirtualJetson): the agent's DVFS backend writes its sysfs tree
  (`virtual:ROOT`), its tegrastats lines reach the agent's tegrastats-stream source in-process.
- A Box2D world (pnav_sim.world.World) whose wheels turn at the drives' speeds.
- WorldInputs, the agent's RobotInputs: the robot's stack on that world (LiDAR scans at the profile's
  rate, camera frames, the map and a waypoint loop, and an AMCL stand-in: a particle cloud drawn around the
  body's pose with a seeded spread). It is the test's stand-in for the rig's localization and sensors
  (pnav rig builds the full one); the agent reads only what it hands over.

RigClock is the one clock: sleeping advances, tick by tick, the board (in step with the agent's link, as
pnav_hil.lockstep.BoardLockStepClock does), the drives (after the CAN bus settled, as
pnav_sim.drives.lockstep.DriveLockStepClock does), the world and the Jetson. A run is deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from planner_sim import laser_scan_of, occupancy_map_of

from pnav.agent.inputs import (
    CameraFrame,
    Goals,
    InputEvent,
    MapUpdate,
    NavigationSettings,
    RobotInputs,
)
from pnav.agent.runtime import Agent, AgentOptions, Predictors
from pnav.agent.types import Odometry, ParticleCloud
from pnav.geometry import Pose2D, Twist
from pnav.jetson.stream import TegrastatsStream
from pnav.link.board import Board
from pnav.profile import Profile, load_profile
from pnav_hil.board import VirtualBoard
from pnav_hil.lockstep import BoardLockStepClock
from pnav_sim.drives.lockstep import settle
from pnav_sim.drives.rig import VirtualDriveRig
from pnav_sim.jetson import VirtualJetson
from pnav_sim.jetson.export import ModelPowerPredictor
from pnav_sim.motor_model import DriveTrainModel
from pnav_sim.world import World
from pnav_sim.world.layouts import Layout, box_walls, from_rects, load_layout

TICK_S = 0.005
TEGRASTATS_INTERVAL_MS = 100
RAIL_PERIOD_S = 0.01
JETSON_STEP_S = 0.02
COMPUTE_RAIL_V = 19.5
TEGRASTATS_EPOCH = datetime(2026, 1, 1, 12, 0, 0)


def open_hall() -> Layout:
    """A 30 m x 30 m empty hall: walls far beyond the TTC's horizon, so the coordinator may save power
    (in the office's 2.3 m corridors the window TTC of Donkey stays near 1.7 s and keeps it performing)."""
    return from_rects(
        "hall",
        box_walls(0.0, 0.0, 30.0, 30.0),
        start_pose=(5.0, 15.0, 0.0),
        waypoints=((5.0, 15.0), (25.0, 15.0)),
    )


def with_agent_keys(profile: Profile, **keys: Any) -> Profile:
    """The profile with some [agent] keys changed (e.g. optional parts), as a robot's own copy would have."""
    raw = dict(profile.raw)
    raw["agent"] = {**dict(raw.get("agent", {})), **keys}
    return Profile(profile.path, raw)


class RigClock:
    """A pnav Clock whose sleep advances every simulated part of the LockStepRig, tick by tick."""

    def __init__(self, rig: LockStepRig, tick_s: float = TICK_S) -> None:
        self.rig = rig
        self.tick_s = tick_s
        self._now_s = 0.0
        self._carry_s = 0.0
        self.ticks = 0

    def now_s(self) -> float:
        return self._now_s

    def sleep_s(self, duration_s: float) -> None:
        if duration_s <= 0:
            duration_s = self.tick_s  # a busy-wait on this clock must still make progress
        self._carry_s += duration_s
        while self._carry_s >= self.tick_s - 1e-12:
            self._carry_s -= self.tick_s
            self.rig.tick(self.tick_s)
            self.ticks += 1
            self._now_s = self.ticks * self.tick_s  # no drift: time is a whole number of ticks


class WorldInputs(RobotInputs):
    """The robot's stack on the world: what a ROS robot's LiDAR driver, camera, map server, AMCL and a
    waypoint script would publish. `applied` keeps every NavigationSettings the agent handed over."""

    name = "world"

    def __init__(
        self,
        world: World,
        *,
        seed: int,
        goals: tuple[Pose2D, ...],
        loop: bool = True,
        particles: int = 200,
        particle_spread_m: float = 0.03,
        particle_rate_hz: float = 2.0,
        camera_rate_hz: float = 10.0,
        odometry_rate_hz: float | None = None,
    ) -> None:
        self.world = world
        self.goals = goals
        self.loop = loop
        self.particles = particles
        self.particle_spread_m = particle_spread_m
        self.rng = np.random.default_rng(seed)
        self.periods_s = {
            "scan": 1.0 / world.lidar.rate_hz,
            "camera": 1.0 / camera_rate_hz,
            "particles": 1.0 / particle_rate_hz,
        }
        if odometry_rate_hz is not None:
            self.periods_s["odometry"] = 1.0 / odometry_rate_hz
        self.due_s: dict[str, float] = {}
        self.applied: list[NavigationSettings] = []
        self.opened = False
        self.closed = False
        self.scans = 0

    def open(self) -> None:
        self.opened = True

    def poll(self, now_s: float) -> list[InputEvent]:
        events: list[InputEvent] = []
        if not self.due_s:
            self.due_s = dict.fromkeys(self.periods_s, now_s)
            events.append(MapUpdate(now_s, occupancy_map_of(self.world.layout.grid)))
            events.append(Goals(now_s, self.goals, self.loop))
        for kind, period_s in self.periods_s.items():
            if now_s + 1e-9 < self.due_s[kind]:
                continue
            self.due_s[kind] += period_s
            events.append(self._event(kind, now_s))
        return events

    def _event(self, kind: str, now_s: float) -> InputEvent:
        world = self.world
        if kind == "scan":
            self.scans += 1
            return replace(laser_scan_of(world.scan()), stamp_s=now_s)
        if kind == "camera":
            return CameraFrame(now_s)
        if kind == "odometry":
            x, y, yaw = world.odometry.pose
            twist = world.kinematics.twist(world.wheel_rad_s)
            return Odometry(now_s, Pose2D(x, y, yaw), twist)
        x, y, yaw = world.true_pose
        spread = self.particle_spread_m
        return ParticleCloud(
            now_s,
            x + self.rng.normal(0.0, spread, self.particles),
            y + self.rng.normal(0.0, spread, self.particles),
            yaw + self.rng.normal(0.0, 0.02, self.particles),
        )

    def apply(self, settings: NavigationSettings) -> bool:
        self.applied.append(settings)
        return True

    def close(self) -> None:
        self.closed = True


@dataclass
class RigRecord:
    """What the rig saw, for the tests' checks (never shown to the agent)."""

    max_wheel_rpm: float = 0.0
    motor_relay_on_s: list[float] = field(default_factory=list)
    lines_fed: int = 0


class LockStepRig:
    def __init__(
        self,
        profile: str | Profile,
        firmware: Path | None,
        *,
        seed: int = 1,
        world: str | Layout = "office",
        tmp: Path,
    ) -> None:
        self.profile = profile if isinstance(profile, Profile) else load_profile(profile)
        self.seed = seed
        self.clock = RigClock(self)
        self.record = RigRecord()
        self.board: VirtualBoard | None = None
        self._board_clock: BoardLockStepClock | None = None
        if firmware is not None:
            self.board = VirtualBoard(firmware, profile=self.profile, seed=seed).start()
            self._board_clock = BoardLockStepClock(self.board)
        self.drives = VirtualDriveRig(self.profile, self.clock, with_adapter=False)
        root = tmp / "jetson"
        root.mkdir()
        self.jetson = VirtualJetson(self.profile.section("jetson"), seed=seed, sysfs_root=root)
        layout = load_layout(world) if isinstance(world, str) else world
        self.world = World(layout, self.profile, seed=seed, people=0, step_s=TICK_S)
        self.tegrastats = TegrastatsStream(interval_ms=TEGRASTATS_INTERVAL_MS, clock=self.clock)
        self._since_line_s = 0.0
        self._since_rail_s = math.inf
        self._since_jetson_s = 0.0
        # While frozen the virtual Jetson does not read its tree (a test breaks one of its files meanwhile).
        self.jetson_frozen = False
        self.motor_names = list(self.world.kinematics.motors.wheel_names)
        self.gear_ratio = self.world.kinematics.motors.gear_ratio

    # -- the one time line ---------------------------------------------------------------------------

    def tick(self, dt_s: float) -> None:
        channel = self.drives.channel
        settle(channel)  # what the host sent before it waited is handled at the time it was sent
        if self._board_clock is not None:
            self._board_clock.sleep_s(dt_s)
        self.drives.bank.step(dt_s)
        states = {state.name: state for state in self.drives.bank.wheel_states()}
        motor_rpm = [states[name].wheel_rpm * self.gear_ratio for name in self.motor_names]
        self.record.max_wheel_rpm = max(self.record.max_wheel_rpm, *(abs(rpm) for rpm in motor_rpm))
        self.world.set_motor_rpm(motor_rpm)
        self.world.step()
        self._since_jetson_s += dt_s
        if self._since_jetson_s >= JETSON_STEP_S - 1e-9 and not self.jetson_frozen:
            self.jetson.step(self._since_jetson_s)
            self._since_jetson_s = 0.0
        self._since_rail_s += dt_s
        if self.board is not None and self._since_rail_s >= RAIL_PERIOD_S - 1e-9:
            self._since_rail_s = 0.0
            current_a = sum(state.bus_current_ma for state in states.values()) / 1000.0
            self.board.set_rail_current("motor_24v", current_a)
            self.board.set_rail_current("compute_19v5", self.jetson.power_w / COMPUTE_RAIL_V)
        self._since_line_s += dt_s
        if self._since_line_s >= TEGRASTATS_INTERVAL_MS / 1000.0 - 1e-9:
            self._since_line_s = 0.0
            stamp = TEGRASTATS_EPOCH + timedelta(seconds=self.clock.now_s())
            self.tegrastats.feed(self.jetson.tegrastats_line(stamp))
            self.record.lines_fed += 1
        settle(channel)

    def attach_board(self, board: Board) -> None:
        assert self._board_clock is not None
        self._board_clock.attach(board)

    # -- the agent -----------------------------------------------------------------------------------

    def inputs(self, **options: Any) -> WorldInputs:
        waypoints = self.world.layout.waypoints
        goals = tuple(Pose2D(x, y, 0.0) for x, y in (*waypoints[1:], waypoints[0]))
        return WorldInputs(self.world, seed=self.seed, goals=goals, **options)

    def predictors(self) -> Predictors:
        """The virtual robot's own models as the power predictor: the drive-train physics for p(v, w) and
        the virtual Jetson's rail model for P_ES (the models `pnav train` learns from)."""
        from planner_sim import DriveTrainPowerPredictor

        model = DriveTrainModel.from_profile(self.profile)
        return Predictors(DriveTrainPowerPredictor(model, 0.05), ModelPowerPredictor())

    def options(self, policy: str, **overrides: Any) -> AgentOptions:
        values: dict[str, Any] = {
            "profile": self.profile,
            "board": str(self.board.link_path) if self.board is not None else "none",
            "can": f"virtual:{self.drives.channel}",
            "dvfs": f"virtual:{self.jetson.sysfs_root}",
            "policy": policy,
            "jetson": self.tegrastats,
            "lockstep": True,
            "quiet": True,
            "power_model": self.predictors(),
        }
        values.update(overrides)
        return AgentOptions(**values)

    def agent(self, options: AgentOptions) -> Agent:
        attach = self.attach_board if self.board is not None else None
        return Agent(options, self.clock, attach_board=attach)

    def close(self) -> None:
        self.tegrastats.close()
        self.drives.close()
        self.jetson.close()
        if self.board is not None:
            self.board.close()


def body_twist(world: World) -> Twist:
    return world.kinematics.twist(world.wheel_rad_s)


def sysfs_settings(jetson: VirtualJetson) -> dict[str, str]:
    """Every governor and limit the DVFS backend may write, as the files hold them now."""
    found: dict[str, str] = {}
    sysfs = jetson.sysfs
    for policy in (0, 2, 4, 6):
        for name in ("scaling_governor", "scaling_min_freq", "scaling_max_freq"):
            found[f"policy{policy}/{name}"] = (sysfs.policy_dir(policy) / name).read_text().strip()
    for name in ("governor", "min_freq", "max_freq"):
        found[f"gpu/{name}"] = (sysfs.gpu_dir / name).read_text().strip()
    return found
