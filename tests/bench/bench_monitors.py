"""Locality checker and collision predictor figures: time per call on this machine.

- ttc_s for one 720-beam scan (the RPLiDAR A3 at 0.5 degrees): target 1 ms, so a 20 Hz scan costs under 2 %
  of a core. Two scans: a room (6 x 4 m with three round obstacles) and a ring of points 1 m around the
  robot (every beam near; the window's pruning keeps least).
- ttc_window_s for the same scans: target 2 ms for the room (the search over the dynamic window is the
  costlier one), 5 ms for the ring (its worst case: many points nearly as soon as the nearest).
- fov_overlap for one pair of poses: target 0.1 ms (a 30 Hz camera frame lasts 33 ms).
- confidence_ratio of a 3,000-particle cloud (the paper's max_particles): target 1 ms.
- pnav replay over the Stage bag (3,454 messages): messages per second, no target.

Each figure is the median of 7 batches' mean process CPU time (time.process_time: the machine is shared, wall
time would measure the others' load). The inputs are checked to give finite results first: a figure that did
not compute what it names fails. The replay figure is wall time.
"""

from __future__ import annotations

import contextlib
import io
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "host"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from timing import per_call_s  # noqa: E402

from pnav.agent.collision import (  # noqa: E402
    CollisionConfig,
    scan_points,
    time_to_collision_s,
    window_time_to_collision_s,
)
from pnav.agent.locality import CameraView, confidence_ratio, fov_overlap  # noqa: E402
from pnav.agent.types import LaserScan, ParticleCloud  # noqa: E402
from pnav.cli import main  # noqa: E402
from pnav.geometry import Pose2D, Twist  # noqa: E402
from pnav.profile import load_profile  # noqa: E402

BEAMS = 720
STAGE_BAG = REPO / "tests" / "data" / "bags" / "stage_base_scan.bag"


def room_scan() -> LaserScan:
    """720 beams from (1.5, 1.0) in a 6 x 4 m room with three 0.3 m posts (the LiDAR's own frame)."""
    angles = -math.pi + 2 * math.pi / BEAMS * np.arange(BEAMS)
    dx, dy = np.cos(angles), np.sin(angles)
    origin_x, origin_y = 1.5, 1.0
    with np.errstate(divide="ignore"):
        to_x = np.where(dx > 0, (6.0 - origin_x) / dx, np.where(dx < 0, -origin_x / dx, np.inf))
        to_y = np.where(dy > 0, (4.0 - origin_y) / dy, np.where(dy < 0, -origin_y / dy, np.inf))
    ranges = np.minimum(to_x, to_y)
    for post_x, post_y in ((3.0, 1.5), (2.0, 3.0), (0.5, 0.2)):
        along = (post_x - origin_x) * dx + (post_y - origin_y) * dy
        miss2 = (post_x - origin_x) ** 2 + (post_y - origin_y) ** 2 - along**2
        hit = (along > 0) & (miss2 < 0.15**2)
        ranges = np.where(hit, np.minimum(ranges, along - np.sqrt(np.maximum(0.15**2 - miss2, 0))), ranges)
    return LaserScan(0.0, -math.pi, 2 * math.pi / BEAMS, ranges, 0.2, 25.0)


def ring_scan() -> LaserScan:
    return LaserScan(0.0, -math.pi, 2 * math.pi / BEAMS, np.full(BEAMS, 1.0), 0.2, 25.0)


def run() -> list[dict[str, Any]]:
    config = CollisionConfig.from_profile(load_profile("donkey"))
    twist = Twist(0.4, 0.05, 0.3)
    radius, horizon = config.footprint_radius_m, config.horizon_s
    v_max, w_max = config.max_linear_m_s, config.max_angular_rad_s
    results: list[dict[str, Any]] = []
    for name, scan in (("room", room_scan()), ("ring", ring_scan())):
        points = scan_points(scan, config.lidar_mount_x_m)
        ttc = time_to_collision_s(points, twist, radius, horizon)
        window = window_time_to_collision_s(points, twist, radius, horizon, v_max, w_max)
        if points.shape[0] != BEAMS or not (math.isfinite(ttc) and math.isfinite(window)):
            raise RuntimeError(f"{name} scan: {points.shape[0]} points, ttc {ttc}, window {window}")

        def ttc(points: np.ndarray = points) -> float:
            return time_to_collision_s(points, twist, radius, horizon)

        def window_ttc(points: np.ndarray = points) -> float:
            return window_time_to_collision_s(points, twist, radius, horizon, v_max, w_max)

        results.append(
            {
                "name": f"ttc_s per 720-beam scan ({name})",
                "value": 1e3 * per_call_s(ttc, 400),
                "unit": "ms",
                "target": "<= 1",
                "note": "closed form per point, numpy; CPU time",
            }
        )
        results.append(
            {
                "name": f"ttc_window_s per 720-beam scan ({name})",
                "value": 1e3 * per_call_s(window_ttc, 40),
                "unit": "ms",
                "target": "<= 2" if name == "room" else "<= 5",
                "note": "points pruned by a lower bound, 4 zooming grids each; CPU time",
            }
        )
    view = CameraView.from_profile(load_profile("donkey"))
    first, second = Pose2D(1.0, 2.0, 0.3), Pose2D(1.05, 2.01, 0.33)
    if not 0.0 < fov_overlap(view, first, second) < 1.0:
        raise RuntimeError("the benchmark's poses do not overlap partly")
    results.append(
        {
            "name": "fov_overlap per pose",
            "value": 1e3 * per_call_s(lambda: fov_overlap(view, first, second), 4000),
            "unit": "ms",
            "target": "<= 0.1",
            "note": "Sutherland-Hodgman on two triangles; CPU time",
        }
    )
    rng = np.random.default_rng(3)
    cloud = ParticleCloud(
        0.0, rng.normal(0, 0.2, 3000), rng.normal(0, 0.2, 3000), np.zeros(3000), rng.random(3000)
    )
    if not math.isfinite(confidence_ratio(cloud)):
        raise RuntimeError("the benchmark's cloud has no spread")
    results.append(
        {
            "name": "confidence_ratio per 3000-particle cloud",
            "value": 1e3 * per_call_s(lambda: confidence_ratio(cloud), 2000),
            "unit": "ms",
            "target": "<= 1",
            "note": "weighted variance; CPU time",
        }
    )
    out = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(out):
        code = main(["replay", str(STAGE_BAG), "--json", "--odom-twist", "world"])
    elapsed_s = time.perf_counter() - started
    lines = out.getvalue().splitlines()
    if code != 0 or len(lines) != 3455:
        raise RuntimeError(f"pnav replay of the Stage bag: exit {code}, {len(lines)} lines")
    results.append(
        {
            "name": "pnav replay, Stage bag",
            "value": (len(lines) - 1) / elapsed_s,
            "unit": "messages/s",
            "note": "90-beam scans and odometry, JSON out, reading the bag included; wall time",
        }
    )
    return results


if __name__ == "__main__":
    for row in run():
        print(row)
