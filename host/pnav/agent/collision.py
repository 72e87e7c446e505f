"""Collision predictor: time to collision (TTC) from one LiDAR scan and the robot's body twist.

Both figures treat the robot as a circle of radius `robot.footprint_radius_m` whose centre is the origin of
the robot frame at the scan's time, and the scan's returns as fixed points in that frame (LiDAR mounted
`lidar.mount_x_m` ahead of the centre, facing forward). docs/pnav.md ("Time to collision") states both
definitions; in short:

- `ttc_s`: the robot keeps its current body twist (v_x, v_y, w), so its centre follows a straight line
  (w = 0) or a circle of radius |v| / |w| about (-v_y / w, v_x / w). `ttc_s` is the earliest t in
  (0, horizon] at which a scan point lies within the radius of the centre; 0 if one already does,
  infinity if none. Closed form per point (line or circle against a circle), no time stepping.
- `ttc_window_s`: the paper's worst case over the dynamic window 0 <= v <= V_max, |w| <= W_max, with v
  along the current direction of travel: the smallest `ttc_s` of any constant command of the window.
  For a curvature k the fastest admissible speed is min(V_max, W_max / |k|), so this is the paper's
  t_c = f_d / V_max wherever the arc of the nearest contact can be driven at V_max, and longer where
  the robot must slow down to turn that tightly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pnav.agent.types import FloatArray, LaserScan
from pnav.errors import PnavError
from pnav.geometry import Twist
from pnav.profile import Profile

COLLISION_KEYS = ("ttc_horizon_s", "timeline")  # [collision.timeline] belongs to the timeline analyzer
TWO_PI = 2.0 * math.pi
# Below this turn over the whole horizon (rad) the arc is a straight line to well under a micrometre.
STRAIGHT_TURN_RAD = 1.0e-9
# ttc_window_s: the bearings from which the footprint can first touch a point (2 asin(R / d) wide, at most
# pi) are searched on a grid of this many steps, then on grids of as many steps over the best grid point's
# neighbours: each stage narrows the bearing 8 times, to pi / 16 / 8^4 ~ 5e-5 rad after the last (the
# contact within 0.02 mm at 0.4 m). Where the least time is a kink (the yaw limit starts to bind) it
# converges as fast: within 0.1 ms, checked against a brute-force search of the window in the tests.
WINDOW_GRID_STEPS = 16
WINDOW_ZOOM_STAGES = 5
# Points are searched in batches of this many, in the order of a lower bound of their time; a point whose
# bound is beyond the best time so far is not searched.
WINDOW_BATCH_POINTS = 128


@dataclass(frozen=True)
class CollisionConfig:
    """The robot as the collision predictor sees it (profile: [robot], [lidar], [kinematics], [collision])."""

    footprint_radius_m: float
    lidar_mount_x_m: float
    horizon_s: float
    max_linear_m_s: float
    max_angular_rad_s: float

    @classmethod
    def from_profile(cls, profile: Profile) -> CollisionConfig:
        from pnav.motors.kinematics import Kinematics

        section = profile.section("collision")
        section.reject_unknown(COLLISION_KEYS)
        kinematics = Kinematics.from_profile(profile)
        # The window's limits are the drives' own: the speed and the yaw rate at max_motor_rpm.
        rpm_per_m_s = abs(kinematics.twist_to_motor_rpm(Twist(1.0, 0.0, 0.0))[0])
        rpm_per_rad_s = max(abs(rpm) for rpm in kinematics.twist_to_motor_rpm(Twist(0.0, 0.0, 1.0)))
        return cls(
            footprint_radius_m=profile.section("robot").get_float(
                "footprint_radius_m", minimum=0.01, maximum=5.0, unit="m"
            ),
            lidar_mount_x_m=profile.section("lidar").get_float(
                "mount_x_m", 0.0, minimum=-5.0, maximum=5.0, unit="m"
            ),
            horizon_s=section.get_float("ttc_horizon_s", minimum=0.1, maximum=600.0, unit="s"),
            max_linear_m_s=kinematics.max_motor_rpm / rpm_per_m_s,
            max_angular_rad_s=kinematics.max_motor_rpm / rpm_per_rad_s,
        )


@dataclass(frozen=True)
class CollisionEstimate:
    """The predictor's output for one scan; infinity means no contact within the horizon."""

    stamp_s: float
    ttc_s: float
    ttc_window_s: float
    # The TTC on the robot's way (its arc, or straight ahead at max_linear_m_s when it is not moving
    # forward) and the speed that TTC was taken at: the collision a velocity cap must prevent.
    path_ttc_s: float = math.inf
    path_speed_m_s: float = 0.0


def scan_points(scan: LaserScan, mount_x_m: float) -> FloatArray:
    """The scan's returns in the robot frame, shape (n, 2); beams without a return are left out."""
    if not (math.isfinite(scan.angle_min_rad) and math.isfinite(scan.angle_increment_rad)):
        raise PnavError(
            f"scan angles (min {scan.angle_min_rad}, increment {scan.angle_increment_rad}) are not finite",
            "give finite angle_min and angle_increment; drop the scan",
        )
    valid = scan.valid()
    angles = scan.angles_rad()[valid]
    ranges = scan.ranges_m[valid]
    return np.column_stack((mount_x_m + ranges * np.cos(angles), ranges * np.sin(angles)))


def _check_twist(twist: Twist) -> tuple[float, float, float]:
    values = (twist.linear_x_m_s, twist.linear_y_m_s, twist.angular_z_rad_s)
    if not all(math.isfinite(value) for value in values):
        raise PnavError(
            f"twist ({values[0]}, {values[1]}, {values[2]}) is not finite",
            "give finite velocities (m/s, rad/s); drop the message",
        )
    return values


def time_to_collision_s(points_xy: FloatArray, twist: Twist, radius_m: float, horizon_s: float) -> float:
    """The earliest t in (0, horizon_s] at which a point lies within radius_m of the centre of a robot that
    starts at the origin and keeps `twist` (body frame); 0 if a point already does, infinity if none."""
    vx, vy, w = _check_twist(twist)
    x = points_xy[:, 0]
    y = points_xy[:, 1]
    dist2 = x * x + y * y
    r2 = radius_m * radius_m
    if dist2.size == 0:
        return math.inf
    if float(dist2.min()) <= r2:
        return 0.0
    speed2 = vx * vx + vy * vy
    if speed2 == 0.0:
        return math.inf  # turning on the spot: the circle sweeps nothing new
    if abs(w) * horizon_s <= STRAIGHT_TURN_RAD:
        # |p - v t|^2 = R^2: the smaller root, in the form that does not cancel.
        along = x * vx + y * vy
        disc = along * along - speed2 * (dist2 - r2)
        hit = (disc >= 0.0) & (along > 0.0)
        if not hit.any():
            return math.inf
        t = (dist2[hit] - r2) / (along[hit] + np.sqrt(disc[hit]))
    else:
        # The centre runs on a circle of radius rho about c; a point at distance d from c is within R of
        # the centre while the centre's angle about c is within alpha of the point's, where
        # sin^2(alpha / 2) = (R^2 - (d - rho)^2) / (4 d rho).
        cx, cy = -vy / w, vx / w
        rho = math.sqrt(speed2) / abs(w)
        along_c = x * cx + y * cy
        d = np.sqrt(np.maximum(dist2 - 2.0 * along_c + rho * rho, 0.0))
        gap = (dist2 - 2.0 * along_c) / (d + rho)  # d - rho without cancellation
        with np.errstate(divide="ignore", invalid="ignore"):  # d = 0: the point is the circle's centre
            half = (r2 - gap * gap) / (4.0 * d * rho)
        hit = half > 0.0
        if not hit.any():
            return math.inf
        alpha = 2.0 * np.arcsin(np.sqrt(np.minimum(half[hit], 1.0)))
        # The point's angle about c, counted from the centre's start (-c) in the sense of the turn.
        ahead = np.arctan2(cy * x[hit] - cx * y[hit], rho * rho - along_c[hit])
        t = np.mod(math.copysign(1.0, w) * ahead - alpha, TWO_PI) / abs(w)
    earliest = float(t.min())
    return earliest if earliest <= horizon_s else math.inf


def _window_time_s(
    distance_m: FloatArray, bearing_rad: FloatArray, max_linear_m_s: float, max_angular_rad_s: float
) -> FloatArray:
    """Time for the centre to reach the point at distance_m and |bearing_rad| (travel frame) along the
    forward arc through it, at the fastest speed the window allows on that arc.

    The arc turns by twice the bearing b and is d b / sin b long; its curvature is 2 sin b / d, so the speed
    is min(V, W d / (2 sin b)) and the time the larger of d (b / sin b) / V (the arc at V) and 2 b / W (the
    turn at W). Behind the robot (b = pi) no forward arc arrives."""
    sin_b = np.sin(bearing_rad)
    with np.errstate(divide="ignore", invalid="ignore"):
        stretch = np.where(bearing_rad > 1e-9, bearing_rad / sin_b, 1.0)
    arc_s = distance_m * stretch / max_linear_m_s
    turn_s = bearing_rad * (2.0 / max_angular_rad_s)
    return np.where(sin_b > 0.0, np.maximum(arc_s, turn_s), np.where(bearing_rad < 1.0, arc_s, np.inf))


def _window_contact_s(
    distance_m: FloatArray,
    angle_rad: FloatArray,
    radius_m: float,
    max_linear_m_s: float,
    max_angular_rad_s: float,
) -> FloatArray:
    """For each point (polar in the travel frame, outside the footprint), the least window time over the
    centre positions that touch it.

    The least is where a ray from the robot first enters the circle of radius R about the point (further
    along a ray the arc is longer and turns no less), so the search runs over the rays' bearings a in
    [angle - asin(R / d), angle + asin(R / d)], each entering at d cos(a - angle) minus
    sqrt(R^2 - d^2 sin^2(a - angle)): a grid, then grids zooming into the best grid point's neighbours."""
    half_width = np.arcsin(radius_m / distance_m)
    low = half_width[:, None]
    centre = angle_rad.copy()
    span = half_width
    offsets = np.linspace(-1.0, 1.0, WINDOW_GRID_STEPS + 1)
    best_s = np.full(distance_m.shape, np.inf)
    rows = np.arange(distance_m.size)
    d = distance_m[:, None]
    for _ in range(WINDOW_ZOOM_STAGES):
        # zoomed grids stay inside the touching bearings (outside them a ray misses the circle)
        off = np.clip(centre[:, None] + span[:, None] * offsets - angle_rad[:, None], -low, low)
        rays = angle_rad[:, None] + off
        across = d * np.sin(off)
        entry_m = d * np.cos(off) - np.sqrt(np.maximum(radius_m * radius_m - across * across, 0.0))
        bearing = np.abs(rays)
        bearing = np.minimum(bearing, 2.0 * math.pi - bearing)
        times = _window_time_s(entry_m, bearing, max_linear_m_s, max_angular_rad_s)
        index = np.argmin(times, axis=1)
        best_s = np.minimum(best_s, times[rows, index])
        centre = rays[rows, index]
        span = span * (2.0 / WINDOW_GRID_STEPS)
    return best_s


def window_time_to_collision_s(
    points_xy: FloatArray,
    twist: Twist,
    radius_m: float,
    horizon_s: float,
    max_linear_m_s: float,
    max_angular_rad_s: float,
) -> float:
    """The smallest time_to_collision_s of any constant command 0 <= v <= max_linear_m_s,
    |w| <= max_angular_rad_s, v along the direction of `twist`'s linear velocity (forward if it has none).
    """
    vx, vy, _ = _check_twist(twist)
    if points_xy.shape[0] == 0:
        return math.inf
    heading = math.atan2(vy, vx) if (vx != 0.0 or vy != 0.0) else 0.0
    cos_h, sin_h = math.cos(heading), math.sin(heading)
    px = points_xy[:, 0] * cos_h + points_xy[:, 1] * sin_h
    py = -points_xy[:, 0] * sin_h + points_xy[:, 1] * cos_h
    dist = np.hypot(px, py)
    if float(dist.min()) <= radius_m:
        return 0.0
    # A lower bound per point: the nearest centre position that touches it is at least |p| - R away and
    # at least the bearing below off the direction of travel, and the arc to it is no shorter than
    # |q| * b / sin(b) (b: the bearing), driven at no more than V_max.
    angle = np.arctan2(py, px)
    bearing = np.maximum(np.abs(angle) - np.arcsin(radius_m / dist), 0.0)
    with np.errstate(divide="ignore"):
        lower_bound = (dist - radius_m) / np.sinc(bearing / math.pi) / max_linear_m_s
    order = np.argsort(lower_bound)
    best = math.inf
    # in batches, nearest lower bound first, until no point left could beat the best so far
    for start in range(0, order.size, WINDOW_BATCH_POINTS):
        batch = order[start : start + WINDOW_BATCH_POINTS]
        batch = batch[lower_bound[batch] < min(best, horizon_s)]
        if batch.size == 0:
            break
        contact = _window_contact_s(dist[batch], angle[batch], radius_m, max_linear_m_s, max_angular_rad_s)
        best = min(best, float(contact.min()))
    return best if best <= horizon_s else math.inf


class CollisionPredictor:
    """TTC for each scan, from the body twist the caller says the robot has at the scan's time."""

    def __init__(self, config: CollisionConfig) -> None:
        self.config = config

    def update(self, scan: LaserScan, twist: Twist) -> CollisionEstimate:
        config = self.config
        points = scan_points(scan, config.lidar_mount_x_m)
        ttc_s = time_to_collision_s(points, twist, config.footprint_radius_m, config.horizon_s)
        speed_m_s = math.hypot(twist.linear_x_m_s, twist.linear_y_m_s)
        if speed_m_s > 0.0:
            path_ttc_s, path_speed_m_s = ttc_s, speed_m_s
        else:
            ahead = Twist(linear_x_m_s=config.max_linear_m_s)
            path_ttc_s = time_to_collision_s(points, ahead, config.footprint_radius_m, config.horizon_s)
            path_speed_m_s = config.max_linear_m_s
        return CollisionEstimate(
            stamp_s=scan.stamp_s,
            path_ttc_s=path_ttc_s,
            path_speed_m_s=path_speed_m_s,
            ttc_s=ttc_s,
            ttc_window_s=window_time_to_collision_s(
                points,
                twist,
                config.footprint_radius_m,
                config.horizon_s,
                config.max_linear_m_s,
                config.max_angular_rad_s,
            ),
        )
