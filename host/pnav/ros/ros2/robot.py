"""The robot's side of the ROS 2 bus: what a Nav2 robot publishes and serves, for the virtual robot
(`pnav rig --ros2`) and the tests.

It publishes with Nav2's own QoS (pnav.ros.ros2.dds.NAV2_TOPICS) the scan (frame `base_scan`), odometry
(`odom` -> `base_link`, also on /tf), AMCL's particles (nav2_msgs/ParticleCloud on /particle_cloud and,
when asked, geometry_msgs/PoseArray on /particlecloud, in `map`, with map -> odom on /tf), the global and
local plans, the map (transient local), a camera's CameraInfo, the waypoint loop (/pnav/waypoints,
transient local) and the detector's people (/people); it takes /cmd_vel and /initialpose; and
it serves the parameters of amcl (max_particles, min_particles, max_beams), controller_server
(controller_frequency) and the detector (its wait) through SetParameters / GetParameters, refusing what
Nav2 refuses (a wrong type, max_particles below min_particles). `on_set(node, name, value)` is each node's
parameter callback: it hands the value to the robot's localization, planner or detector, or returns why it
is refused.

Stamps: the robot's own time line (the rig's simulated time, or the robot's clock) is moved to ROS time by
`to_ros_time` for every header.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan, VelocityCommand
from pnav.geometry import Pose2D
from pnav.ros.ros2 import convert, msgs
from pnav.ros.ros2.dds import DEFAULT, MAP, NAV2_TOPICS, SENSOR_DATA, Participant, Reader, Writer, topic_name
from pnav.ros.ros2.parameters import ParameterScalar, ParameterServer

# (node, name, value) -> None to take the value, or the reason it is refused (a node's parameter callback).
ROBOT_QOS = {"camera": SENSOR_DATA, "waypoints": MAP, "people": DEFAULT}
ParameterHook = Callable[[str, str, ParameterScalar], "str | None"]


def nav2_parameters() -> dict[str, dict[str, ParameterScalar]]:
    """Nav2's defaults of the parameters the agent sets (nav2_amcl, nav2_controller), and a detector's."""
    return {
        "/amcl": {"max_particles": 2000, "min_particles": 500, "max_beams": 60},
        "/controller_server": {"controller_frequency": 20.0},
        "/detector": {"yolo_wait_ms": 0},
    }


@dataclass(frozen=True)
class RobotFrames:
    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    laser: str = "base_scan"
    camera: str = "camera_link"


@dataclass
class RobotTopics:
    """The robot's topic names; "" leaves one out."""

    scan: str = "/scan"
    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    particle_cloud: str = "/particle_cloud"
    particlecloud: str = ""
    plan: str = "/plan"
    local_plan: str = "/local_plan"
    tf: str = "/tf"
    map: str = "/map"
    camera: str = ""
    waypoints: str = "/pnav/waypoints"
    people: str = "/people"
    initialpose: str = "/initialpose"


def _amcl_refusal(values: Mapping[str, ParameterScalar]) -> Callable[[str, ParameterScalar], str | None]:
    def check(name: str, value: ParameterScalar) -> str | None:
        # nav2_amcl dynamicParametersCallback: min_particles greater than max_particles is refused.
        minimum = value if name == "min_particles" else values.get("min_particles")
        maximum = value if name == "max_particles" else values.get("max_particles")
        if isinstance(minimum, int) and isinstance(maximum, int) and minimum > maximum:
            return "You've set min_particles to be greater than max particles, this isn't allowed."
        return None

    return check


class Ros2Robot:
    """A Nav2 robot on the bus (module docstring)."""

    def __init__(
        self,
        participant: Participant,
        *,
        topics: RobotTopics | None = None,
        frames: RobotFrames | None = None,
        parameters: Mapping[str, Mapping[str, ParameterScalar]] | None = None,
        on_set: ParameterHook | None = None,
        to_ros_time: Callable[[float], float] = lambda stamp_s: stamp_s,
        answer_parameters: bool = True,
    ) -> None:
        self.participant = participant
        self.topics = topics or RobotTopics()
        self.frames = frames or RobotFrames()
        self.to_ros_time = to_ros_time
        self.on_set = on_set
        self._writers: dict[str, Writer[Any]] = {}
        names = self.topics
        for role, message_type in (
            ("scan", msgs.LaserScan),
            ("odom", msgs.Odometry),
            ("particle_cloud", msgs.ParticleCloud),
            ("particlecloud", msgs.PoseArray),
            ("plan", msgs.Path),
            ("local_plan", msgs.Path),
            ("tf", msgs.TFMessage),
            ("map", msgs.OccupancyGrid),
            ("camera", msgs.CameraInfo),
            ("waypoints", msgs.PoseArray),
            ("people", msgs.PoseArray),
        ):
            name = getattr(names, role)
            if name:
                qos = ROBOT_QOS.get(role) or NAV2_TOPICS[f"/{role}"]
                self._writers[role] = participant.writer(topic_name(name), message_type, qos)
        self._initial_poses: Reader[msgs.PoseWithCovarianceStamped] | None = None
        if names.initialpose:  # amcl: rclcpp::SystemDefaultsQoS()
            self._initial_poses = participant.reader(
                topic_name(names.initialpose), msgs.PoseWithCovarianceStamped, NAV2_TOPICS["/odom"]
            )
        self._commands: Reader[msgs.Twist] | None = None
        if names.cmd_vel:
            self._commands = participant.reader(
                topic_name(names.cmd_vel), msgs.Twist, NAV2_TOPICS["/cmd_vel"].with_depth(10)
            )
        self.servers: dict[str, ParameterServer] = {}
        for node, values in (parameters if parameters is not None else nav2_parameters()).items():
            held = dict(values)
            self.servers[node] = ParameterServer(
                participant, node, held, on_set=self._hook(node, held), answer=answer_parameters
            )
        self._odom_pose: Pose2D | None = None

    def _hook(
        self, node: str, held: dict[str, ParameterScalar]
    ) -> Callable[[str, ParameterScalar], str | None]:
        amcl_check = _amcl_refusal(held) if node.rstrip("/").endswith("amcl") else None

        def check(name: str, value: ParameterScalar) -> str | None:
            refusal = amcl_check(name, value) if amcl_check is not None else None
            if refusal is None and self.on_set is not None:
                refusal = self.on_set(node, name, value)
            return refusal

        return check

    def _ros(self, stamp_s: float) -> float:
        return self.to_ros_time(stamp_s)

    def writer(self, role: str) -> Writer[Any]:
        return self._writers[role]

    # ---------------------------------------------------------------------------------- publish

    def publish_scan(self, scan: LaserScan, scan_time_s: float = 0.0) -> None:
        if "scan" in self._writers:
            moved = replace(scan, stamp_s=self._ros(scan.stamp_s))
            self._writers["scan"].write(convert.laser_scan_msg(moved, self.frames.laser, scan_time_s))

    def publish_odometry(self, odometry: Odometry) -> None:
        """/odom, and odom -> base_link on /tf."""
        stamp = self._ros(odometry.stamp_s)
        self._odom_pose = odometry.pose
        if "odom" in self._writers:
            moved = replace(odometry, stamp_s=stamp)
            self._writers["odom"].write(convert.odometry_msg(moved, self.frames.odom, self.frames.base))
        self.publish_transforms(stamp, [(self.frames.odom, self.frames.base, odometry.pose)])

    def publish_particles(self, cloud: ParticleCloud, estimate: Pose2D | None = None) -> None:
        """AMCL's particles; with the pose estimate, map -> odom on /tf (as AMCL broadcasts it)."""
        moved = replace(cloud, stamp_s=self._ros(cloud.stamp_s))
        if "particle_cloud" in self._writers:
            self._writers["particle_cloud"].write_raw(convert.particle_cloud_bytes(moved, self.frames.map))
        if "particlecloud" in self._writers:
            self._writers["particlecloud"].write_raw(convert.pose_array_bytes(moved, self.frames.map))
        if estimate is not None and self._odom_pose is not None:
            map_to_odom = convert.compose(estimate, _inverse(self._odom_pose))
            self.publish_transforms(moved.stamp_s, [(self.frames.map, self.frames.odom, map_to_odom)])

    def publish_plan(self, plan: Plan) -> None:
        role = "plan" if plan.kind == "global" else "local_plan"
        if role in self._writers:
            moved = replace(plan, stamp_s=self._ros(plan.stamp_s))
            self._writers[role].write(convert.path_msg(moved, self.frames.map))

    def publish_map(self, grid: OccupancyMap, stamp_s: float) -> None:
        if "map" in self._writers:
            self._writers["map"].write(convert.occupancy_grid_msg(grid, self._ros(stamp_s), self.frames.map))

    def publish_camera_frame(self, stamp_s: float, width: int = 640, height: int = 480) -> None:
        if "camera" in self._writers:
            head = convert.header(self._ros(stamp_s), self.frames.camera)
            self._writers["camera"].write(msgs.CameraInfo(header=head, width=width, height=height))

    def publish_waypoints(self, waypoints: list[Pose2D], stamp_s: float) -> None:
        """The waypoint loop for the agent (latched: transient local)."""
        if "waypoints" in self._writers:
            head = convert.header(self._ros(stamp_s), self.frames.map)
            self._writers["waypoints"].write(
                msgs.PoseArray(header=head, poses=[convert.pose_msg(p) for p in waypoints])
            )

    def publish_people(self, people: list[tuple[float, float]], stamp_s: float) -> None:
        """The detector's people (their positions in map) in the frame taken at stamp_s."""
        if "people" in self._writers:
            head = convert.header(self._ros(stamp_s), self.frames.map)
            poses = [convert.pose_msg(Pose2D(x_m, y_m, 0.0)) for x_m, y_m in people]
            self._writers["people"].write(msgs.PoseArray(header=head, poses=poses))

    def publish_transforms(self, ros_stamp_s: float, transforms: list[tuple[str, str, Pose2D]]) -> None:
        """Transforms already in ROS time (parent, child, pose of the child in the parent)."""
        if "tf" in self._writers:
            self._writers["tf"].write(
                msgs.TFMessage(
                    transforms=[
                        convert.transform_msg(ros_stamp_s, parent, child, pose)
                        for parent, child, pose in transforms
                    ]
                )
            )

    # ------------------------------------------------------------------------------ take, serve

    def take_commands(self, stamp_s: float) -> list[VelocityCommand]:
        """The /cmd_vel commands received since the last call (stamped with the robot's time)."""
        if self._commands is None:
            return []
        return [VelocityCommand(stamp_s, convert.twist_of(twist)) for twist, _ in self._commands.take()]

    def take_initial_poses(self) -> list[msgs.PoseWithCovarianceStamped]:
        """The /initialpose messages received since the last call (AMCL re-initializes around them)."""
        if self._initial_poses is None:
            return []
        return [message for message, _ in self._initial_poses.take()]

    def service(self) -> list[tuple[str, str, ParameterScalar]]:
        """Answers the parameter requests waiting; (node, name, value) of each value a node took."""
        return [
            (node, name, value) for node, server in self.servers.items() for name, value in server.service()
        ]

    def subscribers(self, role: str) -> int:
        """How many readers (the agent's) a topic's writer has met."""
        return self._writers[role].matched_count()

    def close(self) -> None:
        for server in self.servers.values():
            server.close()
        self.servers.clear()
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()
        for reader in (self._commands, self._initial_poses):
            if reader is not None:
                reader.close()
        self._commands = self._initial_poses = None


def _inverse(pose: Pose2D) -> Pose2D:
    cos_yaw, sin_yaw = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return Pose2D(
        -cos_yaw * pose.x_m - sin_yaw * pose.y_m, sin_yaw * pose.x_m - cos_yaw * pose.y_m, -pose.yaw_rad
    )
