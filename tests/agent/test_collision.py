"""Collision predictor: ttc_s and ttc_window_s against hand-worked cases, a time-stepped reference, a
brute-force search of the dynamic window, and the profile."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pnav.agent.collision import (
    CollisionConfig,
    CollisionPredictor,
    scan_points,
    time_to_collision_s,
    window_time_to_collision_s,
)
from pnav.agent.types import LaserScan
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.profile import ProfileError, load_profile

STEP_S = 0.001


def stepped_ttc_s(points: np.ndarray, twist: Twist, radius_m: float, horizon_s: float) -> float:
    """Reference: the robot's pose integrated in 1 ms steps (Pose2D.advanced); the first step at which a point
    is within the radius. Late by at most one step."""
    pose = Pose2D()
    centres = []
    for _ in range(round(horizon_s / STEP_S)):
        pose = pose.advanced(twist, STEP_S)
        centres.append((pose.x_m, pose.y_m))
    path = np.array(centres)
    gap = np.hypot(path[:, None, 0] - points[None, :, 0], path[:, None, 1] - points[None, :, 1]).min(axis=1)
    hits = np.nonzero(gap <= radius_m)[0]
    return math.inf if hits.size == 0 else (hits[0] + 1) * STEP_S


def test_straight_at_a_point_hand_worked() -> None:
    """GIVEN a point 2 m ahead, a 0.5 m robot at 1 m/s
    WHEN the TTC is computed
    THEN the robot's edge reaches it after (2 - 0.5) / 1 = 1.5 s."""
    assert time_to_collision_s(np.array([[2.0, 0.0]]), Twist(1.0, 0.0, 0.0), 0.5, 10.0) == pytest.approx(1.5)


def test_point_passed_at_a_distance_is_never_hit() -> None:
    """GIVEN a point 1 m to the side of a straight path, robot radius 0.5 m
    WHEN the robot drives straight
    THEN it never touches the point: infinity."""
    assert time_to_collision_s(np.array([[2.0, 1.0]]), Twist(1.0, 0.0, 0.0), 0.5, 10.0) == math.inf


def test_point_beside_the_path_is_grazed_hand_worked() -> None:
    """GIVEN a point 3 m ahead and 0.3 m to the left, radius 0.5 m, 0.5 m/s straight
    WHEN the TTC is computed
    THEN contact is where the centre is sqrt(0.5^2 - 0.3^2) = 0.4 m short of it: (3 - 0.4) / 0.5 = 5.2 s."""
    ttc = time_to_collision_s(np.array([[3.0, 0.3]]), Twist(0.5, 0.0, 0.0), 0.5, 10.0)
    assert ttc == pytest.approx(5.2)


def test_mecanum_sideways_hand_worked() -> None:
    """GIVEN a point 2 m to the left and a mecanum robot moving left at 0.5 m/s (v_y)
    WHEN the TTC is computed
    THEN (2 - 0.4) / 0.5 = 3.2 s; driving forward instead never hits it."""
    point = np.array([[0.0, 2.0]])
    assert time_to_collision_s(point, Twist(0.0, 0.5, 0.0), 0.4, 10.0) == pytest.approx(3.2)
    assert time_to_collision_s(point, Twist(0.5, 0.0, 0.0), 0.4, 10.0) == math.inf


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_arc_hand_worked(sign: float) -> None:
    """GIVEN v = 1 m/s, w = +-1 rad/s (centre on a 1 m circle about (0, +-1)), a point on that circle a
    quarter turn ahead, robot radius 0.1 m
    WHEN the TTC is computed
    THEN contact is when the chord to the point is 0.1 m: t = pi/2 - 2 asin(0.1 / 2)."""
    point = np.array([[1.0, sign * 1.0]])
    ttc = time_to_collision_s(point, Twist(1.0, 0.0, sign * 1.0), 0.1, 10.0)
    assert ttc == pytest.approx(math.pi / 2 - 2 * math.asin(0.05), abs=1e-12)


def test_arc_with_lateral_velocity_hand_worked() -> None:
    """GIVEN a mecanum twist v_y = 1 m/s, w = 1 rad/s: the centre circles (-1, 0) with radius 1, starting
    sideways to the left; a point at (-1, 1) is a quarter turn ahead
    WHEN the TTC is computed with radius 0.1 m
    THEN the same chord rule gives pi/2 - 2 asin(0.05)."""
    ttc = time_to_collision_s(np.array([[-1.0, 1.0]]), Twist(0.0, 1.0, 1.0), 0.1, 10.0)
    assert ttc == pytest.approx(math.pi / 2 - 2 * math.asin(0.05), abs=1e-12)


def test_inside_now_is_zero_and_spinning_in_place_is_infinite() -> None:
    """GIVEN a point within the footprint, and separately a robot turning on the spot
    WHEN the TTC is computed
    THEN 0 for the first; infinity for the second (the circle sweeps nothing new)."""
    assert time_to_collision_s(np.array([[0.3, 0.0]]), Twist(1.0, 0.0, 0.0), 0.4, 10.0) == 0.0
    assert time_to_collision_s(np.array([[1.0, 0.0]]), Twist(0.0, 0.0, 1.0), 0.4, 10.0) == math.inf


def test_beyond_the_horizon_is_infinite() -> None:
    """GIVEN a point 20 m ahead at 1 m/s and a 10 s horizon
    WHEN the TTC is computed
    THEN it is infinite; with a 30 s horizon it is 19.6 s."""
    point = np.array([[20.0, 0.0]])
    assert time_to_collision_s(point, Twist(1.0, 0.0, 0.0), 0.4, 10.0) == math.inf
    assert time_to_collision_s(point, Twist(1.0, 0.0, 0.0), 0.4, 30.0) == pytest.approx(19.6)


def test_tiny_yaw_rate_matches_straight_line() -> None:
    """GIVEN the straight case and the same with w = 1e-9 rad/s (a radius of 700,000 km: the path bends by
    0.5 v w t^2 ~ 2e-8 m before contact)
    WHEN the TTC is computed
    THEN the arc formula agrees with the straight one to 0.1 us (no cancellation at a huge radius)."""
    point = np.array([[5.0, 0.2]])
    straight = time_to_collision_s(point, Twist(0.7, 0.0, 0.0), 0.3, 10.0)
    arc = time_to_collision_s(point, Twist(0.7, 0.0, 1e-9), 0.3, 10.0)
    assert arc == pytest.approx(straight, abs=1e-7)


def test_non_finite_twist_is_refused() -> None:
    """GIVEN a NaN velocity
    WHEN the TTC is asked for
    THEN a PnavError names the twist."""
    with pytest.raises(PnavError, match="not finite"):
        time_to_collision_s(np.array([[1.0, 0.0]]), Twist(math.nan, 0.0, 0.0), 0.3, 10.0)
    with pytest.raises(PnavError, match="not finite"):
        window_time_to_collision_s(np.array([[1.0, 0.0]]), Twist(0.0, math.inf, 0.0), 0.3, 10.0, 1.0, 1.0)


# points outside a 0.3 m footprint, 0.301 to 4.5 m away in any direction
points_strategy = st.lists(
    st.tuples(st.floats(0.301, 4.5), st.floats(-math.pi, math.pi)), min_size=1, max_size=12
).map(lambda polar: np.array([(r * math.cos(a), r * math.sin(a)) for r, a in polar], dtype=np.float64))
twist_strategy = st.builds(Twist, st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0))


def centre_at(twist: Twist, t_s: float) -> tuple[float, float]:
    pose = Pose2D()
    for _ in range(200):
        pose = pose.advanced(twist, t_s / 200)
    return pose.x_m, pose.y_m


@st.composite
def scene(draw: st.DrawFn) -> tuple[np.ndarray, Twist]:
    """A twist and points near its path (some hit, some graze, some miss) plus clutter, none inside."""
    twist = draw(twist_strategy)
    points = []
    for _ in range(draw(st.integers(1, 4))):
        x_m, y_m = centre_at(twist, draw(st.floats(0.1, 2.9)))
        offset_m, angle = draw(st.floats(0.0, 0.6)), draw(st.floats(-math.pi, math.pi))
        points.append((x_m + offset_m * math.cos(angle), y_m + offset_m * math.sin(angle)))
    points.extend(draw(st.lists(st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)), max_size=6)))
    array = np.array(points, dtype=np.float64)
    return array[np.hypot(array[:, 0], array[:, 1]) > 0.31], twist


@given(case=scene())
def test_matches_time_stepped_reference(case: tuple[np.ndarray, Twist]) -> None:
    """GIVEN points near the path of a random body twist (mecanum v_y included)
    WHEN the closed form and a 1 ms time-stepped simulation are compared
    THEN the closed form is never later, and at most one step earlier unless the first contact was a
    graze shorter than a step (which the stepped reference steps over)."""
    points, twist = case
    radius_m, horizon_s = 0.3, 3.0
    if points.shape[0] == 0:
        return
    exact = time_to_collision_s(points, twist, radius_m, horizon_s)
    stepped = stepped_ttc_s(points, twist, radius_m, horizon_s)
    assert exact > 0.0  # no point starts inside
    assert exact <= stepped + 1e-9  # the reference never finds a contact the closed form missed
    if stepped - exact > STEP_S + 1e-9:
        # the reference stepped over the first contact: it must have lasted less than a step
        assert _gap_m(points, twist, exact + STEP_S) > radius_m or exact > horizon_s - STEP_S


def _gap_m(points: np.ndarray, twist: Twist, t_s: float) -> float:
    """The distance from the robot's centre at t_s (integrated in 2000 steps) to the nearest point."""
    pose = Pose2D()
    for _ in range(2000):
        pose = pose.advanced(twist, t_s / 2000)
    return float(np.hypot(points[:, 0] - pose.x_m, points[:, 1] - pose.y_m).min())


@given(
    distance_m=st.floats(1.0, 6.0),
    lateral_m=st.floats(-0.25, 0.25),
    twist=st.builds(Twist, st.floats(0.1, 1.0), st.just(0.0), st.floats(-0.05, 0.05)),
    advance_s=st.floats(0.05, 0.5),
)
def test_ttc_decreases_by_the_time_driven_at_an_obstacle(
    distance_m: float, lateral_m: float, twist: Twist, advance_s: float
) -> None:
    """GIVEN an obstacle ahead and a robot driving at it with a constant twist
    WHEN the robot has driven advance_s along its path (the obstacle seen from its new pose)
    THEN the TTC is smaller by exactly advance_s."""
    radius_m, horizon_s = 0.3, 60.0
    obstacle = np.array([[distance_m, lateral_m]])
    before = time_to_collision_s(obstacle, twist, radius_m, horizon_s)
    if not advance_s < before < math.inf:
        return  # the path misses it, or reaches it sooner
    pose = Pose2D()
    for _ in range(1000):
        pose = pose.advanced(twist, advance_s / 1000)
    cos_yaw, sin_yaw = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    dx, dy = obstacle[0, 0] - pose.x_m, obstacle[0, 1] - pose.y_m
    moved = np.array([[cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy]])
    after = time_to_collision_s(moved, twist, radius_m, horizon_s)
    assert after < before
    assert after == pytest.approx(before - advance_s, abs=1e-6)


def test_window_straight_ahead_is_the_papers_fd_over_vmax() -> None:
    """GIVEN one point 3 m straight ahead, radius 0.5 m, V_max 0.5 m/s, W_max 1 rad/s
    WHEN ttc_window_s is computed
    THEN it is f_d / V_max = (3 - 0.5) / 0.5 = 5 s (no arc reaches it sooner)."""
    ttc = window_time_to_collision_s(np.array([[3.0, 0.0]]), Twist(), 0.5, 10.0, 0.5, 1.0)
    assert ttc == pytest.approx(5.0, abs=1e-9)


def test_window_where_the_yaw_limit_binds_hand_worked() -> None:
    """GIVEN a point 2 m to the left (reached only by a half circle of radius 1, curvature 1), a tiny
    footprint, V_max 1 m/s and W_max 0.5 rad/s (so that arc is driven at 0.5 m/s at most)
    WHEN ttc_window_s is computed
    THEN it is the arc length pi over 0.5 m/s: 2 pi s, less the footprint's head start (a few ms)."""
    ttc = window_time_to_collision_s(np.array([[0.0, 2.0]]), Twist(), 0.001, 10.0, 1.0, 0.5)
    assert 2 * math.pi - 0.01 < ttc < 2 * math.pi


def test_window_behind_a_differential_robot_is_never_reached_forward() -> None:
    """GIVEN a single point straight behind the robot
    WHEN ttc_window_s is computed for forward commands (0 <= v)
    THEN no arc of the window reaches it within the horizon: infinity."""
    assert window_time_to_collision_s(np.array([[-1.0, 0.0]]), Twist(), 0.2, 10.0, 0.5, 1.0) == math.inf


def test_window_follows_the_direction_of_travel() -> None:
    """GIVEN a mecanum robot moving left and a point 2 m to its left
    WHEN ttc_window_s is computed
    THEN the window is taken about the direction of travel: (2 - 0.4) / V_max."""
    ttc = window_time_to_collision_s(np.array([[0.0, 2.0]]), Twist(0.0, 0.3, 0.0), 0.4, 10.0, 0.8, 1.0)
    assert ttc == pytest.approx(1.6 / 0.8, abs=1e-9)


def boundary_commands(v_max: float, w_max: float, count: int) -> list[tuple[float, float]]:
    """The window's edge: v = V_max with w across, and |w| = W_max with v across. For every curvature the
    fastest admissible command lies there, so the least TTC over the window is the least over these."""
    across_w = [(v_max, w) for w in np.linspace(-w_max, w_max, count)]
    across_v = [(v, sign * w_max) for v in np.linspace(0.0, v_max, count)[1:] for sign in (-1.0, 1.0)]
    return across_w + across_v


@settings(max_examples=25)
@given(points=points_strategy, heading=st.floats(-math.pi, math.pi))
def test_window_matches_a_brute_force_search_of_the_window(points: np.ndarray, heading: float) -> None:
    """GIVEN random points and a direction of travel
    WHEN ttc_window_s is compared with the least ttc_s over 3,000 commands on the window's edge
    THEN it is never later than that by more than 0.1 ms (its own search's precision: it searches the
    continuum) and never earlier by more than 5 ms (the commands' spacing)."""
    radius_m, horizon_s, v_max, w_max = 0.3, 10.0, 0.6, 1.2
    window = window_time_to_collision_s(
        points, Twist(math.cos(heading), math.sin(heading), 0.0), radius_m, horizon_s, v_max, w_max
    )
    searched = math.inf
    for v, w in boundary_commands(v_max, w_max, 1001):
        twist = Twist(v * math.cos(heading), v * math.sin(heading), w)
        searched = min(searched, time_to_collision_s(points, twist, radius_m, horizon_s))
    if math.isinf(searched):
        assert math.isinf(window) or window > horizon_s - 0.005
    else:
        assert window <= searched + 1e-4
        assert searched - window <= 0.005


@given(
    points=points_strategy, twist=st.builds(Twist, st.floats(0.0, 0.6), st.just(0.0), st.floats(-1.2, 1.2))
)
def test_window_is_never_later_than_the_current_command(points: np.ndarray, twist: Twist) -> None:
    """GIVEN a twist inside the window (forward, within V_max and W_max)
    WHEN both figures are computed
    THEN the worst case over the window comes no later than the current command's TTC (to its 0.1 ms)."""
    window = window_time_to_collision_s(points, twist, 0.3, 10.0, 0.6, 1.2)
    assert window <= time_to_collision_s(points, twist, 0.3, 10.0) + 1e-4


def test_scan_points_use_the_mount_and_drop_beams_without_return() -> None:
    """GIVEN a 4-beam scan (0, 90, 180, 270 degrees) with one beam out of range and one NaN, LiDAR 0.1 m
    ahead of the centre
    WHEN its points are taken in the robot frame
    THEN two points remain, shifted by the mount."""
    scan = LaserScan(0.0, 0.0, math.pi / 2, np.array([1.0, 30.0, 2.0, math.nan]), 0.1, 25.0)
    points = scan_points(scan, 0.1)
    assert points == pytest.approx(np.array([[1.1, 0.0], [-1.9, 0.0]]), abs=1e-12)


def test_scan_with_non_finite_angles_is_refused() -> None:
    """GIVEN a scan whose angle increment is NaN (every point would be NaN)
    WHEN its points are asked for
    THEN a PnavError names the angles instead of a TTC computed from NaN."""
    scan = LaserScan(0.0, 0.0, math.nan, np.array([1.0, 2.0]), 0.1, 25.0)
    with pytest.raises(PnavError, match="scan angles"):
        scan_points(scan, 0.0)


def test_predictor_from_the_shipped_profiles() -> None:
    """GIVEN the shipped profiles
    WHEN the predictor's configuration is read
    THEN it has the footprint, the LiDAR mount, the 10 s horizon and the drives' own limits (Donkey:
    3200 rpm / 40 * 2 pi / 60 * 0.076 m = 0.637 m/s, / (0.25 + 0.25) m = 1.27 rad/s)."""
    donkey = CollisionConfig.from_profile(load_profile("donkey"))
    assert donkey.footprint_radius_m == 0.40 and donkey.lidar_mount_x_m == 0.1 and donkey.horizon_s == 10.0
    assert donkey.max_linear_m_s == pytest.approx(3200 / 40 * 2 * math.pi / 60 * 0.076)
    assert donkey.max_angular_rad_s == pytest.approx(donkey.max_linear_m_s / 0.5)
    waffle = CollisionConfig.from_profile(load_profile("turtlebot_waffle"))
    assert waffle.footprint_radius_m == 0.22 and waffle.lidar_mount_x_m == -0.064
    assert waffle.max_angular_rad_s == pytest.approx(waffle.max_linear_m_s / 0.144)


def test_unknown_collision_key_is_refused(tmp_path: Path) -> None:
    """GIVEN a profile whose [collision] has a misspelt key
    WHEN the configuration is read
    THEN a ProfileError names the key."""
    source = load_profile("donkey").path.read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(source.replace("ttc_horizon_s = 10.0", "ttc_horizon_s = 10.0\nttc_horizon = 5.0"))
    with pytest.raises(ProfileError, match=r"collision\.ttc_horizon "):
        CollisionConfig.from_profile(load_profile(bad))


def test_predictor_update_on_a_scan() -> None:
    """GIVEN the Donkey, a 720-beam scan of a wall 3 m ahead (x = 3 m in the LiDAR's frame) and 0.5 m/s
    WHEN the predictor runs
    THEN ttc_s = (3 + 0.1 - 0.4) / 0.5 = 5.4 s and ttc_window_s = 2.7 m / V_max."""
    config = CollisionConfig.from_profile(load_profile("donkey"))
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        ranges = np.where(np.cos(angles) > 0.05, 3.0 / np.cos(angles), math.inf)
    scan = LaserScan(12.5, -math.pi, 2 * math.pi / 720, ranges, 0.2, 25.0)
    estimate = CollisionPredictor(config).update(scan, Twist(0.5, 0.0, 0.0))
    assert estimate.stamp_s == 12.5
    assert estimate.ttc_s == pytest.approx(5.4)
    assert estimate.ttc_window_s == pytest.approx(2.7 / config.max_linear_m_s)
    assert (estimate.path_ttc_s, estimate.path_speed_m_s) == (estimate.ttc_s, 0.5)


def test_at_rest_the_way_is_straight_ahead_at_vmax() -> None:
    """GIVEN the same wall 3 m ahead and the robot at rest, or spinning in place
    WHEN the predictor runs
    THEN ttc_s is infinite (it goes nowhere), and the TTC on its way is that of driving straight ahead at
    V_max: 2.7 m / V_max, taken at V_max (the velocity cap's distance once it starts)."""
    config = CollisionConfig.from_profile(load_profile("donkey"))
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    with np.errstate(divide="ignore"):
        ranges = np.where(np.cos(angles) > 0.05, 3.0 / np.cos(angles), math.inf)
    scan = LaserScan(12.5, -math.pi, 2 * math.pi / 720, ranges, 0.2, 25.0)
    for twist in (Twist(), Twist(0.0, 0.0, 0.8)):
        estimate = CollisionPredictor(config).update(scan, twist)
        assert estimate.ttc_s == math.inf
        assert estimate.path_ttc_s == pytest.approx(2.7 / config.max_linear_m_s)
        assert estimate.path_speed_m_s == config.max_linear_m_s
