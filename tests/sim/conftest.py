"""Fixtures of the world and localization tests: shipped profiles, profiles with changed tables, a room."""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import pytest

from pnav.profile import Profile, load_profile
from pnav_sim.world.layouts import MAPS_DIR, Layout, box_walls, from_rects

# The real TurtleBot3 map as the package ships it (ROBOTIS, Apache-2.0; attribution in maps/SOURCE.md).
TEST_MAP_YAML = MAPS_DIR / "turtlebot3_world.yaml"
TEST_MAP_PGM = MAPS_DIR / "turtlebot3_world.pgm"


@pytest.fixture
def waffle() -> Profile:
    return load_profile("turtlebot_waffle")


@pytest.fixture
def donkey() -> Profile:
    return load_profile("donkey")


@pytest.fixture
def profile_with() -> Callable[..., Profile]:
    """A shipped profile with some tables' keys replaced: profile_with("donkey", body={"slip_mean": 0})."""

    def make(name: str, **tables: dict[str, Any]) -> Profile:
        base = load_profile(name)
        raw = copy.deepcopy(dict(base.raw))
        for table, values in tables.items():
            raw[table] = {**raw.get(table, {}), **values}
        return Profile(base.path, raw)

    return make


@pytest.fixture
def room() -> Layout:
    """An empty 4 m x 4 m room (inner faces at x, y = 0 and 4), robot in the middle."""
    return from_rects("room", box_walls(0.0, 0.0, 4.0, 4.0), start_pose=(2.0, 2.0, 0.0))
