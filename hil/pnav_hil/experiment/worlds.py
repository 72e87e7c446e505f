"""Where the experiment runs: a built-in world or any ROS map (map_server YAML), the robot that drives it,
and the waypoint loop: the world's own, one read from a file (--waypoints), or, for a map without one, a
loop chosen through the map's free space.

The paper ran the TurtleBot Waffle in the TurtleBot3 world; Donkey (the paper's robot) drives the office
and warehouse worlds. A map with no robot named runs the TurtleBot Waffle (the smaller robot fits more maps).

The chosen loop: the free cells where the robot's footprint has LOOP_CLEARANCE_MARGIN_M to spare around it,
the connected part of them nearest the map's start pose, and in it LOOP_WAYPOINTS points spread by
farthest-point sampling from that start, visited in the order of their angle around their centroid (a
loop that does not cross itself). Deterministic: the same map gives the same loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pnav.errors import PnavError
from pnav.profile import Profile, load_profile
from pnav_hil.rig.waypoints import read_waypoints
from pnav_sim.world.layouts import BUILTIN, Layout, Point, Pose, from_map, load_layout

# The robot each built-in world is driven by (the paper: TurtleBot Waffle in Gazebo; Donkey on the floor).
WORLD_ROBOTS = {"turtlebot3": "turtlebot_waffle", "office": "donkey", "warehouse": "donkey"}
MAP_ROBOT = "turtlebot_waffle"
DEFAULT_WORLD = "turtlebot3"
# Every world of `make experiment`, each with its robot.
EXPERIMENT_WORLDS = tuple(WORLD_ROBOTS)
LOOP_WAYPOINTS = 4
LOOP_CLEARANCE_MARGIN_M = 0.15
# Waypoints closer than this to each other do not make a loop worth driving.
MIN_WAYPOINT_SPACING_M = 0.5


@dataclass(frozen=True)
class WorldChoice:
    """The world of one experiment: its layout (with the loop and start pose set), the robot profile and
    where the loop came from ("world", "file", "chosen")."""

    name: str
    spec: str  # as given on the command line
    layout: Layout
    profile_name: str
    profile: Profile
    waypoints_source: str
    waypoints_file: str | None = None

    @property
    def waypoints(self) -> tuple[Point, ...]:
        return self.layout.waypoints

    def to_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            "spec": self.spec,
            "robot": self.profile_name,
            "waypoints_source": self.waypoints_source,
            "waypoints_file": self.waypoints_file,
            "start_pose": [round(value, 4) for value in self.layout.start_pose],
        }


def is_map_spec(spec: str) -> bool:
    """A ROS map (a .yaml file or a folder with map.yaml) rather than a built-in world's name."""
    return spec.endswith((".yaml", ".yml")) or "/" in spec or Path(spec).is_dir()


def resolve_world(
    spec: str, *, profile: str | None = None, waypoints_file: Path | None = None
) -> WorldChoice:
    """The world of `--world SPEC` (a built-in name or a map YAML), its robot and its loop."""
    if is_map_spec(spec):
        layout = from_map(spec)
        robot = profile or MAP_ROBOT
    elif spec in BUILTIN:
        layout = load_layout(spec)
        robot = profile or WORLD_ROBOTS.get(spec, MAP_ROBOT)
    else:
        raise PnavError(
            f"unknown world {spec!r}",
            f"use one of {', '.join(BUILTIN)} or the path of a ROS map (map.yaml with its image beside it)",
        )
    robot_profile = load_profile(robot)
    radius_m = footprint_radius_m(robot_profile)
    if waypoints_file is not None:
        points = read_waypoints(waypoints_file)
        check_waypoints(layout, points, radius_m, str(waypoints_file))
        return WorldChoice(
            layout.name,
            spec,
            _with_loop(layout, points),
            robot,
            robot_profile,
            "file",
            str(waypoints_file),
        )
    if len(layout.waypoints) >= 2:
        return WorldChoice(layout.name, spec, layout, robot, robot_profile, "world")
    points = choose_loop(layout, radius_m)
    return WorldChoice(layout.name, spec, _with_loop(layout, points), robot, robot_profile, "chosen")


def footprint_radius_m(profile: Profile) -> float:
    return profile.section("robot").get_float("footprint_radius_m", minimum=0.01, maximum=5.0)


def _with_loop(layout: Layout, points: tuple[Point, ...]) -> Layout:
    """The layout driving `points`, starting on the first one, facing the second."""
    (x0, y0), (x1, y1) = points[0], points[1]
    start: Pose = (x0, y0, math.atan2(y1 - y0, x1 - x0))
    return replace(layout, waypoints=points, start_pose=start)


def check_waypoints(layout: Layout, points: tuple[Point, ...], radius_m: float, source: str) -> None:
    """Every waypoint in free space where the robot fits (its footprint clear of every occupied cell)."""
    grid = layout.grid
    clearance = grid.clearance_m()
    for index, (x_m, y_m) in enumerate(points, start=1):
        row, column = grid.cell_of(x_m, y_m)
        inside = 0 <= row < grid.height_cells and 0 <= column < grid.width_cells
        if not inside or float(clearance[row, column]) < radius_m:
            where = "outside the map" if not inside else f"{float(clearance[row, column]):.2f} m from a wall"
            raise PnavError(
                f"{source}: waypoint {index} ({x_m:g}, {y_m:g}) is {where}",
                f"put every waypoint in free space at least {radius_m:g} m (the robot's radius) from walls",
            )


def choose_loop(layout: Layout, radius_m: float, count: int = LOOP_WAYPOINTS) -> tuple[Point, ...]:
    """LOOP_WAYPOINTS waypoints spread through the free space connected to the map's start pose."""
    from scipy.ndimage import label  # type: ignore[import-untyped]

    grid = layout.grid
    clearance_m = grid.clearance_m()
    roomy = clearance_m >= radius_m + LOOP_CLEARANCE_MARGIN_M
    components, found = label(roomy)
    if found == 0:
        raise PnavError(
            f"map {layout.name} has no free space {radius_m + LOOP_CLEARANCE_MARGIN_M:.2f} m from every wall",
            "give the loop with --waypoints FILE, or a robot with a smaller footprint (--profile)",
        )
    res = grid.resolution_m
    rows, columns = np.nonzero(roomy)
    xs = grid.origin_x_m + (columns + 0.5) * res
    ys = grid.origin_y_m + (rows + 0.5) * res
    # Farthest points alone would hug the walls: a cell's distance counts in full only where it has twice
    # the clearance the robot needs (the middle of a corridor, not its edge).
    needed_m = radius_m + LOOP_CLEARANCE_MARGIN_M
    roominess = np.minimum(clearance_m[rows, columns] / (2.0 * needed_m), 1.0)
    start_x, start_y = layout.start_pose[0], layout.start_pose[1]
    nearest = int(np.argmin((xs - start_x) ** 2 + (ys - start_y) ** 2))
    part = components[rows, columns] == components[rows[nearest], columns[nearest]]
    xs, ys, roominess = xs[part], ys[part], roominess[part]
    first = int(np.argmin((xs - start_x) ** 2 + (ys - start_y) ** 2))
    chosen = [first]
    distance = np.hypot(xs - xs[first], ys - ys[first])
    for _ in range(count - 1):
        index = int(np.argmax(distance * roominess))
        if distance[index] < MIN_WAYPOINT_SPACING_M:
            break
        chosen.append(index)
        distance = np.minimum(distance, np.hypot(xs - xs[index], ys - ys[index]))
    if len(chosen) < 2:
        raise PnavError(
            f"map {layout.name}: the free space around the start is smaller than {MIN_WAYPOINT_SPACING_M} m",
            "give the loop with --waypoints FILE",
        )
    points = [(round(float(xs[i]), 3), round(float(ys[i]), 3)) for i in chosen]
    centre_x = sum(x for x, _ in points) / len(points)
    centre_y = sum(y for _, y in points) / len(points)

    def angle_from_first(point: Point) -> float:
        first_angle = math.atan2(points[0][1] - centre_y, points[0][0] - centre_x)
        return (math.atan2(point[1] - centre_y, point[0] - centre_x) - first_angle) % (2.0 * math.pi)

    return tuple(sorted(points, key=angle_from_first))
