"""The detector (YOLO's role in the paper's stack): the people a camera frame shows, in the map frame.

A person is in a frame when the centre of its circle lies inside the camera's horizontal field of view,
within the camera's range, with no wall between the camera and the near side of the person (people do not
hide each other: the camera looks over a shoulder more often than a LiDAR does). Each reported position
carries seeded gaussian noise (a detector's box and the depth behind it are not exact).
"""

from __future__ import annotations

import math

import numpy as np

from pnav_sim.world.camera import CameraSpec
from pnav_sim.world.lidar import FloatArray, cast_numpy

POSITION_NOISE_M = 0.05
NO_CIRCLES = np.zeros((0, 3))


class Detector:
    def __init__(
        self,
        camera: CameraSpec,
        walls: FloatArray,
        rng: np.random.Generator,
        *,
        position_noise_m: float = POSITION_NOISE_M,
    ) -> None:
        self.camera = camera
        self.walls = walls
        self.rng = rng
        self.position_noise_m = position_noise_m

    def visible(self, camera_pose: tuple[float, float, float], people: FloatArray) -> FloatArray:
        """The rows of `people` (x_m, y_m, radius_m) the camera at camera_pose sees, without noise."""
        if people.shape[0] == 0:
            return NO_CIRCLES
        x, y, yaw = camera_pose
        dx, dy = people[:, 0] - x, people[:, 1] - y
        distance = np.hypot(dx, dy)
        bearing = np.arctan2(dy, dx)
        off_axis = np.abs((bearing - yaw + math.pi) % (2.0 * math.pi) - math.pi)
        candidate = (distance <= self.camera.range_m) & (off_axis <= self.camera.fov_horizontal_rad / 2.0)
        if not candidate.any():
            return NO_CIRCLES
        wall_m = cast_numpy(
            (x, y),
            bearing[candidate],
            self.walls,
            NO_CIRCLES,
            float(distance[candidate].max()),
            one_sided=True,
        )
        seen = wall_m >= distance[candidate] - people[candidate, 2]
        return np.asarray(people[candidate][seen], dtype=np.float64)

    def detect(
        self, camera_pose: tuple[float, float, float], people: FloatArray
    ) -> tuple[tuple[float, float, float], ...]:
        """What the detector reports for a frame: the visible people with their position noise."""
        seen = self.visible(camera_pose, people)
        noise = self.rng.normal(0.0, self.position_noise_m, (seen.shape[0], 2))
        return tuple(
            (float(row[0] + dxy[0]), float(row[1] + dxy[1]), float(row[2]))
            for row, dxy in zip(seen.tolist(), noise.tolist(), strict=True)
        )
