"""ROS 1 figures: what pnav's ros1 inputs cost per message, and the latencies on a real graph.

- Decode and conversion of raw messages (what the subscriber callback does per message: rospy's
  deserialize_numpy plus pnav's conversion for a 360-beam LaserScan; amcl's PoseArray of 3000 particles
  read as one numpy view of its bytes).
- On a private roscore (loopback), in one process: odometry from the robot's side (pnav.ros.ros1.robot) to
  pnav's ros1 inputs, from publish() to the event out of poll() (polled in a tight loop); and a
  dynamic_reconfigure set, from apply() to the server's confirmation (dynamic_reconfigure's own Server).
Needs Debian's ROS 1 (make setup); fails loudly without it.
"""

from __future__ import annotations

import io
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[2]
MESSAGES = 2000
ROUND_TRIPS = 200
SETS = 30


def _raw(message: Any) -> bytes:
    buffer = io.BytesIO()
    message.serialize(buffer)
    return buffer.getvalue()


def _decode_rate(role: str, ros_type: str, raw: bytes, count: int) -> float:
    """Messages per second through the conversion the ros1 inputs' callback runs for `role`."""
    from pnav.ros.ros1.inputs import Ros1Inputs

    convert = Ros1Inputs().converters()[role]
    started = time.perf_counter()
    for index in range(count):
        convert(ros_type, raw, float(index))
    return count / (time.perf_counter() - started)


def _conversions() -> list[dict[str, Any]]:
    from pnav.agent.types import LaserScan
    from pnav.geometry import Pose2D
    from pnav.ros.ros1 import convert

    scan = LaserScan(0.0, -np.pi, 2 * np.pi / 360, np.linspace(0.2, 3.5, 360), 0.12, 3.5)
    scan_raw = _raw(convert.laser_scan_msg(scan, 1.0, "base_scan"))
    rng = np.random.default_rng(1)
    poses = [Pose2D(float(x), float(y), float(t)) for x, y, t in rng.normal(size=(3000, 3))]
    cloud_raw = _raw(convert.pose_array_msg(poses, 1.0, "map"))
    return [
        {
            "name": "ros1 LaserScan (360 beams) decode + convert",
            "value": _decode_rate("scan", "sensor_msgs/LaserScan", scan_raw, MESSAGES),
            "unit": "msg/s",
            "target": ">= 1000",
            "note": "a LiDAR sends 5-10 per second",
        },
        {
            "name": "ros1 PoseArray (3000 particles) decode + convert",
            "value": _decode_rate("particles", "geometry_msgs/PoseArray", cloud_raw, MESSAGES),
            "unit": "msg/s",
            "target": ">= 500",
            "note": "amcl publishes on each filter update (a few per second)",
        },
    ]


def _graph_figures() -> list[dict[str, Any]]:
    sys.path.insert(0, str(REPO_ROOT / "tests" / "ros" / "ros1"))
    from ros1_graph import RosGraph, ros1_missing, wait_until

    missing = ros1_missing()
    if missing:
        raise RuntimeError(f"cannot measure on a ROS 1 graph: {missing}")
    base = Path(tempfile.mkdtemp(prefix="bench_ros1_"))
    graph = RosGraph(base, REPO_ROOT)
    started = time.monotonic()
    graph.start_master()
    master_start_s = time.monotonic() - started
    os.environ.update({key: value for key, value in graph.env.items() if key.startswith("ROS")})
    from pnav.agent.types import Odometry
    from pnav.clock import MonotonicClock
    from pnav.geometry import Pose2D, Twist
    from pnav.ros.ros1.inputs import Ros1Inputs
    from pnav.ros.ros1.names import Ros1Options
    from pnav.ros.ros1.robot import Ros1RobotSide

    clock = MonotonicClock()
    inputs = Ros1Inputs(Ros1Options(), clock)
    try:
        inputs.open()
        assert inputs.node is not None
        robot = Ros1RobotSide(Ros1Options(), inputs.node)
        robot.open()
        wait_until(lambda: robot.publishers["odom"].get_num_connections() > 0, 30.0, "the subscription")
        latencies_ms = []
        for index in range(ROUND_TRIPS):
            sent_s = time.perf_counter()
            robot.odometry(
                Odometry(0.0, Pose2D(float(index), 0.0, 0.0), Twist()), inputs.node.rospy.get_time()
            )
            deadline = sent_s + 5.0
            got = False
            while not got and time.perf_counter() < deadline:
                got = any(isinstance(event, Odometry) for event in inputs.poll(clock.now_s()))
            if not got:
                raise RuntimeError(f"odometry {index} did not arrive within 5 s")
            latencies_ms.append((time.perf_counter() - sent_s) * 1000.0)
        set_ms = []
        for index in range(SETS):
            value = 1000 + index
            sent_s = time.perf_counter()
            inputs.apply(SimpleNamespace(max_particles=value))
            if not inputs.clients["amcl"].wait_settled(10.0):
                raise RuntimeError("amcl's server did not confirm a set within 10 s")
            set_ms.append((time.perf_counter() - sent_s) * 1000.0)
        robot.close()
    finally:
        inputs.close()
        graph.close()
    latencies_ms.sort()
    return [
        {"name": "ros1 roscore start (private, loopback)", "value": master_start_s, "unit": "s"},
        {
            "name": "ros1 odometry publish -> poll, median",
            "value": statistics.median(latencies_ms),
            "unit": "ms",
            "target": "<= 5",
        },
        {
            "name": "ros1 odometry publish -> poll, 95th percentile",
            "value": latencies_ms[int(0.95 * len(latencies_ms))],
            "unit": "ms",
        },
        {
            "name": "ros1 dynamic_reconfigure set (apply -> confirmed), median",
            "value": statistics.median(set_ms),
            "unit": "ms",
            "target": "<= 50",
            "note": "service lookup at the master, TCPROS call, the server's reply",
        },
    ]


def run() -> list[dict[str, Any]]:
    return _conversions() + _graph_figures()


if __name__ == "__main__":
    for row in run():
        print(row)
