"""The robot's side of the ROS 1 wire: what a robot running the TurtleBot3 navigation stack puts on the
graph, made from pnav's typed inputs. The virtual robot (`pnav rig --ros1`) and the tests' peers use it;
the agent never does (it reads the other side, inputs.py).

It publishes the scan, odometry, tf (map -> odom -> base_footprint -> base_scan), the localization's
particles, both plans, the map (latched), the camera's frames and the detector's people, each on the
topic names.INPUT_ROLES gives; it serves amcl's and move_base's dynamic_reconfigure parameters
(dynamic_reconfigure's own Server, the parameters of their .cfg files) and hands every configuration a
server takes to `on_settings`; it takes /cmd_vel and /yolo_wait and hands them on. Stamps are ROS time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros1 import convert, ros1_module
from pnav.ros.ros1.names import Ros1Options
from pnav.ros.ros1.node import Ros1Node
from pnav.ros.ros1.reconfigure import AMCL_PARAMETERS, MOVE_BASE_PARAMETERS, config_type

QUEUE_SIZE = 10
FRAMES = {"map": "map", "odom": "odom", "base": "base_footprint", "scan": "base_scan"}

SettingsCallback = Callable[[str, Mapping[str, Any]], None]


class Ros1RobotSide:
    """Publishers, subscribers and dynamic_reconfigure servers of a robot's stack on the process's node."""

    def __init__(
        self,
        options: Ros1Options,
        node: Ros1Node,
        *,
        on_settings: SettingsCallback | None = None,
        on_cmd_vel: Callable[[Twist], None] | None = None,
        on_yolo_wait: Callable[[int], None] | None = None,
    ) -> None:
        self.options = options
        self.node = node
        self.on_settings = on_settings
        self.on_cmd_vel = on_cmd_vel
        self.on_yolo_wait = on_yolo_wait
        self.publishers: dict[str, Any] = {}
        self.servers: dict[str, Any] = {}
        self._keep: list[Any] = []
        self.published = 0

    def open(self) -> None:
        rospy = self.node.rospy
        topics = self.options.topics
        for role, ros_type, latched in (
            ("scan", "sensor_msgs/LaserScan", False),
            ("odom", "nav_msgs/Odometry", False),
            ("particles", "geometry_msgs/PoseArray", False),
            ("global_plan", "nav_msgs/Path", False),
            ("local_plan", "nav_msgs/Path", False),
            ("map", "nav_msgs/OccupancyGrid", True),
            ("waypoints", "geometry_msgs/PoseArray", True),
            ("camera", "sensor_msgs/CameraInfo", False),
            ("people", "geometry_msgs/PoseArray", False),
        ):
            if topics.get(role):
                self.publishers[role] = rospy.Publisher(
                    topics[role], convert.message_class(ros_type), queue_size=QUEUE_SIZE, latch=latched
                )
        self.publishers["tf"] = rospy.Publisher(
            "/tf", convert.message_class("tf2_msgs/TFMessage"), queue_size=100
        )
        server_module = ros1_module("dynamic_reconfigure.server")
        for role, parameters in (("amcl", AMCL_PARAMETERS), ("move_base", MOVE_BASE_PARAMETERS)):
            name = self.options.servers.get(role, "")
            if name:
                self.servers[role] = server_module.Server(
                    config_type(parameters), self._taken(role), namespace=name
                )
        if topics.get("cmd_vel") and self.on_cmd_vel is not None:
            on_cmd_vel = self.on_cmd_vel
            self._keep.append(
                rospy.Subscriber(
                    topics["cmd_vel"],
                    convert.message_class("geometry_msgs/Twist"),
                    lambda message: on_cmd_vel(convert.twist_of(message)),
                    queue_size=QUEUE_SIZE,
                )
            )
        if self.on_yolo_wait is not None:
            on_yolo_wait = self.on_yolo_wait
            self._keep.append(
                rospy.Subscriber(
                    self.options.paper_topic("yolo_wait"),
                    convert.message_class("std_msgs/Int32"),
                    lambda message: on_yolo_wait(int(message.data)),
                    queue_size=QUEUE_SIZE,
                )
            )
        self.node.on_master_return(self._republish_configuration)

    def _taken(self, role: str) -> Callable[[Any, int], Any]:
        def callback(config: Any, _level: int) -> Any:
            if self.on_settings is not None:
                self.on_settings(role, {key: config[key] for key in config if key != "groups"})
            return config

        return callback

    def _republish_configuration(self) -> None:
        """After a master restart the parameter server is empty: the servers write their values back."""
        for server in self.servers.values():
            server.update_configuration({})

    def configuration(self, role: str) -> dict[str, Any]:
        server = self.servers[role]
        return {key: server.config[key] for key in server.config if key != "groups"}

    def _publish(self, role: str, message: Any) -> None:
        publisher = self.publishers.get(role)
        if publisher is not None:
            publisher.publish(message)
            self.published += 1

    def scan(self, scan: LaserScan, stamp_s: float) -> None:
        self._publish("scan", convert.laser_scan_msg(scan, stamp_s, FRAMES["scan"]))

    def odometry(self, odometry: Odometry, stamp_s: float) -> None:
        self._publish(
            "odom",
            convert.odometry_msg(odometry.pose, odometry.twist, stamp_s, FRAMES["odom"], FRAMES["base"]),
        )

    def transforms(self, map_to_odom: Pose2D, odom_to_base: Pose2D, stamp_s: float) -> None:
        """tf: the localization's map -> odom and the odometry's odom -> base_footprint, with the LiDAR
        at the base's origin (base_footprint -> base_scan)."""
        message = convert.message_class("tf2_msgs/TFMessage")()
        message.transforms = [
            convert.transform_msg(map_to_odom, stamp_s, FRAMES["map"], FRAMES["odom"]),
            convert.transform_msg(odom_to_base, stamp_s, FRAMES["odom"], FRAMES["base"]),
            convert.transform_msg(Pose2D(), stamp_s, FRAMES["base"], FRAMES["scan"]),
        ]
        self._publish("tf", message)

    def particles(self, cloud: ParticleCloud, stamp_s: float) -> None:
        poses = [
            Pose2D(float(x), float(y), float(yaw))
            for x, y, yaw in zip(cloud.x_m, cloud.y_m, cloud.yaw_rad, strict=True)
        ]
        self._publish("particles", convert.pose_array_msg(poses, stamp_s, FRAMES["map"]))

    def plan(self, plan: Plan, stamp_s: float) -> None:
        role = "global_plan" if plan.kind == "global" else "local_plan"
        frame = FRAMES["map"] if plan.kind == "global" else FRAMES["odom"]
        self._publish(role, convert.path_msg(plan.x_m, plan.y_m, stamp_s, frame))

    def occupancy_map(self, grid: OccupancyMap, stamp_s: float) -> None:
        self._publish("map", convert.occupancy_grid_msg(grid, stamp_s, FRAMES["map"]))

    def waypoints(self, waypoints: Sequence[Pose2D], stamp_s: float) -> None:
        self._publish("waypoints", convert.pose_array_msg(list(waypoints), stamp_s, FRAMES["map"]))

    def camera_frame(self, stamp_s: float, width: int = 640, height: int = 480) -> None:
        """A camera frame's CameraInfo (what a camera driver publishes beside each image)."""
        info = convert.message_class("sensor_msgs/CameraInfo")()
        info.header = convert.header(stamp_s, "camera_rgb_optical_frame")
        info.width, info.height = width, height
        self._publish("camera", info)

    def people(self, people: Sequence[tuple[float, float, float]], stamp_s: float) -> None:
        poses = [Pose2D(x_m, y_m, 0.0) for x_m, y_m, _ in people]
        self._publish("people", convert.pose_array_msg(poses, stamp_s, FRAMES["map"]))

    def close(self) -> None:
        for publisher in self.publishers.values():
            publisher.unregister()
        for subscriber in self._keep:
            subscriber.unregister()
        self.publishers.clear()
        self._keep.clear()
