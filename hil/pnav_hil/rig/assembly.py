"""Every part of the virtual robot in one rig, on one timeline: what an agent connects to.

    with Rig(RigConfig("turtlebot_waffle", "turtlebot3", "pnav", loops=1, seed=1), work_dir) as rig:
        rig.start()
        rig.board_port, rig.can_spec, rig.dvfs_spec      # what the agent opens, as on a robot
        rig.inputs                                       # its RobotInputs (in this process)
        rig.clock.sleep_s(1.0)                           # lock-step: every part advances one second

Parts: the virtual robot (pnav_sim.robot: Box2D world, LiDAR, odometry, MCL as AMCL, camera, detector,
the virtual Jetson and its sysfs tree); the virtual CiA 402 drives (python-can `virtual` bus in lock-step,
behind the virtual slcan adapter's pty in real time), whose wheel speeds move the Box2D body; the real
PDMS firmware in simavr behind its pty (VirtualBoard), each rail's current set from the power tree at every
step, its relays switching the drives' DC bus, the LiDAR and the camera. Each world step (RigClock): the
rails' currents go to the board, the firmware runs the step in the harness's process (BoardLockStepClock)
while the drives (DriveLockStepClock), the world and the robot's stack run here, then the relays, the
faults, the ground truth and the stop condition.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from pnav.board_profile import BoardProfile, board_profile
from pnav.errors import PnavError
from pnav.profile import Profile, load_profile
from pnav_hil.board import Event, VirtualBoard
from pnav_hil.lockstep import BoardLockStepClock
from pnav_hil.paths import default_firmware
from pnav_hil.rig.clock import RigClock
from pnav_hil.rig.faults import FaultPlan, FaultSpec, RefusedWrites
from pnav_hil.rig.power import PowerTree
from pnav_sim.drives.lockstep import DriveLockStepClock
from pnav_sim.drives.rig import VirtualDriveRig
from pnav_sim.robot.channel import SimRobotInputs
from pnav_sim.robot.robot import RobotConfig, VirtualRobot
from pnav_sim.world import BUILTIN, Layout, PersonSpec, from_map, load_layout
from pnav_sim.world.layouts import Point

DRIVE_TICK_S = 0.002
# The ground truth keeps the rails' power this often (every tenth world step).
RAIL_TRUTH_PERIOD_S = 0.1
# A run without loops done by then stops: this many times the loop's length at the planner's top speed.
TIME_LIMIT_FACTOR = 4.0
TIME_LIMIT_MIN_S = 30.0
POLICIES = ("default", "udvfs", "pnav", "pnav+udvfs")


def load_world(world: str, waypoints: tuple[Point, ...] | None) -> Layout:
    """A built-in world by name, or a ROS map YAML (which then needs waypoints)."""
    if world in BUILTIN:
        return load_layout(world)
    path = Path(world)
    if path.suffix not in (".yaml", ".yml"):
        raise PnavError(f"unknown world {world!r}", f"use one of {', '.join(BUILTIN)} or a ROS map .yaml")
    layout = from_map(path)
    if waypoints is None:
        raise PnavError(f"map {path} has no waypoint loop", "give the loop's waypoints (--waypoints FILE)")
    return layout


@dataclass(frozen=True)
class RigConfig:
    profile: str
    world: str
    policy: str
    loops: int = 1
    seed: int = 0
    realtime: bool = False
    waypoints: tuple[Point, ...] | None = None
    people: int | None = None
    simavr: bool = True  # False: no board in the loop (the rig's speed without the firmware)
    max_seconds: float | None = None  # None: TIME_LIMIT_FACTOR x the loop at top speed, per loop
    faults: tuple[FaultSpec, ...] = ()
    firmware: Path | None = None

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise PnavError(f"unknown policy {self.policy!r}", f"use one of {', '.join(POLICIES)}")
        if self.loops < 1:
            raise PnavError(f"--loops {self.loops}", "run at least one loop")
        if self.seed < 0:
            raise PnavError(f"--seed {self.seed} is negative", "use a seed >= 0")
        if self.max_seconds is not None and not self.max_seconds > 0:
            raise PnavError(f"time limit {self.max_seconds} s", "give a limit > 0 s")


@dataclass(frozen=True)
class RailSample:
    """The true power of every rail, the motors' electrical power and the Jetson's, at one instant."""

    stamp_s: float
    rails_w: dict[str, float]
    motor_w: float
    jetson_w: float


class AgentLink:
    """The agent's board link as BoardLockStepClock needs it, once the agent has made it. The agent is
    handed `attach` (it holds this object, which holds only its own link: no part of the rig)."""

    def __init__(self) -> None:
        self._link: Any = None

    def attach(self, link: Any) -> None:
        self._link = link

    @property
    def transport(self) -> Any:
        return None if self._link is None else getattr(self._link, "transport", None)


class Rig:
    def __init__(self, config: RigConfig, work_dir: Path) -> None:
        self.config = config
        self.work_dir = Path(work_dir)
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.profile: Profile = load_profile(config.profile)
        self.board_profile: BoardProfile = board_profile(self.profile)
        self.power = PowerTree(self.board_profile)
        layout = load_world(config.world, config.waypoints)
        jetson_root = self.work_dir / "jetson"
        jetson_root.mkdir(exist_ok=True)
        self.robot = VirtualRobot(
            RobotConfig(
                layout,
                self.profile,
                seed=config.seed,
                people=config.people,
                waypoints=config.waypoints,
                jetson_root=jetson_root,
            )
        )
        self.inputs = SimRobotInputs(self.robot.channel)
        self.drive_clock = DriveLockStepClock(tick_s=DRIVE_TICK_S)
        self.drives = VirtualDriveRig(
            self.profile,
            self.drive_clock,
            with_adapter=config.realtime,
            slcan_path=self.work_dir / "can0" if config.realtime else None,
        )
        self.drive_clock.attach(self.drives.bank, self.drives.channel)
        self._kinematics = self.drives.bank.model.kinematics
        self.agent_link = AgentLink()
        self.board: VirtualBoard | None = None
        self.board_clock: BoardLockStepClock | None = None
        self._pins: tuple[int, int] | None = None
        self._pins_lock = threading.Lock()
        if config.simavr:
            self.board = VirtualBoard(
                config.firmware or default_firmware(),
                self.work_dir / "pdms0",
                eeprom_path=self.work_dir / "eeprom.bin",
                realtime=config.realtime,
                seed=config.seed,
                profile=self.profile,
                sensor_errors=True,
                on_event=self._on_board_event,
            )
            if not config.realtime:  # in real time the harness paces the firmware itself
                self.board_clock = BoardLockStepClock(self.board, self.agent_link)
        # Before the firmware drives its pins the relays are off (the harness gates their rails so); with
        # no board in the loop nothing switches them.
        self.relays: dict[str, bool] = {relay.name: self.board is None for relay in self.board_profile.relays}
        self._apply_relays()
        self.clock = RigClock(
            self.robot.step_s,
            drives=self.drive_clock,
            board=self.board_clock,
            before=[self._rails_stage],
            during=[self._world_stage],
            after=[self._relay_stage, self._fault_stage, self._truth_stage, self._stop_stage],
        )
        self.faults = FaultPlan(config.faults, self)
        self._refused: RefusedWrites | None = None
        self.rail_truth: list[RailSample] = []
        self._next_rail_truth_s = 0.0
        self.tegrastats_sink: Callable[[str], None] | None = None
        self.stop = threading.Event()
        self.stop_reason = ""
        self.time_limit_s = config.max_seconds or self._time_limit_s()
        self._started = False

    # -- what the agent connects to ------------------------------------------------------------------
    @property
    def board_port(self) -> str | None:
        return None if self.board is None else str(self.board.link_path)

    @property
    def can_spec(self) -> str:
        """python-can INTERFACE:CHANNEL of the drives: the in-process bus, or the adapter's pty."""
        adapter = self.drives.adapter
        if adapter is not None:
            return f"slcan:{adapter.path}"
        return f"virtual:{self.drives.channel}"

    @property
    def dvfs_spec(self) -> str:
        return f"virtual:{self.robot.jetson.sysfs_root}"

    @property
    def jetson_root(self) -> Path:
        return self.robot.jetson.sysfs_root

    def attach_board_link(self, link: Any) -> None:
        """The agent's board link (pnav.link.board.Board), which the board's lock-step clock keeps in step."""
        self.agent_link.attach(link)

    # -- life cycle ------------------------------------------------------------------------------------
    def start(self) -> None:
        """Power on: the board's firmware boots, the drives boot, the map and the goals go out."""
        if self.board is not None:
            self.board.start()
        self.robot.start()
        self._started = True

    def close(self) -> None:
        self.faults.end_all()
        if self._refused is not None:
            self._refused.allow()
        with contextlib.suppress(Exception):
            self.drives.close()
        if self.board is not None:
            self.board.close()
        self.robot.close()

    def __enter__(self) -> Rig:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    def _time_limit_s(self) -> float:
        goals = self.robot.goals
        points = [self.robot.world.true_pose[:2], *goals]
        length_m = sum(math.dist(a, b) for a, b in itertools.pairwise(points))
        speed = self.profile.section("planner").get_float("max_vx_m_s", 0.2)
        return max(TIME_LIMIT_MIN_S, TIME_LIMIT_FACTOR * length_m / speed * self.config.loops)

    # -- one step's stages -----------------------------------------------------------------------------
    def _motor_rpm(self) -> list[float]:
        """The drives' motor speeds, forward positive, in the kinematics' wheel order."""
        by_name = {state.name: state.wheel_rpm for state in self.drives.bank.wheel_states()}
        gear = self._kinematics.gear_ratio
        return [by_name[name] * gear for name in self._kinematics.wheel_names]

    def _world_stage(self) -> None:
        self.robot.step(self._motor_rpm())
        if self.tegrastats_sink is not None:
            for _stamp, line in self.robot.tegrastats_lines:
                self.tegrastats_sink(line)
        self.robot.tegrastats_lines.clear()

    def _rail_currents(self) -> dict[str, float]:
        motor_a = sum(state.bus_current_ma for state in self.drives.bank.wheel_states()) / 1000.0
        truth = self.power.rails(
            motor_bus_current_a=motor_a, jetson_power_w=self.robot.jetson.power_w, relays=self.relays
        )
        return dict(truth.current_a)

    def _rails_stage(self) -> None:
        if self.board is None:
            return
        # A gated rail (its relay open) is held at zero by the harness; the rest get their current now.
        for rail, current_a in self._rail_currents().items():
            self.board.set_rail_current(rail, current_a)

    def _on_board_event(self, event: Event) -> None:
        if event.name == "pins":
            with self._pins_lock:
                self._pins = (int(event.fields["porta"], 16), int(event.fields["ddra"], 16))

    def _relay_stage(self) -> None:
        if self.board is None:
            return
        with self._pins_lock:
            pins = self._pins
        if pins is None:
            return
        porta, ddra = pins
        self.relays = {relay.name: relay.is_on(porta, ddra) for relay in self.board.relays}
        self._apply_relays()

    def _apply_relays(self) -> None:
        """The relays' loads: the drives' DC bus, the LiDAR and the camera."""
        powered = self.relays.get("motors", True)
        for drive in self.drives.bank.drives.values():
            drive.power_stage_on = powered
        self.robot.set_power(lidar=self.relays.get("lidar", True), camera=self.relays.get("camera", True))

    def _fault_stage(self) -> None:
        self.faults.step(self.clock.now_s())

    def _truth_stage(self) -> None:
        now = self.clock.now_s()
        if now < self._next_rail_truth_s - 1e-9:
            return
        self._next_rail_truth_s += RAIL_TRUTH_PERIOD_S
        motor_a = sum(state.bus_current_ma for state in self.drives.bank.wheel_states()) / 1000.0
        truth = self.power.rails(
            motor_bus_current_a=motor_a, jetson_power_w=self.robot.jetson.power_w, relays=self.relays
        )
        self.rail_truth.append(
            RailSample(
                now,
                dict(truth.power_w),
                self.drives.bank.motor_power_w() if self.relays.get("motors", True) else 0.0,
                self.robot.jetson.power_w,
            )
        )

    def _stop_stage(self) -> None:
        if self.stop.is_set():
            return
        if self.robot.loop_tracker.completed >= self.config.loops:
            self.stop_reason = f"{self.config.loops} loop(s) done"
            self.stop.set()
        elif self.clock.now_s() >= self.time_limit_s:
            self.stop_reason = f"time limit {self.time_limit_s:g} s reached"
            self.stop.set()

    # -- fault knobs (FaultKnobs) ----------------------------------------------------------------------
    def _require_board(self) -> VirtualBoard:
        if self.board is None:
            raise PnavError("this fault needs the board", "run the rig with the firmware in simavr")
        return self.board

    def reset_board(self) -> None:
        self._require_board().reset()

    def unplug_board(self) -> None:
        self._require_board().unplug()

    def plug_board(self) -> None:
        self._require_board().plug()

    def stop_drive_heartbeat(self, node_id: int | None) -> int:
        drives = self.drives.bank.drives
        chosen = node_id if node_id is not None else min(drives)
        if chosen not in drives:
            raise PnavError(f"no drive with node id {chosen}", f"use one of {sorted(drives)}")
        drives[chosen].node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
        return chosen

    def restart_drive_heartbeat(self, node_id: int) -> None:
        drive = self.drives.bank.drives[node_id]
        drive.node.nmt.start_heartbeat(self.profile.section("can").get_int("heartbeat_period_ms", 100))

    def cut_can(self) -> None:
        self.drives.host_link_cut()

    def restore_can(self) -> None:
        self.drives.host_link_restored()

    def refuse_dvfs(self) -> list[str]:
        tree = self.robot.jetson.sysfs
        paths = [
            tree.policy_dir(policy) / name
            for policy in sorted(tree.policies())
            for name in ("scaling_governor", "scaling_min_freq", "scaling_max_freq", "scaling_setspeed")
        ]
        paths += [tree.gpu_dir / name for name in ("governor", "min_freq", "max_freq", "userspace/set_freq")]
        self._refused = RefusedWrites(paths)
        self._refused.refuse()
        return [str(path.relative_to(tree.root)) for path in paths]

    def allow_dvfs(self) -> None:
        if self._refused is not None:
            self._refused.allow()
            self._refused = None

    def person_ahead(self, distance_m: float) -> tuple[int, tuple[float, float]]:
        world = self.robot.world
        x, y, yaw = world.true_pose
        grid = world.layout.grid
        for share in (1.0, 0.8, 0.6, 0.4):
            point = (x + share * distance_m * math.cos(yaw), y + share * distance_m * math.sin(yaw))
            if grid.is_free(*point):
                break
        index = world.add_person(PersonSpec(start=point, speed_m_s=0.0, route=(point,)))
        return index, point

    def person_leaves(self, index: int) -> None:
        self.robot.world.remove_person(index)
