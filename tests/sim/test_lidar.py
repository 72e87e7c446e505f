"""The LiDAR: ray casts against known geometry, noise, range limits, and the numpy caster against Box2D."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from pnav.profile import Profile
from pnav_sim.world import World, load_layout
from pnav_sim.world.layouts import Layout, PersonSpec
from pnav_sim.world.lidar import cast_numpy, lidar_from_profile
from pnav_sim.world.loop import run_loop


def room_ranges(sensor_x: float, sensor_y: float, angles: np.ndarray, size_m: float = 4.0) -> np.ndarray:
    """Distance from a point inside the square [0, size]^2 to its boundary along each angle."""
    cos, sin = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(cos > 0, (size_m - sensor_x) / cos, np.where(cos < 0, -sensor_x / cos, np.inf))
        ty = np.where(sin > 0, (size_m - sensor_y) / sin, np.where(sin < 0, -sensor_y / sin, np.inf))
    return np.minimum(tx, ty)


def exact_lidar(profile_with: Callable[..., Profile], **lidar: object) -> Profile:
    return profile_with(
        "turtlebot_waffle", lidar={"range_noise_m": 0.0, "mount_x_m": 0.0, "range_max_m": 10.0, **lidar}
    )


def test_scan_of_a_square_room_is_exact(room: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN a noise-free LiDAR at a known pose in a 4 m square room WHEN it scans THEN every beam's range
    equals the analytic distance to the walls (numpy caster to 1e-9 m, Box2D's float32 geometry to 1e-4 m)."""
    world = World(room, exact_lidar(profile_with), start_pose=(1.3, 2.6, 0.4), people=0)
    scan = world.scan(noise=False)
    expected = room_ranges(1.3, 2.6, scan.angles_rad() + 0.4)
    assert scan.ranges_m.size == 360
    np.testing.assert_allclose(scan.ranges_m, expected, atol=1e-9)
    np.testing.assert_allclose(world.scan(noise=False, caster="box2d").ranges_m, expected, atol=1e-4)


def test_a_person_is_seen_at_distance_minus_radius(
    room: Layout, profile_with: Callable[..., Profile]
) -> None:
    """GIVEN a person of radius 0.25 m standing 1.2 m straight ahead WHEN scanning THEN the forward beam
    reads 0.95 m and beams well to the side still see the walls."""
    layout = Layout(
        room.name,
        room.grid,
        room.segments,
        (1.0, 2.0, 0.0),
        (),
        (PersonSpec(start=(2.2, 2.0)),),
        None,
        room.rects,
    )
    world = World(layout, exact_lidar(profile_with), people=1)
    scan = world.scan(noise=False)
    forward = int(np.argmin(np.abs(scan.angles_rad())))
    assert scan.ranges_m[forward] == pytest.approx(0.95, abs=1e-6)  # the person sits at float32 coordinates
    left = int(np.argmin(np.abs(scan.angles_rad() - math.pi / 2)))
    assert scan.ranges_m[left] == pytest.approx(2.0, abs=1e-9)
    box2d = world.scan(noise=False, caster="box2d")
    assert box2d.ranges_m[forward] == pytest.approx(0.95, abs=1e-4)


def test_range_limits_read_inf(room: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN a LiDAR whose range window is 1.0..1.5 m, 1.2 m from one wall of the room WHEN scanning THEN
    only beams whose true range lies in the window read finite, the others +inf."""
    world = World(
        room, exact_lidar(profile_with, range_min_m=1.0, range_max_m=1.5), start_pose=(1.2, 2.0, 0.0)
    )
    scan = world.scan(noise=False)
    truth = room_ranges(1.2, 2.0, scan.angles_rad())
    inside = (truth >= 1.0) & (truth <= 1.5)
    assert inside.any() and (~inside).any()
    assert np.all(np.isfinite(scan.ranges_m) == inside)
    np.testing.assert_allclose(scan.ranges_m[inside], truth[inside], atol=1e-9)


def test_noise_has_the_configured_spread_and_no_bias(
    room: Layout, profile_with: Callable[..., Profile]
) -> None:
    """GIVEN range noise 0.02 m WHEN taking 20 scans of 360 beams THEN the error has mean ~0 and standard
    deviation 0.02 m within 5 %, and the same seed repeats the same noise."""
    profile = exact_lidar(profile_with, range_noise_m=0.02)
    world = World(room, profile, seed=7)
    truth = room_ranges(2.0, 2.0, world.scan(noise=False).angles_rad())
    errors = np.concatenate([world.scan().ranges_m - truth for _ in range(20)])
    assert abs(errors.mean()) < 4 * 0.02 / math.sqrt(errors.size)
    assert errors.std() == pytest.approx(0.02, rel=0.05)
    again = World(room, profile, seed=7)
    np.testing.assert_array_equal(again.scan().ranges_m, World(room, profile, seed=7).scan().ranges_m)


def test_numpy_and_box2d_casters_agree_on_the_turtlebot3_map(waffle: Profile) -> None:
    """GIVEN the TurtleBot3 world with its people, at several poses along the loop WHEN casting 360 beams
    with both ray casters THEN the same beams return and their ranges agree within 1e-4 m (float32)."""
    layout = load_layout("turtlebot3")
    for x, y, yaw in [(-1.65, -0.55, 0.0), (0.0, -0.55, 1.0), (1.65, 0.0, 2.5), (-0.5, 0.55, -2.0)]:
        world = World(layout, waffle, start_pose=(x, y, yaw))
        world.step(50)
        fast = world.scan(noise=False).ranges_m
        reference = world.scan(noise=False, caster="box2d").ranges_m
        finite = np.isfinite(reference)
        assert finite.sum() > 300
        assert np.array_equal(np.isfinite(fast), finite)
        np.testing.assert_allclose(fast[finite], reference[finite], atol=1e-4)


def test_cast_numpy_handles_empty_worlds_and_origins_inside_circles() -> None:
    """GIVEN no geometry, or a sensor inside a circle WHEN casting THEN nothing reads +inf, inside reads 0."""
    angles = np.linspace(-math.pi, math.pi, 8, endpoint=False)
    empty = cast_numpy((0.0, 0.0), angles, np.zeros((0, 4)), np.zeros((0, 3)), 5.0)
    assert np.all(np.isinf(empty))
    inside = cast_numpy((0.0, 0.0), angles, np.zeros((0, 4)), np.array([[0.1, 0.0, 0.5]]), 5.0)
    assert np.all(inside == 0.0)


def test_lidar_profile_errors_name_the_key(profile_with: Callable[..., Profile]) -> None:
    """GIVEN a [lidar] table with a rate out of the RPLiDAR's 5..20 Hz, or an unknown key WHEN read THEN the
    error names the key and the allowed range."""
    with pytest.raises(Exception, match=r"lidar\.rate_hz.*\[5, 20\]"):
        lidar_from_profile(profile_with("turtlebot_waffle", lidar={"rate_hz": 40.0}))
    with pytest.raises(Exception, match=r"lidar\.colour"):
        lidar_from_profile(profile_with("turtlebot_waffle", lidar={"colour": "red"}))


@pytest.mark.parametrize("rate_hz", [5.0, 7.0, 12.5, 20.0])
def test_scans_come_at_the_configured_rate(rate_hz: float, profile_with: Callable[..., Profile]) -> None:
    """GIVEN a LiDAR rate anywhere in the RPLiDAR's 5..20 Hz (also rates that are no whole number of 10 ms
    world steps) WHEN the loop runs for 4 s THEN it scans 4 s x rate times, each scan no later than one
    world step after it was due, and the summary reports the rate and the count."""
    profile = profile_with("turtlebot_waffle", lidar={"rate_hz": rate_hz})
    result = run_loop(load_layout("turtlebot3"), profile, seconds=4.0, people=0, localize=False)
    times = np.array(result.scan_times_s)
    expected = round(4.0 * rate_hz)
    assert times.size == expected == len(result.trajectory)
    due = np.arange(1, expected + 1) / rate_hz
    assert np.all(times >= due - 1e-9)
    assert np.all(times - due < 0.01 + 1e-9)
    assert result.summary["lidar"] == {"rate_hz": rate_hz, "scans": expected}
    with pytest.raises(Exception, match=r"lidar\.rate_hz"):
        lidar_from_profile(profile_with("turtlebot_waffle", lidar={"rate_hz": 4.9}))
