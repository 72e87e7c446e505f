"""`ros2`: the agent's RobotInputs from a ROS 2 (Nav2) robot, over DDS, and its knobs as Nav2 parameters.

    pnav agent --inputs ros2                       # ROS_DOMAIN_ID, CYCLONEDDS_URI as Nav2 has them
    pnav agent --inputs ros2:domain=7,config=loopback,detector=

Subscriptions (topic names and QoS: pnav.ros.ros2.dds.NAV2_TOPICS; each topic can be renamed or turned off
with an empty value): /scan (best effort), /odom, /cmd_vel, /particle_cloud (nav2_msgs/ParticleCloud, best
effort as nav2_amcl publishes it) and /particlecloud (geometry_msgs/PoseArray), /plan, /local_plan, /tf,
/map (transient local: the map arrives even when it was published before the agent joined), when `goal`
names it a goal topic (RViz's /goal_pose: for a robot whose drives the agent commands itself; beside Nav2,
Nav2 drives), /pnav/waypoints (geometry_msgs/PoseArray in map, transient local: the agent's waypoint loop,
as the ROS 1 node reads it), /people (geometry_msgs/PoseArray in map: the detector's people, each a disc
of `person_radius`) and, when `camera` names one, a camera's CameraInfo (one CameraFrame per image; without
a camera each odometry message stands for a frame, as the bag replay does).

Stamps: a message's header stamp (ROS time) moved onto the agent's clock by the offset between the two
clocks. The offset is measured at each poll, late by however long the poll took to start after the
agent read its clock: the largest offset measured is kept (the least late), and a measurement more than
OFFSET_STEP_S below it is taken as a clock step (an NTP correction), so that two messages in order on the
robot stay in order here. A stamp in the future (beyond `future_tolerance_s`), far in the past (beyond
`max_age_s`: simulated time, a clock that is off) or zero is replaced by the DDS source timestamp, and
counted and reported once per topic; a message older than the last one taken on its topic is dropped and
counted (the agent never sees a topic go back in time). No stamp is later than the poll's time.

Settings (apply): amcl `max_particles` and `max_beams` (integers), controller_server
`controller_frequency` (a double in Nav2), the detector's wait (`detector`, `detector_parameter`; an
integer in ms) through each node's SetParameters service; apply() returns True once every node confirmed
the values it was given, and the reports (set, refused, unanswered, unavailable) go to `reports`, the log
and /diagnostics. Nav2's amcl re-creates its particle filter when max_particles changes, around the pose
it was activated at: after each confirmed change the source sends amcl its last particles' mean and
covariance on /initialpose, so localization carries on where it was.

Faults: a topic the robot publishes with another type than the agent reads is a one-line PnavError naming
the topic and both types (unless a writer of the right type is also there: then a warning); a publisher
that goes away is reported, and its return needs nothing (DDS discovery matches it again).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from pnav.agent.inputs import (
    CameraFrame,
    Detections,
    Goals,
    InputContext,
    InputEvent,
    MapUpdate,
    NavigationSettings,
    RobotInputs,
)
from pnav.errors import PnavError
from pnav.profile import Section

LOG = logging.getLogger("pnav.ros2")
PROFILE_TABLE = "ros2"
DEFAULT_FUTURE_TOLERANCE_S = 0.05
DEFAULT_MAX_AGE_S = 10.0
OFFSET_STEP_S = 0.05
TAKE_LIMIT = 512
AMCL_REINITIALIZES = (
    "max_particles",
    "min_particles",
)  # nav2_amcl: reinit_pf  # samples taken per topic and poll (the readers' depths are far smaller)


@dataclass(frozen=True)
class Ros2Settings:
    """Where the robot's stack is on the bus. Topics: fully qualified ROS names, "" for off."""

    domain: int | None = None  # None: ROS_DOMAIN_ID
    config: str = ""  # "": CYCLONEDDS_URI (or ROS_LOCALHOST_ONLY); "loopback"; a file; the XML itself
    interface: str = ""  # with peers: build the configuration (an interface name or address)
    peers: str = ""  # "a+b": unicast peers, multicast off
    scan: str = "/scan"
    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    cmd_vel_stamped: bool = False  # Jazzy's controller_server with enable_stamped_cmd_vel
    particle_cloud: str = "/particle_cloud"
    particlecloud: str = "/particlecloud"
    plan: str = "/plan"
    local_plan: str = "/local_plan"
    tf: str = "/tf"
    map: str = "/map"
    goal: str = ""  # e.g. /goal_pose: only where the agent drives the robot itself (Nav2 drives its own)
    waypoints: str = "/pnav/waypoints"  # geometry_msgs/PoseArray in map, transient local: the agent's loop
    loop: bool = True  # the waypoints are driven as a loop
    people: str = "/people"  # geometry_msgs/PoseArray in map: the detector's people
    person_radius: float = 0.3  # m: the disc each person of `people` stands for
    camera: str = ""
    amcl: str = "/amcl"
    controller: str = "/controller_server"
    detector: str = "/detector"
    detector_parameter: str = "yolo_wait_ms"
    # Nav2's amcl re-creates its particle filter around the pose it was activated at when max_particles or
    # min_particles change: after each confirmed change the last particles' estimate goes to this topic, as
    # RViz's "2D Pose Estimate" would send it. "" to leave amcl alone.
    initialpose: str = "/initialpose"
    outputs: bool = True  # publish the agent's monitors and decisions (pnav.ros.ros2.outputs)
    ns: str = ""  # a namespace in front of the published topics (ns=/robot1: /robot1/fov_overlap)
    parameter_timeout_s: float = 1.0
    future_tolerance_s: float = DEFAULT_FUTURE_TOLERANCE_S
    max_age_s: float = DEFAULT_MAX_AGE_S

    @classmethod
    def parse(cls, argument: str, table: Section | None = None) -> Ros2Settings:
        """From the profile's [ros2] table, then `key=value,key=value` (the part after `ros2:`)."""
        values: dict[str, Any] = {}
        known = {item.name: item for item in fields(cls)}
        if table is not None:
            table.reject_unknown(list(known))
            for name, item in known.items():
                if table.has(name):
                    values[name] = _from_table(table, name, item.type)
        for part in filter(None, (piece.strip() for piece in argument.split(","))):
            name, sep, text = part.partition("=")
            name = name.strip()
            if not sep or name not in known:
                raise PnavError(
                    f"inputs spec ros2:{argument}: {part!r} is not KEY=VALUE of a known key",
                    f"use keys {', '.join(known)} (docs/ros.md)",
                )
            values[name] = _from_text(name, text.strip(), known[name].type)
        return cls(**values)

    def topics(self) -> dict[str, str]:
        return {
            role: getattr(self, role)
            for role in ("scan", "odom", "cmd_vel", "particle_cloud", "particlecloud", "plan", "local_plan",
                         "tf", "map", "goal", "waypoints", "people", "camera")
            if getattr(self, role)
        }  # fmt: skip


def _from_table(table: Section, name: str, kind: Any) -> Any:
    if kind in ("int | None", "int"):
        return table.get_int(name, minimum=0)
    if kind == "bool":
        return table.get_bool(name)
    if kind == "float":
        return table.get_float(name, minimum=0.0)
    return table.get_str(name)


def _from_text(name: str, text: str, kind: Any) -> Any:
    try:
        if kind in ("int | None", "int"):
            return int(text)
        if kind == "float":
            value = float(text)
            if not math.isfinite(value) or value < 0:
                raise ValueError(text)
            return value
    except ValueError:
        raise PnavError(f"inputs spec ros2: {name}={text!r} is not a number", f"give {name}=NUMBER") from None
    if kind == "bool":
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise PnavError(f"inputs spec ros2: {name}={text!r} is not true or false", f"give {name}=true")
        return text.lower() in ("true", "1", "yes")
    return text


@dataclass
class TopicState:
    """What the source knows about one subscription."""

    role: str
    topic: str
    type_name: str
    received: int = 0
    dropped_out_of_order: int = 0
    restamped: int = 0
    writers: int = 0
    last_stamp_s: float = -math.inf
    warned: set[str] = field(default_factory=set)


class ClockOffset:
    """The offset between two clocks from measurements that can only be late (a poll starts some time after
    the agent read its clock): the largest measured is kept; one more than OFFSET_STEP_S below it is a
    clock step and taken as it is."""

    def __init__(self) -> None:
        self.offset_s: float | None = None

    def update(self, measured_s: float) -> float:
        if self.offset_s is None or measured_s > self.offset_s or self.offset_s - measured_s > OFFSET_STEP_S:
            self.offset_s = measured_s
        return self.offset_s


class Ros2Inputs(RobotInputs):
    """The ROS 2 robot's inputs and knobs over DDS (module docstring)."""

    name = "ros2"

    def __init__(
        self,
        settings: Ros2Settings | None = None,
        *,
        ros_time: Callable[[], float] = time.time,
        environ: Mapping[str, str] | None = None,
    ) -> None:
        self.settings = settings or Ros2Settings()
        self.ros_time = ros_time
        self.environ = environ
        self.participant: Any = None
        self.outputs: Any = None
        self.reports: list[Any] = []
        self.warnings: list[str] = []
        self.topics: dict[str, TopicState] = {}
        self.transforms: dict[tuple[str, str], Any] = {}
        self._readers: dict[str, Any] = {}
        self._clients: dict[str, Any] = {}
        self._wanted: dict[str, dict[str, Any]] = {}
        self._type_errors: set[tuple[str, str]] = set()
        self._now_s = -math.inf  # the last poll's time: the parameter clients run on the agent's clock
        self._offset = ClockOffset()  # agent clock - ROS time
        self._last_cloud: Any = None
        self._initial_pose: Any = None
        self._initial_pose_due = False  # a confirmed change waits for the first particle cloud
        self.initial_poses_sent = 0

    # ---------------------------------------------------------------------------------- open

    def dds_config(self) -> Any:
        from pnav.ros.ros2.dds import DdsConfig

        settings = self.settings
        return DdsConfig.choose(
            settings.domain, settings.config, settings.interface, settings.peers, self.environ
        )

    def open(self) -> None:
        from pnav.ros.ros2 import dds, msgs
        from pnav.ros.ros2.parameters import SetParametersClient

        if self.participant is not None:
            return
        self.participant = dds.Participant(self.dds_config())
        try:
            settings = self.settings
            readers: dict[str, tuple[type[Any], dds.QosProfile]] = {
                "scan": (msgs.LaserScan, dds.SENSOR_DATA.with_depth(10)),
                "odom": (msgs.Odometry, dds.DEFAULT.with_depth(50)),
                "cmd_vel": (
                    msgs.TwistStamped if settings.cmd_vel_stamped else msgs.Twist,
                    dds.LATEST.with_depth(20),
                ),
                "particle_cloud": (msgs.ParticleCloud, dds.SENSOR_DATA),
                "particlecloud": (msgs.PoseArray, dds.SENSOR_DATA),
                "plan": (msgs.Path, dds.LATEST.with_depth(5)),
                "local_plan": (msgs.Path, dds.LATEST.with_depth(5)),
                "tf": (msgs.TFMessage, dds.TF),
                "map": (msgs.OccupancyGrid, dds.MAP),
                "goal": (msgs.PoseStamped, dds.DEFAULT),
                "waypoints": (msgs.PoseArray, dds.MAP),
                "people": (msgs.PoseArray, dds.DEFAULT.with_depth(20)),
                "camera": (msgs.CameraInfo, dds.SENSOR_DATA.with_depth(10)),
            }
            for role, topic in settings.topics().items():
                message_type, qos = readers[role]
                reader = self.participant.reader(dds.topic_name(topic), message_type, qos)
                self._readers[role] = reader
                self.topics[role] = TopicState(role, topic, msgs.dds_type_name(message_type))
            for key, node in (
                ("amcl", settings.amcl),
                ("controller", settings.controller),
                ("detector", settings.detector),
            ):
                if node:
                    dds.check_ros_name(node, "node")
                    self._clients[key] = SetParametersClient(
                        self.participant, node, timeout_s=settings.parameter_timeout_s
                    )
            if settings.initialpose and "amcl" in self._clients:
                self._initial_pose = self.participant.writer(
                    dds.topic_name(settings.initialpose), msgs.PoseWithCovarianceStamped, dds.DEFAULT
                )
            if settings.outputs:
                from pnav.ros.ros2.outputs import Ros2Outputs

                if settings.ns:
                    dds.check_ros_name(settings.ns, "namespace")
                self.outputs = Ros2Outputs(self.participant, settings.ns, self.ros_time)
        except BaseException:
            self.close()
            raise

    @property
    def sink(self) -> Any:
        """The agent's records onto the bus (pnav.ros.ros2.outputs): one more recording sink of the agent,
        which takes it once these inputs are open; None when they publish nothing."""
        return self.outputs

    # ---------------------------------------------------------------------------------- poll

    def poll(self, now_s: float) -> list[InputEvent]:
        if self.participant is None:
            raise PnavError("the ros2 inputs are not open", "call open() first")
        self._now_s = now_s
        self._check_types()
        wall_s = self.ros_time()
        offset_s = self._offset.update(now_s - wall_s)
        events: list[InputEvent] = []
        for role, reader in self._readers.items():
            state = self.topics[role]
            self._track_writers(state, reader)
            for raw in reader.take_raw(TAKE_LIMIT):
                try:
                    events.extend(self._convert(state, reader, raw, wall_s, offset_s, now_s))
                except Exception as error:  # one undecodable sample is reported, the others go on
                    self._warn_once(state, "decode", f"{state.topic}: a sample could not be read ({error})")
        for client in self._clients.values():
            self._report(client.service(now_s))
        self._send_initial_pose()
        events.sort(key=lambda event: event.stamp_s)
        return events

    def _stamp(self, state: TopicState, header_s: float, source_s: float, wall_s: float, offset_s: float,
               now_s: float) -> float:  # fmt: skip
        settings = self.settings
        problem = ""
        if header_s <= 0.0:
            problem = "carries no header stamp"
        elif header_s > wall_s + settings.future_tolerance_s:
            problem = f"is stamped {header_s - wall_s:.3f} s in the future"
        elif wall_s - header_s > settings.max_age_s:
            problem = (
                f"is stamped {wall_s - header_s:.1f} s in the past (simulated time, or a clock that is off?)"
            )
        basis_s = header_s
        if problem:
            state.restamped += 1
            basis_s = min(source_s, wall_s)
            self._warn_once(state, "stamp", f"{state.topic} {problem}: its DDS source time is used instead")
        return min(basis_s + offset_s, now_s)

    def _convert(self, state: TopicState, reader: Any, raw: Any, wall_s: float, offset_s: float,
                 now_s: float) -> list[InputEvent]:  # fmt: skip
        from pnav.ros.ros2 import convert

        role = state.role
        source_s = raw.source_timestamp_ns / 1e9
        if role in ("particle_cloud", "particlecloud"):
            header = convert.header_of(raw.data)
            stamp = self._ordered(
                state, self._stamp(state, header.stamp_s, source_s, wall_s, offset_s, now_s)
            )
            if stamp is None:
                return []
            if role == "particle_cloud":
                cloud = convert.particle_cloud_input(raw.data, stamp)
            else:
                cloud = convert.pose_array_input(raw.data, stamp)
            self._last_cloud = cloud
            return [cloud]
        message = reader.decode(raw.data)
        if role == "tf":
            for transform in message.transforms:
                self.transforms[(transform.header.frame_id, transform.child_frame_id)] = transform
            state.received += 1
            return []
        if role == "cmd_vel" and not self.settings.cmd_vel_stamped:
            header_s = 0.0  # a Twist has no header: its DDS source time is when it was sent
            stamp = self._ordered(state, min(min(source_s, wall_s) + offset_s, now_s))
        else:
            header_s = convert.stamp_s(message.header.stamp)
            stamp = self._ordered(state, self._stamp(state, header_s, source_s, wall_s, offset_s, now_s))
        if stamp is None:
            return []
        if role == "scan":
            return [convert.scan_input(message, stamp)]
        if role == "odom":
            odometry = convert.odometry_input(message, stamp)
            return [odometry] if self.settings.camera else [odometry, CameraFrame(stamp)]
        if role == "cmd_vel":
            return [convert.command_input(message, stamp)]
        if role in ("plan", "local_plan"):
            return [convert.plan_input(message, stamp, "global" if role == "plan" else "local")]
        if role == "map":
            return [MapUpdate(stamp, convert.occupancy_map(message))]
        if role == "goal":
            return [Goals(stamp, (convert.pose2d(message.pose),), loop=False)]
        if role == "waypoints":
            return [
                Goals(stamp, tuple(convert.pose2d(pose) for pose in message.poses), loop=self.settings.loop)
            ]
        if role == "people":
            radius = self.settings.person_radius
            return [
                Detections(stamp, tuple((pose.position.x, pose.position.y, radius) for pose in message.poses))
            ]
        return [CameraFrame(stamp)]

    def _ordered(self, state: TopicState, stamp: float) -> float | None:
        if stamp < state.last_stamp_s:
            state.dropped_out_of_order += 1
            self._warn_once(
                state,
                "order",
                f"{state.topic}: a message {state.last_stamp_s - stamp:.3f} s older than the last one came "
                "late and was dropped",
            )
            return None
        state.last_stamp_s = stamp
        state.received += 1
        return stamp

    def _track_writers(self, state: TopicState, reader: Any) -> None:
        count = reader.matched_count()
        if count == state.writers:
            return
        if count == 0:
            self._warn(f"{state.topic}: its publisher is gone (waiting for it to come back)")
        elif state.writers == 0 and state.received:
            LOG.info("%s: a publisher is back", state.topic)
        state.writers = count

    def _check_types(self) -> None:
        from pnav.ros.ros2.dds import topic_name

        by_dds_topic = {topic_name(state.topic): state for state in self.topics.values()}
        for publication in self.participant.publications().values():
            state = by_dds_topic.get(publication.topic)
            if state is None or publication.type_name == state.type_name:
                continue
            key = (publication.topic, publication.type_name)
            if key in self._type_errors:
                continue
            problem = (
                f"{state.topic} is published as {publication.ros_type} "
                f"({publication.type_name}), but the agent reads it as "
                f"{_ros_type(state.type_name)} ({state.type_name})"
            )
            if self._readers[state.role].matched_count() == 0:
                fix = f"publish {_ros_type(state.type_name)} there, or point {state.role}= at the right topic"
                raise PnavError(problem, fix)
            self._type_errors.add(key)
            self._warn(f"{problem}; the writer of the right type is used")

    # ---------------------------------------------------------------------------------- settings

    def wanted(self, settings: NavigationSettings) -> dict[str, dict[str, Any]]:
        """Node -> parameter -> value for the settings (the types Nav2 declares them with)."""
        wanted: dict[str, dict[str, Any]] = {}
        if "amcl" in self._clients:
            wanted["amcl"] = {"max_particles": settings.max_particles, "max_beams": settings.amcl_beams}
        if "controller" in self._clients:
            wanted["controller"] = {"controller_frequency": float(settings.controller_frequency_hz)}
        if "detector" in self._clients:
            wanted["detector"] = {self.settings.detector_parameter: settings.yolo_wait_ms}
        return wanted

    def apply(self, settings: NavigationSettings) -> bool:
        if self.participant is None:
            raise PnavError("the ros2 inputs are not open", "call open() first")
        self._wanted = self.wanted(settings)
        for key, values in self._wanted.items():
            self._clients[key].want(values)
        if math.isfinite(self._now_s):  # sent now on the last poll's time; before any poll, at the first
            for client in self._clients.values():
                self._report(client.service(self._now_s))
        return self.settings_confirmed()

    def settings_confirmed(self) -> bool:
        """Every node confirmed the values of the last settings applied."""
        return bool(self._wanted) and all(
            self._clients[key].parameters[name].done
            for key, values in self._wanted.items()
            for name in values
        )

    def parameter_statuses(self) -> list[Any]:
        return [status for client in self._clients.values() for status in client.parameters.values()]

    def _report(self, reports: list[Any]) -> None:
        from pnav.ros.ros2.parameters import Outcome

        reinitialized = False
        for report in reports:
            self.reports.append(report)
            if report.outcome is Outcome.SET:
                LOG.info("%s", report.line())
                amcl = self._clients.get("amcl")
                if amcl is not None and report.node == amcl.node and report.name in AMCL_REINITIALIZES:
                    reinitialized = True
            else:
                self._warn(report.line())
        if reinitialized:
            self._initial_pose_due = True
        self._send_initial_pose()
        if reports and self.outputs is not None:
            self.outputs.parameters(self.ros_time(), self.parameter_statuses())

    def _send_initial_pose(self) -> None:
        from pnav.ros.ros2 import convert

        if not self._initial_pose_due or self._initial_pose is None or self._last_cloud is None:
            return
        self._initial_pose_due = False
        message = convert.initial_pose_msg(self._last_cloud, self.ros_time())
        if message is not None:
            self._initial_pose.write(message)
            self.initial_poses_sent += 1
            LOG.info(
                "amcl's particle filter was re-created: its last estimate sent to %s",
                self.settings.initialpose,
            )

    # ---------------------------------------------------------------------------------- messages

    def _warn(self, text: str) -> None:
        self.warnings.append(text)
        LOG.warning("%s", text)

    def _warn_once(self, state: TopicState, kind: str, text: str) -> None:
        if kind not in state.warned:
            state.warned.add(kind)
            self._warn(text + " (reported once)")

    def close(self) -> None:
        for client in self._clients.values():
            client.close()
        self._clients.clear()
        for reader in self._readers.values():
            reader.close()
        self._readers.clear()
        if self.outputs is not None:
            self.outputs.close()
            self.outputs = None
        if self._initial_pose is not None:
            self._initial_pose.close()
            self._initial_pose = None
        if self.participant is not None:
            self.participant.close()
            self.participant = None


def _ros_type(dds_name: str) -> str:
    from pnav.ros.ros2.msgs import ros_type_name

    return ros_type_name(dds_name)


def ros2_inputs_factory(argument: str, context: InputContext) -> RobotInputs:
    """`ros2[:KEY=VALUE,...]` (entry point `pnav.inputs`: ros2); the profile's [ros2] table gives the
    robot's defaults."""
    from pnav.ros.ros2 import require_cyclonedds

    require_cyclonedds()
    table = context.profile.section(PROFILE_TABLE, required=False)
    return Ros2Inputs(Ros2Settings.parse(argument, table))
