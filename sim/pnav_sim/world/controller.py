"""A simple waypoint-loop controller (for tests and `pnav sim run`; the real planner comes later).

Differential bodies turn towards the next waypoint (in place when it lies far off the heading) and drive
forward; mecanum bodies translate straight at it while turning to face the travel direction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from pnav.errors import PnavError
from pnav_sim.world.kinematics import Twist, WheelKinematics
from pnav_sim.world.layouts import Point, Pose
from pnav_sim.world.lidar import Scan
from pnav_sim.world.world import wrap_angle

TURN_IN_PLACE_RAD = 0.6
STOP_CONE_RAD = 0.5


class WaypointController:
    def __init__(
        self,
        kinematics: WheelKinematics,
        waypoints: Sequence[Point],
        *,
        speed_m_s: float | None = None,
        tolerance_m: float = 0.15,
        yaw_gain: float = 2.0,
        stop_distance_m: float = 0.35,
    ) -> None:
        if len(waypoints) < 2:
            raise PnavError(
                f"a loop needs at least 2 waypoints, got {len(waypoints)}", "give 2 or more waypoints"
            )
        self.kinematics = kinematics
        self.waypoints = list(waypoints)
        self.speed_m_s = 0.8 * kinematics.max_speed_m_s if speed_m_s is None else speed_m_s
        self.tolerance_m = tolerance_m
        self.yaw_gain = yaw_gain
        self.stop_distance_m = stop_distance_m
        self.index = 1
        self.reached = 0

    @property
    def target(self) -> Point:
        return self.waypoints[self.index]

    @property
    def loops(self) -> int:
        return self.reached // len(self.waypoints)

    def command(self, pose: Pose, scan: Scan | None = None) -> list[float]:
        """Wheel speeds (rad/s) that move a body at `pose` towards the current waypoint. With a scan, the
        body holds still (turning only) while something is within stop_distance_m in its travel direction."""
        x, y, yaw = pose
        tx, ty = self.target
        distance = math.hypot(tx - x, ty - y)
        if distance < self.tolerance_m:
            self.reached += 1
            self.index = (self.index + 1) % len(self.waypoints)
            tx, ty = self.target
            distance = math.hypot(tx - x, ty - y)
        bearing = math.atan2(ty - y, tx - x)
        heading_error = wrap_angle(bearing - yaw)
        max_yaw_rate = self.kinematics.max_speed_m_s / self.kinematics.yaw_lever_m
        wz = max(-max_yaw_rate, min(max_yaw_rate, self.yaw_gain * heading_error))
        speed = min(self.speed_m_s, 1.5 * distance + 0.05)
        if scan is not None and self._blocked(
            scan, heading_error if self.kinematics.kind == "mecanum" else 0.0
        ):
            speed = 0.0
        if self.kinematics.kind == "differential":
            forward = 0.0 if abs(heading_error) > TURN_IN_PLACE_RAD else speed * math.cos(heading_error)
            twist = Twist(forward, 0.0, wz)
        else:
            twist = Twist(speed * math.cos(heading_error), speed * math.sin(heading_error), wz)
        return self.kinematics.wheel_speeds(twist)

    def _blocked(self, scan: Scan, travel_rad: float) -> bool:
        angles = scan.angles_rad()
        ahead = np.abs(np.asarray((angles - travel_rad + math.pi) % (2 * math.pi) - math.pi)) < STOP_CONE_RAD
        close = scan.ranges_m[ahead]
        return bool(np.any(close < self.stop_distance_m))
