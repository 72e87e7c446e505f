"""The world as a whole: lock-step determinism, people, the waypoint controller and the fixed-step clock."""

from __future__ import annotations

import numpy as np
import pytest

from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.world import World, load_layout
from pnav_sim.world.loop import run_loop


def test_same_seed_same_run_and_another_seed_differs(waffle: Profile) -> None:
    """GIVEN the office world with people, slip, noise and MCL WHEN run twice with one seed and once with
    another THEN the first two summaries and trajectories are identical and the third differs."""
    layout = load_layout("office")
    first = run_loop(layout, waffle, seconds=8.0, seed=21)
    second = run_loop(layout, waffle, seconds=8.0, seed=21)
    other = run_loop(layout, waffle, seconds=8.0, seed=22)
    assert first.summary == second.summary
    assert first.trajectory == second.trajectory
    assert first.estimates == second.estimates
    assert other.trajectory != first.trajectory


def test_clock_is_owned_by_the_simulation(waffle: Profile) -> None:
    """GIVEN a world with a 0.02 s step WHEN stepped 150 times THEN its clock reads exactly 3 s (no wall
    clock involved) and scans carry that time."""
    world = World(load_layout("turtlebot3"), waffle, step_s=0.02)
    world.step(150)
    assert world.time_s == pytest.approx(3.0, abs=1e-9)
    assert world.scan().timestamp_s == world.time_s
    with pytest.raises(PnavError, match="step"):
        World(load_layout("turtlebot3"), waffle, step_s=0.5)


def test_people_walk_their_routes_and_are_seen(donkey: Profile) -> None:
    """GIVEN the warehouse with 6 people (4 of the layout and 2 extra random walkers) WHEN 20 s pass THEN
    every person moved, and a scan from the robot's pose contains returns matching a person's circle."""
    world = World(load_layout("warehouse"), donkey, seed=3, people=6)
    start = world.people_circles().copy()
    farthest = np.zeros(6)
    for _ in range(20):
        world.step(100)
        farthest = np.maximum(farthest, np.hypot(*(world.people_circles()[:, :2] - start[:, :2]).T))
    assert world.people_circles().shape == (6, 3)
    assert np.all(farthest > 0.5)
    points = world.scan(noise=False).points_world()
    gaps = [
        np.abs(np.hypot(points[:, 0] - x, points[:, 1] - y) - r).min() for x, y, r in world.people_circles()
    ]
    assert min(gaps) < 1e-3


def test_controller_completes_loops_in_every_world(waffle: Profile, donkey: Profile) -> None:
    """GIVEN each built-in world without people, steering by the ground truth WHEN driven long enough for a
    loop THEN at least one loop is completed without touching a wall."""
    for name, profile, seconds in (
        ("turtlebot3", waffle, 62.0),
        ("office", donkey, 70.0),
        ("warehouse", donkey, 100.0),
    ):
        summary = run_loop(load_layout(name), profile, seconds=seconds, people=0, localize=False).summary
        assert summary["loops"] >= 1, (name, summary)
        assert summary["contact_s"] == 0.0, (name, summary)
        assert "localization" not in summary


def test_run_loop_refuses_bad_arguments(waffle: Profile) -> None:
    """GIVEN a non-positive duration or a layout without waypoints WHEN run THEN a PnavError explains."""
    with pytest.raises(PnavError, match="seconds"):
        run_loop(load_layout("office"), waffle, seconds=0.0)
    from pnav_sim.world.layouts import from_map

    from .conftest import TEST_MAP_YAML

    with pytest.raises(PnavError, match="waypoint"):
        run_loop(from_map(TEST_MAP_YAML), waffle, seconds=1.0)


def test_virtual_jetson_runs_the_same_localization_load(waffle: Profile) -> None:
    """GIVEN the virtual Jetson stepped with the run WHEN MCL uses 3000 instead of 500 particles THEN its
    AMCL latency and CPU power rise, and the average rails add up to the reported power."""
    pytest.importorskip("pnav_sim.jetson", reason="the virtual Jetson is built in parallel")
    layout = load_layout("turtlebot3")
    light = run_loop(layout, waffle, seconds=4.0, max_particles=500).summary["jetson"]
    heavy = run_loop(layout, waffle, seconds=4.0, max_particles=3000).summary["jetson"]
    assert heavy["amcl_latency_mean_ms"] > 2 * light["amcl_latency_mean_ms"]
    assert heavy["rails_w"]["CPU"] > light["rails_w"]["CPU"]
    for jetson in (light, heavy):
        assert jetson["power_w"] == pytest.approx(sum(jetson["rails_w"].values()), abs=0.01)
        assert jetson["energy_j"] == pytest.approx(jetson["power_w"] * 4.0, rel=0.01)
