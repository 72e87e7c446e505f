"""ROS 1 messages to pnav's typed inputs and back.

Reading: a message arrives as raw bytes with its connection header (rospy.AnyMsg), so the type is known
before anything is decoded and a wrong type is an error naming both. Its header stamp is read off the raw
bytes (a std_msgs/Header is first in every stamped message) and the body is decoded with numpy arrays;
the field-by-field conversion is pnav.agent.bag_inputs' (one conversion for bags and for live topics).

Writing (the virtual robot and the tests' peers): pnav's types as the messages a robot publishes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from pnav.agent.bag_inputs import Input, _pose, _twist, to_input
from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import FloatArray, LaserScan, ParticleCloud
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros1 import ros1_module

# bag_inputs' conversions of the geometry messages (one for bags and live topics alike).
pose_of = _pose  # geometry_msgs/Pose -> Pose2D
twist_of = _twist  # geometry_msgs/Twist -> Twist
HEADER_STAMP = struct.Struct("<III")  # std_msgs/Header: seq, stamp.secs, stamp.nsecs (then frame_id)
# bag_inputs' roles for the ROS 1 roles it converts.
BAG_ROLES = {
    "scan": "scan",
    "odom": "odom",
    "cmd_vel": "cmd_vel",
    "particles": "particles",
    "global_plan": "global_plan",
    "local_plan": "local_plan",
}


def message_class(ros_type: str) -> Any:
    """The generated class of a ROS 1 message type ("sensor_msgs/LaserScan")."""
    package, _, name = ros_type.partition("/")
    module = ros1_module(f"{package}.msg")
    try:
        return getattr(module, name)
    except AttributeError as error:
        raise PnavError(f"ROS 1 package {package} has no message {name}", "check the type name") from error


def header_stamp_s(raw: bytes) -> float | None:
    """The header stamp (ROS time, s) of a serialized stamped message; None when it is unset (zero)."""
    if len(raw) < HEADER_STAMP.size:
        raise PnavError(f"a stamped message of {len(raw)} bytes is too short for its header")
    _, secs, nsecs = HEADER_STAMP.unpack_from(raw, 0)
    if secs == 0 and nsecs == 0:
        return None
    return float(secs) + float(nsecs) * 1e-9


def decode(ros_type: str, raw: bytes) -> Any:
    """The message of `ros_type` in `raw` (its arrays of numbers as numpy arrays)."""
    message = message_class(ros_type)()
    message.deserialize_numpy(raw, np)
    return message


def particle_cloud_of_raw(raw: bytes, stamp_s: float) -> ParticleCloud:
    """amcl's particles (a serialized geometry_msgs/PoseArray) as a ParticleCloud, without decoding poses."""
    x_m, y_m, yaw_rad = pose_array_of_raw(raw)
    return ParticleCloud(stamp_s, x_m, y_m, yaw_rad)


def to_typed(role: str, ros_type: str, message: Any, stamp_s: float) -> Input:
    """The pnav input of a decoded message of `role`, stamped on the agent's clock."""
    package, _, name = ros_type.partition("/")
    return to_input(BAG_ROLES[role], f"{package}/msg/{name}", message, stamp_s)


# Writing -----------------------------------------------------------------------------------------------


def ros_time(stamp_s: float) -> Any:
    return ros1_module("genpy").Time.from_sec(max(0.0, stamp_s))


def header(stamp_s: float, frame_id: str) -> Any:
    result = ros1_module("std_msgs.msg").Header()
    result.stamp = ros_time(stamp_s)
    result.frame_id = frame_id
    return result


def pose_msg(pose: Pose2D) -> Any:
    geometry = ros1_module("geometry_msgs.msg")
    result = geometry.Pose()
    result.position.x, result.position.y = pose.x_m, pose.y_m
    result.orientation.z, result.orientation.w = math.sin(pose.yaw_rad / 2), math.cos(pose.yaw_rad / 2)
    return result


def twist_msg(twist: Twist) -> Any:
    result = ros1_module("geometry_msgs.msg").Twist()
    result.linear.x, result.linear.y, result.angular.z = (
        twist.linear_x_m_s,
        twist.linear_y_m_s,
        twist.angular_z_rad_s,
    )
    return result


def laser_scan_msg(scan: LaserScan, stamp_s: float, frame_id: str, scan_time_s: float = 0.0) -> Any:
    result = ros1_module("sensor_msgs.msg").LaserScan()
    result.header = header(stamp_s, frame_id)
    result.angle_min = scan.angle_min_rad
    result.angle_increment = scan.angle_increment_rad
    result.angle_max = scan.angle_min_rad + scan.angle_increment_rad * max(len(scan.ranges_m) - 1, 0)
    result.scan_time = scan_time_s
    result.range_min, result.range_max = scan.range_min_m, scan.range_max_m
    result.ranges = np.asarray(scan.ranges_m, dtype=np.float32)
    return result


def odometry_msg(pose: Pose2D, twist: Twist, stamp_s: float, frame_id: str, child_frame_id: str) -> Any:
    result = ros1_module("nav_msgs.msg").Odometry()
    result.header = header(stamp_s, frame_id)
    result.child_frame_id = child_frame_id
    result.pose.pose = pose_msg(pose)
    result.twist.twist = twist_msg(twist)
    return result


def pose_array_msg(poses: Sequence[Pose2D], stamp_s: float, frame_id: str) -> Any:
    result = ros1_module("geometry_msgs.msg").PoseArray()
    result.header = header(stamp_s, frame_id)
    result.poses = [pose_msg(pose) for pose in poses]
    return result


def path_msg(x_m: Iterable[float], y_m: Iterable[float], stamp_s: float, frame_id: str) -> Any:
    geometry = ros1_module("geometry_msgs.msg")
    result = ros1_module("nav_msgs.msg").Path()
    result.header = header(stamp_s, frame_id)
    for x, y in zip(x_m, y_m, strict=True):
        stamped = geometry.PoseStamped()
        stamped.header = result.header
        stamped.pose = pose_msg(Pose2D(float(x), float(y), 0.0))
        result.poses.append(stamped)
    return result


def transform_msg(pose: Pose2D, stamp_s: float, parent: str, child: str) -> Any:
    """One geometry_msgs/TransformStamped: `child` at `pose` in `parent` (for a tf2_msgs/TFMessage)."""
    result = ros1_module("geometry_msgs.msg").TransformStamped()
    result.header = header(stamp_s, parent)
    result.child_frame_id = child
    result.transform.translation.x, result.transform.translation.y = pose.x_m, pose.y_m
    result.transform.rotation.z = math.sin(pose.yaw_rad / 2)
    result.transform.rotation.w = math.cos(pose.yaw_rad / 2)
    return result


def occupancy_grid_msg(grid: OccupancyMap, stamp_s: float, frame_id: str = "map") -> Any:
    """A nav_msgs/OccupancyGrid of the map (cells 100, 0 or -1, row-major from the origin)."""
    result = message_class("nav_msgs/OccupancyGrid")()
    result.header = header(stamp_s, frame_id)
    result.info.map_load_time = ros_time(stamp_s)
    result.info.resolution = grid.resolution_m
    result.info.width, result.info.height = grid.width_cells, grid.height_cells
    result.info.origin.position.x, result.info.origin.position.y = grid.origin_x_m, grid.origin_y_m
    result.info.origin.orientation.w = 1.0
    result.data = grid.to_int8()
    return result


def occupancy_map_of(message: Any) -> OccupancyMap:
    """The map of a nav_msgs/OccupancyGrid (PnavError naming the problem for one pnav cannot use)."""
    info = message.info
    origin = pose_of(info.origin)
    return OccupancyMap.from_int8(
        np.asarray(message.data, dtype=np.int8),
        int(info.width),
        int(info.height),
        float(info.resolution),
        origin.x_m,
        origin.y_m,
        origin.yaw_rad,
    )


def _after_header(raw: bytes) -> int:
    """The offset of the first field after a serialized std_msgs/Header (seq, stamp, frame_id)."""
    if len(raw) < 16:
        raise PnavError(f"a stamped message of {len(raw)} bytes is too short for its header")
    (frame_len,) = struct.unpack_from("<I", raw, 12)
    return 16 + int(frame_len)


def pose_array_of_raw(raw: bytes) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y and yaw of every pose of a serialized geometry_msgs/PoseArray, read as one numpy view.

    amcl's cloud of thousands of poses arrives several times a second; decoding it pose by pose in Python
    costs about 10 ms each (bench_ros1), this about 0.1 ms. The layout is fixed by the message definition:
    Header, then uint32 count, then count x (position x, y, z, orientation x, y, z, w) float64."""
    offset = _after_header(raw)
    if len(raw) < offset + 4:
        raise PnavError("a geometry_msgs/PoseArray ends before its pose count")
    (count,) = struct.unpack_from("<I", raw, offset)
    if len(raw) != offset + 4 + 56 * count:
        raise PnavError(
            f"a geometry_msgs/PoseArray of {count} poses has {len(raw)} bytes, not {offset + 4 + 56 * count}"
        )
    poses = np.frombuffer(raw, dtype="<f8", count=7 * count, offset=offset + 4).reshape(count, 7)
    qx, qy, qz, qw = poses[:, 3], poses[:, 4], poses[:, 5], poses[:, 6]
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return poses[:, 0].astype(np.float64), poses[:, 1].astype(np.float64), yaw.astype(np.float64)
