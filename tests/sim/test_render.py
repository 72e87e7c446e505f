"""The top-down picture: a legend and a scale bar a reader can use, and a camera view that stops at walls."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pnav.profile import Profile
from pnav_sim.render import MAX_SIDE_PX, STRIP_PX, TEXT, VIEW, Scene, bounds_m, render_png, scale_bar_m
from pnav_sim.world import World
from pnav_sim.world.layouts import Layout


def _pixels(path: Path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def test_scale_bar_is_as_long_as_it_says(tmp_path: Path, room: Layout) -> None:
    """GIVEN the 4 m room drawn 1000 px wide WHEN the picture is written THEN the strip below the map holds a
    title and a scale bar whose dark run is its labelled length in metres times the map's px per metre (+-3
    px), and the picture is the map plus the strip."""
    out = tmp_path / "room.png"
    width_px, height_px = render_png(room, out, Scene(title="a 4 m room"))
    pixels = _pixels(out)
    assert pixels.shape[:2] == (height_px, width_px)
    x0, y0, x1, y1 = bounds_m(room)
    px_per_m = MAX_SIDE_PX / max(x1 - x0, y1 - y0)
    assert height_px == round((y1 - y0) * px_per_m) + STRIP_PX
    bar_m = scale_bar_m(px_per_m, width_px)
    assert bar_m * px_per_m <= width_px / 5 < 2.5 * bar_m * px_per_m  # the longest round length that fits
    strip = pixels[height_px - STRIP_PX :]
    dark = np.all(strip == TEXT, axis=2)
    longest_run_px = 0
    for row in dark:
        padded = np.concatenate(([0], row.astype(np.int8), [0]))
        edges = np.flatnonzero(np.diff(padded))
        runs = edges[1::2] - edges[::2]
        longest_run_px = max(longest_run_px, int(runs.max(initial=0)))
    assert longest_run_px == pytest.approx(bar_m * px_per_m, abs=3)


def test_legend_names_what_is_drawn(tmp_path: Path, room: Layout, waffle: Profile) -> None:
    """GIVEN a scene with a robot, a scan and a camera view, and one with nothing WHEN drawn THEN the first
    strip carries a swatch of each drawn colour and the empty one carries none of them (the legend follows
    the scene), while both strips have text."""
    world = World(room, waffle, people=0)
    full = Scene(
        robot_pose=world.true_pose,
        scan_points=world.scan().points_world(),
        frustum=world.camera_view(),
    )
    colours = {(70, 130, 255), (230, 20, 20), VIEW}
    for scene, expected in ((full, colours), (Scene(), set())):
        out = tmp_path / "legend.png"
        _, height_px = render_png(room, out, scene)
        strip = _pixels(out)[height_px - STRIP_PX :].reshape(-1, 3)
        present = {tuple(int(v) for v in colour) for colour in np.unique(strip, axis=0)}
        assert colours & present == expected
        assert TEXT in present


def test_camera_view_stops_at_the_wall(room: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN the camera 0.8 m from the room's east wall, looking at it, with a 4 m range WHEN its view is
    computed THEN no corner lies beyond the wall and the middle ray ends on it; looking along the room from
    0.3 m off the south wall the middle ray ends on the north wall at 3.7 m; and with a 1 m range in the
    open the middle ray ends at the range (the view is not cut without cause)."""
    profile = profile_with("turtlebot_waffle", camera={"mount_x_m": 0.0, "range_m": 4.0})
    world = World(room, profile, start_pose=(3.2, 2.0, 0.0), people=0)
    view = world.camera_view(rays=41)
    assert view[0] == pytest.approx((3.2, 2.0))
    assert max(x for x, _ in view) == pytest.approx(4.0, abs=1e-9)
    assert view[21][0] == pytest.approx(4.0, abs=1e-9)
    long_way = World(room, profile, start_pose=(2.0, 0.3, math.pi / 2), people=0)
    far = long_way.camera_view(rays=41)
    middle_x, middle_y = far[21]
    assert (middle_x, middle_y) == pytest.approx((2.0, 4.0), abs=1e-6)  # float32 body position
    wide = World(
        room, profile_with("turtlebot_waffle", camera={"mount_x_m": 0.0, "range_m": 1.0}), people=0
    ).camera_view(rays=41)
    assert wide[21] == pytest.approx(
        (3.0, 2.0), abs=1e-6
    )  # range 1 m from (2, 2): the frustum's own far edge
