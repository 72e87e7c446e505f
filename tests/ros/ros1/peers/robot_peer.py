"""Test peer: publishes what a robot's stack would, one message per JSON line on stdin.

{"role": "scan"|"odom"|"particles"|"path"|"twist", "topic": "/scan", "stamp_offset_s": -0.1 (header stamp
relative to now; null: unset), ...the role's fields}. Before the first message of a topic it waits for a
subscriber. Prints {"published": topic, "stamp": header stamp} after each.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np
import rospy

from pnav.agent.types import LaserScan
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros1 import convert

TYPES = {
    "scan": "sensor_msgs/LaserScan",
    "odom": "nav_msgs/Odometry",
    "particles": "geometry_msgs/PoseArray",
    "path": "nav_msgs/Path",
    "twist": "geometry_msgs/Twist",
}


def build(command: dict[str, Any], stamp_s: float) -> Any:
    role = command["role"]
    if role == "scan":
        ranges = np.asarray(command["ranges_m"], dtype=np.float64)
        scan = LaserScan(
            0.0, command.get("angle_min_rad", -np.pi), command["angle_increment_rad"], ranges, 0.1, 10.0
        )
        return convert.laser_scan_msg(scan, stamp_s, "base_scan")
    if role == "odom":
        return convert.odometry_msg(
            Pose2D(*command["pose"]), Twist(*command["twist"]), stamp_s, "odom", "base_footprint"
        )
    if role == "particles":
        return convert.pose_array_msg([Pose2D(*pose) for pose in command["poses"]], stamp_s, "map")
    if role == "path":
        return convert.path_msg(command["x_m"], command["y_m"], stamp_s, "map")
    return convert.twist_msg(Twist(*command["twist"]))


def main() -> int:
    rospy.init_node("robot_peer", disable_signals=True)
    publishers: dict[str, Any] = {}
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        command = json.loads(line)
        topic = command["topic"]
        if topic not in publishers:
            cls = convert.message_class(command.get("type", TYPES[command["role"]]))
            publishers[topic] = rospy.Publisher(topic, cls, queue_size=100)
            deadline = time.monotonic() + 20.0
            while publishers[topic].get_num_connections() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
        offset = command.get("stamp_offset_s")
        stamp_s = 0.0 if offset is None else rospy.get_time() + offset
        publishers[topic].publish(build(command, stamp_s))
        print(json.dumps({"published": topic, "stamp": stamp_s}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
