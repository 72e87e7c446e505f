"""ROS 2 messages <-> the agent's typed inputs (pnav.agent.types) and back.

Reading reuses pnav.agent.bag_inputs.to_input, which works on any message with the ROS field names (a
rosbags message from a bag or a pnav.ros.ros2.msgs message from DDS): one conversion for both. Particle
clouds are the exception: a Nav2 cloud of 2,000 particles takes Cyclone's Python decoder ~30 ms, so
nav2_msgs/ParticleCloud and geometry_msgs/PoseArray are read and written here with numpy over the CDR bytes
(their particles are fixed-size records); tests/ros/ros2/test_convert.py holds them equal to the types'
own encoding.

Frames (REP 105): scans in the LiDAR's frame, odometry in `odom` with the child `base_link`, particles
and plans in `map`; /tf carries map -> odom (AMCL) and odom -> base_link (odometry).
"""

from __future__ import annotations

import itertools
import math
import struct
from dataclasses import dataclass

import numpy as np

from pnav.agent.bag_inputs import to_input
from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan, VelocityCommand
from pnav.geometry import Pose2D, Twist, wrap_angle
from pnav.ros.ros2 import msgs
from pnav.ros.ros2.dds import CDR_LE_HEADER

NS_PER_S = 1_000_000_000
PARTICLE_RECORD = np.dtype(
    [("px", "<f8"), ("py", "<f8"), ("pz", "<f8"), ("qx", "<f8"), ("qy", "<f8"), ("qz", "<f8"), ("qw", "<f8"),
     ("weight", "<f8")]
)  # fmt: skip
POSE_RECORD = np.dtype(
    [("px", "<f8"), ("py", "<f8"), ("pz", "<f8"), ("qx", "<f8"), ("qy", "<f8"), ("qz", "<f8"), ("qw", "<f8")]
)


class CdrError(ValueError):
    """Bytes that are not a valid encoding of the type they were read as."""


# time and rotations ------------------------------------------------------------------------------------


def time_msg(stamp_s: float) -> msgs.Time:
    """builtin_interfaces/Time of a stamp in seconds (>= 0)."""
    total_ns = max(0, round(stamp_s * NS_PER_S))
    return msgs.Time(sec=total_ns // NS_PER_S, nanosec=total_ns % NS_PER_S)


def stamp_s(stamp: msgs.Time) -> float:
    return stamp.sec + stamp.nanosec / NS_PER_S


def header(stamp: float, frame_id: str) -> msgs.Header:
    return msgs.Header(stamp=time_msg(stamp), frame_id=frame_id)


def quaternion(yaw_rad: float) -> msgs.Quaternion:
    return msgs.Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0))


def yaw_of(orientation: msgs.Quaternion) -> float:
    x, y, z, w = orientation.x, orientation.y, orientation.z, orientation.w
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_msg(pose: Pose2D) -> msgs.Pose:
    return msgs.Pose(position=msgs.Point(x=pose.x_m, y=pose.y_m, z=0.0), orientation=quaternion(pose.yaw_rad))


def pose2d(pose: msgs.Pose) -> Pose2D:
    return Pose2D(pose.position.x, pose.position.y, yaw_of(pose.orientation))


def twist_msg(twist: Twist) -> msgs.Twist:
    return msgs.Twist(
        linear=msgs.Vector3(x=twist.linear_x_m_s, y=twist.linear_y_m_s, z=0.0),
        angular=msgs.Vector3(x=0.0, y=0.0, z=twist.angular_z_rad_s),
    )


def twist_of(twist: msgs.Twist) -> Twist:
    return Twist(twist.linear.x, twist.linear.y, twist.angular.z)


def compose(base: Pose2D, local: Pose2D) -> Pose2D:
    """`local` (given in `base`'s frame) in the frame `base` is given in."""
    cos_yaw, sin_yaw = math.cos(base.yaw_rad), math.sin(base.yaw_rad)
    return Pose2D(
        base.x_m + cos_yaw * local.x_m - sin_yaw * local.y_m,
        base.y_m + sin_yaw * local.x_m + cos_yaw * local.y_m,
        wrap_angle(base.yaw_rad + local.yaw_rad),
    )


# ROS -> typed inputs -----------------------------------------------------------------------------------


def scan_input(message: msgs.LaserScan, stamp: float) -> LaserScan:
    converted = to_input("scan", "sensor_msgs/msg/LaserScan", message, stamp)
    assert isinstance(converted, LaserScan)
    return converted


def odometry_input(message: msgs.Odometry, stamp: float) -> Odometry:
    converted = to_input("odom", "nav_msgs/msg/Odometry", message, stamp)
    assert isinstance(converted, Odometry)
    return converted


def command_input(message: msgs.Twist | msgs.TwistStamped, stamp: float) -> VelocityCommand:
    msgtype = "geometry_msgs/msg/TwistStamped" if isinstance(message, msgs.TwistStamped) else "Twist"
    converted = to_input("cmd_vel", msgtype, message, stamp)
    assert isinstance(converted, VelocityCommand)
    return converted


def plan_input(message: msgs.Path, stamp: float, kind: str) -> Plan:
    converted = to_input(
        "global_plan" if kind == "global" else "local_plan", "nav_msgs/msg/Path", message, stamp
    )
    assert isinstance(converted, Plan)
    return converted


def occupancy_map(message: msgs.OccupancyGrid) -> OccupancyMap:
    info = message.info
    return OccupancyMap.from_int8(
        np.asarray(message.data, dtype=np.int8),
        int(info.width),
        int(info.height),
        float(info.resolution),
        info.origin.position.x,
        info.origin.position.y,
        yaw_of(info.origin.orientation),
    )


# particles over raw CDR --------------------------------------------------------------------------------


@dataclass(frozen=True)
class HeaderFields:
    stamp_s: float
    frame_id: str


def _read_header(data: bytes) -> tuple[HeaderFields, int]:
    """The std_msgs/Header at the start of a message's CDR, and the body offset after it."""
    if len(data) < 16 or not data.startswith(CDR_LE_HEADER):
        raise CdrError(f"not XCDR1 little-endian CDR ({data[:4].hex()}, {len(data)} bytes)")
    body = memoryview(data)[4:]
    sec, nanosec, length = struct.unpack_from("<iII", body, 0)
    end = 12 + length
    if length == 0 or end > len(body) or body[end - 1] != 0:
        raise CdrError(f"header frame_id of {length} bytes does not fit the {len(data)}-byte message")
    frame_id = bytes(body[12 : end - 1]).decode("utf-8", "replace")
    return HeaderFields(sec + nanosec / NS_PER_S, frame_id), end


def _records(data: bytes, record: np.dtype[np.void]) -> tuple[HeaderFields, np.ndarray]:
    fields, offset = _read_header(data)
    body = memoryview(data)[4:]
    offset = (offset + 3) & ~3
    if offset + 4 > len(body):
        raise CdrError("the sequence length is missing")
    (count,) = struct.unpack_from("<I", body, offset)
    start = (offset + 4 + 7) & ~7 if count else offset + 4
    if start + count * record.itemsize > len(body):
        raise CdrError(f"{count} records of {record.itemsize} bytes do not fit the {len(data)}-byte message")
    return fields, np.frombuffer(body, dtype=record, count=count, offset=start)


def _yaw_array(records: np.ndarray) -> np.ndarray:
    x, y, z, w = records["qx"], records["qy"], records["qz"], records["qw"]
    yaw: np.ndarray = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return yaw


def particle_cloud_input(data: bytes, stamp: float) -> ParticleCloud:
    """nav2_msgs/ParticleCloud CDR bytes -> ParticleCloud (with the weights)."""
    _, records = _records(data, PARTICLE_RECORD)
    return ParticleCloud(
        stamp_s=stamp,
        x_m=records["px"].astype(np.float64),
        y_m=records["py"].astype(np.float64),
        yaw_rad=_yaw_array(records),
        weights=records["weight"].astype(np.float64),
    )


def pose_array_input(data: bytes, stamp: float) -> ParticleCloud:
    """geometry_msgs/PoseArray CDR bytes (AMCL's /particlecloud) -> ParticleCloud with equal weights."""
    _, records = _records(data, POSE_RECORD)
    return ParticleCloud(
        stamp_s=stamp,
        x_m=records["px"].astype(np.float64),
        y_m=records["py"].astype(np.float64),
        yaw_rad=_yaw_array(records),
    )


def header_of(data: bytes) -> HeaderFields:
    """The header of a message whose CDR starts with a std_msgs/Header."""
    return _read_header(data)[0]


def _encode_records(head: msgs.Header, records: np.ndarray) -> bytes:
    empty = msgs.PoseArray(header=head).serialize(use_version_2=False)  # the header, then count 0
    count_at = len(empty) - 4
    prefix = bytearray(empty)
    struct.pack_into("<I", prefix, count_at, len(records))
    if len(records):
        body_length = len(prefix) - 4
        prefix.extend(b"\0" * (((body_length + 7) & ~7) - body_length))
    return bytes(prefix) + records.tobytes()


def particle_cloud_bytes(cloud: ParticleCloud, frame_id: str = "map") -> bytes:
    """ParticleCloud -> nav2_msgs/ParticleCloud CDR bytes (weights 1/n where the cloud has none)."""
    count = len(cloud.x_m)
    records = np.zeros(count, dtype=PARTICLE_RECORD)
    records["px"], records["py"] = cloud.x_m, cloud.y_m
    records["qz"], records["qw"] = np.sin(cloud.yaw_rad / 2.0), np.cos(cloud.yaw_rad / 2.0)
    records["weight"] = cloud.weights if cloud.weights is not None else (1.0 / count if count else 0.0)
    return _encode_records(header(cloud.stamp_s, frame_id), records)


def pose_array_bytes(cloud: ParticleCloud, frame_id: str = "map") -> bytes:
    """ParticleCloud -> geometry_msgs/PoseArray CDR bytes (the weights are dropped)."""
    records = np.zeros(len(cloud.x_m), dtype=POSE_RECORD)
    records["px"], records["py"] = cloud.x_m, cloud.y_m
    records["qz"], records["qw"] = np.sin(cloud.yaw_rad / 2.0), np.cos(cloud.yaw_rad / 2.0)
    return _encode_records(header(cloud.stamp_s, frame_id), records)


def initial_pose_msg(
    cloud: ParticleCloud, stamp: float, frame_id: str = "map"
) -> msgs.PoseWithCovarianceStamped | None:
    """The cloud's (weighted) mean pose and covariance as AMCL's /initialpose takes them: x, y and the
    circular mean heading; covariance rows x, y, z, roll, pitch, yaw (None for an empty cloud)."""
    count = len(cloud.x_m)
    if count == 0:
        return None
    weights = np.ones(count) if cloud.weights is None else np.asarray(cloud.weights, dtype=np.float64)
    if weights.shape != (count,) or not np.isfinite(weights).all() or weights.sum() <= 0.0:
        weights = np.ones(count)
    weights = weights / weights.sum()
    x_m, y_m, yaw = (np.asarray(values, dtype=np.float64) for values in (cloud.x_m, cloud.y_m, cloud.yaw_rad))
    mean_x, mean_y = float(weights @ x_m), float(weights @ y_m)
    mean_yaw = math.atan2(float(weights @ np.sin(yaw)), float(weights @ np.cos(yaw)))
    dx, dy = x_m - mean_x, y_m - mean_y
    dyaw = np.arctan2(np.sin(yaw - mean_yaw), np.cos(yaw - mean_yaw))
    covariance = [0.0] * 36
    for (row, a), (column, b) in itertools.product(((0, dx), (1, dy), (5, dyaw)), repeat=2):
        covariance[6 * row + column] = float(weights @ (a * b))
    return msgs.PoseWithCovarianceStamped(
        header=header(stamp, frame_id),
        pose=msgs.PoseWithCovariance(pose=pose_msg(Pose2D(mean_x, mean_y, mean_yaw)), covariance=covariance),
    )


# typed -> ROS (the robot's side) -----------------------------------------------------------------------


def laser_scan_msg(scan: LaserScan, frame_id: str, scan_time_s: float = 0.0) -> msgs.LaserScan:
    ranges = np.asarray(scan.ranges_m, dtype=np.float32)
    return msgs.LaserScan(
        header=header(scan.stamp_s, frame_id),
        angle_min=scan.angle_min_rad,
        angle_max=scan.angle_min_rad + scan.angle_increment_rad * max(len(ranges) - 1, 0),
        angle_increment=scan.angle_increment_rad,
        time_increment=0.0,
        scan_time=scan_time_s,
        range_min=scan.range_min_m,
        range_max=scan.range_max_m,
        ranges=ranges.tolist(),
        intensities=[],
    )


def odometry_msg(
    odometry: Odometry, frame_id: str = "odom", child_frame_id: str = "base_link"
) -> msgs.Odometry:
    return msgs.Odometry(
        header=header(odometry.stamp_s, frame_id),
        child_frame_id=child_frame_id,
        pose=msgs.PoseWithCovariance(pose=pose_msg(odometry.pose)),
        twist=msgs.TwistWithCovariance(twist=twist_msg(odometry.twist)),
    )


def path_msg(plan: Plan, frame_id: str = "map") -> msgs.Path:
    head = header(plan.stamp_s, frame_id)
    yaw = np.zeros(len(plan.x_m))
    if len(plan.x_m) > 1:  # each pose faces the next point, as Nav2's planners give them
        yaw[:-1] = np.arctan2(np.diff(plan.y_m), np.diff(plan.x_m))
        yaw[-1] = yaw[-2]
    return msgs.Path(
        header=head,
        poses=[
            msgs.PoseStamped(header=head, pose=pose_msg(Pose2D(float(x), float(y), float(angle))))
            for x, y, angle in zip(plan.x_m, plan.y_m, yaw, strict=True)
        ],
    )


def transform_msg(stamp: float, parent: str, child: str, pose: Pose2D) -> msgs.TransformStamped:
    return msgs.TransformStamped(
        header=header(stamp, parent),
        child_frame_id=child,
        transform=msgs.Transform(
            translation=msgs.Vector3(x=pose.x_m, y=pose.y_m, z=0.0), rotation=quaternion(pose.yaw_rad)
        ),
    )


def transform_pose(transform: msgs.Transform) -> Pose2D:
    return Pose2D(transform.translation.x, transform.translation.y, yaw_of(transform.rotation))


def occupancy_grid_msg(grid: OccupancyMap, stamp: float, frame_id: str = "map") -> msgs.OccupancyGrid:
    """OccupancyMap -> nav_msgs/OccupancyGrid (occupied 100, free 0, unknown -1; rows from the origin)."""
    values = np.where(grid.unknown, -1, np.where(grid.occupied, 100, 0)).astype(np.int8)
    height, width = values.shape
    return msgs.OccupancyGrid(
        header=header(stamp, frame_id),
        info=msgs.MapMetaData(
            map_load_time=time_msg(stamp),
            resolution=grid.resolution_m,
            width=width,
            height=height,
            origin=pose_msg(Pose2D(grid.origin_x_m, grid.origin_y_m, 0.0)),
        ),
        data=values.reshape(-1).tolist(),
    )
