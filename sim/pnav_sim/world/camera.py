"""The camera (RealSense L515-like): pinhole intrinsics, its pose on the robot, and the floor-plane
view frustum the locality checker overlaps (FOV_w = 2 atan(w / 2 f_x), FOV_h = 2 atan(h / 2 f_y))."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pnav.profile import Profile


@dataclass(frozen=True)
class CameraSpec:
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    range_m: float
    rate_hz: float
    mount_x_m: float = 0.0

    @property
    def fov_horizontal_rad(self) -> float:
        return 2.0 * math.atan(self.width_px / (2.0 * self.fx_px))

    @property
    def fov_vertical_rad(self) -> float:
        return 2.0 * math.atan(self.height_px / (2.0 * self.fy_px))

    def intrinsics(self) -> tuple[tuple[float, float, float], ...]:
        """The 3x3 camera matrix K (principal point at the image centre)."""
        return (
            (self.fx_px, 0.0, self.width_px / 2.0),
            (0.0, self.fy_px, self.height_px / 2.0),
            (0.0, 0.0, 1.0),
        )

    def pose(self, robot_pose: tuple[float, float, float]) -> tuple[float, float, float]:
        x_m, y_m, yaw_rad = robot_pose
        return (x_m + self.mount_x_m * math.cos(yaw_rad), y_m + self.mount_x_m * math.sin(yaw_rad), yaw_rad)

    def frustum(self, robot_pose: tuple[float, float, float]) -> list[tuple[float, float]]:
        """The horizontal view triangle out to range_m in world coordinates: apex, right, left."""
        x_m, y_m, yaw_rad = self.pose(robot_pose)
        half = self.fov_horizontal_rad / 2.0
        reach_m = self.range_m / math.cos(half)
        return [
            (x_m, y_m),
            (x_m + reach_m * math.cos(yaw_rad - half), y_m + reach_m * math.sin(yaw_rad - half)),
            (x_m + reach_m * math.cos(yaw_rad + half), y_m + reach_m * math.sin(yaw_rad + half)),
        ]


def camera_from_profile(profile: Profile) -> CameraSpec:
    section = profile.section("camera")
    section.reject_unknown(("width_px", "height_px", "fx_px", "fy_px", "range_m", "rate_hz", "mount_x_m"))
    return CameraSpec(
        width_px=section.get_int("width_px", minimum=16, maximum=8192),
        height_px=section.get_int("height_px", minimum=16, maximum=8192),
        fx_px=section.get_float("fx_px", minimum=1.0, unit="px"),
        fy_px=section.get_float("fy_px", minimum=1.0, unit="px"),
        range_m=section.get_float("range_m", minimum=0.1, maximum=100.0, unit="m"),
        rate_hz=section.get_float("rate_hz", minimum=0.1, maximum=1000.0, unit="Hz"),
        mount_x_m=section.get_float("mount_x_m", 0.0, minimum=-2.0, maximum=2.0, unit="m"),
    )
