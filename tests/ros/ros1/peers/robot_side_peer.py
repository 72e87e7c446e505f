"""Test peer: pnav's robot side of the ROS 1 wire (pnav.ros.ros1.robot) as a small robot: it drives a
straight line at 0.2 m/s and publishes, at argv[1] Hz for argv[2] cycles (once every role listed in
argv[3], comma-separated, has a subscriber; the walls argv[4] m nearer each cycle), the scan, odometry, tf,
particles, both plans, a camera frame and one person 1.5 m ahead, and once the map and a loop of
three waypoints; it serves amcl's and move_base's dynamic_reconfigure parameters
and prints each configuration they take ({"settings": role, "config": {...}}) and each /yolo_wait.
Prints {"ready": true} once on the graph, {"done": n} at the end; stays until stdin closes."""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros1.names import Ros1Options
from pnav.ros.ros1.node import Ros1Node
from pnav.ros.ros1.robot import Ros1RobotSide

EMIT_LOCK = threading.Lock()


def emit(record: object) -> None:
    """One whole line per record (the servers' callbacks run on threads of their own)."""
    with EMIT_LOCK:
        sys.stdout.write(json.dumps(record) + "\n")
        sys.stdout.flush()


def main() -> int:
    rate_hz, cycles = float(sys.argv[1]), int(sys.argv[2])
    wait_for = sys.argv[3].split(",") if len(sys.argv) > 3 and sys.argv[3] else []  # roles to wait for
    closing_m = float(sys.argv[4]) if len(sys.argv) > 4 else 0.01  # how much nearer the walls come per cycle
    node = Ros1Node.get("virtual_robot")
    robot = Ros1RobotSide(
        Ros1Options(),
        node,
        on_settings=lambda role, config: emit({"settings": role, "config": dict(config)}),
        on_yolo_wait=lambda ms: emit({"yolo_wait": ms}),
    )
    robot.open()
    emit({"ready": True})
    rospy = node.rospy
    grid = np.zeros((40, 60), dtype=bool)
    grid[0, :] = grid[-1, :] = True
    robot.occupancy_map(OccupancyMap(grid, np.zeros_like(grid), 0.05, -1.0, -1.0), rospy.get_time())
    deadline = time.monotonic() + 30.0
    while any(robot.publishers[role].get_num_connections() == 0 for role in wait_for):
        if time.monotonic() > deadline:
            emit({"error": f"no subscriber on {wait_for} within 30 s"})
            return 1
        time.sleep(0.02)
    robot.waypoints([Pose2D(2.0, 0.0, 0.0), Pose2D(2.0, 1.5, 1.57), Pose2D(0.0, 1.5, 3.14)], rospy.get_time())
    period_s = 1.0 / rate_hz
    next_s = time.monotonic()
    for cycle in range(cycles):
        stamp_s = rospy.get_time()
        x_m = 0.2 * cycle * period_s
        pose = Pose2D(x_m, 0.0, 0.0)
        ranges = np.full(360, max(0.3, 2.0 - closing_m * cycle))
        robot.scan(LaserScan(stamp_s, -np.pi, 2 * np.pi / 360, ranges, 0.12, 3.5), stamp_s)
        robot.odometry(Odometry(stamp_s, pose, Twist(0.2, 0.0, 0.0)), stamp_s)
        robot.transforms(Pose2D(0.1, 0.0, 0.0), pose, stamp_s)
        xs = x_m + 0.1 + np.array([-0.05, 0.0, 0.05])
        robot.particles(ParticleCloud(stamp_s, xs, np.zeros(3), np.zeros(3)), stamp_s)
        robot.plan(Plan(stamp_s, "global", np.array([x_m, 2.0]), np.array([0.0, 0.0])), stamp_s)
        robot.plan(Plan(stamp_s, "local", np.array([x_m, x_m + 0.3]), np.array([0.0, 0.0])), stamp_s)
        robot.camera_frame(stamp_s)
        robot.people([(x_m + 1.5, 0.5, 0.3)], stamp_s)
        next_s += period_s
        time.sleep(max(0.0, next_s - time.monotonic()))
    emit({"done": cycles})
    for _ in sys.stdin:
        pass
    robot.close()
    node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
