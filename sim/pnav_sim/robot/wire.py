"""The `sim:SOCKET` wire: robot-input events and settings between the virtual robot and a remote agent.

A message is a 4-byte big-endian length N, N bytes of UTF-8 JSON (the header), then the raw bytes of the
arrays the header lists in its "arrays" entry ([name, dtype, shape] each, in that order, C order). Floats
in the JSON are exact (Python's repr); arrays keep their dtype bit for bit, infinities included.

Headers by "kind": "hello" (server -> client, first: version, the offset of the robot's time on the
client's monotonic clock), "event" (server -> client: "type" and the fields of one pnav.agent input),
"apply" (client -> server: an id and the NavigationSettings fields), "applied" (server -> client: the
id, whether the robot took the settings, and why not).

This module imports no part of the simulation: the agent's side loads it alone.
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav_sim.robot.events import CameraFrame, Detections, Goals, InputEvent, MapUpdate, NavigationSettings

VERSION = 1
HEADER_BYTES = 4
MAX_MESSAGE_BYTES = 64 * 1024 * 1024
Arrays = dict[str, np.ndarray]


class WireError(PnavError):
    """A message that does not decode."""


def frame(header: dict[str, Any], arrays: Arrays | None = None) -> bytes:
    """One message: the header (with its array list) and the arrays' bytes."""
    arrays = arrays or {}
    contiguous = {name: np.ascontiguousarray(array) for name, array in arrays.items()}
    listed = [[name, array.dtype.str, list(array.shape)] for name, array in contiguous.items()]
    text = json.dumps({**header, "arrays": listed}, separators=(",", ":"), allow_nan=True).encode()
    return b"".join([struct.pack(">I", len(text)), text, *(array.tobytes() for array in contiguous.values())])


def _array_bytes(listed: list[Any]) -> int:
    return sum(int(np.dtype(dtype).itemsize * int(np.prod(shape))) for _name, dtype, shape in listed)


def take_message(buffer: bytearray) -> tuple[dict[str, Any], Arrays] | None:
    """The first complete message of `buffer` (removed from it), or None while it is incomplete."""
    if len(buffer) < HEADER_BYTES:
        return None
    (length,) = struct.unpack(">I", bytes(buffer[:HEADER_BYTES]))
    if length > MAX_MESSAGE_BYTES:
        raise WireError(f"a sim message header of {length} bytes", "connect to a pnav rig's socket")
    if len(buffer) < HEADER_BYTES + length:
        return None
    try:
        header = json.loads(bytes(buffer[HEADER_BYTES : HEADER_BYTES + length]))
        listed = header.get("arrays", [])
        total = HEADER_BYTES + length + _array_bytes(listed)
    except (ValueError, TypeError) as error:
        raise WireError(
            f"a sim message does not decode ({error})", "connect to a pnav rig's socket"
        ) from error
    if len(buffer) < total:
        return None
    arrays: Arrays = {}
    offset = HEADER_BYTES + length
    for name, dtype, shape in listed:
        size = int(np.dtype(dtype).itemsize * int(np.prod(shape)))
        arrays[name] = np.frombuffer(bytes(buffer[offset : offset + size]), dtype=dtype).reshape(shape).copy()
        offset += size
    del buffer[:total]
    return header, arrays


def encode_event(event: InputEvent, offset_s: float = 0.0) -> bytes:
    """An event's message, its stamps moved by offset_s (onto the receiver's clock)."""
    stamp = event.stamp_s + offset_s
    if isinstance(event, LaserScan):
        return frame(
            {
                "kind": "event",
                "type": "LaserScan",
                "stamp_s": stamp,
                "angle_min_rad": event.angle_min_rad,
                "angle_increment_rad": event.angle_increment_rad,
                "range_min_m": event.range_min_m,
                "range_max_m": event.range_max_m,
            },
            {"ranges_m": np.asarray(event.ranges_m, dtype=np.float64)},
        )
    if isinstance(event, Odometry):
        pose, twist = event.pose, event.twist
        return frame(
            {
                "kind": "event",
                "type": "Odometry",
                "stamp_s": stamp,
                "pose": [pose.x_m, pose.y_m, pose.yaw_rad],
                "twist": [twist.linear_x_m_s, twist.linear_y_m_s, twist.angular_z_rad_s],
            }
        )
    if isinstance(event, ParticleCloud):
        arrays = {"x_m": event.x_m, "y_m": event.y_m, "yaw_rad": event.yaw_rad}
        if event.weights is not None:
            arrays["weights"] = event.weights
        return frame(
            {"kind": "event", "type": "ParticleCloud", "stamp_s": stamp},
            {name: np.asarray(array, dtype=np.float64) for name, array in arrays.items()},
        )
    if isinstance(event, Plan):
        return frame(
            {"kind": "event", "type": "Plan", "stamp_s": stamp, "plan_kind": event.kind},
            {"x_m": np.asarray(event.x_m, np.float64), "y_m": np.asarray(event.y_m, np.float64)},
        )
    if isinstance(event, MapUpdate):
        grid = event.map
        return frame(
            {
                "kind": "event",
                "type": "MapUpdate",
                "stamp_s": stamp,
                "resolution_m": grid.resolution_m,
                "origin_x_m": grid.origin_x_m,
                "origin_y_m": grid.origin_y_m,
            },
            {"occupied": np.asarray(grid.occupied, np.bool_), "unknown": np.asarray(grid.unknown, np.bool_)},
        )
    if isinstance(event, Goals):
        return frame(
            {
                "kind": "event",
                "type": "Goals",
                "stamp_s": stamp,
                "waypoints": [[pose.x_m, pose.y_m, pose.yaw_rad] for pose in event.waypoints],
                "loop": event.loop,
            }
        )
    if isinstance(event, CameraFrame):
        return frame({"kind": "event", "type": "CameraFrame", "stamp_s": stamp})
    if isinstance(event, Detections):
        return frame(
            {
                "kind": "event",
                "type": "Detections",
                "stamp_s": stamp,
                "people": [list(person) for person in event.people],
            }
        )
    raise WireError(f"no sim wire form for {type(event).__name__}", "send the robot's own outputs only")


def decode_event(header: dict[str, Any], arrays: Arrays) -> InputEvent:
    kind = header.get("type")
    stamp = float(header["stamp_s"])
    try:
        if kind == "LaserScan":
            return LaserScan(
                stamp,
                float(header["angle_min_rad"]),
                float(header["angle_increment_rad"]),
                arrays["ranges_m"],
                float(header["range_min_m"]),
                float(header["range_max_m"]),
            )
        if kind == "Odometry":
            return Odometry(stamp, Pose2D(*map(float, header["pose"])), Twist(*map(float, header["twist"])))
        if kind == "ParticleCloud":
            return ParticleCloud(
                stamp, arrays["x_m"], arrays["y_m"], arrays["yaw_rad"], arrays.get("weights")
            )
        if kind == "Plan":
            return Plan(stamp, header["plan_kind"], arrays["x_m"], arrays["y_m"])
        if kind == "MapUpdate":
            return MapUpdate(
                stamp,
                OccupancyMap(
                    arrays["occupied"],
                    arrays["unknown"],
                    float(header["resolution_m"]),
                    float(header["origin_x_m"]),
                    float(header["origin_y_m"]),
                ),
            )
        if kind == "Goals":
            waypoints = tuple(Pose2D(*map(float, pose)) for pose in header["waypoints"])
            return Goals(stamp, waypoints, bool(header["loop"]))
        if kind == "CameraFrame":
            return CameraFrame(stamp)
        if kind == "Detections":
            people = tuple((float(x), float(y), float(r)) for x, y, r in header["people"])
            return Detections(stamp, people)
    except (KeyError, TypeError, ValueError) as error:
        raise WireError(
            f"a sim {kind} event does not decode ({error!r})", "use the rig's own version"
        ) from error
    raise WireError(f"unknown sim event type {kind!r}", "use a pnav rig of the same version")


SETTINGS_FIELDS = ("max_particles", "amcl_beams", "yolo_wait_ms", "controller_frequency_hz")


def encode_settings(request_id: int, settings: NavigationSettings) -> bytes:
    return frame(
        {"kind": "apply", "id": request_id, **{name: getattr(settings, name) for name in SETTINGS_FIELDS}}
    )


def decode_settings(header: dict[str, Any]) -> NavigationSettings:
    try:
        return NavigationSettings(*(int(header[name]) for name in SETTINGS_FIELDS))
    except (KeyError, TypeError, ValueError) as error:
        raise WireError(
            f"navigation settings that do not decode ({error!r})", "send whole numbers"
        ) from error
