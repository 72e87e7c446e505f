"""The ROS 1 vocabulary of pnav: the topics it reads (with their types), the topics and parameters it
writes, and the `ros1:OPTIONS` spec that renames any of them. Pure data: no rospy here.

Defaults are the TurtleBot3 navigation stack the paper ran (amcl, move_base with NavFn and DWA, darknet_ros
on the camera's image): docs/ros.md lists each topic with what it carries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from pnav.errors import PnavError

# Role -> (default topic, the ROS 1 message types that can fill it). An empty topic turns a role off.
INPUT_ROLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "scan": ("/scan", ("sensor_msgs/LaserScan",)),
    "odom": ("/odom", ("nav_msgs/Odometry",)),
    "cmd_vel": ("/cmd_vel", ("geometry_msgs/Twist", "geometry_msgs/TwistStamped")),
    "particles": ("/particlecloud", ("geometry_msgs/PoseArray",)),
    "global_plan": ("/move_base/NavfnROS/plan", ("nav_msgs/Path",)),
    "local_plan": ("/move_base/DWAPlannerROS/local_plan", ("nav_msgs/Path",)),
    "map": ("/map", ("nav_msgs/OccupancyGrid",)),
    "goal": ("/move_base_simple/goal", ("geometry_msgs/PoseStamped",)),
    "waypoints": ("/pnav/waypoints", ("geometry_msgs/PoseArray",)),
    # One CameraInfo per frame, stamped as the image: the frame's time without its megabyte of pixels.
    "camera": (
        "/camera/rgb/camera_info",
        ("sensor_msgs/CameraInfo", "sensor_msgs/Image", "sensor_msgs/CompressedImage"),
    ),
    "people": ("/people", ("geometry_msgs/PoseArray",)),
}
ROLES = tuple(INPUT_ROLES)
# Roles whose messages carry a std_msgs/Header first (all but a bare Twist on /cmd_vel).
HEADERLESS_TYPES = frozenset({"geometry_msgs/Twist"})

# The paper's parameters (FIGURES.md, "ROS parameters in pNav"), published where its nodes did: a topic
# at the root each (the collision monitor's /time_to_collision), and on the parameter server under the
# node's name (/pnav/yolo_wait, ...). Name -> (message type, latched).
PAPER_TOPICS: dict[str, tuple[str, bool]] = {
    "amcl_confidence": ("std_msgs/Float32", False),
    "fov_overlap": ("std_msgs/Float32", False),
    "dwa_status": ("std_msgs/String", True),
    "yolo_wait": ("std_msgs/Int32", True),
    "time_to_collision": ("std_msgs/Float32", False),
}
# The agent's other monitors and decisions, under /pnav/.
PNAV_TOPICS: dict[str, tuple[str, bool]] = {
    "ttc_window": ("std_msgs/Float32", False),
    "mode": ("std_msgs/String", True),
    "cpu_mhz": ("std_msgs/Float32", True),
    "gpu_mhz": ("std_msgs/Float32", True),
    "max_particles": ("std_msgs/Int32", True),
    "amcl_beams": ("std_msgs/Int32", True),
    "controller_frequency": ("std_msgs/Int32", True),
    "velocity_cap": ("std_msgs/Float32", True),
    "predicted_power": ("std_msgs/Float32", True),
    "reason": ("std_msgs/String", True),
    "board_power": ("std_msgs/Float32", False),
}
# What each knob of NavigationSettings sets: (server role, dynamic_reconfigure parameter, Python type).
RECONFIGURE_KNOBS: dict[str, tuple[str, str, type]] = {
    "max_particles": ("amcl", "max_particles", int),
    "amcl_beams": ("amcl", "laser_max_beams", int),
    "controller_frequency_hz": ("move_base", "controller_frequency", float),
}

DEFAULT_NODE_NAME = "pnav"
OPTIONS_FIX = (
    "give ros1:KEY=VALUE,... with KEY a role (" + ", ".join(ROLES) + "), node, amcl, move_base, "
    "ns, param_timeout, retry, param_period, loop, person_radius, master_wait"
)


def _topic(key: str, value: str) -> str:
    if value and (not value.startswith("/") or " " in value):
        raise PnavError(f"ros1 option {key}={value!r} is not a global topic name", "start it with '/'")
    return value


def _positive(key: str, value: str) -> float:
    try:
        number = float(value)
    except ValueError:
        number = math.nan
    if not (math.isfinite(number) and number > 0):
        raise PnavError(f"ros1 option {key}={value!r} is not a positive number of seconds", "give e.g. 2.0")
    return number


@dataclass(frozen=True)
class Ros1Options:
    """Where pnav finds the stack on a ROS 1 graph. The master is ROS_MASTER_URI (ROS's own variable)."""

    node_name: str = DEFAULT_NODE_NAME
    topics: Mapping[str, str] = field(default_factory=lambda: {r: t for r, (t, _) in INPUT_ROLES.items()})
    servers: Mapping[str, str] = field(default_factory=lambda: {"amcl": "/amcl", "move_base": "/move_base"})
    output_namespace: str = ""  # "" puts the paper's topics at the root, as its nodes had them
    param_timeout_s: float = 2.0  # a dynamic_reconfigure call unanswered this long is given up and retried
    retry_period_s: float = 1.0
    param_period_s: float = 1.0  # the parameter server gets the monitors' values at most this often
    master_wait_s: float = 2.0  # open() fails if no master answers within this time
    loop_waypoints: bool = True
    person_radius_m: float = 0.3

    @classmethod
    def parse(cls, text: str) -> Ros1Options:
        """From the OPTIONS of `ros1:OPTIONS` ("" for every default)."""
        options = cls()
        topics = dict(options.topics)
        servers = dict(options.servers)
        changes: dict[str, object] = {}
        for item in filter(None, (part.strip() for part in text.split(","))):
            key, sep, value = item.partition("=")
            key = key.strip()
            value = value.strip()
            if not sep:
                raise PnavError(f"ros1 option {item!r} has no '='", OPTIONS_FIX)
            if key in INPUT_ROLES:
                topics[key] = _topic(key, value)
            elif key in servers:
                servers[key] = _topic(key, value)
            elif key == "node":
                if not value.replace("_", "").isalnum() or value[0].isdigit():
                    raise PnavError(f"ros1 option node={value!r} is not a ROS node name", "use letters, _")
                changes["node_name"] = value
            elif key == "ns":
                changes["output_namespace"] = _topic(key, value).rstrip("/")
            elif key in ("param_timeout", "retry", "param_period", "master_wait"):
                attribute = {
                    "param_timeout": "param_timeout_s",
                    "retry": "retry_period_s",
                    "param_period": "param_period_s",
                    "master_wait": "master_wait_s",
                }[key]
                changes[attribute] = _positive(key, value)
            elif key == "person_radius":
                changes["person_radius_m"] = _positive(key, value)
            elif key == "loop":
                if value.lower() not in ("true", "false", "1", "0"):
                    raise PnavError(f"ros1 option loop={value!r} is not a boolean", "give loop=true or false")
                changes["loop_waypoints"] = value.lower() in ("true", "1")
            else:
                raise PnavError(f"unknown ros1 option {key!r}", OPTIONS_FIX)
        return replace(options, topics=topics, servers=servers, **changes)  # type: ignore[arg-type]

    def paper_topic(self, name: str) -> str:
        return f"{self.output_namespace}/{name}"

    def pnav_topic(self, name: str) -> str:
        return f"{self.output_namespace}/{self.node_name}/{name}"

    def parameter(self, name: str) -> str:
        """The parameter-server name of one of the paper's parameters (the node's private namespace)."""
        return f"/{self.node_name}/{name}"
