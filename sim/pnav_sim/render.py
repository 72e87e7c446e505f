"""Top-down PNG of a world: occupancy grid, wall segments, people, the robot, a scan, the camera's view,
particles, the waypoint loop and a driven path (pillow), with a title, a legend and a scale bar in a strip
below the map."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pnav_sim.world.layouts import Layout, Point, Pose
from pnav_sim.world.mapfile import FloatArray

MAX_SIDE_PX = 1000
MARGIN_M = 0.3
STRIP_PX = 64  # the legend strip below the map
FONT_PX = 15
SCALE_BAR_STEPS_M = (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0)

WALL = (0, 0, 0)
OCCUPIED = (200, 200, 200)
ROBOT = (70, 130, 255)
ROBOT_OUTLINE = (0, 40, 140)
SCAN = (230, 20, 20)
PATH = (30, 90, 220)
WAYPOINTS = (60, 170, 60)
PERSON = (255, 150, 40)
PERSON_OUTLINE = (160, 80, 0)
PARTICLE = (150, 0, 170)
VIEW = (255, 244, 190)
VIEW_OUTLINE = (220, 180, 0)
TEXT = (20, 20, 20)


@dataclass
class Scene:
    """What to draw besides the layout; every part is optional."""

    robot_pose: Pose | None = None
    robot_size_m: tuple[float, float] = (0.3, 0.3)  # length, width
    scan_points: FloatArray | None = None  # (K, 2) world points
    path: Sequence[Point] = ()
    people: FloatArray | None = None  # (C, 3) x, y, radius
    particles: FloatArray | None = None  # (N, 3)
    frustum: Sequence[Point] = ()  # the camera's view (a polygon; World.camera_view() clips it by walls)
    waypoints: Sequence[Point] = field(default_factory=tuple)
    title: str = ""


def bounds_m(layout: Layout) -> tuple[float, float, float, float]:
    """The drawn area: the walls plus MARGIN_M (x_min, y_min, x_max, y_max)."""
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


def scale_bar_m(px_per_m: float, width_px: int) -> float:
    """The longest round length whose bar fits in a fifth of the picture's width."""
    fitting = [length for length in SCALE_BAR_STEPS_M if length * px_per_m <= width_px / 5]
    return fitting[-1] if fitting else SCALE_BAR_STEPS_M[0]


def render_png(layout: Layout, out_path: str | Path, scene: Scene | None = None) -> tuple[int, int]:
    """Writes the picture and returns its (width_px, height_px): the map is MAX_SIDE_PX on its longer
    side, the legend strip STRIP_PX below it."""
    from PIL import Image, ImageDraw, ImageFont

    scene = scene or Scene(waypoints=layout.waypoints)
    x0, y0, x1, y1 = bounds_m(layout)
    px_per_m = MAX_SIDE_PX / max(x1 - x0, y1 - y0)
    width_px, map_height_px = max(1, round((x1 - x0) * px_per_m)), max(1, round((y1 - y0) * px_per_m))
    height_px = map_height_px + STRIP_PX

    def to_px(x_m: float, y_m: float) -> tuple[float, float]:
        return ((x_m - x0) * px_per_m, (y1 - y_m) * px_per_m)

    image = Image.new("RGB", (width_px, height_px), (255, 255, 255))
    draw = ImageDraw.Draw(image)
    legend: list[tuple[str, tuple[int, int, int]]] = [("wall", WALL), ("occupied cell", OCCUPIED)]
    if len(scene.frustum) >= 3:
        draw.polygon([to_px(*point) for point in scene.frustum], fill=VIEW, outline=VIEW_OUTLINE)
        legend.append(("camera view", VIEW))
    grid = layout.grid
    rows, columns = np.nonzero(grid.occupied)
    res = grid.resolution_m
    for row, column in zip(rows.tolist(), columns.tolist(), strict=True):
        cx, cy = grid.origin_x_m + column * res, grid.origin_y_m + row * res
        ax, ay = to_px(cx, cy + res)
        bx, by = to_px(cx + res, cy)
        draw.rectangle((ax, ay, bx, by), fill=OCCUPIED)
    for sx, sy, ex, ey in layout.segments.tolist():
        draw.line((*to_px(sx, sy), *to_px(ex, ey)), fill=WALL, width=2)
    if scene.waypoints:
        loop = [to_px(*point) for point in [*scene.waypoints, scene.waypoints[0]]]
        draw.line(loop, fill=WAYPOINTS, width=1)
        for px, py in loop[:-1]:
            draw.ellipse((px - 5, py - 5, px + 5, py + 5), outline=WAYPOINTS, width=2)
        legend.append(("waypoint loop", WAYPOINTS))
    if len(scene.path) > 1:
        draw.line([to_px(*point) for point in scene.path], fill=PATH, width=2)
        legend.append(("driven path", PATH))
    if scene.particles is not None and scene.particles.size:
        for px, py in (to_px(x, y) for x, y in scene.particles[:, :2].tolist()):
            draw.rectangle((px - 1, py - 1, px + 1, py + 1), fill=PARTICLE)
        legend.append(("MCL particles", PARTICLE))
    if scene.people is not None and scene.people.size:
        for x, y, radius in scene.people.tolist():
            px, py = to_px(x, y)
            r_px = radius * px_per_m
            draw.ellipse((px - r_px, py - r_px, px + r_px, py + r_px), fill=PERSON, outline=PERSON_OUTLINE)
        legend.append(("person", PERSON))
    if scene.scan_points is not None and scene.scan_points.size:
        for px, py in (to_px(x, y) for x, y in scene.scan_points.tolist()):
            draw.ellipse((px - 2, py - 2, px + 2, py + 2), fill=SCAN)
        legend.append(("LiDAR scan", SCAN))
    if scene.robot_pose is not None:
        x, y, yaw = scene.robot_pose
        half_l, half_w = scene.robot_size_m[0] / 2, scene.robot_size_m[1] / 2
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        corners = [
            to_px(x + cos_yaw * cx - sin_yaw * cy, y + sin_yaw * cx + cos_yaw * cy)
            for cx, cy in ((half_l, half_w), (-half_l, half_w), (-half_l, -half_w), (half_l, -half_w))
        ]
        draw.polygon(corners, fill=ROBOT, outline=ROBOT_OUTLINE)
        draw.line(
            (*to_px(x, y), *to_px(x + half_l * 1.4 * cos_yaw, y + half_l * 1.4 * sin_yaw)),
            fill=WALL,
            width=3,
        )
        legend.append(("robot (heading)", ROBOT))
    _strip(
        draw,
        ImageFont.load_default(size=FONT_PX),
        scene.title or layout.name,
        legend,
        px_per_m,
        width_px,
        map_height_px,
    )
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out, format="PNG")
    return width_px, height_px


def _strip(
    draw: Any,
    font: Any,
    title: str,
    legend: list[tuple[str, tuple[int, int, int]]],
    px_per_m: float,
    width_px: int,
    top_px: int,
) -> None:
    """The title and the scale bar on the first line of the strip, the legend's swatches on the second."""
    draw.line((0, top_px, width_px, top_px), fill=(120, 120, 120), width=1)
    line1, line2 = top_px + 8, top_px + 36
    draw.text((10, line1), title, fill=TEXT, font=font)
    bar_m = scale_bar_m(px_per_m, width_px)
    bar_px = bar_m * px_per_m
    label = f"{bar_m:g} m"
    label_px = draw.textlength(label, font=font)
    right = width_px - 10
    left = right - label_px - 8 - bar_px
    middle = line1 + FONT_PX / 2 + 1
    draw.line((left, middle, left + bar_px, middle), fill=TEXT, width=3)
    for end in (left, left + bar_px):
        draw.line((end, middle - 5, end, middle + 5), fill=TEXT, width=2)
    draw.text((left + bar_px + 8, line1), label, fill=TEXT, font=font)
    x = 10.0
    for name, colour in legend:
        draw.rectangle((x, line2 + 2, x + 14, line2 + 14), fill=colour, outline=(90, 90, 90))
        draw.text((x + 19, line2), name, fill=TEXT, font=font)
        x += 19 + draw.textlength(name, font=font) + 16
