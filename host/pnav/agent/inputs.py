"""The robot's navigation-side inputs and knobs, as the agent sees them: `RobotInputs`, and sources by spec.

A source hands the agent what the robot's stack produces (scans, odometry, the localization's particles,
plans, the static map, goals, camera frames, detections) and takes the coordinator's navigation settings
(particles, beams, the detector's wait, the controller's rate). The agent polls it once per step:

    inputs = create_inputs("bag:run.bag", InputContext(profile, clock))
    inputs.open()
    for event in inputs.poll(clock.now_s()):   # everything new since the last poll, in stamp order
        ...
    accepted = inputs.apply(NavigationSettings(500, 30, 200, 10))
    inputs.close()

Stamps (`stamp_s`) are seconds on the agent's clock (the `Clock` given to the agent): the time the data
refers to (a ROS header stamp converted to the agent's clock, a bag message's time shifted to the
replay's start). A source converts its own time line; the agent never sees another.

Sources by spec string, loaded only when asked for (as python-can loads its interfaces): `bag:PATH` (this
module: a recorded ROS 1 or ROS 2 bag replayed at the pace of the clock), and whatever installed
distributions register in the entry-point group `pnav.inputs` (pnav-sim: `sim:SOCKET`, the virtual robot
across processes; issue 13: `ros1`, `ros2`). An entry point is named after the spec's kind (the part before
the first ':') and points at a factory `factory(argument: str, context: InputContext) -> RobotInputs`
(argument: the part after the ':', "" when there is none). The lock-step rig passes an in-process
RobotInputs object to the agent directly.
"""

from __future__ import annotations

import abc
import importlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import DriveFeedback, LaserScan, Odometry, ParticleCloud, Plan, VelocityCommand
from pnav.clock import Clock
from pnav.errors import PnavError
from pnav.geometry import Pose2D
from pnav.profile import Profile

if TYPE_CHECKING:
    from pnav.agent.bag_inputs import BagInputs, BagMessage

ENTRY_POINT_GROUP = "pnav.inputs"
MAP_TYPE = "nav_msgs/msg/OccupancyGrid"
GOALS_TYPE = "pnav_msgs/msg/Goals"
# The parameter ranges a source is given (the coordinator's table; pnav.agent.coordinator checks the
# profile against the same ranges).
MAX_PARTICLES_RANGE = (1, 100_000)
AMCL_BEAMS_RANGE = (1, 10_000)
YOLO_WAIT_RANGE_MS = (0, 10_000)
CONTROLLER_FREQUENCY_RANGE_HZ = (1, 100)


@dataclass(frozen=True)
class MapUpdate:
    """The static map (nav_msgs/OccupancyGrid on /map), new or changed."""

    stamp_s: float
    map: OccupancyMap


@dataclass(frozen=True)
class Goals:
    """The waypoints to drive to, in the map frame, in order; loop: start again after the last."""

    stamp_s: float
    waypoints: tuple[Pose2D, ...]
    loop: bool = False


@dataclass(frozen=True)
class CameraFrame:
    """A camera image was taken at stamp_s: the FOV overlap monitor takes the robot's pose at that stamp."""

    stamp_s: float


@dataclass(frozen=True)
class Detections:
    """The detector's people in one image (YOLO's role), in the map frame: (x_m, y_m, radius_m) each."""

    stamp_s: float
    people: tuple[tuple[float, float, float], ...]


InputEvent = (
    LaserScan
    | Odometry
    | VelocityCommand
    | ParticleCloud
    | Plan
    | DriveFeedback
    | MapUpdate
    | Goals
    | CameraFrame
    | Detections
)
INPUT_EVENT_TYPES: tuple[type, ...] = (
    LaserScan,
    Odometry,
    VelocityCommand,
    ParticleCloud,
    Plan,
    DriveFeedback,
    MapUpdate,
    Goals,
    CameraFrame,
    Detections,
)


def _check_int(name: str, value: int, limits: tuple[int, int], unit: str = "") -> None:
    low, high = limits
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        suffix = f" {unit}" if unit else ""
        raise PnavError(f"navigation setting {name} = {value!r} is invalid", f"give {low}..{high}{suffix}")


@dataclass(frozen=True)
class NavigationSettings:
    """What the robot's localization, detector and stack take from the coordinator (the paper's knobs)."""

    max_particles: int
    amcl_beams: int
    yolo_wait_ms: int
    controller_frequency_hz: int

    def __post_init__(self) -> None:
        _check_int("max_particles", self.max_particles, MAX_PARTICLES_RANGE)
        _check_int("amcl_beams", self.amcl_beams, AMCL_BEAMS_RANGE)
        _check_int("yolo_wait_ms", self.yolo_wait_ms, YOLO_WAIT_RANGE_MS, "ms")
        _check_int(
            "controller_frequency_hz", self.controller_frequency_hz, CONTROLLER_FREQUENCY_RANGE_HZ, "Hz"
        )


@dataclass(frozen=True)
class InputContext:
    """What a source may need to build itself: the robot profile and the agent's clock (a source that
    stamps on another time line converts to this one)."""

    profile: Profile
    clock: Clock


class RobotInputs(abc.ABC):
    """The robot's navigation-side inputs (what its stack publishes) and knobs (what it takes)."""

    name: str = ""

    @abc.abstractmethod
    def open(self) -> None:
        """Connect to the source; PnavError (one line) if it cannot be reached."""

    @abc.abstractmethod
    def poll(self, now_s: float) -> list[InputEvent]:
        """Everything new since the last poll, in stamp order (stamps on the agent's clock, <= now_s)."""

    @abc.abstractmethod
    def apply(self, settings: NavigationSettings) -> bool:
        """Hand the settings to the robot's localization, detector and stack; True when they were taken."""

    @abc.abstractmethod
    def close(self) -> None:
        """Let go of the source (safe to call twice)."""

    def __enter__(self) -> RobotInputs:
        self.open()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------- the registry

InputsFactory = Callable[[str, InputContext], RobotInputs]
# Built-in kinds: "module:factory", imported only when asked for.
BUILTIN_INPUTS: dict[str, str] = {
    "bag": "pnav.agent.inputs:bag_inputs_factory",
    "ros1": "pnav.ros.ros1.inputs:ros1_inputs_factory",
}
SPEC_FIX = (
    "give bag:PATH (a recorded ROS 1 or ROS 2 bag), or a kind an installed distribution provides "
    "(pnav-sim: sim:SOCKET; ROS: ros1, ros2)"
)


def _load(entry: str) -> InputsFactory:
    module_name, _, attribute = entry.partition(":")
    factory: InputsFactory = getattr(importlib.import_module(module_name), attribute)
    return factory


def _plugin_factories() -> dict[str, Any]:
    from importlib.metadata import entry_points

    found: dict[str, Any] = {}
    for entry_point in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(entry_point.name, entry_point)  # a second one is the same dist found twice
    return found


def inputs_kinds() -> list[str]:
    """The kinds of spec this installation knows: built in and registered through `pnav.inputs`."""
    return sorted({*BUILTIN_INPUTS, *_plugin_factories()})


def split_spec(spec: str) -> tuple[str, str]:
    """(kind, argument) of a spec such as "bag:run.bag" or "ros2"; PnavError for an empty one."""
    kind, _, argument = spec.strip().partition(":")
    if not kind:
        raise PnavError(f"inputs spec {spec!r} names no kind", SPEC_FIX)
    return kind, argument


def create_inputs(spec: str, context: InputContext) -> RobotInputs:
    """The source a spec names (not opened yet); one-line PnavError for an unknown or unloadable kind."""
    kind, argument = split_spec(spec)
    if kind in BUILTIN_INPUTS:
        factory = _load(BUILTIN_INPUTS[kind])
    else:
        plugins = _plugin_factories()
        if kind not in plugins:
            known = ", ".join(inputs_kinds())
            raise PnavError(f"unknown inputs spec {spec!r} (kinds installed here: {known})", SPEC_FIX)
        try:
            factory = plugins[kind].load()
        except Exception as error:  # a broken plugin is the user's install, not a crash of the agent
            raise PnavError(
                f"inputs kind {kind!r} ({plugins[kind].value}) cannot be loaded "
                f"({type(error).__name__}: {error})",
                "reinstall the distribution that provides it",
            ) from error
    inputs = factory(argument, context)
    if not isinstance(inputs, RobotInputs):
        raise PnavError(
            f"inputs kind {kind!r} built a {type(inputs).__name__}, not a RobotInputs",
            "report this to the distribution that provides it",
        )
    return inputs


# -------------------------------------------------------------------------------- bag:PATH, a replay


def _stamped(value: Any, stamp_s: float) -> Any:
    """The same input with another stamp (the dataclasses of pnav.agent.types are frozen)."""
    from dataclasses import replace

    return replace(value, stamp_s=stamp_s)


class BagReplayInputs(RobotInputs):
    """A recorded bag (ROS 1 .bag, ROS 2 folder, .db3 or .mcap) replayed at the pace of the agent's clock.

    Messages are read through pnav.agent.bag_inputs (topics found by type, as `pnav replay` does) and come
    out when the clock has moved as far past the replay's start (the first poll) as the message lies past
    the bag's first message; their stamps are shifted onto the agent's clock. A bag carries no camera
    frames: each odometry message also stands for one (a CameraFrame at its stamp), as `pnav replay` takes
    the FOV overlap per odometry message. A bag the agent recorded also gives back its static map (/map,
    nav_msgs/OccupancyGrid) and its goals (/pnav/goals, pnav_msgs/Goals). Messages the bag's reader refuses
    are skipped and counted (`refused`). A bag cannot take settings: apply() keeps the last ones
    (`applied`) and returns False.
    """

    name = "bag"

    def __init__(self, path: str | Path, topics: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.topics = dict(topics or {})
        self.refused = 0
        self.replayed = 0
        self.applied: NavigationSettings | None = None
        self._bag: BagInputs | None = None
        self._messages: Iterator[BagMessage] | None = None
        self._pending: BagMessage | None = None
        self._bag_start_s: float | None = None
        self._replay_start_s: float | None = None
        self._extras: list[tuple[float, InputEvent]] = []
        self._exhausted = False

    def open(self) -> None:
        from pnav.agent.bag_inputs import BagInputs

        bag = BagInputs(self.path, self.topics)
        try:
            bag.open()
        except BaseException:
            bag.close()
            raise
        if not bag.roles:
            bag.close()
            raise PnavError(
                f"inputs bag {self.path} has none of the topics the agent uses",
                "give a bag with LaserScan, Odometry, PoseArray or ParticleCloud, or Path messages",
            )
        self._bag = bag
        self._messages = bag.messages()
        self._extras = self._map_and_goals(bag.available)

    @property
    def finished(self) -> bool:
        """Every message of the bag has been handed out."""
        return self._exhausted and self._pending is None and not self._extras

    def _map_and_goals(self, available: dict[str, str]) -> list[tuple[float, InputEvent]]:
        """The bag's maps and goal sets (bag time, event stamped with it), read once at open."""
        wanted = {topic for topic, msgtype in available.items() if msgtype in (MAP_TYPE, GOALS_TYPE)}
        if not wanted:
            return []
        from rosbags.highlevel import AnyReader

        from pnav.agent.bag_inputs import _yaw

        found: list[tuple[float, InputEvent]] = []
        with AnyReader([self.path]) as reader:
            connections = [connection for connection in reader.connections if connection.topic in wanted]
            for connection, stamp_ns, raw in reader.messages(connections=connections):
                t_s = stamp_ns / 1e9
                try:
                    message: Any = reader.deserialize(raw, connection.msgtype)
                    if connection.msgtype == MAP_TYPE:
                        info = message.info
                        origin = info.origin
                        grid = OccupancyMap.from_int8(
                            message.data,
                            int(info.width),
                            int(info.height),
                            float(info.resolution),
                            float(origin.position.x),
                            float(origin.position.y),
                            _yaw(origin.orientation),
                        )
                        found.append((t_s, MapUpdate(t_s, grid)))
                    else:
                        waypoints = tuple(
                            Pose2D(float(pose.position.x), float(pose.position.y), _yaw(pose.orientation))
                            for pose in message.waypoints
                        )
                        found.append((t_s, Goals(t_s, waypoints, bool(message.loop))))
                except Exception:  # a map the planner refuses, a type the bag does not define: skipped
                    self.refused += 1
        found.sort(key=lambda item: item[0])
        return found

    def _next(self) -> BagMessage | None:
        if self._pending is None and self._messages is not None:
            self._pending = next(self._messages, None)
            if self._pending is None:
                self._exhausted = True
                self._messages = None
        return self._pending

    def poll(self, now_s: float) -> list[InputEvent]:
        if self._replay_start_s is None:
            self._replay_start_s = now_s
        start_s = self._replay_start_s
        events: list[InputEvent] = []
        while True:
            message = self._next()
            message_t_s = math.inf if message is None else message.t_s
            extra_t_s = self._extras[0][0] if self._extras else math.inf
            t_s = min(message_t_s, extra_t_s)
            if t_s == math.inf:
                break
            if self._bag_start_s is None:
                self._bag_start_s = t_s
            stamp_s = start_s + (t_s - self._bag_start_s)
            if stamp_s > now_s:
                break
            if extra_t_s <= message_t_s:
                events.append(_stamped(self._extras.pop(0)[1], stamp_s))
                self.replayed += 1
                continue
            assert message is not None
            self._pending = None
            if message.value is None:
                self.refused += 1
                continue
            value = _stamped(message.value, stamp_s)
            events.append(value)
            if isinstance(value, Odometry):
                events.append(CameraFrame(stamp_s))
            self.replayed += 1
        return events

    def apply(self, settings: NavigationSettings) -> bool:
        self.applied = settings
        return False

    def close(self) -> None:
        if self._bag is not None:
            self._bag.close()
            self._bag = None
        self._messages = None


def bag_inputs_factory(argument: str, context: InputContext) -> RobotInputs:
    """`bag:PATH`."""
    if not argument:
        raise PnavError("inputs spec bag: names no bag", "write bag:PATH, e.g. bag:run.bag")
    return BagReplayInputs(argument)


__all__ = [
    "ENTRY_POINT_GROUP",
    "BagReplayInputs",
    "CameraFrame",
    "Detections",
    "Goals",
    "InputContext",
    "InputEvent",
    "MapUpdate",
    "NavigationSettings",
    "RobotInputs",
    "create_inputs",
    "inputs_kinds",
    "split_spec",
]
