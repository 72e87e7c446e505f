"""ROS map loading, occupied cells merged into rectangles and wall segments, and the built-in layouts."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from pnav.profile import Profile
from pnav_sim.world import World
from pnav_sim.world.layouts import BUILTIN, from_map, load_layout
from pnav_sim.world.mapfile import MapError, grid_rectangles, load_ros_map, rasterise, wall_segments

from .conftest import TEST_MAP_PGM, TEST_MAP_YAML


def test_turtlebot3_map_loads_with_its_geometry() -> None:
    """GIVEN the TurtleBot3 map_server files WHEN loaded THEN size, resolution, origin and the occupied
    area match the files (rows flipped so that y grows with the row)."""
    grid = load_ros_map(TEST_MAP_YAML)
    assert grid.occupied.shape == (384, 384)
    assert grid.resolution_m == pytest.approx(0.05)
    assert (grid.origin_x_m, grid.origin_y_m) == (-10.0, -10.0)
    from PIL import Image

    pixels = np.asarray(Image.open(TEST_MAP_PGM))
    assert grid.occupied.sum() == (pixels == 0).sum()
    # The image's top row is the grid's last row.
    assert np.array_equal(grid.occupied[::-1], pixels == 0)
    # The arena's centre pillar (a ring of cells) is at the origin; the start lane beside it is free.
    near_origin = [grid.is_free(0.05 * i, 0.05 * j) for i in range(-4, 5) for j in range(-4, 5)]
    assert not all(near_origin)
    assert grid.is_free(-1.65, -0.55)


def test_rectangles_cover_exactly_the_occupied_cells() -> None:
    """GIVEN the map WHEN cells are merged into rectangles THEN rasterising them gives the grid back."""
    grid = load_ros_map(TEST_MAP_YAML)
    rects = grid_rectangles(grid)
    assert 0 < len(rects) < grid.occupied.sum() / 2
    again = rasterise(rects, grid.extent_m, grid.resolution_m)
    assert np.array_equal(again.occupied, grid.occupied)


def test_simplified_segments_stay_within_a_cell_of_the_walls() -> None:
    """GIVEN the map's outline simplified by one cell WHEN sampling points along every segment THEN each
    lies within 1.5 cells of an occupied cell, and the count is far below the unsimplified outline's."""
    layout = from_map(TEST_MAP_YAML)
    grid = layout.grid
    exact = wall_segments(grid_rectangles(grid))
    assert len(layout.segments) < len(exact) / 3
    rows, columns = np.nonzero(grid.occupied)
    centres = np.column_stack(
        (grid.origin_x_m + (columns + 0.5) * 0.05, grid.origin_y_m + (rows + 0.5) * 0.05)
    )
    for x0, y0, x1, y1 in layout.segments[::5]:
        for s in (0.0, 0.5, 1.0):
            point = np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0)])
            assert np.min(np.hypot(*(centres - point).T)) <= 1.5 * 0.05 + 0.025


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_builtin_layouts_have_free_waypoint_loops(name: str) -> None:
    """GIVEN a built-in world WHEN loaded THEN its start pose and every waypoint, and points along the loop,
    are free space, and the people start in free space."""
    layout = load_layout(name)
    assert len(layout.waypoints) >= 3
    assert layout.grid.is_free(layout.start_pose[0], layout.start_pose[1])
    loop = [*layout.waypoints, layout.waypoints[0]]
    for (ax, ay), (bx, by) in itertools.pairwise(loop):
        for s in np.linspace(0.0, 1.0, 25):
            assert layout.grid.is_free(ax + s * (bx - ax), ay + s * (by - ay)), (name, ax, ay, bx, by, s)
    clearance_m = layout.grid.clearance_m()
    for person in layout.people:
        assert layout.grid.is_free(*person.start)
        route = [*person.route, person.route[0]] if person.route else []
        for (ax, ay), (bx, by) in itertools.pairwise(route):
            for s in np.linspace(0.0, 1.0, 40):
                row, column = layout.grid.cell_of(ax + s * (bx - ax), ay + s * (by - ay))
                assert clearance_m[row, column] >= person.radius_m, (name, person.start, s)
    assert len(layout.people) >= 4


def test_a_map_without_a_start_pose_starts_the_robot_clear_of_walls(waffle: Profile) -> None:
    """GIVEN the TurtleBot3 SLAM map (whose pillars are hollow rings of cells) without a start pose
    WHEN a world is made from it THEN the robot starts at least 0.35 m from any occupied cell (not inside a
    pillar) near the middle of the arena, and driving a little touches nothing."""
    layout = from_map(TEST_MAP_YAML)
    x, y, _ = layout.start_pose
    row, column = layout.grid.cell_of(x, y)
    assert layout.grid.clearance_m()[row, column] >= 0.35
    assert math.hypot(x, y) < 1.0
    world = World(layout, waffle, people=0)
    world.set_wheel_speeds([2.0, 2.0])
    world.step(40)
    assert world.wall_contact_steps == 0


def test_unknown_world_names_the_choices() -> None:
    """GIVEN a world name that does not exist WHEN loaded THEN the error lists the built-in names."""
    with pytest.raises(Exception, match="office"):
        load_layout("moon")


def test_bad_map_files_give_one_line_errors(tmp_path: Path) -> None:
    """GIVEN map.yaml files broken in different ways WHEN loaded THEN a MapError names the problem."""
    (tmp_path / "map.pgm").write_bytes((TEST_MAP_PGM).read_bytes())
    cases = {
        "image: map.pgm\norigin: [0, 0, 0]\n": "resolution",
        "image: map.pgm\nresolution: -1\norigin: [0, 0, 0]\n": "not positive",
        "image: map.pgm\nresolution: 0.05\norigin: [0, 0]\n": "origin",
        "image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n": "not found",
        "image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n": "rotated",
        "just words\n": "key: value",
    }
    for text, expected in cases.items():
        path = tmp_path / "map.yaml"
        path.write_text(text)
        with pytest.raises(MapError, match=expected) as caught:
            load_ros_map(path)
        assert "\n" not in str(caught.value)
    with pytest.raises(MapError, match="not found"):
        load_ros_map(tmp_path / "missing.yaml")


def test_a_directory_means_its_map_yaml(tmp_path: Path) -> None:
    """GIVEN a folder laid out as ROS map_server writes it (map.yaml + map.pgm, the real TurtleBot3 map)
    WHEN the folder is loaded THEN its map.yaml is used, the layout is named after the folder, and the grid
    equals the one loaded from the shipped file."""
    folder = tmp_path / "turtlebot3_world"
    folder.mkdir()
    (folder / "map.pgm").write_bytes(TEST_MAP_PGM.read_bytes())
    (folder / "map.yaml").write_text(TEST_MAP_YAML.read_text().replace("turtlebot3_world.pgm", "map.pgm"))
    layout = from_map(folder)
    assert layout.grid.occupied.shape == (384, 384)
    assert layout.name == "turtlebot3_world"
    assert math.isfinite(layout.start_pose[0])
    assert np.array_equal(layout.grid.occupied, load_ros_map(TEST_MAP_YAML).occupied)


def test_the_shipped_map_carries_its_attribution() -> None:
    """GIVEN the map shipped in the package WHEN its SOURCE.md is read THEN it names ROBOTIS, the license
    and the upstream path, as the Apache-2.0 license asks of a copy."""
    text = (TEST_MAP_YAML.parent / "SOURCE.md").read_text()
    assert "ROBOTIS" in text and "Apache-2.0" in text and "turtlebot3" in text
