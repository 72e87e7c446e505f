"""The power-aware planner as one object: global plan on the inflated static map, DWA local planner on the
scan's local costmap, replanning when the way is blocked, recovery when stuck, and a status the waypoint
monitor and the coordinator read.

planner = PowerAwarePlanner(PlannerConfig.from_profile(profile), static_map, predictor)
planner.set_goal(now_s, Pose2D(1.6, -0.5))
output = planner.step(now_s, pose, twist, scan)   # every 1 / controller_frequency_hz
output.command, output.status, output.local_plan, output.global_plan

No clock and no I/O: step() is given the time, the robot's pose in the map frame (the localization's
estimate), its body twist (odometry or the drives' feedback) and the latest scan (None or the same scan
again when none is new).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from pnav.agent.planner.config import PlannerConfig
from pnav.agent.planner.costmap import GlobalCostmap, LocalCostmap, sensor_pose
from pnav.agent.planner.dwa import DwaChoice, DwaPlanner, DwaSettings
from pnav.agent.planner.global_planner import GridPath, NoPathError, plan_path
from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.planner.path import PathTrack
from pnav.agent.planner.recovery import Recovery
from pnav.agent.types import LaserScan, MotorPowerPredictor, Plan, VelocityCommand
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist, wrap_angle

# The robot's place on the plan is searched this far behind it and this many trajectory reaches ahead.
TRACK_BEHIND_M = 0.5
# A plan point counts as blocked when an obstacle is closer to it than the footprint minus this share of a
# local-costmap cell: the global costmap measures between cell centres, so a plan it made may pass a hair
# closer than the local one measures, and must not be replanned for that.
BLOCKED_CELL_SHARE = 1.0
# The plan's polyline is simplified to within this share of a map cell of the cells' centres: the grid's
# staircases become straight runs, which the DWA projects its trajectories onto far faster.
SIMPLIFY_SHARE = 0.5
# Below these the robot counts as stopped (no braking left to do).
STOPPED_M_S = 0.005
STOPPED_RAD_S = 0.02
# Gain of the final turn onto the goal's yaw (rad/s per rad of error).
GOAL_YAW_GAIN = 1.5


class PlannerStatus(str, Enum):
    """IDLE: no goal. PLANNING: a global plan was (re)made this cycle. RUNNING: following the plan.
    RECOVERING: backing off or rotating to get unstuck. GOAL_REACHED. FAILED: no way to the goal."""

    IDLE = "IDLE"
    PLANNING = "PLANNING"
    RUNNING = "RUNNING"
    RECOVERING = "RECOVERING"
    GOAL_REACHED = "GOAL_REACHED"
    FAILED = "FAILED"


@dataclass(frozen=True)
class PlannerOutput:
    """One cycle's result. predicted_power_w is p(v, w) of the command (NaN when theta = 0 or not a DWA
    command); reason says why the planner recovers or failed."""

    stamp_s: float
    status: PlannerStatus
    command: VelocityCommand
    local_plan: Plan
    global_plan: Plan
    predicted_power_w: float = math.nan
    reason: str = ""
    recoveries: int = 0
    choice: DwaChoice | None = None
    new_plan: bool = False  # global_plan was made this cycle (PLANNING, or a RUNNING refresh)


class PowerAwarePlanner:
    def __init__(
        self, config: PlannerConfig, static_map: OccupancyMap, predictor: MotorPowerPredictor | None = None
    ) -> None:
        self.config = config
        self.predictor = predictor
        self.dwa = DwaPlanner(config.limits, config.dwa)
        self.global_costmap = GlobalCostmap(
            static_map,
            config.inflation,
            obstacle_range_m=config.obstacle_range_m,
            raytrace_range_m=config.raytrace_range_m,
            allow_unknown=config.allow_unknown,
        )
        self.local_costmap = LocalCostmap(
            config.local_costmap_size_m, config.local_costmap_resolution_m, config.clearance_cap_m
        )
        self.recovery = Recovery(config.recovery, config.limits)
        self.status = PlannerStatus.IDLE
        self.reason = ""
        self.goal: Pose2D | None = None
        self.path: GridPath | None = None
        self.track: PathTrack | None = None
        self.recoveries = 0
        self.plans_made = 0
        self._robot_s_m = 0.0
        self._robot_offset_m = 0.0
        self._need_plan = False
        self._last_scan_stamp_s = math.nan
        self._previous = Twist()
        self._best_remaining_m: float | None = None
        self._progress_time_s = 0.0
        self._planned_s = -math.inf
        self._plans_output = 0

    # Run-time settings (the coordinator's knobs).
    @property
    def settings(self) -> DwaSettings:
        return self.dwa.settings

    def configure(self, **changes: float | int) -> None:
        """Changes DWA settings while running (controller_frequency_hz, theta_power, sim_time_s, sample
        counts, weights, speed_cap_m_s ...); a bad value raises PnavError and changes nothing."""
        settings = self.dwa.settings.with_changes(self.config.limits, **changes)
        self.config.check_reach(settings)
        self.dwa.settings = settings

    def set_speed_cap(self, max_speed_m_s: float | None) -> None:
        """Caps the translational speed (None: no cap); a lower cap applies from the next command on."""
        self.configure(speed_cap_m_s=math.inf if max_speed_m_s is None else max_speed_m_s)

    # Goals.
    def set_goal(self, now_s: float, goal: Pose2D) -> None:
        if not (math.isfinite(goal.x_m) and math.isfinite(goal.y_m) and math.isfinite(goal.yaw_rad)):
            raise PnavError(f"goal {goal} is not finite", "give a goal with finite x, y and yaw")
        self.goal = goal
        self.path = None
        self.track = None
        self._need_plan = True
        self.recoveries = 0
        self.reason = ""
        self.status = PlannerStatus.PLANNING
        self._best_remaining_m = None
        self._progress_time_s = now_s

    def cancel(self) -> None:
        self.goal = None
        self.path = None
        self.track = None
        self.status = PlannerStatus.IDLE
        self.reason = ""

    # The control cycle.
    def step(self, now_s: float, pose: Pose2D, twist: Twist, scan: LaserScan | None) -> PlannerOutput:
        self._take_scan(pose, scan)
        if self.goal is None or self.status in (PlannerStatus.GOAL_REACHED, PlannerStatus.FAILED):
            return self._output(now_s, pose, Twist())
        goal = self.goal
        if self.status is PlannerStatus.RECOVERING:
            command = self.recovery.step(now_s, pose, self.local_costmap)
            if command is not None:
                return self._output(now_s, pose, command)
            self._need_plan = True
        replanned = False
        if self._need_plan or self.track is None:
            refused = self._plan(now_s, pose)
            if refused is not None:
                return refused
            replanned = True
        elif 0.0 < self.config.replan_period_s <= now_s - self._planned_s:
            self._refresh(now_s, pose)
        assert self.track is not None
        self._locate(pose)
        if self._blocked(pose):
            refused = self._plan(now_s, pose)
            if refused is not None:
                return refused
            self._locate(pose)
            if self._blocked(pose):
                return self._recover(now_s, pose, "the way stays blocked after replanning")
            replanned = True
        track = self.track

        distance_to_goal = math.hypot(goal.x_m - pose.x_m, goal.y_m - pose.y_m)
        if distance_to_goal <= self.settings.goal_tolerance_m:
            return self._at_goal(now_s, pose, twist, goal)

        remaining = self._remaining_m()
        if self._best_remaining_m is None:
            self._best_remaining_m = remaining  # a new plan or a recovery: measure from here
        elif remaining < self._best_remaining_m - self.config.recovery.progress_min_m:
            self._best_remaining_m = remaining
            self._progress_time_s = now_s
            self.recoveries = 0
        elif now_s - self._progress_time_s > self.config.recovery.progress_timeout_s:
            return self._recover(
                now_s, pose, f"no progress for {self.config.recovery.progress_timeout_s:g} s"
            )

        scan_age_s = now_s - self.local_costmap.stamp_s if self.local_costmap.ready else math.inf
        if scan_age_s > self.config.scan_timeout_s:
            # Blind: no scan yet, or the LiDAR stopped. Hold still until one comes.
            self.status = PlannerStatus.RUNNING
            self.reason = (
                "waiting for a LiDAR scan"
                if math.isinf(scan_age_s)
                else f"no LiDAR scan for {scan_age_s:.2f} s: holding still"
            )
            self._progress_time_s = now_s
            return self._output(now_s, pose, Twist())
        choice = self.dwa.choose(
            pose, twist, self._previous, track, self._robot_s_m, self.local_costmap, self.predictor
        )
        if not choice.found:
            if _moving(twist):
                # An obstacle appeared closer than the window allows for: brake as hard as the drive can
                # (the stopping distance is far shorter than any trajectory), recover once stopped.
                self.status = PlannerStatus.RUNNING
                self.reason = "braking: every trajectory of the window collides"
                return self._output(now_s, pose, self._braked(twist))
            return self._recover(now_s, pose, "no admissible trajectory: every sample collides")
        self.status = PlannerStatus.PLANNING if replanned else PlannerStatus.RUNNING
        self.reason = ""
        return self._output(now_s, pose, choice.command, choice)

    # Steps of the cycle.
    def _take_scan(self, pose: Pose2D, scan: LaserScan | None) -> None:
        if scan is None or scan.stamp_s == self._last_scan_stamp_s:
            return
        sensor = sensor_pose(pose, self.config.lidar_mount_x_m)
        self.local_costmap.update(scan, sensor, pose.x_m, pose.y_m)
        self.global_costmap.update_from_scan(scan, sensor)
        self._last_scan_stamp_s = scan.stamp_s

    def _plan(self, now_s: float, pose: Pose2D) -> PlannerOutput | None:
        """Plans from the pose to the goal; None when done, else the cycle's output (RECOVERING when only the
        obstacles the LiDAR sees close the way, FAILED when the static map alone does)."""
        assert self.goal is not None
        start, goal = (pose.x_m, pose.y_m), (self.goal.x_m, self.goal.y_m)
        try:
            path = plan_path(self.global_costmap, start, goal, cost_factor=self.config.path_cost_factor)
        except NoPathError as error:
            try:
                plan_path(
                    self.global_costmap, start, goal, cost_factor=self.config.path_cost_factor, observed=False
                )
            except NoPathError:
                self._fail(str(error))
                return self._output(now_s, pose, Twist())
            return self._recover(
                now_s, pose, f"the way is blocked by obstacles the LiDAR sees ({error.problem})"
            )
        self._adopt(now_s, path, self._track_of(path))
        return None

    def _refresh(self, now_s: float, pose: Pose2D) -> None:
        """Nav2's replanning at a fixed rate, so that a detour ends once the short way is clear again: a new
        plan shorter than what is left of the current one by more than progress_min_m replaces it, and that
        counts as progress. The goal is the same, so the status stays RUNNING. Otherwise (no path, or no
        shorter one) the current plan stays; the blocked check decides about it."""
        assert self.goal is not None
        self._planned_s = now_s
        start, goal = (pose.x_m, pose.y_m), (self.goal.x_m, self.goal.y_m)
        try:
            path = plan_path(self.global_costmap, start, goal, cost_factor=self.config.path_cost_factor)
        except NoPathError:
            return
        track = self._track_of(path)
        self._locate(pose)
        if track.length_m >= self._remaining_m() - self.config.recovery.progress_min_m:
            return
        self._adopt(now_s, path, track)
        self._progress_time_s = now_s

    def _track_of(self, path: GridPath) -> PathTrack:
        simplify_m = SIMPLIFY_SHARE * self.global_costmap.resolution_m
        return PathTrack.from_points(path.x_m, path.y_m, simplify_m=simplify_m)

    def _remaining_m(self) -> float:
        assert self.track is not None
        return float(self.track.remaining_m(np.array(self._robot_s_m), np.array(self._robot_offset_m)))

    def _adopt(self, now_s: float, path: GridPath, track: PathTrack) -> None:
        self.path = path
        self.track = track
        self._robot_s_m = 0.0
        self._best_remaining_m = None
        self._need_plan = False
        self._planned_s = now_s
        self.plans_made += 1

    def _locate(self, pose: Pose2D) -> None:
        assert self.track is not None
        ahead_m = TRACK_BEHIND_M + 3.0 * self.dwa.reach_m() + self.settings.lookahead_m
        s, offset = self.track.project(
            np.array([pose.x_m]),
            np.array([pose.y_m]),
            self._robot_s_m - TRACK_BEHIND_M,
            self._robot_s_m + ahead_m,
        )
        self._robot_s_m = float(s[0])
        self._robot_offset_m = float(offset[0])

    def _blocked(self, pose: Pose2D) -> bool:
        """True when an obstacle the latest scan shows lies on the plan ahead (within the local costmap)."""
        assert self.track is not None
        if not self.local_costmap.ready:
            return False
        radius = self.config.limits.footprint_radius_m
        reach = self.config.local_costmap_size_m / 2.0 - radius
        step = self.local_costmap.resolution_m
        s = np.arange(self._robot_s_m + radius, min(self._robot_s_m + reach, self.track.length_m), step)
        if s.size == 0:
            return False
        x, y = self.track.points_at(s)
        inside = np.hypot(x - pose.x_m, y - pose.y_m) <= reach
        clearance = self.local_costmap.clearance_m(x[inside], y[inside])
        return bool(np.any(clearance < radius - BLOCKED_CELL_SHARE * step))

    def _at_goal(self, now_s: float, pose: Pose2D, twist: Twist, goal: Pose2D) -> PlannerOutput:
        error = wrap_angle(goal.yaw_rad - pose.yaw_rad)
        if self.config.yaw_goal_tolerance_rad >= math.pi or abs(error) <= self.config.yaw_goal_tolerance_rad:
            self.status = PlannerStatus.GOAL_REACHED
            return self._output(now_s, pose, Twist())
        limits = self.config.limits
        step = limits.wheel_accel_m_s2 / limits.yaw_lever_m * self.settings.period_s
        top = self.config.recovery.rotate_speed_rad_s
        wanted = max(-top, min(top, GOAL_YAW_GAIN * error))
        current = twist.angular_z_rad_s
        self.status = PlannerStatus.RUNNING
        return self._output(now_s, pose, Twist(0.0, 0.0, max(current - step, min(current + step, wanted))))

    def _recover(self, now_s: float, pose: Pose2D, reason: str) -> PlannerOutput:
        self.recoveries += 1
        if self.recoveries > self.config.recovery.max_recoveries:
            self._fail(
                f"stuck: {self.config.recovery.max_recoveries} recoveries did not free the robot ({reason})"
            )
            return self._output(now_s, pose, Twist())
        if not self.recovery.start(now_s, pose, self.local_costmap, self._turn_sign(pose), reason):
            self._fail(f"boxed in: no recovery motion is free ({reason})")
            return self._output(now_s, pose, Twist())
        self.status = PlannerStatus.RECOVERING
        self.reason = reason
        self._need_plan = True
        self._progress_time_s = now_s
        self._best_remaining_m = None
        command = self.recovery.step(now_s, pose, self.local_costmap)
        return self._output(now_s, pose, command or Twist())

    def _turn_sign(self, pose: Pose2D) -> float:
        """Which way to rotate: towards the plan a lookahead ahead (or the goal)."""
        if self.track is not None:
            x, y = self.track.points_at(np.array([self._robot_s_m + self.settings.lookahead_m]))
            target = (float(x[0]), float(y[0]))
        elif self.goal is not None:
            target = (self.goal.x_m, self.goal.y_m)
        else:
            return 1.0
        bearing = math.atan2(target[1] - pose.y_m, target[0] - pose.x_m)
        return 1.0 if wrap_angle(bearing - pose.yaw_rad) >= 0 else -1.0

    def _braked(self, twist: Twist) -> Twist:
        limits, period = self.config.limits, self.settings.period_s
        linear = limits.wheel_accel_m_s2 * period
        angular = linear / limits.yaw_lever_m
        return Twist(
            _towards_zero(twist.linear_x_m_s, linear),
            _towards_zero(twist.linear_y_m_s, linear),
            _towards_zero(twist.angular_z_rad_s, angular),
        )

    def _fail(self, reason: str) -> None:
        self.status = PlannerStatus.FAILED
        self.reason = reason

    def _output(
        self, now_s: float, pose: Pose2D, command: Twist, choice: DwaChoice | None = None
    ) -> PlannerOutput:
        self._previous = command
        if self.track is not None and self.status not in (PlannerStatus.GOAL_REACHED, PlannerStatus.IDLE):
            rest_x, rest_y = self.track.after(self._robot_s_m)
            global_x = np.concatenate(([pose.x_m], rest_x))
            global_y = np.concatenate(([pose.y_m], rest_y))
        else:
            global_x, global_y = np.array([pose.x_m]), np.array([pose.y_m])
        if choice is not None:
            local_x, local_y = choice.trajectory_x_m, choice.trajectory_y_m
        else:
            local_x, local_y = np.array([pose.x_m]), np.array([pose.y_m])
        return PlannerOutput(
            stamp_s=now_s,
            status=self.status,
            command=VelocityCommand(now_s, command),
            local_plan=Plan(now_s, "local", local_x, local_y),
            global_plan=Plan(now_s, "global", global_x, global_y),
            predicted_power_w=choice.predicted_power_w if choice is not None else math.nan,
            reason=self.reason,
            recoveries=self.recoveries,
            choice=choice,
            new_plan=self._take_new_plan(),
        )

    def _take_new_plan(self) -> bool:
        new = self.plans_made != self._plans_output
        self._plans_output = self.plans_made
        return new


def _moving(twist: Twist) -> bool:
    return (
        math.hypot(twist.linear_x_m_s, twist.linear_y_m_s) > STOPPED_M_S
        or abs(twist.angular_z_rad_s) > STOPPED_RAD_S
    )


def _towards_zero(value: float, step: float) -> float:
    return math.copysign(max(0.0, abs(value) - step), value)
