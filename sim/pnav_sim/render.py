"""Top-down PNG of a world: occupancy grid, wall segments, people, the robot, a scan, the camera view,
particles, the waypoint loop and a driven path (pillow)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pnav_sim.world.layouts import Layout, Point, Pose
from pnav_sim.world.mapfile import FloatArray

MAX_SIDE_PX = 1000
MARGIN_M = 0.3


@dataclass
class Scene:
    """What to draw besides the layout; every part is optional."""

    robot_pose: Pose | None = None
    robot_size_m: tuple[float, float] = (0.3, 0.3)  # length, width
    scan_points: FloatArray | None = None  # (K, 2) world points
    path: Sequence[Point] = ()
    people: FloatArray | None = None  # (C, 3) x, y, radius
    particles: FloatArray | None = None  # (N, 3)
    frustum: Sequence[Point] = ()
    waypoints: Sequence[Point] = field(default_factory=tuple)


def _bounds(layout: Layout) -> tuple[float, float, float, float]:
    if layout.segments.size:
        xs = np.concatenate((layout.segments[:, 0], layout.segments[:, 2]))
        ys = np.concatenate((layout.segments[:, 1], layout.segments[:, 3]))
        return (
            float(xs.min()) - MARGIN_M,
            float(ys.min()) - MARGIN_M,
            float(xs.max()) + MARGIN_M,
            float(ys.max()) + MARGIN_M,
        )
    return layout.grid.extent_m


def render_png(layout: Layout, out_path: str | Path, scene: Scene | None = None) -> tuple[int, int]:
    """Writes the picture and returns its (width_px, height_px)."""
    from PIL import Image, ImageDraw

    scene = scene or Scene(waypoints=layout.waypoints)
    x0, y0, x1, y1 = _bounds(layout)
    px_per_m = MAX_SIDE_PX / max(x1 - x0, y1 - y0)
    width_px, height_px = max(1, round((x1 - x0) * px_per_m)), max(1, round((y1 - y0) * px_per_m))

    def to_px(x_m: float, y_m: float) -> tuple[float, float]:
        return ((x_m - x0) * px_per_m, (y1 - y_m) * px_per_m)

    image = Image.new("RGB", (width_px, height_px), (255, 255, 255))
    draw = ImageDraw.Draw(image)
    if scene.frustum:
        draw.polygon([to_px(*point) for point in scene.frustum], fill=(255, 244, 190), outline=(220, 180, 0))
    grid = layout.grid
    rows, columns = np.nonzero(grid.occupied)
    res = grid.resolution_m
    for row, column in zip(rows.tolist(), columns.tolist(), strict=True):
        cx, cy = grid.origin_x_m + column * res, grid.origin_y_m + row * res
        ax, ay = to_px(cx, cy + res)
        bx, by = to_px(cx + res, cy)
        draw.rectangle((ax, ay, bx, by), fill=(200, 200, 200))
    for sx, sy, ex, ey in layout.segments.tolist():
        draw.line((*to_px(sx, sy), *to_px(ex, ey)), fill=(0, 0, 0), width=2)
    if scene.waypoints:
        loop = [to_px(*point) for point in [*scene.waypoints, scene.waypoints[0]]]
        draw.line(loop, fill=(60, 170, 60), width=1)
        for px, py in loop[:-1]:
            draw.ellipse((px - 5, py - 5, px + 5, py + 5), outline=(60, 170, 60), width=2)
    if len(scene.path) > 1:
        draw.line([to_px(*point) for point in scene.path], fill=(30, 90, 220), width=2)
    if scene.particles is not None:
        for px, py in (to_px(x, y) for x, y in scene.particles[:, :2].tolist()):
            draw.point((px, py), fill=(150, 0, 170))
    if scene.people is not None:
        for x, y, radius in scene.people.tolist():
            px, py = to_px(x, y)
            r_px = radius * px_per_m
            draw.ellipse(
                (px - r_px, py - r_px, px + r_px, py + r_px), fill=(255, 150, 40), outline=(160, 80, 0)
            )
    if scene.scan_points is not None:
        for px, py in (to_px(x, y) for x, y in scene.scan_points.tolist()):
            draw.ellipse((px - 1.5, py - 1.5, px + 1.5, py + 1.5), fill=(230, 20, 20))
    if scene.robot_pose is not None:
        x, y, yaw = scene.robot_pose
        half_l, half_w = scene.robot_size_m[0] / 2, scene.robot_size_m[1] / 2
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        corners = [
            to_px(x + cos_yaw * cx - sin_yaw * cy, y + sin_yaw * cx + cos_yaw * cy)
            for cx, cy in ((half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w))
        ]
        draw.polygon(corners, fill=(70, 130, 255), outline=(0, 40, 140))
        draw.line(
            (*to_px(x, y), *to_px(x + half_l * 1.4 * cos_yaw, y + half_l * 1.4 * sin_yaw)),
            fill=(0, 0, 0),
            width=3,
        )
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out, format="PNG")
    return width_px, height_px
