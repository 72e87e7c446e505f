"""The agent: pNav's parts over the robot's real I/O, one step at a time, on an injected clock.

    agent = Agent(AgentOptions(profile="donkey", board="/dev/pdms", can="socketcan:can0",
                               dvfs="jetson-sysfs", policy="pnav", inputs="ros2", record=Path("run")),
                  MonotonicClock())
    with agent:                      # start(): every part opened in order; close(): the safe exit
        agent.run(stop=lambda: stopping)

The same object runs in real time on the Jetson (`pnav agent`) and in the lock-step rig: it owns no clock
and reads none (the Clock is given), and in lock-step (AgentOptions.lockstep) it starts no thread: the board
link is polled in step() and in every wait of the agent's parts (the clock they are given polls it), the
DVFS watchdog (a wall-clock thread) is off and tegrastats lines are handed over in-process. In real time
the board link runs on a LinkThread, so no disk or display stall delays a heartbeat.

start() opens, in this order, what can fail without touching the robot first: the recording, the power
model (policies pnav and pnav+udvfs), the DVFS backend, the Jetson's power source and the robot's inputs;
then the board (handshake, motor relay on) and the CAN drives. A part that is missing or unreachable is a
one-line PnavError naming the part and the fix, unless the profile's [agent] optional lists it (then a
warning, and the agent runs without it, or waits for the board).

step() at clock.now_s(): the board's telemetry (BoardPower), the Jetson's lines (JetsonState), the inputs'
events in stamp order (each scan: TTC and its window, then a coordinator decision under the pnav
policies: DVFS, planner theta and controller rate, speed cap, the robot's navigation settings); at the
planner's rate the power-aware planner turns the pose, twist and scan into a command for the
MotorController, whose step() runs every agent step; everything is recorded; the status line.

close() is the safe exit, on every way out (the end of run(), SIGTERM through the caller's stop flag, an
exception): drives quick-stopped (and given up to STOP_WAIT_S to stand), frequencies restored, motor relay
off, recording closed and readable. Each action runs even when an earlier one failed.

The agent reads no ground truth: only its inputs, the board's telemetry, sysfs and tegrastats.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TextIO

from pnav.agent.collision import CollisionConfig, CollisionEstimate, CollisionPredictor
from pnav.agent.coordinator import Coordinator, CoordinatorInputs, Decision
from pnav.agent.inputs import (
    CameraFrame,
    Detections,
    Goals,
    InputContext,
    InputEvent,
    MapUpdate,
    NavigationSettings,
    RobotInputs,
    create_inputs,
)
from pnav.agent.locality import CameraView, FovOverlapMonitor, confidence_ratio
from pnav.agent.planner import OccupancyMap, PlannerConfig, PlannerStatus, PowerAwarePlanner
from pnav.agent.types import (
    BoardPower,
    DriveFeedback,
    EmbeddedPowerPredictor,
    JetsonState,
    LaserScan,
    MotorPowerPredictor,
    Odometry,
    ParticleCloud,
    Plan,
    VelocityCommand,
)
from pnav.agent.waypoints import PlanStatus, PlanTrend, WaypointConfig, WaypointMonitor, WaypointState
from pnav.clock import Clock
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist, wrap_angle
from pnav.profile import Profile, ProfileError, load_profile

if TYPE_CHECKING:
    from pnav.board_profile import BoardProfile
    from pnav.dvfs.interface import DvfsBackend
    from pnav.dvfs.policies import DvfsPolicy
    from pnav.jetson.power import PowerSource
    from pnav.jetson.reader import TimedSample
    from pnav.link.board import Board
    from pnav.link.runner import DropQueue, LinkThread
    from pnav.motors.controller import ControllerStatus, MotorController
    from pnav.power.meter import PowerSnapshot
    from pnav.recording import Recorder, RecordingSink
    from pnav.recording.board_records import BoardRecords

AGENT_KEYS: tuple[str, ...] = (
    "period_ms",
    "status_period_s",
    "optional",
    "board_port",
    "jetson_source",
    "jetson_period_ms",
    "inputs",
    "motor_relay",
    "drive_reset_period_s",
    "goal_retry_s",
)
PARTS: tuple[str, ...] = ("board", "drives", "dvfs", "jetson", "inputs")
# The agent's policies: the DVFS policy that sets the clocks, and whether the coordinator's decisions drive
# the planner (theta, controller rate, speed cap) and the robot's navigation settings.
POLICIES: dict[str, tuple[str, bool]] = {
    "default": ("default", False),
    "udvfs": ("udvfs", False),
    "pnav": ("pnav", True),
    "pnav+udvfs": ("udvfs", True),
}
# How long the safe exit gives the quick-stopped drives to stand before the motor relay opens.
STOP_WAIT_S = 1.0
STOP_SPEED_RPM = 5.0
# Link counters and a recording checkpoint this often (agent time).
STATS_PERIOD_S = 1.0
# Odometry kept to find the robot's pose at a camera frame's or a particle cloud's stamp.
ODOMETRY_HISTORY_S = 5.0
# An input event stamped more than this after the poll's time is refused (a source on another time line).
FUTURE_TOLERANCE_S = 0.5
# Refused inputs are recorded with their reason this many distinct times, then only counted.
DISTINCT_REFUSALS = 100


class PowerPredictors(Protocol):
    """The power predictor's two halves, as the planner (p(v, w)) and the coordinator (P_ES) use them: a
    trained pnav.agent.power_model.PowerModel, or any pair of objects with these interfaces."""

    @property
    def motor(self) -> MotorPowerPredictor: ...

    @property
    def embedded(self) -> EmbeddedPowerPredictor: ...


@dataclass(frozen=True)
class Predictors:
    """A PowerPredictors of two given objects (e.g. the virtual robot's own models in a test)."""

    motor: MotorPowerPredictor
    embedded: EmbeddedPowerPredictor


def _part_error(part: str, error: PnavError) -> PnavError:
    return PnavError(f"{part}: {error.problem}", error.fix)


# ------------------------------------------------------------------------------------------ settings


@dataclass(frozen=True)
class AgentConfig:
    """The profile's [agent] table (docs/agent.md)."""

    period_s: float = 0.02
    status_period_s: float = 1.0
    optional: frozenset[str] = frozenset()
    board_port: str | None = None
    jetson_source: str = "tegrastats"
    jetson_period_s: float = 0.5
    inputs: str = "none"
    motor_relay: str | None = None
    drive_reset_period_s: float = 2.0
    goal_retry_s: float = 5.0

    @classmethod
    def from_profile(cls, profile: Profile) -> AgentConfig:
        section = profile.section("agent", required=False)
        section.reject_unknown(AGENT_KEYS)
        optional = section.get_list("optional", [])
        for index, part in enumerate(optional):
            if part not in PARTS:
                raise ProfileError(
                    f"profile {section.source}: agent.optional[{index}] = {part!r} is not a part",
                    f"list only {', '.join(PARTS)}",
                )
        board_port = section.get_str("board_port", "") or None
        motor_relay = section.get_str("motor_relay", "") or None
        return cls(
            period_s=section.get_int("period_ms", 20, minimum=5, maximum=1000, unit="ms") / 1000.0,
            status_period_s=section.get_float("status_period_s", 1.0, minimum=0.1, maximum=3600.0, unit="s"),
            optional=frozenset(optional),
            board_port=board_port,
            jetson_source=section.get_str("jetson_source", "tegrastats"),
            jetson_period_s=section.get_int("jetson_period_ms", 500, minimum=10, maximum=60000, unit="ms")
            / 1000.0,
            inputs=section.get_str("inputs", "none"),
            motor_relay=motor_relay,
            drive_reset_period_s=section.get_float(
                "drive_reset_period_s", 2.0, minimum=0.1, maximum=600.0, unit="s"
            ),
            goal_retry_s=section.get_float("goal_retry_s", 5.0, minimum=0.0, maximum=3600.0, unit="s"),
        )


@dataclass
class AgentOptions:
    """What `pnav agent` is told (None: the profile's [agent] default).

    board: the board's serial port ("none": no board; allowed where [agent] optional lists it).
    can: INTERFACE:CHANNEL of the drives' CAN bus (python-can), e.g. socketcan:can0, slcan:/dev/ttyACM1,
        virtual:rig ("none": no drives); None: the profile's [can].
    dvfs: jetson-sysfs | virtual:ROOT | none; None: [coordinator.dvfs] backend.
    policy: default | udvfs | pnav | pnav+udvfs; None: [coordinator.dvfs] policy.
    inputs: a spec (bag:PATH, sim:SOCKET, ros1, ros2, none) or an in-process RobotInputs.
    jetson: tegrastats | ina3221 | tegrastats-stream:PATH | tegrastats-stream (lines fed in-process) |
        auto | none, or an in-process PowerSource.
    power_model: a model file, a loaded PowerModel or other PowerPredictors; None: [power_model] model_path.
    lockstep: no thread at all (the board polled in step() and in every wait, no DVFS watchdog).
    stamp_epoch_s: added to the clock's seconds in the recording (pnav agent: the Unix time at the clock's
        zero, so bags carry UTC stamps; the rig: 0, so they carry simulated seconds).
    can_options: python-can bus options (e.g. sleep_after_open for slcan).
    sinks: more RecordingSinks that get every record the recording gets (e.g. ROS publishers of the
        agent's monitors and decisions), with or without a bag.
    """

    profile: str | Path | Profile
    board: str | None = None
    can: str | None = None
    dvfs: str | None = None
    policy: str | None = None
    inputs: str | RobotInputs | None = None
    jetson: str | PowerSource | None = None
    record: Path | None = None
    rrd: Path | None = None
    quiet: bool = False
    power_model: str | Path | PowerPredictors | None = None
    lockstep: bool = False
    stamp_epoch_s: float = 0.0
    can_options: Mapping[str, Any] = field(default_factory=dict)
    connect_timeout_s: float = 5.0
    status_stream: TextIO | None = None
    sinks: tuple[RecordingSink, ...] = ()


# --------------------------------------------------------------------------------------- pose keeping


def compose(first: Pose2D, second: Pose2D) -> Pose2D:
    """first (+) second: the pose `second` (given in first's frame) in first's parent frame."""
    cos_yaw, sin_yaw = math.cos(first.yaw_rad), math.sin(first.yaw_rad)
    return Pose2D(
        first.x_m + cos_yaw * second.x_m - sin_yaw * second.y_m,
        first.y_m + sin_yaw * second.x_m + cos_yaw * second.y_m,
        wrap_angle(first.yaw_rad + second.yaw_rad),
    )


def inverse(pose: Pose2D) -> Pose2D:
    cos_yaw, sin_yaw = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return Pose2D(
        -cos_yaw * pose.x_m - sin_yaw * pose.y_m, sin_yaw * pose.x_m - cos_yaw * pose.y_m, -pose.yaw_rad
    )


def cloud_estimate(cloud: ParticleCloud) -> Pose2D | None:
    """The localization's estimate: the (weighted) mean position and the circular mean heading."""
    count = len(cloud.x_m)
    if count == 0:
        return None
    if cloud.weights is not None and len(cloud.weights) == count and float(sum(cloud.weights)) > 0.0:
        weights = [float(w) for w in cloud.weights]
    else:
        weights = [1.0] * count
    total = sum(weights)
    x_m = sum(w * float(x) for w, x in zip(weights, cloud.x_m, strict=True)) / total
    y_m = sum(w * float(y) for w, y in zip(weights, cloud.y_m, strict=True)) / total
    sin_sum = sum(w * math.sin(float(yaw)) for w, yaw in zip(weights, cloud.yaw_rad, strict=True))
    cos_sum = sum(w * math.cos(float(yaw)) for w, yaw in zip(weights, cloud.yaw_rad, strict=True))
    if not all(math.isfinite(value) for value in (x_m, y_m, sin_sum, cos_sum)):
        return None
    return Pose2D(x_m, y_m, math.atan2(sin_sum, cos_sum))


class PoseKeeper:
    """The robot's pose in the map frame as a ROS stack forms it: odometry (odom -> base) corrected by the
    localization (map -> odom), which each particle cloud sets from its estimate and the odometry at the
    cloud's stamp. Before the first cloud the map frame is the odometry's."""

    def __init__(self, history_s: float = ODOMETRY_HISTORY_S) -> None:
        self.history_s = history_s
        self._odometry: deque[tuple[float, Pose2D]] = deque()
        self.map_from_odom = Pose2D()
        self.localized = False

    def add_odometry(self, stamp_s: float, pose: Pose2D) -> None:
        if self._odometry and stamp_s < self._odometry[-1][0]:
            return  # out of order: the newest pose stands
        self._odometry.append((stamp_s, pose))
        while len(self._odometry) > 2 and self._odometry[0][0] < stamp_s - self.history_s:
            self._odometry.popleft()

    def odometry_at(self, stamp_s: float) -> Pose2D | None:
        """The odometry pose at stamp_s, interpolated between its neighbours (the nearest at the ends)."""
        history = self._odometry
        if not history:
            return None
        if stamp_s <= history[0][0]:
            return history[0][1]
        if stamp_s >= history[-1][0]:
            return history[-1][1]
        before = history[0]
        for after in history:
            if after[0] >= stamp_s:
                span = after[0] - before[0]
                share = 0.0 if span <= 0.0 else (stamp_s - before[0]) / span
                a, b = before[1], after[1]
                return Pose2D(
                    a.x_m + share * (b.x_m - a.x_m),
                    a.y_m + share * (b.y_m - a.y_m),
                    wrap_angle(a.yaw_rad + share * wrap_angle(b.yaw_rad - a.yaw_rad)),
                )
            before = after
        return history[-1][1]

    def add_estimate(self, stamp_s: float, estimate: Pose2D) -> None:
        odometry = self.odometry_at(stamp_s)
        if odometry is None:
            odometry = Pose2D()
        self.map_from_odom = compose(estimate, inverse(odometry))
        self.localized = True

    def map_pose(self) -> Pose2D | None:
        if not self._odometry:
            return None
        return compose(self.map_from_odom, self._odometry[-1][1])


# ------------------------------------------------------------------------------------------ status


@dataclass
class AgentStatus:
    """What the status line shows, and what the rig and tests read of the agent's state."""

    time_s: float = math.nan
    policy: str = ""
    mode: str = "-"
    cpu_mhz: float = math.nan
    gpu_mhz: float = math.nan
    ttc_s: float = math.nan
    ttc_window_s: float = math.nan
    motor_w: float = math.nan
    board_w: float = math.nan
    jetson_w: float = math.nan
    drives: str = "-"
    board: str = "-"
    planner: str = "-"
    goal: str = "-"
    steps: int = 0
    scans: int = 0
    decisions: int = 0
    commands: int = 0
    loops_completed: int = 0
    dvfs_errors: int = 0
    inputs_refused: int = 0

    def line(self) -> str:
        def number(value: float, digits: int = 1) -> str:
            if math.isnan(value):
                return "-"
            return "inf" if math.isinf(value) else f"{value:.{digits}f}"

        return (
            f"t {number(self.time_s)} s | {self.policy} {self.mode} | cpu {number(self.cpu_mhz, 0)} MHz "
            f"gpu {number(self.gpu_mhz, 0)} MHz | ttc {number(self.ttc_s)} s "
            f"(window {number(self.ttc_window_s)} s) | motor {number(self.motor_w)} W board "
            f"{number(self.board_w)} W jetson {number(self.jetson_w)} W | drives {self.drives} | "
            f"board {self.board} | planner {self.planner} goal {self.goal}"
        )


@dataclass(frozen=True)
class _Settings:
    """The coordinator's knobs in force (the planner's and the robot's)."""

    planner_theta: float
    controller_frequency_hz: float
    speed_cap_m_s: float  # inf: no cap


# -------------------------------------------------------------------------------- the lock-step clock


class _PollingClock:
    """The clock the agent's parts wait on in lock-step: every wait polls the board link as well, in
    slices of the link's poll period, so a drive start-up or a DVFS write never starves the heartbeat."""

    def __init__(self, clock: Clock, poll: Callable[[], float | None]) -> None:
        self.clock = clock
        self._poll = poll  # polls the board when there is one; returns the link's poll period or None

    def now_s(self) -> float:
        return self.clock.now_s()

    def sleep_s(self, duration_s: float) -> None:
        period_s = self._poll()
        if period_s is None or duration_s <= period_s:
            self.clock.sleep_s(duration_s)
            self._poll()
            return
        end_s = self.clock.now_s() + duration_s
        while (left_s := end_s - self.clock.now_s()) > 1e-9:
            self.clock.sleep_s(min(period_s, left_s))
            self._poll()


# ------------------------------------------------------------------------------------------ the agent


class Agent:
    def __init__(
        self,
        options: AgentOptions,
        clock: Clock,
        *,
        attach_board: Callable[[Board], None] | None = None,
    ) -> None:
        """attach_board: called with the Board right after it is made, before its port is opened (the rig's
        lock-step clock keeps its transport in step)."""
        self.options = options
        self.raw_clock = clock
        self.profile = (
            options.profile if isinstance(options.profile, Profile) else load_profile(options.profile)
        )
        self.config = AgentConfig.from_profile(self.profile)
        from pnav.dvfs.interface import DvfsConfig

        self.dvfs_config = DvfsConfig.from_profile(self.profile)
        self.policy = options.policy or self.dvfs_config.policy
        if self.policy not in POLICIES:
            raise PnavError(f"unknown policy {self.policy!r}", f"use one of {', '.join(POLICIES)}")
        self.dvfs_policy_name, self.coordinated = POLICIES[self.policy]
        self._attach_board = attach_board
        # The clock the parts wait on: in lock-step every wait also polls the board link.
        self.clock: Clock = _PollingClock(clock, self._poll_in_wait) if options.lockstep else clock
        self.status = AgentStatus(policy=self.policy)
        # pNav's parts (pure).
        self.collision = CollisionPredictor(CollisionConfig.from_profile(self.profile))
        self.fov = FovOverlapMonitor(CameraView.from_profile(self.profile))
        self.waypoints = WaypointMonitor(WaypointConfig.from_profile(self.profile))
        self.planner_config = PlannerConfig.from_profile(self.profile)
        self.pose = PoseKeeper()
        self.planner: PowerAwarePlanner | None = None
        self.coordinator: Coordinator | None = None
        self.model: PowerPredictors | None = None
        # I/O parts, opened by start().
        self.recorder: Recorder | None = None
        self.board: Board | None = None
        self.board_profile: BoardProfile | None = None
        self.link: LinkThread | None = None
        self.controller: MotorController | None = None
        self.dvfs: DvfsBackend | None = None
        self.dvfs_policy: DvfsPolicy | None = None
        self.jetson: PowerSource | None = None
        self.inputs: RobotInputs | None = None
        self.motor_relay: str | None = None
        from pnav.agent.power_model import PowerModelConfig

        self.motor_rail = PowerModelConfig.from_profile(self.profile).motor_rail
        # State.
        self.started = False
        self.closed = False
        self.start_s = math.nan  # the clock's time when start() finished
        self.warnings: list[str] = []
        self.last_decision: Decision | None = None
        self.last_estimate: CollisionEstimate | None = None
        self.last_waypoint_state: WaypointState | None = None
        self.last_board_power: BoardPower | None = None
        self.last_jetson: JetsonState | None = None
        self.last_drive_status: ControllerStatus | None = None
        self.last_settings: NavigationSettings | None = None
        self.settings_accepted = False
        self.goals: tuple[Pose2D, ...] = ()
        self.goal_index = 0
        self.goal_loop = False
        self._board_events: DropQueue[Any] | None = None
        self._board_records: BoardRecords | None = None
        self._last_log_ns = 0
        self._scan: LaserScan | None = None
        self._fov_overlap: float | None = None
        self._confidence: float | None = None
        self._odometry_from_inputs = False
        self._odometry_twist: Twist | None = None
        self._input_command: Twist | None = None
        self._feedback_twist: Twist | None = None
        self._next_plan_s = -math.inf
        self._next_stats_s = -math.inf
        self._next_status_s = -math.inf
        self._next_jetson_s = -math.inf
        self._next_drive_reset_s = -math.inf
        self._drive_fault_text = ""
        # The handshake after which the motor relay was last switched on: a later one (the board came back
        # after a reset or an unplug, its relays at their boot state) switches it on again.
        self._relay_handshake = 0
        self._relay_switched_on = False
        self._relay_command: Any = None
        self._can: Any = None  # the drives' CanConfig once they were opened (for a restart)
        self._command_refused = ""
        self._goal_failed = ""
        self._goal_failed_s = math.nan
        self._dvfs_error = ""
        self._input_refused: set[str] = set()
        # The plain planner (theta 0) at the profile's rate, uncapped, until a decision says otherwise.
        self._settings = _Settings(0.0, self.planner_config.dwa.controller_frequency_hz, math.inf)

    # -------------------------------------------------------------------------------------- time

    def _ns(self, t_s: float) -> int:
        return round((t_s + self.options.stamp_epoch_s) * 1e9)

    def _log_ns(self, t_s: float | None = None, ns: int | None = None) -> int:
        """A log time for the recording that never goes back across topics."""
        value = ns if ns is not None else self._ns(self.raw_clock.now_s() if t_s is None else t_s)
        self._last_log_ns = max(self._last_log_ns, value)
        return self._last_log_ns

    # ------------------------------------------------------------------------------------- start

    def optional(self, part: str) -> bool:
        return part in self.config.optional

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        if not self.options.quiet:
            print(f"pnav agent: warning: {text}", file=self._stream(), flush=True)
        self.event("warning", text)

    def _stream(self) -> TextIO:
        return self.options.status_stream or sys.stderr

    def event(self, kind: str, text: str) -> None:
        """Record one of the agent's events (/pnav/events)."""
        if self.recorder is not None:
            self.recorder.event(self._log_ns(), kind, text)

    def start(self) -> Agent:
        if self.started:
            return self
        self.started = True
        try:
            self._open_recording()
            self._load_power_model()
            self._open_dvfs()
            self._open_jetson()
            self._open_inputs()
            self._open_board()
            self._open_drives()
        except BaseException:
            self.close()
            raise
        now_s = self.raw_clock.now_s()
        self.start_s = now_s
        self._next_stats_s = now_s + STATS_PERIOD_S
        self._next_status_s = now_s
        parts = [
            f"board {self.board.port if self.board is not None else 'none'}",
            f"drives {'on ' + self.controller.can.interface if self.controller is not None else 'none'}",
            f"dvfs {self.dvfs.name if self.dvfs is not None else 'none'}",
            f"jetson {self.jetson.name if self.jetson is not None else 'none'}",
            f"inputs {self.inputs.name if self.inputs is not None else 'none'}",
        ]
        self.event("started", f"policy {self.policy}; " + ", ".join(parts))
        return self

    def _without(self, part: str, label: str, why: str, give: str) -> None:
        """A part left out: fine where [agent] optional lists it, else one line naming it and the fix."""
        if not self.optional(part):
            raise PnavError(
                f"{label}: {why}, and the profile does not list {part} as optional",
                f'{give} or add "{part}" to [agent] optional',
            )

    def _open_recording(self) -> None:
        options = self.options
        if options.record is None and options.rrd is None and not options.sinks:
            return
        from pnav.recording import Recorder, open_recorder

        relay_names: dict[int, str] = {}
        if "board" in self.profile.raw:
            from pnav.board_profile import board_profile

            relay_names = {relay.index: relay.name for relay in board_profile(self.profile).relays}
        try:
            files = open_recorder(options.record, options.rrd, relay_names)
        except PnavError as error:
            raise _part_error("recording", error) from error
        self.recorder = Recorder([*files.sinks, *options.sinks])

    def _load_power_model(self) -> None:
        from pnav.agent.power_model import PowerModelConfig, load_power_model

        given = self.options.power_model
        if given is not None and not isinstance(given, str | Path):
            self.model = given
        elif given is not None or self.coordinated:
            path = (
                Path(given) if given is not None else PowerModelConfig.from_profile(self.profile).model_path
            )
            if not path.exists():
                if not self.coordinated:
                    return
                name = self.profile.name
                raise PnavError(
                    f"power model: {path} does not exist (policy {self.policy} needs the trained predictor)",
                    f"train one: `pnav sim profile --profile {name} --out BAG` (the virtual robot) or a bag "
                    f"the agent recorded under --policy default, then `pnav train --bag BAG --profile {name} "
                    f"--out {path}`; or run with --policy default or udvfs",
                )
            try:
                self.model = load_power_model(path, self.profile.name)
            except PnavError as error:
                raise _part_error("power model", error) from error
        if self.coordinated:
            assert self.model is not None
            self.coordinator = Coordinator.from_profile(self.profile, self.model.embedded)

    def _open_dvfs(self) -> None:
        from pnav.dvfs import backend_from_profile, create_policy

        spec = self.options.dvfs or self.dvfs_config.backend
        name, _, root = spec.partition(":")
        options: dict[str, Any] = {}
        if root:
            if name != "virtual":
                raise PnavError(
                    f"DVFS: backend spec {spec!r} has a root, which only virtual takes", "write virtual:ROOT"
                )
            options["root"] = root
        elif name == "virtual":
            raise PnavError(
                "DVFS: backend virtual needs the virtual Jetson's tree", "write --dvfs virtual:ROOT"
            )
        if self.options.lockstep and name != "none":
            options["watchdog_s"] = None  # a wall-clock thread has no place on a simulated time line
        try:
            backend = backend_from_profile(self.profile, name, **options)
            backend.open()
        except PnavError as error:
            if not self.optional("dvfs"):
                raise _part_error("DVFS", error) from error
            self._warn(f"DVFS: {error} (runs without DVFS: [agent] optional lists dvfs)")
            backend = backend_from_profile(self.profile, "none")
            backend.open()
        self.dvfs = backend
        self.dvfs_policy = create_policy(self.dvfs_policy_name, backend, self.dvfs_config)

    def _open_jetson(self) -> None:
        from pnav.jetson.sources import source_from_spec

        given = self.options.jetson if self.options.jetson is not None else self.config.jetson_source
        if not isinstance(given, str):
            self.jetson = given
            return
        if self.options.lockstep and given.startswith("tegrastats") and given != "tegrastats-stream":
            raise PnavError(
                f"Jetson power: {given} reads its lines in a thread, which a lock-step run cannot have",
                "pass tegrastats-stream (lines fed in-process with Agent.feed_tegrastats) or an object",
            )
        try:
            self.jetson = source_from_spec(given, clock=self.raw_clock)
        except PnavError as error:
            if not self.optional("jetson"):
                raise _part_error("Jetson power", error) from error
            self._warn(f"Jetson power: {error} (runs without: [agent] optional lists jetson)")

    def _open_inputs(self) -> None:
        given = self.options.inputs if self.options.inputs is not None else self.config.inputs
        if isinstance(given, str):
            if given.strip() == "none":
                return
            try:
                inputs = create_inputs(given, InputContext(self.profile, self.raw_clock))
            except PnavError as error:
                raise _part_error("inputs", error) from error
        else:
            inputs = given
        try:
            inputs.open()
        except PnavError as error:
            inputs.close()
            if not self.optional("inputs"):
                raise _part_error("inputs", error) from error
            self._warn(f"inputs: {error} (runs without: [agent] optional lists inputs)")
            return
        self.inputs = inputs
        # A source on a live graph (ros1) publishes the agent's records there: its sink joins the recording.
        sink = getattr(inputs, "sink", None)
        if sink is not None:
            from pnav.recording import Recorder

            if self.recorder is None:
                self.recorder = Recorder([sink])
            else:
                self.recorder.sinks.append(sink)

    def _open_board(self) -> None:
        from pnav.board_profile import board_profile
        from pnav.link.board import Board
        from pnav.link.runner import DropQueue, LinkThread
        from pnav.recording.board_records import BoardRecords

        port = self.options.board if self.options.board is not None else self.config.board_port
        has_board = "board" in self.profile.raw
        if port == "none" or (port is None and not has_board):
            why = "--board none" if port == "none" else f"profile {self.profile.path.name} has no [board]"
            self._without("board", "board", why, "give the board's port (--board /dev/pdms)")
            return
        if not has_board:
            raise PnavError(
                f"board: profile {self.profile.path.name} has no [board] table",
                "describe the board ([board], [[channels]], [[rails]], [[relays]]) or leave out --board",
            )
        if port is None:
            raise PnavError("board: no port given", "give --board PORT or [agent] board_port")
        self.board_profile = board_profile(self.profile)
        self.motor_relay = self._motor_relay(self.board_profile)
        board = Board(port, self.board_profile, self.raw_clock)
        self.board = board
        if self._attach_board is not None:
            self._attach_board(board)
        self._board_events = DropQueue()
        self._board_records = BoardRecords(board, lambda: self._ns(self.raw_clock.now_s()), link_log=True)
        board.listeners.append(self._on_board_event)
        try:
            board.connect(timeout_s=self.options.connect_timeout_s)
        except PnavError as error:
            if not self.optional("board"):
                raise _part_error("board", error) from error
            self._warn(f"board: {error} (waiting for it: [agent] optional lists board)")
            board.close()
            board.start()
        else:
            for warning in board.warnings():
                self._warn(f"board: {warning}")
            if self.motor_relay is not None:
                try:
                    board.set_relay(self.motor_relay, True)
                except PnavError as error:
                    raise _part_error(f"board (motor relay {self.motor_relay})", error) from error
                self._relay_handshake = board.core.counters.handshakes
                self._relay_switched_on = True
                self.event("motor_relay", f"{self.motor_relay} on")
        if not self.options.lockstep:
            self.link = LinkThread(board).start()

    def _motor_relay(self, board: BoardProfile) -> str | None:
        from pnav.agent.power_model import PowerModelConfig

        names = [relay.name for relay in board.relays]
        if self.config.motor_relay is not None:
            if self.config.motor_relay not in names:
                raise ProfileError(
                    f"profile {self.profile.path.name}: agent.motor_relay = {self.config.motor_relay!r} "
                    "is not a relay of the board",
                    f"use one of {', '.join(names) or '(no relays)'}",
                )
            return self.config.motor_relay
        motor_rail = PowerModelConfig.from_profile(self.profile).motor_rail
        return next((relay.name for relay in board.relays if relay.load_rail == motor_rail), None)

    def _open_drives(self) -> None:
        from pnav.motors.interface import CanConfig

        spec = self.options.can
        if spec == "none" or "can" not in self.profile.raw:
            why = "--can none" if spec == "none" else f"profile {self.profile.path.name} has no [can]"
            self._without("drives", "CAN drives", why, "give the drives' bus (--can socketcan:can0)")
            return
        can = CanConfig.from_profile(self.profile)
        if spec is not None:
            interface, separator, channel = spec.partition(":")
            if not separator or not interface or not channel:
                raise PnavError(
                    f"CAN drives: --can {spec!r} is not INTERFACE:CHANNEL",
                    "write e.g. socketcan:can0 or slcan:/dev/ttyACM1",
                )
            can = replace(can, interface=interface, channel=channel)
        self._can = can
        try:
            self.controller = self._start_controller(can)
        except PnavError as error:
            if not self.optional("drives"):
                raise _part_error("CAN drives", error) from error
            self._warn(f"CAN drives: {error} (runs without: [agent] optional lists drives)")

    def _start_controller(self, can: Any) -> MotorController:
        from pnav.motors.controller import MotorController

        options: dict[str, Any] = {}
        if self.options.can_options:
            options["bus_options"] = dict(self.options.can_options)
        controller = MotorController.from_profile(self.profile, self.clock, can=can, **options)
        controller.start()
        return controller

    # -------------------------------------------------------------------------------------- the loop

    def run(self, stop: Callable[[], bool] = lambda: False, *, duration_s: float | None = None) -> None:
        """step() every [agent] period_ms until stop() or duration_s of the clock; start() first if needed.
        A step that overruns its period starts the next one at once (no catching up)."""
        self.start()
        period_s = self.config.period_s
        next_s = self.raw_clock.now_s()
        end_s = None if duration_s is None else next_s + duration_s
        while not stop():
            if end_s is not None and self.raw_clock.now_s() >= end_s - 1e-9:
                break
            self.step()
            next_s += period_s
            now_s = self.raw_clock.now_s()
            if next_s < now_s:
                next_s = now_s
            self.wait_s(next_s - now_s)

    def wait_s(self, duration_s: float) -> None:
        """Wait on the agent's clock (in lock-step the board link is polled while time passes)."""
        if duration_s > 0:
            self.clock.sleep_s(duration_s)

    def step(self) -> None:
        """One iteration at clock.now_s()."""
        if not self.started or self.closed:
            raise PnavError("the agent is not running", "call start() first (or use it as a context manager)")
        now_s = self.raw_clock.now_s()
        self.status.time_s = now_s - self.start_s
        self.status.steps += 1
        self._step_board(now_s)
        self._step_jetson(now_s)
        self._step_inputs(now_s)
        self._step_planner(now_s)
        self._step_drives(now_s)
        self._step_dvfs(now_s)
        if now_s >= self._next_stats_s:
            self._next_stats_s = now_s + STATS_PERIOD_S
            self._stats()
        if now_s >= self._next_status_s:
            self._next_status_s = now_s + self.config.status_period_s
            self._print_status()

    # ----------------------------------------------------------------------------------- the board

    def _on_board_event(self, event: Any) -> None:
        """The Board's listener (in real time the link thread's): build the event's record where it happens
        (the meter as of this event) and hand both over, never blocking."""
        assert self._board_events is not None and self._board_records is not None
        self._board_events.put((event, self._board_records.on_event(event)))

    def _poll_in_wait(self) -> float | None:
        board = self.board
        if board is None or self.link is not None:
            return None
        board.poll()
        return board.poll_s

    def _step_board(self, now_s: float) -> None:
        from pnav.link.core import BoardReset, Connected, FaultReceived

        board = self.board
        if board is None:
            return
        if self.link is not None:
            self.link.check()
        else:
            board.poll()
        assert self._board_events is not None
        while (handed := self._board_events.get_nowait()) is not None:
            event, item = handed
            self._write_board_record(item)
            if item is not None and item[0] == "power":
                self._take_board_power(item[3])
            elif isinstance(event, Connected) and board.core.counters.handshakes > self._relay_handshake:
                self._motor_relay_again()
            elif isinstance(event, BoardReset):
                self.event("board_reset", event.reason)
            elif isinstance(event, FaultReceived):
                self.event("board_fault", f"{event.fault.kind.name.lower()} on channel {event.fault.channel}")
        if self._relay_command is not None and self._relay_command.done:
            command, self._relay_command = self._relay_command, None
            self.event("motor_relay", command.describe())
        self.status.board = board.core.state.value

    def _write_board_record(self, item: Any) -> None:
        if item is None or self.recorder is None or self._board_records is None:
            return
        text = self._board_records.write(self.recorder, (item[0], self._log_ns(ns=item[1]), *item[2:]))
        if text is not None:
            self.event("board", text)

    def _take_board_power(self, snapshot: PowerSnapshot) -> None:
        rails = {
            name: reading.power_w for name, reading in snapshot.rails.items() if reading.power_w is not None
        }
        total = math.nan if snapshot.total_power_w is None else snapshot.total_power_w
        self.last_board_power = BoardPower(self.raw_clock.now_s(), rails, total, fresh=not snapshot.stale)
        self.status.motor_w = rails.get(self.motor_rail, math.nan)
        self.status.board_w = total

    def _motor_relay_again(self) -> None:
        """After the board came back (a reset, an unplug) its relays are at their boot state: the motor
        relay goes on again, without waiting in the loop (the command is followed in later steps)."""
        from pnav import protocol as wire

        board = self.board
        if board is None or self.motor_relay is None or self.closed:
            return
        index = board.profile.relay(self.motor_relay).index
        mask = 1 << index

        def submit() -> Any:
            return board.core.submit(
                lambda rid: wire.SetRelays(request_id=rid, relay_mask=mask, relay_state=mask),
                name=f"SET_RELAYS {self.motor_relay}=on",
            )

        if self.link is not None:
            with self.link.lock:
                self._relay_command = submit()
        else:
            self._relay_command = submit()
        self._relay_handshake = board.core.counters.handshakes
        self._relay_switched_on = True
        self.event("board_connected", f"board back on {board.port}: motor relay {self.motor_relay} on again")

    # ---------------------------------------------------------------------------------- the Jetson

    def feed_tegrastats(self, line: str) -> None:
        """Hand one tegrastats line to an in-process tegrastats-stream source (the lock-step rig)."""
        from pnav.jetson.stream import TegrastatsStream

        if not isinstance(self.jetson, TegrastatsStream):
            raise PnavError(
                "the agent's Jetson source takes no lines in-process",
                "start it with jetson='tegrastats-stream' (or pass a TegrastatsStream)",
            )
        self.jetson.feed(line)

    def _step_jetson(self, now_s: float) -> None:
        source = self.jetson
        if source is None:
            return
        take = getattr(source, "take_samples", None)
        if callable(take):
            for timed in take():
                self._take_tegrastats(timed)
            return
        if now_s < self._next_jetson_s:
            return
        self._next_jetson_s = now_s + self.config.jetson_period_s
        power = source.read()
        if power is None:
            return
        cores: tuple[float | None, ...] = ()
        gpu_mhz = math.nan
        if self.dvfs is not None and self.dvfs.name != "none":
            state = self.dvfs.state()
            cores, gpu_mhz = tuple(state.cpu_mhz), state.gpu_mhz
        self._take_jetson(
            JetsonState(now_s, dict(power.rails_mw), power.total_mw, cores, gpu_mhz, source=power.source),
            power,
        )

    def _take_tegrastats(self, timed: TimedSample) -> None:
        from pnav.jetson.reader import clocks_from_sample, power_from_sample

        source = self.jetson
        assert source is not None
        power = power_from_sample(timed.sample, source.name)
        clocks = clocks_from_sample(timed.sample)
        state = JetsonState(
            stamp_s=timed.stamp_s,
            rails_mw=dict(power.rails_mw),
            total_mw=power.total_mw,
            cpu_core_mhz=clocks.cpu_core_mhz,
            gpu_mhz=clocks.gpu_mhz,
            cpu_load=clocks.cpu_load,
            gpu_load=clocks.gpu_load,
            source=source.name,
        )
        self._take_jetson(state, power)

    def _take_jetson(self, state: JetsonState, power: Any) -> None:
        self.last_jetson = state
        self.status.jetson_w = state.total_mw / 1000.0
        self.status.cpu_mhz = state.cpu_mhz
        self.status.gpu_mhz = state.gpu_mhz
        if self.recorder is not None:
            stamp_ns = self._log_ns(state.stamp_s)
            self.recorder.jetson(stamp_ns, power)
            if state.cpu_core_mhz or math.isfinite(state.gpu_mhz):
                self.recorder.jetson_clocks(
                    stamp_ns, state.cpu_core_mhz, state.cpu_load, state.gpu_mhz, state.gpu_load
                )

    # ---------------------------------------------------------------------------------- the inputs

    def _step_inputs(self, now_s: float) -> None:
        if self.inputs is None:
            return
        events = self.inputs.poll(now_s)
        for event in sorted(events, key=lambda item: item.stamp_s):
            if not isinstance(event.stamp_s, float | int) or not math.isfinite(event.stamp_s):
                self._refuse(f"{type(event).__name__} with stamp {event.stamp_s!r}")
                continue
            if event.stamp_s > now_s + FUTURE_TOLERANCE_S:
                self._refuse(
                    f"{type(event).__name__} stamped {event.stamp_s - now_s:.3f} s in the future: "
                    "the source is on another clock"
                )
                continue
            try:
                self._take_input(now_s, event)
            except PnavError as error:  # a value a part refuses: that input is dropped, the loop goes on
                self._refuse(f"{type(event).__name__}: {error}")

    def _refuse(self, text: str) -> None:
        """Count a refused input; record each reason the first time it comes (no flood: the count is in the
        stop event)."""
        self.status.inputs_refused += 1
        if text not in self._input_refused and len(self._input_refused) < DISTINCT_REFUSALS:
            self._input_refused.add(text)
            self.event("input_refused", text)

    def _take_input(self, now_s: float, event: InputEvent) -> None:
        recorder = self.recorder
        header_ns = self._ns(event.stamp_s)
        if isinstance(event, LaserScan):
            if recorder is not None:
                recorder.scan(self._log_ns(now_s), header_ns, event)
            self._on_scan(now_s, event)
        elif isinstance(event, Odometry):
            values = (event.pose.x_m, event.pose.y_m, event.pose.yaw_rad)
            twist = event.twist
            if not all(math.isfinite(v) for v in (*values, twist.linear_x_m_s, twist.angular_z_rad_s)):
                raise PnavError("odometry is not finite", "fix the odometry's source")
            self._odometry_from_inputs = True
            self.pose.add_odometry(event.stamp_s, event.pose)
            self._odometry_twist = event.twist
            if recorder is not None:
                recorder.odometry(self._log_ns(now_s), header_ns, event)
        elif isinstance(event, ParticleCloud):
            self._confidence = confidence_ratio(event)
            estimate = cloud_estimate(event)
            if estimate is not None:
                self.pose.add_estimate(event.stamp_s, estimate)
            if recorder is not None:
                recorder.particles(self._log_ns(now_s), header_ns, event)
        elif isinstance(event, CameraFrame):
            pose = self.pose.odometry_at(event.stamp_s)
            if pose is not None:
                self._fov_overlap = self.fov.update(pose)
        elif isinstance(event, Plan):
            # The robot's own planner's plans feed the waypoint monitor while the agent is not planning.
            if not self._agent_plans():
                speed = self._speed_m_s(self._twist())
                self.last_waypoint_state = self.waypoints.update(
                    event, self.pose.map_pose() if event.kind == "local" else None, speed
                )
            if recorder is not None:
                recorder.plan(self._log_ns(now_s), header_ns, event)
        elif isinstance(event, MapUpdate):
            self._on_map(now_s, event.map)
            if recorder is not None:
                recorder.occupancy_map(self._log_ns(now_s), header_ns, event.map)
        elif isinstance(event, Goals):
            self._on_goals(now_s, event)
            if recorder is not None:
                recorder.goals(self._log_ns(now_s), event.waypoints, event.loop)
        elif isinstance(event, Detections):
            if recorder is not None:
                recorder.detections(self._log_ns(now_s), header_ns, event.people)
        elif isinstance(event, VelocityCommand):
            self._input_command = event.twist
        elif isinstance(event, DriveFeedback):
            if self.controller is None:
                self._feedback_twist = event.twist
        else:
            raise PnavError(f"unknown input {type(event).__name__}", "give one of pnav.agent.inputs' events")

    def _twist(self) -> Twist:
        """The robot's body twist: the drives' feedback, else the odometry's, else the last command seen."""
        for twist in (self._feedback_twist, self._odometry_twist, self._input_command):
            if twist is not None:
                return twist
        return Twist()

    @staticmethod
    def _speed_m_s(twist: Twist) -> float:
        return math.hypot(twist.linear_x_m_s, twist.linear_y_m_s)

    # ----------------------------------------------------------------------- scans and decisions

    def _on_scan(self, now_s: float, scan: LaserScan) -> None:
        self._scan = scan
        twist = self._twist()
        estimate = self.collision.update(scan, twist)
        self.last_estimate = estimate
        self.status.scans += 1
        self.status.ttc_s = estimate.ttc_s
        self.status.ttc_window_s = estimate.ttc_window_s
        waypoint = self.last_waypoint_state
        status = waypoint.status if waypoint is not None else PlanStatus.PLANNING
        trend = waypoint.trend if waypoint is not None else PlanTrend.UNKNOWN
        speed = self._speed_m_s(twist)
        if self.recorder is not None:
            from pnav.recording import MonitorRecord

            self.recorder.monitors(
                self._log_ns(now_s),
                self._ns(scan.stamp_s),
                MonitorRecord(
                    ttc_s=estimate.ttc_s,
                    ttc_window_s=estimate.ttc_window_s,
                    ttc_horizon_s=self.collision.config.horizon_s,
                    speed_m_s=speed,
                    fov_overlap=self._fov_overlap,
                    confidence_ratio=self._confidence,
                    plan_status=status.value,
                    plan_trend=trend.value,
                ),
            )
        if self.coordinator is None:
            return
        # The coordinator's t_c is the TTC on the robot's way (its current motion, or straight ahead at
        # V_max at rest; docs/pnav.md says why not the window's worst case); its horizon is the TTC's.
        inputs = CoordinatorInputs(
            stamp_s=scan.stamp_s,
            fov_overlap=self._fov_overlap,
            particle_confidence=self._confidence,
            planner_progressing=trend is PlanTrend.PROGRESS,
            planner_deviating=trend is PlanTrend.DEVIATION,
            planner_status=status,
            ttc_s=estimate.path_ttc_s,
            ttc_horizon_s=self.collision.config.horizon_s,
            speed_mps=speed,
            ttc_speed_mps=estimate.path_speed_m_s,
            path_ttc_s=estimate.path_ttc_s,
            path_speed_mps=estimate.path_speed_m_s,
        )
        decision = self.coordinator.decide(inputs)
        self._apply(now_s, decision)

    def _apply(self, now_s: float, decision: Decision) -> None:
        self.last_decision = decision
        self.status.decisions += 1
        self.status.mode = decision.mode.value
        if self.dvfs_policy_name == "pnav":
            self._dvfs_step(now_s, decision)
        self._configure_planner(
            _Settings(
                decision.planner_theta, float(decision.controller_frequency_hz), decision.velocity_cap_mps
            )
        )
        settings = NavigationSettings(
            max_particles=decision.max_particles,
            amcl_beams=decision.amcl_beams,
            yolo_wait_ms=decision.yolo_wait_ms,
            controller_frequency_hz=decision.controller_frequency_hz,
        )
        if settings != self.last_settings and self.inputs is not None:
            self.last_settings = settings
            self.settings_accepted = bool(self.inputs.apply(settings))
        if self.recorder is not None:
            from pnav.recording import DecisionRecord

            cpu, gpu = self.dvfs.requested if self.dvfs is not None else (None, None)
            self.recorder.decision(
                self._log_ns(now_s),
                self._ns(decision.stamp_s),
                DecisionRecord(
                    policy=self.policy,
                    mode=decision.mode.value,
                    cpu_mhz=decision.cpu_mhz,
                    gpu_mhz=decision.gpu_mhz,
                    yolo_wait_ms=decision.yolo_wait_ms,
                    max_particles=decision.max_particles,
                    amcl_beams=decision.amcl_beams,
                    controller_frequency_hz=decision.controller_frequency_hz,
                    planner_theta=decision.planner_theta,
                    velocity_cap_mps=decision.velocity_cap_mps,
                    safe_time_s=decision.safe_time_s,
                    constraint_met=decision.constraint_met,
                    predicted_power_w=decision.predicted_power_w,
                    reason=decision.reason,
                    requested_cpu_mhz=cpu,
                    requested_gpu_mhz=gpu,
                    settings_accepted=self.settings_accepted,
                ),
            )

    def _configure_planner(self, settings: _Settings) -> None:
        """The coordinator's knobs in force from now on; the planner takes what differs from its own."""
        self._settings = settings
        planner = self.planner
        if planner is None:
            return
        current = planner.settings
        changes: dict[str, float] = {}
        if settings.planner_theta != current.theta_power:
            changes["theta_power"] = settings.planner_theta
        if settings.controller_frequency_hz != current.controller_frequency_hz:
            changes["controller_frequency_hz"] = settings.controller_frequency_hz
        if settings.speed_cap_m_s != current.speed_cap_m_s:
            changes["speed_cap_m_s"] = settings.speed_cap_m_s
        if changes:
            planner.configure(**changes)

    # --------------------------------------------------------------------------------- the planner

    def _agent_plans(self) -> bool:
        return self.planner is not None and bool(self.goals)

    def _on_map(self, now_s: float, grid: OccupancyMap) -> None:
        predictor = self.model.motor if (self.model is not None and self.coordinated) else None
        planner = PowerAwarePlanner(self.planner_config, grid, predictor)
        self.planner = planner
        self._configure_planner(self._settings)
        if self.goals:
            planner.set_goal(now_s, self.goals[self.goal_index])
        self.event("map", f"{grid.width_cells} x {grid.height_cells} cells of {grid.resolution_m:g} m")

    def _on_goals(self, now_s: float, goals: Goals) -> None:
        for pose in goals.waypoints:
            if not all(math.isfinite(value) for value in (pose.x_m, pose.y_m, pose.yaw_rad)):
                raise PnavError(f"goal {pose} is not finite", "give goals with finite x, y and yaw")
        self.goals = tuple(goals.waypoints)
        self.goal_index = 0
        self.goal_loop = goals.loop
        if not self.goals:
            if self.planner is not None:
                self.planner.cancel()
            return
        if self.planner is not None:
            self.planner.set_goal(now_s, self.goals[0])
        self.status.goal = f"1/{len(self.goals)}"

    def _step_planner(self, now_s: float) -> None:
        planner = self.planner
        if planner is None or not self.goals or now_s < self._next_plan_s:
            return
        # The next cycle one period on; after an overrun (or the first cycle) one period from now.
        period_s = planner.settings.period_s
        self._next_plan_s += period_s
        if self._next_plan_s <= now_s:
            self._next_plan_s = now_s + period_s
        pose = self.pose.map_pose()
        if pose is None:
            return
        output = planner.step(now_s, pose, self._twist(), self._scan)
        self.status.planner = output.status.value
        twist = self._capped(output.command.twist)
        recorder = self.recorder
        if recorder is not None:
            stamp_ns = self._log_ns(now_s)
            if output.new_plan or output.status is PlannerStatus.PLANNING:
                recorder.plan(stamp_ns, self._ns(now_s), output.global_plan)
            recorder.plan(stamp_ns, self._ns(now_s), output.local_plan)
        speed = self._speed_m_s(self._twist())
        self.waypoints.update(output.global_plan, None, speed)
        self.last_waypoint_state = self.waypoints.update(output.local_plan, pose, speed)
        self._send_command(now_s, twist)
        if output.status is PlannerStatus.GOAL_REACHED:
            self._next_goal(now_s)
        elif output.status is PlannerStatus.FAILED:
            if output.reason != self._goal_failed:  # once per reason, not once per planner cycle
                self._goal_failed = output.reason
                self.event("goal_failed", output.reason)
            self._retry_goal(now_s, planner)
        else:
            self._goal_failed = ""
            self._goal_failed_s = math.nan

    def _retry_goal(self, now_s: float, planner: PowerAwarePlanner) -> None:
        """A failed goal is tried again after goal_retry_s of standing still (0: never): a person standing on
        a waypoint, or in the only way to it, has usually left by then, and a patrol should not end there."""
        retry_s = self.config.goal_retry_s
        if retry_s <= 0.0 or not self.goals:
            return
        if math.isnan(self._goal_failed_s):
            self._goal_failed_s = now_s
        elif now_s - self._goal_failed_s >= retry_s:
            self._goal_failed_s = math.nan
            self.event(
                "goal_retry", f"goal {self.goal_index + 1} of {len(self.goals)} again after {retry_s:g} s"
            )
            planner.set_goal(now_s, self.goals[self.goal_index])

    def _capped(self, twist: Twist) -> Twist:
        cap = self._settings.speed_cap_m_s
        speed = self._speed_m_s(twist)
        if not math.isfinite(cap) or speed <= cap:
            return twist
        scale = cap / speed if speed > 0 else 0.0
        return Twist(twist.linear_x_m_s * scale, twist.linear_y_m_s * scale, twist.angular_z_rad_s)

    def _next_goal(self, now_s: float) -> None:
        planner = self.planner
        assert planner is not None
        reached = self.goal_index
        self.event("goal_reached", f"goal {reached + 1} of {len(self.goals)} at {now_s:.3f} s")
        self.goal_index += 1
        if self.goal_index >= len(self.goals):
            if not self.goal_loop:
                self.goals = ()
                self.status.goal = "done"
                return
            self.goal_index = 0
            self.status.loops_completed += 1
            self.event("loop_completed", f"loop {self.status.loops_completed} at {now_s:.3f} s")
        planner.set_goal(now_s, self.goals[self.goal_index])
        self.status.goal = f"{self.goal_index + 1}/{len(self.goals)}"

    def _send_command(self, now_s: float, twist: Twist) -> None:
        from pnav.motors.interface import MotorError

        controller = self.controller
        if controller is None:
            return
        try:
            controller.command(twist)
        except MotorError as error:  # refused (a latched fault, the bus off): the drives hold still
            if str(error) != self._command_refused:
                self._command_refused = str(error)
                self.event("command_refused", str(error))
            return
        self._command_refused = ""
        self.status.commands += 1
        if self.recorder is not None:
            self.recorder.command(self._log_ns(now_s), twist)

    # ---------------------------------------------------------------------------------- the drives

    def _step_drives(self, now_s: float) -> None:
        from pnav.motors.interface import MotorError

        controller = self.controller
        if controller is None:
            if self._can is not None and now_s >= self._next_drive_reset_s and not self.closed:
                self._next_drive_reset_s = now_s + self.config.drive_reset_period_s
                self._restart_drives()
            return
        try:
            status = controller.step()
        except MotorError as error:  # the adapter went away: close what is left, start again later
            self.event("drives_lost", str(error))
            self._drop_controller()
            self._next_drive_reset_s = now_s + self.config.drive_reset_period_s
            return
        self.last_drive_status = status
        self.status.drives = status.mode
        self._feedback_twist = status.measured
        if not self._odometry_from_inputs:
            self.pose.add_odometry(now_s, status.pose)
        if self.recorder is not None:
            self.recorder.drive_feedback(
                self._log_ns(now_s),
                [wheel.name for wheel in status.wheels],
                [wheel.velocity_rpm for wheel in status.wheels],
                [
                    math.nan if wheel.current_ma is None else wheel.current_ma / 1000.0
                    for wheel in status.wheels
                ],
                status.measured,
            )
        faults = "; ".join(fault.describe() for fault in status.faults)
        if status.bus_fault is not None:
            faults = "; ".join(filter(None, (faults, status.bus_fault.describe())))
        if faults != self._drive_fault_text:
            self._drive_fault_text = faults
            self.event("drive_fault" if faults else "drives_ok", faults or "no drive fault")
        if status.faults and now_s >= self._next_drive_reset_s:
            self._next_drive_reset_s = now_s + self.config.drive_reset_period_s
            try:
                controller.reset_faults()
            except MotorError as error:
                self.event("drives_reset", f"not yet: {error}")
            else:
                self.event("drives_reset", "faults cleared, drives enabled")

    def _drop_controller(self) -> None:
        controller, self.controller = self.controller, None
        if controller is None:
            return
        try:
            controller.backend.close()
        except Exception as error:  # the bus is already gone: nothing more can be told to it
            self.event("drives_lost", f"closing the bus: {type(error).__name__}: {error}")
        controller.mode = "idle"
        self.status.drives = "lost"

    def _restart_drives(self) -> None:
        try:
            self.controller = self._start_controller(self._can)
        except PnavError as error:
            self.event("drives_restart", f"not yet: {error}")
        else:
            self.event("drives_restart", f"drives back on {self._can.interface} {self._can.channel}")

    # ------------------------------------------------------------------------------------ DVFS

    def _step_dvfs(self, now_s: float) -> None:
        if self.dvfs_policy is None:
            return
        # pnav: the decisions set the clocks (in _apply); here only the watchdog is fed.
        self._dvfs_step(now_s, None)

    def _dvfs_step(self, now_s: float, decision: Decision | None) -> None:
        from pnav.dvfs.interface import DvfsError

        policy = self.dvfs_policy
        if policy is None:
            return
        try:
            request = policy.step(now_s, decision)
        # A refused write (the backend reads a limit back before it writes: a file gone bad is an OSError):
        # the governors go back, the next decision tries again.
        except (DvfsError, OSError) as error:
            try:
                policy.backend.restore()
            except DvfsError as restore_error:
                text = f"{error}; restoring: {restore_error}"
            else:
                text = f"{error}; governors restored"
            if text != self._dvfs_error:  # once per kind of failure, not at every decision
                self.event("dvfs_error", text)
            self._dvfs_error = text
            self.status.dvfs_errors += 1
        else:
            if request is not None:  # a write went through: a later refusal is news again
                self._dvfs_error = ""

    # ---------------------------------------------------------------------------------- the rest

    def _stats(self) -> None:
        recorder = self.recorder
        if recorder is None:
            return
        board = self.board
        if board is not None:
            if self.link is not None:
                with self.link.lock:
                    counters = board.core.link_counters()
            else:
                counters = board.core.link_counters()
            recorder.link_stats(self._log_ns(), counters)
        recorder.checkpoint()

    def _print_status(self) -> None:
        if self.options.quiet:
            return
        stream = self._stream()
        ending = "\r" if getattr(stream, "isatty", lambda: False)() else "\n"
        stream.write(self.status.line() + ending)
        stream.flush()

    # --------------------------------------------------------------------------------- safe exit

    def close(self) -> None:
        """The safe exit: drives quick-stopped, frequencies restored, motor relay off, recording closed.
        Every action is tried even when one before it failed; the first failure is raised at the end."""
        if self.closed:
            return
        self.closed = True
        failures: list[BaseException] = []

        def attempt(what: str, action: Callable[[], None]) -> None:
            try:
                action()
            except Exception as error:  # the safe exit goes on: each remaining part is made safe too
                failures.append(error)
                self.event("exit_error", f"{what}: {type(error).__name__}: {error}")

        attempt("drives", self._stop_drives)
        attempt("DVFS", self._restore_dvfs)
        attempt("board", self._release_board)
        attempt("inputs", self._close_inputs)
        attempt("Jetson", self._close_jetson)
        attempt("recording", self._close_recording)
        if failures:
            first = failures[0]
            if isinstance(first, PnavError):
                raise first
            raise PnavError(
                f"the safe exit met {type(first).__name__}: {first}", "see the recording's events"
            )

    def _stop_drives(self) -> None:
        controller = self.controller
        if controller is None:
            return
        self.controller = None
        backend = controller.backend
        try:
            backend.quick_stop()
            deadline_s = self.raw_clock.now_s() + STOP_WAIT_S
            while self.raw_clock.now_s() < deadline_s:
                readings = backend.readings()
                if all(abs(reading.velocity_rpm) <= STOP_SPEED_RPM for reading in readings.values()):
                    break
                self.clock.sleep_s(0.02)
            states = sorted({reading.state for reading in backend.readings().values()})
            self.event("drives_stopped", f"quick stop: {', '.join(states)}")
        finally:
            backend.close()
            controller.mode = "idle"

    def _restore_dvfs(self) -> None:
        backend = self.dvfs
        if backend is None:
            return
        self.dvfs = None
        backend.close()
        self.event("dvfs_restored", f"{backend.name}: governors and limits as found")

    def _release_board(self) -> None:
        board = self.board
        if board is None:
            return
        link, self.link = self.link, None
        try:
            if link is not None:
                link.stop()
            if self.motor_relay is None or not self._relay_switched_on:
                pass
            elif board.core.connected:
                board.set_relay(self.motor_relay, False)
                self.event("motor_relay", f"{self.motor_relay} off")
                # The relay's new state in the recording: the telemetry that follows the command.
                self._step_board_records()
            else:
                self.event(
                    "motor_relay", f"board not connected: {self.motor_relay} goes off by the board's failsafe"
                )
        finally:
            board.close()

    def _step_board_records(self) -> None:
        board = self.board
        if board is None or self._board_events is None:
            return
        board.wait_until(lambda: False, 2.0 / max(1, board.profile.board.telemetry_rate_hz))
        while (handed := self._board_events.get_nowait()) is not None:
            self._write_board_record(handed[1])

    def _close_inputs(self) -> None:
        inputs, self.inputs = self.inputs, None
        if inputs is not None:
            inputs.close()

    def _close_jetson(self) -> None:
        jetson, self.jetson = self.jetson, None
        if jetson is not None:
            jetson.close()

    def _close_recording(self) -> None:
        recorder = self.recorder
        if recorder is None:
            return
        dropped = 0 if self._board_events is None else self._board_events.dropped
        self.event(
            "stopped",
            f"after {self.status.steps} steps; inputs refused: {self.status.inputs_refused}; "
            f"DVFS writes refused: {self.status.dvfs_errors}; board records dropped: {dropped}",
        )
        self.recorder = None
        recorder.close()

    def __enter__(self) -> Agent:
        return self.start()

    def __exit__(self, *exc_info: object) -> None:
        self.close()


__all__ = [
    "AGENT_KEYS",
    "POLICIES",
    "Agent",
    "AgentConfig",
    "AgentOptions",
    "AgentStatus",
    "PoseKeeper",
    "PowerPredictors",
    "Predictors",
    "cloud_estimate",
    "compose",
    "inverse",
]
