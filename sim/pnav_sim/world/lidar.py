"""A 2D LiDAR (RPLiDAR A3-like): 360 degrees, configurable beams, range limits, Gaussian range noise.

Two ray casters give the same ranges: `cast_numpy` intersects all beams with the static wall segments and
the people's circles at once (fast, used for scans), and `cast_box2d` asks the Box2D world one RayCast per
beam (the physics' own geometry, the reference the tests compare against).
Beams that see nothing within range_max_m, or closer than range_min_m, read +inf (as ROS LaserScan does
for "no return").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pnav.profile import Profile

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LidarSpec:
    beams: int
    rate_hz: float
    range_min_m: float
    range_max_m: float
    range_noise_m: float
    mount_x_m: float = 0.0

    @property
    def angle_increment_rad(self) -> float:
        return 2.0 * math.pi / self.beams

    def beam_angles_rad(self) -> FloatArray:
        """Beam angles in the sensor frame, from -pi, counter-clockwise."""
        return np.asarray(-math.pi + np.arange(self.beams) * self.angle_increment_rad, dtype=np.float64)


def lidar_from_profile(profile: Profile) -> LidarSpec:
    section = profile.section("lidar")
    section.reject_unknown(("beams", "rate_hz", "range_min_m", "range_max_m", "range_noise_m", "mount_x_m"))
    range_min_m = section.get_float("range_min_m", minimum=0.0, maximum=5.0, unit="m")
    return LidarSpec(
        beams=section.get_int("beams", minimum=8, maximum=4096),
        rate_hz=section.get_float("rate_hz", minimum=5.0, maximum=20.0, unit="Hz"),
        range_min_m=range_min_m,
        range_max_m=section.get_float("range_max_m", minimum=range_min_m + 0.1, maximum=100.0, unit="m"),
        range_noise_m=section.get_float("range_noise_m", 0.0, minimum=0.0, maximum=1.0, unit="m"),
        mount_x_m=section.get_float("mount_x_m", 0.0, minimum=-2.0, maximum=2.0, unit="m"),
    )


@dataclass(frozen=True)
class Scan:
    """One scan: ranges_m[i] along angle_min_rad + i * angle_increment_rad in the sensor frame."""

    timestamp_s: float
    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: FloatArray
    range_min_m: float
    range_max_m: float
    sensor_pose: tuple[float, float, float]  # ground truth x_m, y_m, yaw_rad of the sensor

    def angles_rad(self) -> FloatArray:
        return np.asarray(
            self.angle_min_rad + np.arange(self.ranges_m.size) * self.angle_increment_rad, np.float64
        )

    def points_world(self) -> FloatArray:
        """(K, 2) world points of the valid returns, placed with the true sensor pose."""
        valid = np.isfinite(self.ranges_m)
        x, y, yaw = self.sensor_pose
        angles = self.angles_rad()[valid] + yaw
        ranges = self.ranges_m[valid]
        return np.column_stack((x + ranges * np.cos(angles), y + ranges * np.sin(angles)))


def cast_numpy(
    origin: tuple[float, float],
    angles_rad: FloatArray,
    segments: FloatArray,
    circles: FloatArray,
    range_max_m: float,
    *,
    one_sided: bool = False,
) -> FloatArray:
    """Distance along each world-frame angle to the first segment (M, 4) or circle (C, 3: x, y, r);
    +inf when nothing is within range_max_m. With one_sided, segments are taken as oriented outlines
    (solid on the left, as wall_segments makes them) and those facing away from the sensor are skipped:
    from free space the first hit is always on a face turned towards the sensor."""
    ox, oy = origin
    dx = np.cos(angles_rad)[:, None]
    dy = np.sin(angles_rad)[:, None]
    best = np.full(angles_rad.shape, np.inf)
    if segments.size:
        # Segments wholly beyond range cannot be hit: dropping them keeps the K x M arrays small.
        ax, ay, bx, by = segments.T
        near = _segment_distance(ox, oy, ax, ay, bx, by) <= range_max_m
        if one_sided:
            near &= (ox - ax) * (by - ay) - (oy - ay) * (bx - ax) > 0.0
        seg = segments[near]
        if seg.size:
            ax, ay, bx, by = (column[None, :] for column in seg.T)
            ex, ey = bx - ax, by - ay
            qx, qy = ax - ox, ay - oy
            with np.errstate(divide="ignore", invalid="ignore"):
                denominator = dx * ey - dy * ex
                t = (qx * ey - qy * ex) / denominator
                u = (qx * dy - qy * dx) / denominator
            hit = (np.abs(denominator) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
            best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
    if circles.size:
        cx, cy, radius = (column[None, :] for column in circles.T)
        fx, fy = ox - cx, oy - cy
        b = dx * fx + dy * fy
        c = fx * fx + fy * fy - radius * radius
        discriminant = b * b - c
        with np.errstate(invalid="ignore"):
            root = np.sqrt(discriminant)
        t_near = -b - root
        t = np.where(c <= 0.0, 0.0, t_near)  # the sensor inside a circle sees it at once
        hit = (discriminant >= 0.0) & (t >= 0.0)
        best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
    best[best > range_max_m] = np.inf
    return best


def _segment_distance(
    px: float, py: float, ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray
) -> FloatArray:
    ex, ey = bx - ax, by - ay
    length_sq = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(((px - ax) * ex + (py - ay) * ey) / length_sq, 0.0, 1.0)
    s = np.where(length_sq > 0, s, 0.0)
    distance: FloatArray = np.hypot(ax + s * ex - px, ay + s * ey - py)
    return distance


def cast_box2d(
    b2world: Any, origin: tuple[float, float], angles_rad: FloatArray, range_max_m: float, ignore_body: Any
) -> FloatArray:
    """The same cast by Box2D: one RayCast per beam, keeping the closest hit (ignoring the robot itself)."""
    import Box2D

    class Closest(Box2D.b2RayCastCallback):  # type: ignore[misc]
        def __init__(self) -> None:
            super().__init__()
            self.fraction = math.inf

        def ReportFixture(self, fixture: Any, point: Any, normal: Any, fraction: float) -> float:  # noqa: N802
            if fixture.body is ignore_body:
                return -1.0
            self.fraction = fraction
            return fraction

    ranges = np.full(angles_rad.shape, np.inf)
    ox, oy = origin
    for index, angle in enumerate(angles_rad):
        callback = Closest()
        end = (ox + range_max_m * math.cos(angle), oy + range_max_m * math.sin(angle))
        b2world.RayCast(callback, (ox, oy), end)
        if math.isfinite(callback.fraction):
            ranges[index] = callback.fraction * range_max_m
    return ranges


def apply_noise(ranges_m: FloatArray, spec: LidarSpec, rng: np.random.Generator) -> FloatArray:
    """Gaussian range noise (seeded), then the sensor's range window."""
    noisy = (
        ranges_m + rng.normal(0.0, spec.range_noise_m, ranges_m.shape) if spec.range_noise_m > 0 else ranges_m
    )
    noisy = np.where((noisy < spec.range_min_m) | (noisy > spec.range_max_m), np.inf, noisy)
    return noisy
