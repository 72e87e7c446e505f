"""The planner's settings from the robot profile's [planner] table (docs/pnav.md explains every key), with
the robot's footprint ([robot] footprint_radius_m), LiDAR mount ([lidar] mount_x_m) and wheel limits
([kinematics])."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pnav.agent.planner.costmap import Inflation
from pnav.agent.planner.dwa import DwaSettings, RobotLimits
from pnav.agent.planner.recovery import RecoverySettings
from pnav.errors import PnavError
from pnav.motors.kinematics import Kinematics
from pnav.profile import Profile, ProfileError

PLANNER_KEYS = (
    "controller_frequency_hz",
    "sim_time_s",
    "vx_samples",
    "vy_samples",
    "wz_samples",
    "smoothing_samples",
    "trajectory_step_m",
    "alpha_heading",
    "beta_clearance",
    "gamma_velocity",
    "theta_power",
    "max_vx_m_s",
    "min_vx_m_s",
    "max_vy_m_s",
    "max_wz_rad_s",
    "lookahead_m",
    "xy_goal_tolerance_m",
    "yaw_goal_tolerance_rad",
    "inflation_radius_m",
    "cost_scaling_factor",
    "path_cost_factor",
    "allow_unknown",
    "local_costmap_size_m",
    "local_costmap_resolution_m",
    "clearance_cap_m",
    "obstacle_range_m",
    "raytrace_range_m",
    "progress_timeout_s",
    "progress_min_m",
    "backoff_distance_m",
    "backoff_speed_m_s",
    "rotate_angle_rad",
    "rotate_speed_rad_s",
    "max_recoveries",
    "scan_timeout_s",
    "replan_period_s",
)


@dataclass(frozen=True)
class PlannerConfig:
    limits: RobotLimits
    dwa: DwaSettings
    recovery: RecoverySettings
    inflation: Inflation
    path_cost_factor: float
    allow_unknown: bool
    yaw_goal_tolerance_rad: float
    local_costmap_size_m: float
    local_costmap_resolution_m: float
    clearance_cap_m: float
    obstacle_range_m: float
    raytrace_range_m: float
    scan_timeout_s: float = 1.0
    lidar_mount_x_m: float = 0.0
    replan_period_s: float = 0.0

    def __post_init__(self) -> None:
        self.check_reach(self.dwa)

    def check_reach(self, dwa: DwaSettings) -> None:
        """Trajectories (and the footprint around them) must stay inside the local costmap."""
        needed_m = (
            dwa.sim_time_s * max(math.hypot(dwa.max_vx_m_s, dwa.max_vy_m_s), abs(dwa.min_vx_m_s))
            + self.limits.footprint_radius_m
        )
        if needed_m > self.local_costmap_size_m / 2.0:
            raise PnavError(
                f"trajectories of {dwa.sim_time_s:g} s reach {needed_m:.2f} m (with the footprint), "
                f"beyond the local costmap's half size {self.local_costmap_size_m / 2.0:.2f} m",
                "use a shorter sim_time_s, lower speeds or a larger local_costmap_size_m",
            )

    @classmethod
    def from_profile(cls, profile: Profile) -> PlannerConfig:
        section = profile.section("planner")
        section.reject_unknown(PLANNER_KEYS)
        footprint_m = profile.section("robot").get_float(
            "footprint_radius_m", minimum=0.02, maximum=5.0, unit="m"
        )
        mount_x_m = profile.section("lidar", required=False).get_float(
            "mount_x_m", 0.0, minimum=-2.0, maximum=2.0
        )
        kinematics = Kinematics.from_profile(profile)
        limits = RobotLimits.from_kinematics(kinematics, footprint_m)
        holonomic = limits.holonomic
        if not holonomic and section.has("vy_samples") and section.get_int("vy_samples") != 1:
            raise PnavError(
                f"profile {profile.path.name}: planner.vy_samples is set for a {kinematics.kind} robot",
                "remove vy_samples (a differential robot cannot move sideways) or set it to 1",
            )
        if not holonomic and section.has("max_vy_m_s") and section.get_float("max_vy_m_s") != 0.0:
            raise PnavError(
                f"profile {profile.path.name}: planner.max_vy_m_s is set for a {kinematics.kind} robot",
                "remove max_vy_m_s (a differential robot cannot move sideways)",
            )
        top_m_s = limits.wheel_speed_m_s
        dwa = DwaSettings(
            alpha_heading=section.get_float("alpha_heading", minimum=0.0, maximum=100.0),
            beta_clearance=section.get_float("beta_clearance", minimum=0.0, maximum=100.0),
            gamma_velocity=section.get_float("gamma_velocity", minimum=0.0, maximum=100.0),
            theta_power=section.get_float("theta_power", minimum=0.0, maximum=100.0),
            controller_frequency_hz=section.get_float(
                "controller_frequency_hz", minimum=1.0, maximum=100.0, unit="Hz"
            ),
            sim_time_s=section.get_float("sim_time_s", minimum=0.2, maximum=10.0, unit="s"),
            vx_samples=section.get_int("vx_samples", minimum=2, maximum=100),
            vy_samples=section.get_int("vy_samples", 1, minimum=1, maximum=100),
            wz_samples=section.get_int("wz_samples", minimum=2, maximum=100),
            smoothing_samples=section.get_int("smoothing_samples", minimum=0, maximum=5),
            trajectory_step_m=section.get_float("trajectory_step_m", minimum=0.005, maximum=0.5, unit="m"),
            lookahead_m=section.get_float("lookahead_m", minimum=0.05, maximum=10.0, unit="m"),
            goal_tolerance_m=section.get_float("xy_goal_tolerance_m", minimum=0.01, maximum=5.0, unit="m"),
            min_vx_m_s=section.get_float("min_vx_m_s", minimum=-top_m_s, maximum=0.0, unit="m/s"),
            max_vx_m_s=section.get_float("max_vx_m_s", minimum=0.01, maximum=top_m_s, unit="m/s"),
            max_vy_m_s=section.get_float(
                "max_vy_m_s", 0.0, minimum=0.0, maximum=top_m_s if holonomic else 0.0, unit="m/s"
            ),
            max_wz_rad_s=section.get_float(
                "max_wz_rad_s", minimum=0.05, maximum=limits.max_wz_rad_s, unit="rad/s"
            ),
        )
        recovery = RecoverySettings(
            backoff_distance_m=section.get_float("backoff_distance_m", minimum=0.0, maximum=2.0, unit="m"),
            backoff_speed_m_s=section.get_float(
                "backoff_speed_m_s", minimum=0.005, maximum=top_m_s, unit="m/s"
            ),
            rotate_angle_rad=section.get_float(
                "rotate_angle_rad", minimum=0.0, maximum=2.0 * math.pi, unit="rad"
            ),
            rotate_speed_rad_s=section.get_float(
                "rotate_speed_rad_s", minimum=0.05, maximum=limits.max_wz_rad_s, unit="rad/s"
            ),
            max_recoveries=section.get_int("max_recoveries", minimum=0, maximum=100),
            progress_timeout_s=section.get_float("progress_timeout_s", minimum=1.0, maximum=600.0, unit="s"),
            progress_min_m=section.get_float("progress_min_m", minimum=0.01, maximum=10.0, unit="m"),
        )
        inflation_radius_m = section.get_float(
            "inflation_radius_m", minimum=footprint_m, maximum=10.0, unit="m"
        )
        obstacle_range_m = section.get_float("obstacle_range_m", minimum=0.1, maximum=100.0, unit="m")
        try:
            config = cls(
                limits=limits,
                dwa=dwa.checked(limits),
                recovery=recovery.checked(limits),
                inflation=Inflation(
                    inscribed_radius_m=footprint_m,
                    inflation_radius_m=inflation_radius_m,
                    cost_scaling_factor=section.get_float(
                        "cost_scaling_factor", minimum=0.01, maximum=100.0, unit="1/m"
                    ),
                ),
                path_cost_factor=section.get_float("path_cost_factor", minimum=0.0, maximum=100.0),
                allow_unknown=section.get_bool("allow_unknown"),
                yaw_goal_tolerance_rad=section.get_float(
                    "yaw_goal_tolerance_rad", minimum=0.01, maximum=math.pi + 0.01, unit="rad"
                ),
                local_costmap_size_m=section.get_float(
                    "local_costmap_size_m", minimum=0.5, maximum=50.0, unit="m"
                ),
                local_costmap_resolution_m=section.get_float(
                    "local_costmap_resolution_m", minimum=0.01, maximum=0.5, unit="m"
                ),
                clearance_cap_m=section.get_float(
                    "clearance_cap_m", minimum=footprint_m, maximum=10.0, unit="m"
                ),
                obstacle_range_m=obstacle_range_m,
                raytrace_range_m=section.get_float(
                    "raytrace_range_m", minimum=obstacle_range_m, maximum=100.0, unit="m"
                ),
                scan_timeout_s=section.get_float("scan_timeout_s", minimum=0.05, maximum=10.0, unit="s"),
                lidar_mount_x_m=mount_x_m,
                replan_period_s=section.get_float(
                    "replan_period_s", 0.0, minimum=0.0, maximum=60.0, unit="s"
                ),
            )
        except ProfileError:
            raise
        except PnavError as error:  # a setting the robot cannot use, or settings that do not fit together
            raise ProfileError(
                f"profile {profile.path.name}: [planner] {error.problem}", error.fix
            ) from error
        return config
