"""Monte Carlo localization as ROS AMCL does it, vectorised with numpy.

- Likelihood field: each cell holds z_hit * exp(-d^2 / 2 sigma_hit^2) + z_rand / range_max, d the distance to
  the nearest occupied cell (capped at likelihood_max_dist_m); a particle's weight is multiplied by
  1 + sum over beams of p^3 (AMCL's likelihood_field model).
- Motion: AMCL's odometry models ("diff" for differential drive, "omni" for mecanum), noise alpha1..alpha5
  (Nav2's names and order; the profile's [amcl] alphas, amcl_alphas()).
- A filter update happens when odometry moved more than update_min_d_m or update_min_a_rad; systematic
  (low-variance) resampling every resample_interval updates.
- max_particles (500..3000, as pNav's coordinator tunes it) and beams can be changed at run time; a new
  particle count takes effect at the next resampling. The count is fixed at max_particles (no KLD
  adaptation): pNav's knob is the particle budget, and a fixed count makes the update time predictable.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from pnav.errors import PnavError
from pnav.profile import Profile, ProfileError
from pnav_sim.world.lidar import Scan
from pnav_sim.world.mapfile import OccupancyGrid

FloatArray = npt.NDArray[np.float64]
Pose = tuple[float, float, float]

MIN_PARTICLES = 500
MAX_PARTICLES = 3000
NAV2_DEFAULT_ALPHA = 0.2
Alphas = tuple[float, float, float, float, float]


def amcl_alphas(profile: Profile) -> Alphas:
    """The odometry noise alpha1..alpha5 of the profile's [amcl] table (Nav2's default 0.2 without it)."""
    section = profile.section("amcl", required=False)
    section.reject_unknown(("alphas",))
    values = section.get_float_list("alphas", [NAV2_DEFAULT_ALPHA] * 5, minimum=0.0)
    if len(values) != 5 or any(value > 1.0 for value in values):
        raise ProfileError(
            f"profile {profile.path.name}: amcl.alphas = {values} is not five values in [0, 1]",
            "give alpha1..alpha5 in Nav2's order, e.g. alphas = [0.2, 0.2, 0.2, 0.2, 0.2]",
        )
    return (values[0], values[1], values[2], values[3], values[4])


@dataclass(frozen=True)
class MclConfig:
    max_particles: int = 1000
    beams: int = 60
    sigma_hit_m: float = 0.2
    z_hit: float = 0.95
    z_rand: float = 0.05
    likelihood_max_dist_m: float = 2.0
    range_max_m: float = 3.5
    laser_x_m: float = 0.0
    odom_model: str = "diff"
    alphas: Alphas = (
        NAV2_DEFAULT_ALPHA,
        NAV2_DEFAULT_ALPHA,
        NAV2_DEFAULT_ALPHA,
        NAV2_DEFAULT_ALPHA,
        NAV2_DEFAULT_ALPHA,
    )
    update_min_d_m: float = 0.2
    update_min_a_rad: float = 0.2
    resample_interval: int = 1

    def checked(self) -> MclConfig:
        if not MIN_PARTICLES <= self.max_particles <= MAX_PARTICLES:
            raise PnavError(
                f"max_particles = {self.max_particles} is out of range",
                f"use {MIN_PARTICLES}..{MAX_PARTICLES}",
            )
        if not 1 <= self.beams <= 4096:
            raise PnavError(f"beams = {self.beams} is out of range", "use 1..4096 beams")
        if self.odom_model not in ("diff", "omni"):
            raise PnavError(f"odom_model = {self.odom_model!r} is unknown", "use diff or omni")
        if self.sigma_hit_m <= 0 or self.likelihood_max_dist_m <= 0 or self.range_max_m <= 0:
            raise PnavError(
                "sigma_hit_m, likelihood_max_dist_m and range_max_m must be > 0", "give positive metres"
            )
        if self.resample_interval < 1:
            raise PnavError(f"resample_interval = {self.resample_interval}", "use 1 or more")
        return self


@dataclass(frozen=True)
class PoseEstimate:
    x_m: float
    y_m: float
    yaw_rad: float
    var_x_m2: float
    var_y_m2: float
    var_yaw_rad2: float

    @property
    def pose(self) -> Pose:
        return (self.x_m, self.y_m, self.yaw_rad)

    @property
    def confidence(self) -> float:
        """pNav's particle confidence ratio 1 / (Var(x) + Var(y))."""
        total = self.var_x_m2 + self.var_y_m2
        return math.inf if total <= 0 else 1.0 / total


def angle_diff(a: FloatArray | float, b: FloatArray | float) -> FloatArray:
    return np.asarray((np.asarray(a) - np.asarray(b) + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


def relative(frame: Pose, pose: Pose) -> Pose:
    """`pose` expressed in the frame of `frame`."""
    dx, dy = pose[0] - frame[0], pose[1] - frame[1]
    cos_yaw, sin_yaw = math.cos(frame[2]), math.sin(frame[2])
    return (cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy, float(angle_diff(pose[2], frame[2])))


def compose(base: Pose, delta: Pose) -> Pose:
    cos_yaw, sin_yaw = math.cos(base[2]), math.sin(base[2])
    return (
        base[0] + cos_yaw * delta[0] - sin_yaw * delta[1],
        base[1] + sin_yaw * delta[0] + cos_yaw * delta[1],
        float(angle_diff(base[2] + delta[2], 0.0)),
    )


def pose_error(estimate: Pose, truth: Pose) -> tuple[float, float]:
    """(position error m, absolute orientation error rad)."""
    return (
        math.hypot(estimate[0] - truth[0], estimate[1] - truth[1]),
        abs(float(angle_diff(estimate[2], truth[2]))),
    )


class LikelihoodField:
    """Per-cell beam-endpoint likelihood of an occupancy grid."""

    def __init__(self, grid: OccupancyGrid, config: MclConfig) -> None:
        self.grid = grid
        self.distance_m = np.minimum(grid.clearance_m(), config.likelihood_max_dist_m)
        self.floor = config.z_rand / config.range_max_m
        far = config.z_hit * math.exp(-(config.likelihood_max_dist_m**2) / (2 * config.sigma_hit_m**2))
        self.outside = far + self.floor
        self.probability = (
            config.z_hit * np.exp(-(self.distance_m**2) / (2 * config.sigma_hit_m**2)) + self.floor
        )

        # A one-cell border holding the far value lets lookups clip instead of masking.
        self._padded = np.pad(self.probability, 1, constant_values=self.outside)
        self._padded_cubed = self._padded**3

    def _indices(self, x_m: FloatArray, y_m: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
        grid = self.grid
        columns = np.floor((x_m - grid.origin_x_m) / grid.resolution_m) + 1
        rows = np.floor((y_m - grid.origin_y_m) / grid.resolution_m) + 1
        np.clip(columns, 0, grid.width_cells + 1, out=columns)
        np.clip(rows, 0, grid.height_cells + 1, out=rows)
        return rows.astype(np.intp), columns.astype(np.intp)

    def lookup(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """The endpoint likelihood p at world points (the far value outside the map)."""
        rows, columns = self._indices(x_m, y_m)
        return np.asarray(self._padded[rows, columns], dtype=np.float64)

    def lookup_cubed(self, x_m: FloatArray, y_m: FloatArray) -> FloatArray:
        """p^3, the term AMCL sums over the beams."""
        rows, columns = self._indices(x_m, y_m)
        return np.asarray(self._padded_cubed[rows, columns], dtype=np.float64)


class MonteCarloLocalization:
    """Particle filter over (x_m, y_m, yaw_rad). Feed it odometry poses and scans with update()."""

    def __init__(self, grid: OccupancyGrid, config: MclConfig | None = None, *, seed: int = 0) -> None:
        self.config = (config or MclConfig()).checked()
        self.field = LikelihoodField(grid, self.config)
        self.grid = grid
        self.rng = np.random.default_rng(seed)
        self.particles: FloatArray = np.zeros((0, 3))
        self.weights: FloatArray = np.zeros(0)
        self._target_count = self.config.max_particles
        self._last_odom: Pose | None = None
        self._updates_since_resample = 0
        self._pending_sensor_update = True
        self.updates = 0
        self.last_beams_used = 0
        self._listeners: list[Callable[[PoseEstimate, FloatArray], None]] = []

    # Run-time knobs.
    @property
    def max_particles(self) -> int:
        return self._target_count

    def set_max_particles(self, count: int) -> None:
        self.config = replace(self.config, max_particles=count).checked()
        self._target_count = count

    @property
    def beams(self) -> int:
        return self.config.beams

    def set_beams(self, beams: int) -> None:
        self.config = replace(self.config, beams=beams).checked()

    def add_listener(self, listener: Callable[[PoseEstimate, FloatArray], None]) -> None:
        """Called after every filter update with the pose estimate and the (N, 3) particle set."""
        self._listeners.append(listener)

    # Initialisation.
    def initialise_gaussian(self, pose: Pose, std_xy_m: float, std_yaw_rad: float) -> None:
        count = self._target_count
        self.particles = np.column_stack(
            (
                self.rng.normal(pose[0], std_xy_m, count),
                self.rng.normal(pose[1], std_xy_m, count),
                angle_diff(self.rng.normal(pose[2], std_yaw_rad, count), 0.0),
            )
        )
        self._reset_weights()

    def initialise_uniform(
        self, area: tuple[float, float, float, float], yaw_range_rad: tuple[float, float]
    ) -> None:
        """Particles spread uniformly over the free cells of an area, yaw uniform in a range."""
        count = self._target_count
        grid = self.grid
        res = grid.resolution_m
        rows, columns = np.nonzero(~grid.occupied)
        xs = grid.origin_x_m + (columns + 0.5) * res
        ys = grid.origin_y_m + (rows + 0.5) * res
        inside = (xs >= area[0]) & (xs <= area[2]) & (ys >= area[1]) & (ys <= area[3])
        if not inside.any():
            raise PnavError(f"no free cell in the area {area}", "give an area inside the map's free space")
        choice = self.rng.integers(0, int(inside.sum()), count)
        self.particles = np.column_stack(
            (
                xs[inside][choice] + self.rng.uniform(-res / 2, res / 2, count),
                ys[inside][choice] + self.rng.uniform(-res / 2, res / 2, count),
                self.rng.uniform(yaw_range_rad[0], yaw_range_rad[1], count),
            )
        )
        self._reset_weights()

    def _reset_weights(self) -> None:
        self.weights = np.full(self.particles.shape[0], 1.0 / self.particles.shape[0])
        self._pending_sensor_update = True

    # The filter.
    def update(self, odom_pose: Pose, scan: Scan, *, force: bool = False) -> bool:
        """Motion update from the odometry change since the last filter update, then the sensor update and
        resampling. Returns False (and does nothing) while the robot has moved less than the thresholds."""
        if self.particles.size == 0:
            raise PnavError(
                "the filter has no particles", "call initialise_gaussian or initialise_uniform first"
            )
        if self._last_odom is None:
            self._last_odom = odom_pose
        dx = odom_pose[0] - self._last_odom[0]
        dy = odom_pose[1] - self._last_odom[1]
        dyaw = float(angle_diff(odom_pose[2], self._last_odom[2]))
        moved = math.hypot(dx, dy) >= self.config.update_min_d_m or abs(dyaw) >= self.config.update_min_a_rad
        if not (moved or force or self._pending_sensor_update):
            return False
        if moved or force:
            self._motion_update(self._last_odom, odom_pose)
            self._last_odom = odom_pose
        self._sensor_update(scan)
        self._pending_sensor_update = False
        self._updates_since_resample += 1
        if self._updates_since_resample >= self.config.resample_interval:
            self._resample()
            self._updates_since_resample = 0
        self.updates += 1
        if self._listeners:
            estimate = self.estimate()
            for listener in self._listeners:
                listener(estimate, self.particles)
        return True

    def _motion_update(self, old: Pose, new: Pose) -> None:
        a1, a2, a3, a4, a5 = self.config.alphas
        count = self.particles.shape[0]
        delta_x, delta_y = new[0] - old[0], new[1] - old[1]
        trans = math.hypot(delta_x, delta_y)
        theta = self.particles[:, 2]
        if self.config.odom_model == "diff":
            rot1 = 0.0 if trans < 0.01 else float(angle_diff(math.atan2(delta_y, delta_x), old[2]))
            rot2 = float(angle_diff(angle_diff(new[2], old[2]), rot1))
            # Driving backwards looks like a half turn: AMCL takes the smaller of the two for the noise.
            rot1_noise = min(abs(rot1), abs(float(angle_diff(rot1, math.pi))))
            rot2_noise = min(abs(rot2), abs(float(angle_diff(rot2, math.pi))))
            rot1_hat = rot1 - self.rng.normal(0.0, math.sqrt(a1 * rot1_noise**2 + a2 * trans**2), count)
            trans_hat = trans - self.rng.normal(
                0.0, math.sqrt(a3 * trans**2 + a4 * rot1_noise**2 + a4 * rot2_noise**2), count
            )
            rot2_hat = rot2 - self.rng.normal(0.0, math.sqrt(a1 * rot2_noise**2 + a2 * trans**2), count)
            self.particles[:, 0] += trans_hat * np.cos(theta + rot1_hat)
            self.particles[:, 1] += trans_hat * np.sin(theta + rot1_hat)
            self.particles[:, 2] = angle_diff(theta + rot1_hat + rot2_hat, 0.0)
        else:
            rot = float(angle_diff(new[2], old[2]))
            bearing = float(angle_diff(math.atan2(delta_y, delta_x), old[2])) if trans >= 1e-6 else 0.0
            trans_hat = trans + self.rng.normal(0.0, math.sqrt(a3 * trans**2 + a1 * rot**2), count)
            rot_hat = rot + self.rng.normal(0.0, math.sqrt(a4 * rot**2 + a2 * trans**2), count)
            strafe_hat = self.rng.normal(0.0, math.sqrt(a1 * rot**2 + a5 * trans**2), count)
            heading = theta + bearing
            self.particles[:, 0] += trans_hat * np.cos(heading) + strafe_hat * np.cos(heading + math.pi / 2)
            self.particles[:, 1] += trans_hat * np.sin(heading) + strafe_hat * np.sin(heading + math.pi / 2)
            self.particles[:, 2] = angle_diff(theta + rot_hat, 0.0)

    def _beam_subset(self, scan: Scan) -> tuple[FloatArray, FloatArray]:
        count = scan.ranges_m.size
        wanted = min(self.config.beams, count)
        indices = (
            np.unique(np.round(np.linspace(0, count - 1, wanted)).astype(np.int64))
            if wanted > 1
            else np.zeros(1, np.int64)
        )
        ranges = scan.ranges_m[indices]
        angles = np.asarray(scan.angle_min_rad + indices * scan.angle_increment_rad, dtype=np.float64)
        valid = np.isfinite(ranges) & (ranges <= self.config.range_max_m)
        return ranges[valid], angles[valid]

    def _sensor_update(self, scan: Scan) -> None:
        ranges, angles = self._beam_subset(scan)
        self.last_beams_used = int(ranges.size)
        if ranges.size == 0:
            return
        x = self.particles[:, 0:1]
        y = self.particles[:, 1:2]
        yaw = self.particles[:, 2:3]
        # cos(yaw + a) expanded: outer products instead of N x K transcendental calls.
        cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
        beam_x = (ranges * np.cos(angles))[None, :]
        beam_y = (ranges * np.sin(angles))[None, :]
        sensor_x = x + self.config.laser_x_m * cos_yaw
        sensor_y = y + self.config.laser_x_m * sin_yaw
        hit_x = sensor_x + cos_yaw * beam_x - sin_yaw * beam_y
        hit_y = sensor_y + sin_yaw * beam_x + cos_yaw * beam_y
        likelihood = 1.0 + np.sum(self.field.lookup_cubed(hit_x, hit_y), axis=1)
        weights = self.weights * likelihood
        total = float(weights.sum())
        self.weights = (
            weights / total
            if total > 0 and math.isfinite(total)
            else np.full_like(weights, 1.0 / weights.size)
        )

    def _resample(self) -> None:
        count = self._target_count
        cumulative = np.cumsum(self.weights)
        cumulative[-1] = 1.0
        positions = (self.rng.uniform(0.0, 1.0) + np.arange(count)) / count
        indices = np.searchsorted(cumulative, positions)
        self.particles = self.particles[indices].copy()
        self.weights = np.full(count, 1.0 / count)

    # Outputs.
    def estimate(self, odom_pose: Pose | None = None) -> PoseEstimate:
        """The weighted mean and variances of the particles. With odom_pose, the mean is carried forward by
        the odometry moved since the last filter update (as AMCL's map->odom transform does)."""
        w = self.weights
        x_mean = float(np.sum(w * self.particles[:, 0]))
        y_mean = float(np.sum(w * self.particles[:, 1]))
        sin_mean = float(np.sum(w * np.sin(self.particles[:, 2])))
        cos_mean = float(np.sum(w * np.cos(self.particles[:, 2])))
        yaw_mean = math.atan2(sin_mean, cos_mean)
        x_now, y_now, yaw_now = x_mean, y_mean, yaw_mean
        if odom_pose is not None and self._last_odom is not None:
            x_now, y_now, yaw_now = compose((x_mean, y_mean, yaw_mean), relative(self._last_odom, odom_pose))
        return PoseEstimate(
            x_now,
            y_now,
            yaw_now,
            float(np.sum(w * (self.particles[:, 0] - x_mean) ** 2)),
            float(np.sum(w * (self.particles[:, 1] - y_mean) ** 2)),
            float(np.sum(w * angle_diff(self.particles[:, 2], yaw_mean) ** 2)),
        )
