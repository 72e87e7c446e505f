"""Worlds: the static geometry (occupancy grid + wall segments), a start pose, a waypoint loop and the people.

Built-in: `turtlebot3` (the ROBOTIS turtlebot3_world map shipped in maps/), `office` (a ring corridor
around a block of rooms) and `warehouse` (aisles between racks). Any map_server map can be loaded too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pnav.errors import PnavError
from pnav_sim.world.mapfile import (
    FloatArray,
    OccupancyGrid,
    Rect,
    grid_rectangles,
    load_ros_map,
    rasterise,
    wall_segments,
)

MAPS_DIR = Path(__file__).resolve().parent / "maps"
GRID_RESOLUTION_M = 0.05
WALL_M = 0.1
START_CLEARANCE_M = 0.35  # a map without a start pose puts the robot this far from any wall

Point = tuple[float, float]
Pose = tuple[float, float, float]


@dataclass(frozen=True)
class PersonSpec:
    """A person walking a closed route (route non-empty) or a seeded random walk inside walk_area."""

    start: Point
    speed_m_s: float = 1.0
    route: tuple[Point, ...] = ()
    walk_area: Rect | None = None
    radius_m: float = 0.25


@dataclass(frozen=True)
class Layout:
    name: str
    grid: OccupancyGrid
    segments: FloatArray
    start_pose: Pose
    waypoints: tuple[Point, ...]
    people: tuple[PersonSpec, ...] = ()
    walk_area: Rect | None = None
    rects: tuple[Rect, ...] = field(default=(), repr=False)


def box_walls(x0: float, y0: float, x1: float, y1: float) -> list[Rect]:
    """Four walls of thickness WALL_M whose inner faces are the given rectangle."""
    w = WALL_M
    return [
        (x0 - w, y0 - w, x1 + w, y0),
        (x0 - w, y1, x1 + w, y1 + w),
        (x0 - w, y0, x0, y1),
        (x1, y0, x1 + w, y1),
    ]


def from_rects(
    name: str,
    rects: list[Rect],
    *,
    start_pose: Pose,
    waypoints: tuple[Point, ...] = (),
    people: tuple[PersonSpec, ...] = (),
    walk_area: Rect | None = None,
) -> Layout:
    """A layout of axis-aligned wall rectangles: exact segments, and a grid rasterised from them."""
    xs = [value for rect in rects for value in (rect[0], rect[2])]
    ys = [value for rect in rects for value in (rect[1], rect[3])]
    margin = 0.5
    extent = (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)
    grid = rasterise(rects, extent, GRID_RESOLUTION_M)
    return Layout(name, grid, wall_segments(rects), start_pose, waypoints, people, walk_area, tuple(rects))


def office() -> Layout:
    """12 m x 8 m floor; a block of rooms in the middle; desks along the walls; a 2.5 m ring corridor."""
    rects = box_walls(0.0, 0.0, 12.0, 8.0)
    rects.append((3.0, 2.5, 9.0, 5.5))  # the rooms' block
    rects += [
        (4.5, 7.4, 6.0, 8.0),
        (7.5, 0.0, 9.0, 0.6),
        (0.0, 3.5, 0.6, 4.5),
        (11.4, 3.2, 12.0, 4.8),
    ]  # desks
    waypoints = ((1.5, 1.25), (10.5, 1.25), (10.5, 6.75), (1.5, 6.75))
    ring = ((2.0, 1.6), (10.0, 1.6), (10.0, 6.4), (2.0, 6.4))
    people = (
        PersonSpec(start=(10.0, 6.4), speed_m_s=1.1, route=(ring[2], ring[3], ring[0], ring[1])),
        PersonSpec(start=(2.0, 1.6), speed_m_s=0.9, route=ring),
        PersonSpec(start=(6.0, 1.0), speed_m_s=0.8, walk_area=(0.5, 0.5, 11.5, 2.2)),
        PersonSpec(start=(6.0, 7.0), speed_m_s=0.8, walk_area=(0.5, 6.0, 11.5, 7.3)),
    )
    return from_rects(
        "office",
        rects,
        start_pose=(1.5, 1.25, 0.0),
        waypoints=waypoints,
        people=people,
        walk_area=(0.5, 0.5, 11.5, 7.5),
    )


def warehouse() -> Layout:
    """20 m x 13 m hall with four 14 m racks; the loop runs down one aisle and back up the next."""
    rects = box_walls(0.0, 0.0, 20.0, 13.0)
    for y0 in (2.0, 4.8, 7.6, 10.4):
        rects.append((3.0, y0, 17.0, y0 + 0.8))
    waypoints = ((1.5, 3.8), (18.5, 3.8), (18.5, 6.6), (1.5, 6.6))
    people = (
        PersonSpec(
            start=(18.0, 6.6), speed_m_s=1.0, route=((18.0, 6.6), (2.0, 6.6), (2.0, 9.5), (18.0, 9.5))
        ),
        PersonSpec(start=(3.0, 1.0), speed_m_s=1.2, route=((3.0, 1.0), (17.0, 1.0))),
        PersonSpec(start=(10.0, 12.0), speed_m_s=0.8, walk_area=(0.5, 11.5, 19.5, 12.5)),
        PersonSpec(start=(19.0, 9.0), speed_m_s=0.8, walk_area=(18.0, 0.5, 19.5, 12.5)),
    )
    return from_rects(
        "warehouse",
        rects,
        start_pose=(1.5, 3.8, 0.0),
        waypoints=waypoints,
        people=people,
        walk_area=(0.5, 0.5, 19.5, 12.5),
    )


def from_map(
    path: str | Path,
    name: str | None = None,
    *,
    start_pose: Pose | None = None,
    waypoints: tuple[Point, ...] = (),
    people: tuple[PersonSpec, ...] = (),
    walk_area: Rect | None = None,
) -> Layout:
    """A layout of a map_server map: occupied cells merged into rectangles, their outline simplified by
    one cell so the ray caster has few segments (walls stay within one cell of the grid)."""
    grid = load_ros_map(path)
    rects = grid_rectangles(grid)
    segments = wall_segments(rects, simplify_m=grid.resolution_m)
    pose = start_pose if start_pose is not None else _central_free_pose(grid)
    source = Path(path)
    label = name or (source.parent.name if source.stem == "map" else source.stem)
    return Layout(label, grid, segments, pose, waypoints, people, walk_area, tuple(rects))


def _central_free_pose(grid: OccupancyGrid) -> Pose:
    """The cell nearest the middle of the walls with START_CLEARANCE_M to every wall (or, in a map too
    tight for that, the one with the most clearance): not inside a hollow pillar of a SLAM map."""
    rows, columns = np.nonzero(grid.occupied)
    if rows.size == 0:
        x0, y0, x1, y1 = grid.extent_m
        return ((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0)
    centre_row, centre_column = float(rows.mean()), float(columns.mean())
    clearance_m = grid.clearance_m()
    roomy = clearance_m >= min(START_CLEARANCE_M, float(clearance_m.max()))
    free_rows, free_columns = np.nonzero(roomy)
    nearest = int(np.argmin((free_rows - centre_row) ** 2 + (free_columns - centre_column) ** 2))
    res = grid.resolution_m
    return (
        float(grid.origin_x_m + (free_columns[nearest] + 0.5) * res),
        float(grid.origin_y_m + (free_rows[nearest] + 0.5) * res),
        0.0,
    )


def turtlebot3() -> Layout:
    """The TurtleBot3 world: a hexagonal arena with a 3 x 3 grid of pillars 1.1 m apart around the origin.
    The loop runs along the lanes between the pillar rows (0.4 m clear of the pillars); people walk
    between the outer pillar rows and the walls."""
    waypoints = ((-1.65, -0.55), (1.65, -0.55), (1.65, 0.55), (-1.65, 0.55))
    people = (
        PersonSpec(start=(-0.8, 1.85), speed_m_s=0.5, route=((-0.8, 1.85), (0.8, 1.85))),
        PersonSpec(start=(0.8, -1.85), speed_m_s=0.5, route=((0.8, -1.85), (-0.8, -1.85))),
        PersonSpec(start=(0.0, 1.9), speed_m_s=0.4, walk_area=(-0.8, 1.75, 0.8, 2.0)),
        PersonSpec(start=(0.0, -1.9), speed_m_s=0.4, walk_area=(-0.8, -2.0, 0.8, -1.75)),
    )
    return from_map(
        MAPS_DIR / "turtlebot3_world.yaml",
        "turtlebot3",
        start_pose=(-1.65, -0.55, 0.0),
        waypoints=waypoints,
        people=people,
        walk_area=(-2.0, -2.0, 2.0, 2.0),
    )


BUILTIN: dict[str, Callable[[], Layout]] = {
    "turtlebot3": turtlebot3,
    "office": office,
    "warehouse": warehouse,
}


def load_layout(name: str) -> Layout:
    factory = BUILTIN.get(name)
    if factory is None:
        raise PnavError(f"unknown world {name!r}", f"use one of {', '.join(BUILTIN)}")
    return factory()
