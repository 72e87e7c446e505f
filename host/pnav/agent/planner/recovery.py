"""Recovery when the robot is stuck (no admissible trajectory, no progress, or the way blocked): back off
from the nearest obstacles, then rotate towards the plan, as Nav2's backup and spin behaviours do; the
planner then plans again. Every motion is checked against the local costmap as it goes and ends on its own
distance, angle or time bound."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from pnav.agent.planner.costmap import LocalCostmap
from pnav.agent.planner.dwa import RobotLimits, collision_free
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist, wrap_angle

# A motion may take this many times its nominal duration (plus the slack) before it is given up.
TIME_ALLOWANCE = 2.0
TIME_SLACK_S = 1.0
# The stretch of a back-off checked ahead of the robot at every step.
LOOKAHEAD_S = 0.5
DIRECTIONS_MECANUM = 8


class RecoveryMotion(str, Enum):
    BACK_OFF = "back_off"
    ROTATE = "rotate"


@dataclass(frozen=True)
class RecoverySettings:
    backoff_distance_m: float
    backoff_speed_m_s: float
    rotate_angle_rad: float
    rotate_speed_rad_s: float
    max_recoveries: int
    progress_timeout_s: float
    progress_min_m: float

    def checked(self, limits: RobotLimits) -> RecoverySettings:
        checks = (
            ("backoff_distance_m", self.backoff_distance_m, 0.0, 2.0),
            ("backoff_speed_m_s", self.backoff_speed_m_s, 0.005, limits.wheel_speed_m_s),
            ("rotate_angle_rad", self.rotate_angle_rad, 0.0, 2.0 * math.pi),
            ("rotate_speed_rad_s", self.rotate_speed_rad_s, 0.05, limits.max_wz_rad_s),
            ("max_recoveries", self.max_recoveries, 0, 100),
            ("progress_timeout_s", self.progress_timeout_s, 1.0, 600.0),
            ("progress_min_m", self.progress_min_m, 0.01, 10.0),
        )
        for name, value, low, high in checks:
            if not low <= value <= high:
                raise PnavError(f"recovery setting {name} = {value}", f"use a value in [{low:g}, {high:g}]")
        return self


@dataclass
class _Motion:
    kind: RecoveryMotion
    twist: Twist
    amount: float  # metres or radians to go
    deadline_s: float  # set when the motion begins


class Recovery:
    """One recovery episode. start() plans its motions from the local costmap; step() gives each command
    until the episode is over (None)."""

    def __init__(self, settings: RecoverySettings, limits: RobotLimits) -> None:
        self.settings = settings.checked(limits)
        self.limits = limits
        self.reason = ""
        self._motions: list[_Motion] = []
        self._start_pose = Pose2D()
        self._last_yaw = 0.0
        self._turned_rad = 0.0

    @property
    def active(self) -> bool:
        return bool(self._motions)

    @property
    def motion(self) -> RecoveryMotion | None:
        return self._motions[0].kind if self._motions else None

    def start(self, now_s: float, pose: Pose2D, costmap: LocalCostmap, turn_sign: float, reason: str) -> bool:
        """Plans the episode; False when no recovery motion is possible at all (the robot is boxed in)."""
        s = self.settings
        self.reason = reason
        self._motions = []
        direction = self._backoff_direction(pose, costmap)
        if direction is not None and s.backoff_distance_m > 0:
            twist = Twist(direction[0] * s.backoff_speed_m_s, direction[1] * s.backoff_speed_m_s, 0.0)
            self._motions.append(_Motion(RecoveryMotion.BACK_OFF, twist, s.backoff_distance_m, math.inf))
        here_m = float(costmap.clearance_m(np.array([pose.x_m]), np.array([pose.y_m]))[0])
        if s.rotate_angle_rad > 0 and (self._motions or here_m >= self.limits.footprint_radius_m):
            sign = 1.0 if turn_sign >= 0 else -1.0
            twist = Twist(0.0, 0.0, sign * s.rotate_speed_rad_s)
            self._motions.append(_Motion(RecoveryMotion.ROTATE, twist, s.rotate_angle_rad, math.inf))
        if self._motions:
            self._begin(now_s, pose)
        return self.active

    def step(self, now_s: float, pose: Pose2D, costmap: LocalCostmap) -> Twist | None:
        while self._motions:
            motion = self._motions[0]
            if self._done(motion, now_s, pose, costmap):
                self._motions.pop(0)
                if self._motions:
                    self._begin(now_s, pose)
                continue
            return motion.twist
        return None

    def _begin(self, now_s: float, pose: Pose2D) -> None:
        motion = self._motions[0]
        if motion.kind is RecoveryMotion.BACK_OFF:
            nominal = motion.amount / self.settings.backoff_speed_m_s
        else:
            nominal = motion.amount / self.settings.rotate_speed_rad_s
        motion.deadline_s = now_s + TIME_ALLOWANCE * nominal + TIME_SLACK_S
        self._start_pose = pose
        self._last_yaw = pose.yaw_rad
        self._turned_rad = 0.0

    def _done(self, motion: _Motion, now_s: float, pose: Pose2D, costmap: LocalCostmap) -> bool:
        if now_s >= motion.deadline_s:
            return True
        if motion.kind is RecoveryMotion.BACK_OFF:
            travelled = math.hypot(pose.x_m - self._start_pose.x_m, pose.y_m - self._start_pose.y_m)
            if travelled >= motion.amount:
                return True
            body = (motion.twist.linear_x_m_s, motion.twist.linear_y_m_s)
            speed = math.hypot(*body)
            return not self._straight_clear(
                pose, (body[0] / speed, body[1] / speed), speed * LOOKAHEAD_S, costmap
            )
        self._turned_rad += abs(wrap_angle(pose.yaw_rad - self._last_yaw))
        self._last_yaw = pose.yaw_rad
        if self._turned_rad >= motion.amount:
            return True
        start_clearance = float(costmap.clearance_m(np.array([pose.x_m]), np.array([pose.y_m]))[0])
        return start_clearance < self.limits.footprint_radius_m

    def _backoff_direction(self, pose: Pose2D, costmap: LocalCostmap) -> tuple[float, float] | None:
        """The body-frame unit direction whose straight back-off gains the most clearance without pressing
        closer to anything: backwards or forwards for a differential robot (backwards first), eight
        directions for a mecanum one."""
        directions: list[tuple[float, float]] = [(-1.0, 0.0), (1.0, 0.0)]  # exact: no sideways crumb
        if self.limits.holonomic:
            angles = math.pi + 2.0 * math.pi * np.arange(DIRECTIONS_MECANUM) / DIRECTIONS_MECANUM
            directions = [(math.cos(angle), math.sin(angle)) for angle in angles.tolist()]
        best: tuple[float, float] | None = None
        best_gain = -math.inf
        for direction in directions:
            gain = self._straight_gain(pose, direction, self.settings.backoff_distance_m, costmap)
            if gain is not None and gain > best_gain + 1e-6:
                best, best_gain = direction, gain
        return best if best_gain > 0 else None

    def _straight_points(
        self, pose: Pose2D, direction: tuple[float, float], distance_m: float, costmap: LocalCostmap
    ) -> tuple[float, np.typing.NDArray[np.float64]]:
        steps = max(2, math.ceil(distance_m / (costmap.resolution_m / 2.0)))
        along = distance_m * np.arange(0, steps + 1) / steps
        cos_yaw, sin_yaw = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        dx = direction[0] * cos_yaw - direction[1] * sin_yaw
        dy = direction[0] * sin_yaw + direction[1] * cos_yaw
        clearance = costmap.clearance_m(pose.x_m + along * dx, pose.y_m + along * dy)
        return float(clearance[0]), clearance[1:]

    def _straight_clear(
        self, pose: Pose2D, direction: tuple[float, float], distance_m: float, costmap: LocalCostmap
    ) -> bool:
        start, ahead = self._straight_points(pose, direction, distance_m, costmap)
        return bool(collision_free(start, ahead, self.limits.footprint_radius_m, escape=False))

    def _straight_gain(
        self, pose: Pose2D, direction: tuple[float, float], distance_m: float, costmap: LocalCostmap
    ) -> float | None:
        start, ahead = self._straight_points(pose, direction, distance_m, costmap)
        if not collision_free(start, ahead, self.limits.footprint_radius_m):
            return None
        return float(ahead[-1] - start)
