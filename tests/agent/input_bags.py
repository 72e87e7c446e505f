"""Input bags for the agent's tests, written with rosbags' own Writer (not pnav's recorder): a robot in a
square room, its scans, odometry and particles, the room's map and a goal, as a ROS 2 stack records them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pnav.recording.bag import MSG_DIR

ROOM_M = 12.0
CELL_M = 0.1
SCAN_BEAMS = 360
GOALS_MSG = (MSG_DIR / "Goals.msg").read_text(encoding="utf-8")


def typestore() -> object:
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(GOALS_MSG, "pnav_msgs/msg/Goals"))
    return store


def _time(store: object, stamp_ns: int) -> object:
    return store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def _header(store: object, stamp_ns: int, frame: str) -> object:
    return store.types["std_msgs/msg/Header"](stamp=_time(store, stamp_ns), frame_id=frame)


def _pose(store: object, x: float, y: float, yaw: float) -> object:
    types = store.types
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        ),
    )


def room_ranges(x: float, y: float, yaw: float) -> np.ndarray:
    """The distances from (x, y) to the walls of the ROOM_M square room along each beam (angle_min -pi)."""
    angles = -math.pi + np.arange(SCAN_BEAMS) * (2 * math.pi / SCAN_BEAMS) + yaw
    cos, sin = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(cos > 0, (ROOM_M - x) / cos, np.where(cos < 0, -x / cos, np.inf))
        ty = np.where(sin > 0, (ROOM_M - y) / sin, np.where(sin < 0, -y / sin, np.inf))
    return np.minimum(tx, ty).astype(np.float32)


def write_room_bag(
    path: Path,
    *,
    seconds: float = 4.0,
    start_ns: int = 1_700_000_000 * 10**9,
    speed_m_s: float = 0.2,
    goal: tuple[float, float] = (9.0, 6.0),
    storage: StoragePlugin = StoragePlugin.MCAP,
) -> dict[str, int]:
    """A robot driving along x at speed_m_s from (3, 6) in the room: /scan at 5 Hz, /odom at 20 Hz,
    /particlecloud at 2 Hz, /map and /pnav/goals once at the start. Returns the message count per topic."""
    store = typestore()
    types = store.types
    counts: dict[str, int] = {}
    with Writer(path, version=9, storage_plugin=storage) as writer:
        connections = {
            "/map": writer.add_connection("/map", "nav_msgs/msg/OccupancyGrid", typestore=store),
            "/pnav/goals": writer.add_connection(
                "/pnav/goals", "pnav_msgs/msg/Goals", typestore=store, msgdef=GOALS_MSG
            ),
            "/scan": writer.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=store),
            "/odom": writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store),
            "/particlecloud": writer.add_connection(
                "/particlecloud", "geometry_msgs/msg/PoseArray", typestore=store
            ),
        }

        def write(topic: str, stamp_ns: int, message: object) -> None:
            writer.write(connections[topic], stamp_ns, store.serialize_cdr(message, message.__msgtype__))
            counts[topic] = counts.get(topic, 0) + 1

        cells = int(ROOM_M / CELL_M)
        grid = np.zeros((cells, cells), dtype=np.int8)
        grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 100
        info = types["nav_msgs/msg/MapMetaData"](
            map_load_time=_time(store, start_ns),
            resolution=CELL_M,
            width=cells,
            height=cells,
            origin=_pose(store, 0.0, 0.0, 0.0),
        )
        write(
            "/map",
            start_ns,
            types["nav_msgs/msg/OccupancyGrid"](
                header=_header(store, start_ns, "map"), info=info, data=grid.reshape(-1)
            ),
        )
        goals = types["pnav_msgs/msg/Goals"](
            header=_header(store, start_ns, "map"),
            waypoints=[_pose(store, goal[0], goal[1], 0.0)],
            loop=False,
        )
        write("/pnav/goals", start_ns, goals)
        covariance = np.zeros(36)
        vector = types["geometry_msgs/msg/Vector3"]
        for step in range(int(seconds * 20)):
            t_s = step / 20.0
            stamp_ns = start_ns + round(t_s * 1e9) + 1_000_000
            x, y = 3.0 + speed_m_s * t_s, 6.0
            odom = types["nav_msgs/msg/Odometry"](
                header=_header(store, stamp_ns, "odom"),
                child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=_pose(store, x - 3.0, 0.0, 0.0), covariance=covariance
                ),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=types["geometry_msgs/msg/Twist"](
                        linear=vector(x=speed_m_s, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0)
                    ),
                    covariance=covariance,
                ),
            )
            write("/odom", stamp_ns, odom)
            if step % 4 == 0:
                scan = types["sensor_msgs/msg/LaserScan"](
                    header=_header(store, stamp_ns, "laser"),
                    angle_min=-math.pi,
                    angle_max=math.pi - 2 * math.pi / SCAN_BEAMS,
                    angle_increment=2 * math.pi / SCAN_BEAMS,
                    time_increment=0.0,
                    scan_time=0.2,
                    range_min=0.1,
                    range_max=20.0,
                    ranges=room_ranges(x, y, 0.0),
                    intensities=np.zeros(0, dtype=np.float32),
                )
                write("/scan", stamp_ns + 1000, scan)
            if step % 10 == 0:
                rng = np.random.default_rng(step)
                poses = [
                    _pose(store, x + float(dx), y + float(dy), 0.0) for dx, dy in rng.normal(0, 0.05, (50, 2))
                ]
                cloud = types["geometry_msgs/msg/PoseArray"](
                    header=_header(store, stamp_ns, "map"), poses=poses
                )
                write("/particlecloud", stamp_ns + 2000, cloud)
    return counts
