"""A stand-in for a Nav2 robot in its own process (Nav2 cannot be installed here: this is the test double,
built on pnav.ros.ros2.robot, which publishes with Nav2's QoS and serves Nav2's parameters).

    python nav2_peer.py            # CYCLONEDDS_URI and ROS_DOMAIN_ID name the test's loopback domain

It publishes the map and two waypoints once (transient local), then at 20 Hz odometry, at 10 Hz a scan,
particles, both plans and a person 1 m ahead, with header stamps from this machine's clock (ROS time). It
serves /amcl, /controller_server and /detector. Lines on stdout (JSON): {"ready": true} once it runs,
{"set": [node, name, value]} for each parameter taken, {"initialpose": [x, y, frame, var x, var yaw]} for
each /initialpose. Commands on stdin, one per line: `future` (the next scan is stamped 5 s ahead), `late`
(the next scan is stamped 1 s before the last one stamped right), `silent` (the parameter services stop
answering), `quit`.
"""

from __future__ import annotations

import json
import math
import os
import select
import sys
import time

import numpy as np

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros2.dds import DdsConfig, Participant
from pnav.ros.ros2.robot import RobotTopics, Ros2Robot

SCAN_PERIOD_S = 0.1
ODOM_PERIOD_S = 0.05


def say(**message: object) -> None:
    print(json.dumps(message), flush=True)


def main() -> int:
    participant = Participant(DdsConfig.from_environment())
    robot = Ros2Robot(
        participant,
        topics=RobotTopics(particlecloud="/particlecloud", camera=os.environ.get("PEER_CAMERA", "")),
        on_set=lambda node, name, value: say(set=[node, name, value]),  # None: every value is taken
    )
    occupied = np.zeros((40, 60), dtype=bool)
    occupied[0, :] = occupied[-1, :] = True
    robot.publish_map(OccupancyMap(occupied, np.zeros_like(occupied), 0.05, -1.5, -1.0), time.time())
    robot.publish_waypoints([Pose2D(1.0, 0.0, 0.0), Pose2D(0.5, 0.4, 1.0)], time.time())
    say(ready=True)
    start = time.time()
    next_scan = next_odom = start
    last_scan_stamp = start
    modifier = ""
    rng = np.random.default_rng(0)
    try:
        while True:
            now = time.time()
            readable, _, _ = select.select([sys.stdin], [], [], 0)
            if readable:
                line = sys.stdin.readline().strip()
                if line in ("", "quit"):
                    return 0
                if line == "silent":
                    for server in robot.servers.values():
                        server.answer = False
                else:
                    modifier = line
            x = 0.2 * (now - start)
            if now >= next_odom:
                next_odom += ODOM_PERIOD_S
                robot.publish_odometry(Odometry(now, Pose2D(x, 0.0, 0.0), Twist(0.2, 0.0, 0.0)))
            if now >= next_scan:
                next_scan += SCAN_PERIOD_S
                stamp = now
                if modifier == "future":
                    stamp = now + 5.0
                elif modifier == "late":
                    stamp = last_scan_stamp - 1.0
                elif not modifier:
                    last_scan_stamp = stamp
                modifier = ""
                ranges = np.full(360, 2.0) + 0.01 * rng.standard_normal(360)
                robot.publish_scan(LaserScan(stamp, -math.pi, math.pi / 180, ranges, 0.12, 3.5))
                count = 200
                robot.publish_particles(
                    ParticleCloud(
                        now,
                        x + 0.05 * rng.standard_normal(count),
                        0.05 * rng.standard_normal(count),
                        0.02 * rng.standard_normal(count),
                        np.full(count, 1.0 / count),
                    ),
                    estimate=Pose2D(x, 0.0, 0.0),
                )
                path_x = np.linspace(x, 2.5, 20)
                robot.publish_plan(Plan(now, "global", path_x, np.zeros(20)))
                robot.publish_plan(Plan(now, "local", path_x[:5], np.zeros(5)))
                robot.publish_camera_frame(now)
                robot.publish_people([(x + 1.0, 0.2)], now)
            robot.service()
            for pose in robot.take_initial_poses():
                position, covariance = pose.pose.pose.position, pose.pose.covariance
                say(initialpose=[position.x, position.y, pose.header.frame_id, covariance[0], covariance[35]])
            time.sleep(0.005)
    finally:
        robot.close()
        participant.close()


if __name__ == "__main__":
    sys.exit(main())
