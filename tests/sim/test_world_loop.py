"""The world as a whole: lock-step determinism, people, the waypoint controller and the fixed-step clock."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.world import World, load_layout
from pnav_sim.world.loop import run_loop
from pnav_sim.world.world import PERSON_STUCK_S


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


@pytest.mark.parametrize(("name", "profile_name"), [("turtlebot3", "turtlebot_waffle"), ("office", "donkey")])
def test_nobody_stands_still_around_a_parked_robot(
    name: str, profile_name: str, profile_with: Callable[..., Profile]
) -> None:
    """GIVEN a built-in world with its people and a robot parked at the loop's start (on their way)
    WHEN 40 s pass THEN no person stays within 0.1 m of one place for a second longer than the stuck
    timeout (they walk around the robot, past each other, and give up an unreachable target instead of
    blocking for good), and none ever overlaps the robot's body."""
    world = World(load_layout(name), profile_with(profile_name), seed=0)
    robot_x, robot_y, _ = world.true_pose
    history = []
    for _ in range(200):
        world.step(20)
        people = world.people_circles()
        history.append(people[:, :2].copy())
        gaps = np.hypot(people[:, 0] - robot_x, people[:, 1] - robot_y) - people[:, 2]
        assert gaps.min() > min(world.body_spec.length_m, world.body_spec.width_m) / 2 - 0.02
    track = np.array(history)  # samples every 0.2 s: (time, person, xy)
    window = round((PERSON_STUCK_S + 1.0) / 0.2)
    for start in range(track.shape[0] - window):
        spread_m = np.hypot(*(track[start : start + window] - track[start]).transpose(2, 0, 1)).max(axis=0)
        assert spread_m.shape == (4,)
        assert spread_m.min() >= 0.1, (start * 0.2, spread_m)


def test_bumping_a_person_is_told_apart_from_hitting_a_wall(waffle: Profile) -> None:
    """GIVEN a person strolling at 0.1 m/s ahead of the TurtleBot in an empty hall WHEN the robot drives
    straight at full speed for 15 s (no scan, no controller: nothing stops it) THEN it catches up and the
    contact counts as a person contact, with no wall contact."""
    from pnav_sim.world.layouts import Layout, PersonSpec, box_walls, from_rects

    hall = from_rects("hall", box_walls(0.0, 0.0, 30.0, 30.0), start_pose=(2.0, 15.0, 0.0))
    stroller = PersonSpec(start=(4.0, 15.0), speed_m_s=0.1, route=((4.0, 15.0), (25.0, 15.0)))
    layout = Layout(hall.name, hall.grid, hall.segments, hall.start_pose, (), (stroller,), None, hall.rects)
    world = World(layout, waffle, people=1)
    top_speed = [world.kinematics.max_wheel_rad_s] * 2
    for _ in range(150):
        world.set_wheel_speeds(top_speed)
        world.step(10)
    assert world.person_contact_steps > 0
    assert world.wall_contact_steps == 0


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
        assert summary["wall_contact_s"] == 0.0, (name, summary)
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
    AMCL latency and CPU power rise; without localization there is no AMCL load (no latency, less CPU
    power than with 500 particles); and the average rails add up to the reported power."""
    layout = load_layout("turtlebot3")
    light = run_loop(layout, waffle, seconds=4.0, max_particles=500).summary["jetson"]
    heavy = run_loop(layout, waffle, seconds=4.0, max_particles=3000).summary["jetson"]
    assert heavy["amcl_latency_mean_ms"] > 2 * light["amcl_latency_mean_ms"]
    assert heavy["rails_w"]["CPU"] > light["rails_w"]["CPU"]
    blind = run_loop(layout, waffle, seconds=4.0, localize=False).summary["jetson"]
    assert "amcl_latency_mean_ms" not in blind
    assert blind["rails_w"]["CPU"] < light["rails_w"]["CPU"]
    for jetson in (light, heavy):
        assert jetson["power_w"] == pytest.approx(sum(jetson["rails_w"].values()), abs=0.01)
        assert jetson["energy_j"] == pytest.approx(jetson["power_w"] * 4.0, rel=0.01)
