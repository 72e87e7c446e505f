"""Monte Carlo localization on the TurtleBot3 map: convergence, tracking, run-time knobs, determinism."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest

from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.localization import MclConfig, MonteCarloLocalization, amcl_alphas, pose_error
from pnav_sim.localization.mcl import NAV2_DEFAULT_ALPHA, Alphas
from pnav_sim.world import World, load_layout
from pnav_sim.world.controller import WaypointController
from pnav_sim.world.kinematics import Twist
from pnav_sim.world.layouts import Layout
from pnav_sim.world.loop import mcl_for, run_loop


@pytest.fixture(scope="module")
def turtlebot3() -> Layout:
    return load_layout("turtlebot3")


def drive_with_mcl(
    world: World, mcl: MonteCarloLocalization, seconds: float
) -> list[tuple[float, float, float]]:
    """Drives the loop by the ground truth for `seconds`, updating MCL on each scan; returns per scan the
    position error, yaw error and the particle confidence."""
    controller = WaypointController(world.kinematics, world.layout.waypoints)
    steps_per_scan = round(1.0 / (world.lidar.rate_hz * world.step_s))
    history = []
    for _ in range(round(seconds / (world.step_s * steps_per_scan))):
        for _ in range(steps_per_scan):
            world.set_wheel_speeds(controller.command(world.true_pose))
            world.step()
        mcl.update(world.odometry.pose, world.scan())
        estimate = mcl.estimate(world.odometry.pose)
        history.append((*pose_error(estimate.pose, world.true_pose), estimate.confidence))
    return history


@pytest.mark.parametrize("seed", [11, 12, 15])
def test_converges_from_a_spread_start(turtlebot3: Layout, waffle: Profile, seed: int) -> None:
    """GIVEN 3000 particles (pNav's maximum) spread uniformly over 2 m x 2 m and 3 rad of heading, off-centre
    from the true pose (the first estimate is ~0.7 m and ~0.4 rad off), with the world's people walking
    WHEN the robot drives its loop for 10 s THEN from 8 s on every estimate is within 0.1 m / 0.1 rad of the
    truth and the particle confidence 1 / (Var(x) + Var(y)) has grown at least twentyfold."""
    world = World(turtlebot3, waffle, seed=seed)
    mcl = mcl_for(world, max_particles=3000, beams=60, seed=seed)
    x, y, yaw = world.true_pose
    mcl.initialise_uniform((x - 0.5, y - 0.5, x + 1.5, y + 1.5), (yaw - 1.0, yaw + 2.0))
    initial = mcl.estimate()
    assert pose_error(initial.pose, world.true_pose)[0] > 0.5
    history = drive_with_mcl(world, mcl, 10.0)
    assert len(history) == 50
    settled = history[40:]
    assert max(position for position, _, _ in settled) < 0.1
    assert max(yaw_error for _, yaw_error, _ in settled) < 0.1
    assert history[-1][2] > 20 * initial.confidence


def test_tracks_a_loop_within_a_decimetre_and_a_tenth_of_a_radian(waffle: Profile) -> None:
    """GIVEN the TurtleBot3 world with its four people and 500 particles, 60 beams, steering by the MCL
    estimate WHEN a whole waypoint loop is driven THEN every estimate is within 0.1 m and 0.1 rad."""
    result = run_loop(load_layout("turtlebot3"), waffle, seconds=62.0, seed=5, max_particles=500, beams=60)
    summary = result.summary
    assert summary["loops"] >= 1
    assert summary["wall_contact_s"] == 0.0
    localization = summary["localization"]
    assert localization["updates"] > 100
    assert localization["position_error_max_m"] < 0.1
    assert localization["yaw_error_max_rad"] < 0.1


def test_mecanum_body_tracks_with_the_omni_model(donkey: Profile) -> None:
    """GIVEN the Donkey (mecanum, omni odometry model) in the warehouse WHEN driving for 30 s THEN the
    estimate stays within 0.1 m / 0.1 rad."""
    result = run_loop(load_layout("warehouse"), donkey, seconds=30.0, seed=2, people=0)
    assert result.mcl is not None and result.mcl.config.odom_model == "omni"
    localization = result.summary["localization"]
    assert result.summary["distance_m"] > 10.0
    assert localization["position_error_max_m"] < 0.1
    assert localization["yaw_error_max_rad"] < 0.1


def test_particle_count_and_beams_change_at_run_time(turtlebot3: Layout, waffle: Profile) -> None:
    """GIVEN a running filter with a listener WHEN max_particles is set to 3000 and later 500, and beams to
    20 THEN the next updates carry (and publish) that many particles and use at most that many beams;
    values outside pNav's [500, 3000] are refused and leave the filter as it was."""
    world = World(turtlebot3, waffle, seed=1, people=0)
    mcl = mcl_for(world, max_particles=500, beams=60, seed=1)
    mcl.initialise_gaussian(world.true_pose, 0.1, 0.05)
    published: list[tuple[float, int]] = []
    mcl.add_listener(lambda estimate, particles: published.append((estimate.x_m, particles.shape[0])))
    drive_with_mcl(world, mcl, 1.0)
    assert mcl.particles.shape == (500, 3)
    assert len(published) == mcl.updates and published[-1] == (mcl.estimate().x_m, 500)
    assert 50 < mcl.last_beams_used <= 60
    mcl.set_max_particles(3000)
    drive_with_mcl(world, mcl, 1.0)
    assert mcl.particles.shape == (3000, 3)
    assert published[-1][1] == 3000
    mcl.set_max_particles(500)
    mcl.set_beams(20)
    drive_with_mcl(world, mcl, 1.0)
    assert mcl.particles.shape == (500, 3) and mcl.max_particles == 500
    assert 10 < mcl.last_beams_used <= 20
    for bad in (499, 3001):
        with pytest.raises(PnavError, match=rf"max_particles = {bad} is out of range; use 500\.\.3000"):
            mcl.set_max_particles(bad)
        assert mcl.max_particles == 500
    with pytest.raises(PnavError, match="beams"):
        mcl.set_beams(0)


def test_same_seed_same_particles(turtlebot3: Layout, waffle: Profile) -> None:
    """GIVEN two identical worlds and filters with the same seed WHEN driven alike THEN the particle sets
    are identical; with another filter seed they differ."""

    def particles(filter_seed: int) -> np.ndarray:
        world = World(turtlebot3, waffle, seed=4)
        mcl = mcl_for(world, max_particles=500, beams=30, seed=filter_seed)
        mcl.initialise_gaussian(world.true_pose, 0.2, 0.1)
        drive_with_mcl(world, mcl, 2.0)
        return mcl.particles.copy()

    first = particles(8)
    np.testing.assert_array_equal(first, particles(8))
    assert not np.array_equal(first, particles(9))


def test_likelihood_field_values(turtlebot3: Layout) -> None:
    """GIVEN the likelihood field WHEN looking up an occupied cell, a point far outside the map and a free
    cell THEN they hold z_hit + z_rand/range_max, the capped far value, and something in between."""
    config = MclConfig(max_particles=500)
    mcl = MonteCarloLocalization(turtlebot3.grid, config)
    field = mcl.field
    grid = turtlebot3.grid
    row, column = (int(v[0]) for v in np.nonzero(grid.occupied))
    occupied_x = np.array([grid.origin_x_m + (column + 0.5) * grid.resolution_m])
    occupied_y = np.array([grid.origin_y_m + (row + 0.5) * grid.resolution_m])
    floor = config.z_rand / config.range_max_m
    assert field.lookup(occupied_x, occupied_y)[0] == pytest.approx(config.z_hit + floor)
    far = config.z_hit * math.exp(-(config.likelihood_max_dist_m**2) / (2 * config.sigma_hit_m**2)) + floor
    assert field.lookup(np.array([500.0]), np.array([500.0]))[0] == pytest.approx(far)
    free = field.lookup(np.array([-1.65]), np.array([-0.55]))[0]
    assert far < free < config.z_hit + floor


def test_filter_refuses_bad_use(turtlebot3: Layout, waffle: Profile) -> None:
    """GIVEN a filter without particles, or a bad configuration WHEN used THEN a PnavError says what to do."""
    world = World(turtlebot3, waffle, people=0)
    mcl = MonteCarloLocalization(turtlebot3.grid, MclConfig(max_particles=500))
    with pytest.raises(PnavError, match="initialise"):
        mcl.update(world.odometry.pose, world.scan())
    with pytest.raises(PnavError, match="odom_model"):
        MonteCarloLocalization(turtlebot3.grid, MclConfig(odom_model="legs"))
    with pytest.raises(PnavError, match="no free cell"):
        mcl.initialise_uniform((100.0, 100.0, 101.0, 101.0), (0.0, 1.0))


def test_the_profiles_amcl_alphas_reach_the_filter(donkey: Profile) -> None:
    """GIVEN Donkey's profile, one without an [amcl] table, and bad [amcl] tables WHEN a filter is made or
    the alphas read THEN Donkey's alphas are in the filter, Nav2's default 0.2 stands in for a missing table,
    and a wrong count, a value above 1 or an unknown key is one line naming [amcl] and the fix."""
    office = load_layout("office")
    mcl = mcl_for(World(office, donkey, people=0), max_particles=500, beams=30, seed=1)
    assert (
        mcl.config.alphas
        == tuple(donkey.section("amcl").get_float_list("alphas"))
        == (0.02, 0.02, 0.05, 0.02, 0.05)
    )
    raw = copy.deepcopy(dict(donkey.raw))
    del raw["amcl"]
    assert amcl_alphas(Profile(donkey.path, raw)) == (NAV2_DEFAULT_ALPHA,) * 5
    for table, problem in (
        ({"alphas": [0.1, 0.1]}, r"amcl\.alphas = \[0\.1, 0\.1\] is not five values in \[0, 1\]; give"),
        ({"alphas": [0.1, 0.1, 0.1, 0.1, 2.0]}, r"is not five values in \[0, 1\]"),
        ({"alphas": [0.1, 0.1, 0.1, 0.1, -0.1]}, r"amcl\.alphas\[4\] = -0\.1 is out of range"),
        ({"alpha": [0.1] * 5}, r"amcl\.alpha is not a known key; use only alphas"),
    ):
        raw["amcl"] = table
        with pytest.raises(PnavError, match=problem):
            amcl_alphas(Profile(donkey.path, raw))


def spin_and_strafe(profile: Profile, alphas: Alphas | None, seed: int) -> list[tuple[float, float]]:
    """Donkey in the office corridor, 500 particles and 30 beams (pNav's power-saving settings), turning at
    1 rad/s one way and then the other while strafing 0.15 m/s left and right and creeping forward, as its
    planner does behind a capped obstacle; per scan from 2 s on, the position error and the confidence."""
    world = World(load_layout("office"), profile, seed=seed, start_pose=(3.0, 1.3, 0.0))
    mcl = mcl_for(world, max_particles=500, beams=30, seed=seed)
    if alphas is not None:
        mcl.config = dataclasses.replace(mcl.config, alphas=alphas)
    mcl.initialise_gaussian(world.true_pose, 0.05, 0.03)
    steps_per_scan = round(1.0 / (world.lidar.rate_hz * world.step_s))
    history = []
    for scan in range(60):
        for _ in range(steps_per_scan):
            seconds = world.time_s
            strafe_m_s = -0.15 if seconds % 6.0 < 3.0 else 0.15
            turn_rad_s = 1.0 if seconds % 4.0 < 2.0 else -1.0
            world.set_wheel_speeds(world.kinematics.wheel_speeds(Twist(0.15, strafe_m_s, turn_rad_s)))
            world.step()
        mcl.update(world.odometry.pose, world.scan())
        estimate = mcl.estimate(world.odometry.pose)
        if scan >= 10:
            history.append((pose_error(estimate.pose, world.true_pose)[0], estimate.confidence))
    return history


@pytest.mark.parametrize("seed", [1, 2])
def test_donkeys_alphas_keep_the_cloud_tight_enough_for_power_saving(donkey: Profile, seed: int) -> None:
    """GIVEN Donkey turning on the spot while strafing (spin_and_strafe) WHEN MCL runs with the profile's
    alphas THEN the estimate stays within 5 cm and the confidence above the coordinator's
    confidence_min plus its hysteresis, so power saving may stay on; with Nav2's default 0.2 (a noise std of
    45 % of the motion, against a 2-sigma slip of 7 % and 11 % for this base) the same drive never reaches
    that confidence and strays at least twice as far."""
    thresholds = donkey.section("coordinator")
    enough = thresholds.get_float("confidence_min") + thresholds.get_float("confidence_hysteresis")
    tuned = spin_and_strafe(donkey, None, seed)
    assert max(error for error, _ in tuned) < 0.05
    assert min(confidence for _, confidence in tuned) > enough
    default = spin_and_strafe(donkey, (NAV2_DEFAULT_ALPHA,) * 5, seed)
    assert max(confidence for _, confidence in default) < enough
    assert max(error for error, _ in default) > 2 * max(error for error, _ in tuned)
