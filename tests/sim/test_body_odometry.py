"""Robot bodies from the profile: kinematics, wheel slip, odometry drift, command timeout, camera."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from pnav.errors import PnavError
from pnav.profile import Profile
from pnav_sim.world import World
from pnav_sim.world.body import body_from_profile
from pnav_sim.world.kinematics import Twist
from pnav_sim.world.layouts import Layout, box_walls, from_rects

NO_SLIP = {"slip_mean": 0.0, "slip_std": 0.0, "yaw_slip_mean": 0.0, "yaw_slip_std": 0.0}


@pytest.fixture
def hall() -> Layout:
    """A 30 m x 30 m empty hall: room to drive straight without touching anything."""
    return from_rects("hall", box_walls(0.0, 0.0, 30.0, 30.0), start_pose=(2.0, 15.0, 0.0))


@pytest.mark.parametrize("name", ["turtlebot_waffle", "donkey"])
def test_inverse_then_forward_kinematics_round_trip(name: str, profile_with: Callable[..., Profile]) -> None:
    """GIVEN a body twist within the wheel limits WHEN turned into wheel speeds and back THEN it is unchanged
    (the lateral part only for the mecanum body)."""
    kinematics = body_from_profile(profile_with(name)).kinematics
    lateral = 0.05 if kinematics.kind == "mecanum" else 0.0
    twist = Twist(0.1, lateral, 0.3)
    back = kinematics.twist(kinematics.wheel_speeds(twist))
    assert back.linear_x_m_s == pytest.approx(0.1)
    assert back.linear_y_m_s == pytest.approx(lateral, abs=1e-12)
    assert back.angular_z_rad_s == pytest.approx(0.3)


def test_wheel_limit_scales_all_wheels_together(waffle: Profile) -> None:
    """GIVEN a twist far beyond the wheel limit WHEN turned into wheel speeds THEN the fastest wheel is at the
    limit and the ratio of the wheels (the direction of motion) is kept."""
    kinematics = body_from_profile(waffle).kinematics
    speeds = kinematics.wheel_speeds(Twist(5.0, 0.0, 5.0))
    assert max(abs(s) for s in speeds) == pytest.approx(kinematics.max_wheel_rad_s)
    unscaled = kinematics.wheel_rad_s(kinematics.motors.twist_to_motor_rpm(Twist(5.0, 0.0, 5.0)))
    assert speeds[0] / speeds[1] == pytest.approx(unscaled[0] / unscaled[1])


def test_odometry_is_exact_without_slip(hall: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN a differential body without slip WHEN it drives an arc for 10 s THEN odometry (in the start
    frame) and the ground truth agree within a millimetre and a milliradian."""
    world = World(hall, profile_with("turtlebot_waffle", body=NO_SLIP), people=0)
    for _ in range(100):
        world.set_wheel_speeds([4.0, 5.0])
        world.step(10)
    x, y, yaw = world.true_pose
    ox, oy, oyaw = world.odometry.pose
    start_x, start_y, _ = hall.start_pose
    assert math.hypot(x - start_x - ox, y - start_y - oy) < 1e-3
    assert abs(yaw - oyaw) < 1e-3
    assert world.odometry.distance_m > 1.0


def test_odometry_over_reports_distance_by_the_slip_mean(
    hall: Layout, profile_with: Callable[..., Profile]
) -> None:
    """GIVEN slip N(0.05, 0.02) per step WHEN driving straight for 20 s THEN the true distance is odometry's
    times (1 - 0.05) within 4 standard errors of the per-step draws, and yaw stays unchanged."""
    body = {**NO_SLIP, "slip_mean": 0.05, "slip_std": 0.02}
    world = World(hall, profile_with("donkey", body=body), seed=3, people=0)
    steps = 2000
    for _ in range(steps // 10):
        world.set_wheel_speeds([8.0] * 4)
        world.step(10)
    ratio = world.true_distance_m / world.odometry.distance_m
    standard_error = 0.02 / math.sqrt(steps)
    assert ratio == pytest.approx(1.0 - 0.05, abs=4 * standard_error)
    assert abs(world.true_pose[2]) < 1e-6


def test_yaw_slip_makes_the_robot_turn_less_than_odometry_says(
    hall: Layout, profile_with: Callable[..., Profile]
) -> None:
    """GIVEN yaw slip 0.1 and no linear slip WHEN spinning in place for 5 s THEN the true rotation is 0.9 of
    the odometry's (unwrapped), the drift the configured model predicts."""
    world = World(hall, profile_with("turtlebot_waffle", body={**NO_SLIP, "yaw_slip_mean": 0.1}), people=0)
    true_turn = odom_turn = 0.0
    last_true, last_odom = world.true_pose[2], world.odometry.yaw_rad
    for _ in range(500):
        world.set_wheel_speeds([-3.0, 3.0])
        world.step()
        true_turn += (world.true_pose[2] - last_true + math.pi) % (2 * math.pi) - math.pi
        odom_turn += (world.odometry.yaw_rad - last_odom + math.pi) % (2 * math.pi) - math.pi
        last_true, last_odom = world.true_pose[2], world.odometry.yaw_rad
    assert odom_turn > math.pi
    assert true_turn / odom_turn == pytest.approx(0.9, rel=1e-3)


def test_per_step_slip_has_the_configured_spread(hall: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN slip N(0.1, 0.02) for translation and N(0.1, 0.03) for rotation WHEN the Donkey drives straight
    for 1000 steps and then spins for 1000 THEN the per-step ratio of true to odometry motion has mean 0.9
    (within 4 standard errors) and the configured standard deviations within 10 %: the random part of the
    drift model, not only its bias."""
    body = {"slip_mean": 0.1, "slip_std": 0.02, "yaw_slip_mean": 0.1, "yaw_slip_std": 0.03}
    world = World(hall, profile_with("donkey", body=body), seed=8, people=0)
    forward, spin = [8.0] * 4, world.kinematics.wheel_speeds(Twist(0.0, 0.0, 1.0))
    for speeds, std in ((forward, 0.02), (spin, 0.03)):
        ratios = []
        for _ in range(1000):
            before, odom_before = world.true_pose, world.odometry.pose
            world.set_wheel_speeds(speeds)
            world.step()
            after, odom_after = world.true_pose, world.odometry.pose
            if speeds is forward:
                true_m = math.hypot(after[0] - before[0], after[1] - before[1])
                ratios.append(
                    true_m / math.hypot(odom_after[0] - odom_before[0], odom_after[1] - odom_before[1])
                )
            else:
                true_rad = (after[2] - before[2] + math.pi) % (2 * math.pi) - math.pi
                odom_rad = (odom_after[2] - odom_before[2] + math.pi) % (2 * math.pi) - math.pi
                ratios.append(true_rad / odom_rad)
        values = np.array(ratios)
        assert values.mean() == pytest.approx(0.9, abs=4 * std / math.sqrt(values.size))
        assert values.std() == pytest.approx(std, rel=0.1)


def test_mecanum_body_moves_sideways(hall: Layout, profile_with: Callable[..., Profile]) -> None:
    """GIVEN the Donkey's mecanum body WHEN the wheels are set for a pure left translation THEN it moves
    along +y without turning or moving forward."""
    world = World(hall, profile_with("donkey", body=NO_SLIP), people=0)
    speeds = world.kinematics.wheel_speeds(Twist(0.0, 0.3, 0.0))
    for _ in range(10):
        world.set_wheel_speeds(speeds)
        world.step(10)
    x, y, yaw = world.true_pose
    assert y - 15.0 == pytest.approx(0.3, abs=1e-3)
    assert abs(x - 2.0) < 1e-4 and abs(yaw) < 1e-6


def test_wheels_stop_when_commands_stop(hall: Layout, waffle: Profile) -> None:
    """GIVEN a moving robot WHEN no wheel command arrives for longer than the command timeout THEN the
    wheels return to zero (the safe state) and the robot stands still; a new command moves it again."""
    world = World(hall, waffle, people=0, command_timeout_s=0.3)
    world.set_wheel_speeds([5.0, 5.0])
    world.step(20)
    assert world.wheel_rad_s == [5.0, 5.0]
    world.step(20)
    assert world.wheel_rad_s == [0.0, 0.0]
    parked = world.true_pose
    world.step(100)
    assert world.true_pose == parked
    world.set_motor_rpm([30.0, 30.0])
    assert world.wheel_rad_s == pytest.approx([math.pi, math.pi])


def test_bad_wheel_commands_are_refused(hall: Layout, waffle: Profile) -> None:
    """GIVEN a differential body WHEN given four wheel speeds or a NaN THEN a PnavError says what to give."""
    world = World(hall, waffle, people=0)
    with pytest.raises(PnavError, match="give 2"):
        world.set_wheel_speeds([1.0, 1.0, 1.0, 1.0])
    with pytest.raises(PnavError, match="finite"):
        world.set_wheel_speeds([float("nan"), 1.0])


def test_walls_stop_the_body_and_odometry_keeps_counting(profile_with: Callable[..., Profile]) -> None:
    """GIVEN a robot driving into a wall WHEN its wheels keep turning THEN the body stops at the wall (contact
    reported) while odometry runs on: the drift of a robot pushing a wall."""
    layout = from_rects("box", box_walls(0.0, 0.0, 2.0, 2.0), start_pose=(1.0, 1.0, 0.0))
    world = World(layout, profile_with("turtlebot_waffle", body=NO_SLIP), people=0)
    for _ in range(200):
        world.set_wheel_speeds([6.0, 6.0])
        world.step(10)
    assert world.true_pose[0] < 2.0 - 0.13
    assert world.wall_contact_steps > 0 and world.person_contact_steps == 0
    assert world.odometry.x_m > 2.0


def test_camera_intrinsics_and_frustum(waffle: Profile, hall: Layout) -> None:
    """GIVEN the profile's camera (640 x 480, fx = fy = 460 px, 4 m range, mounted ahead of the centre) WHEN
    asked for its field of view and frustum at a pose THEN FOV = 2 atan(w / 2 fx) and the frustum's edges
    lie at +-FOV/2 from the heading, reaching 4 m along it."""
    world = World(hall, waffle, start_pose=(5.0, 5.0, math.pi / 2), people=0)
    camera = world.camera
    assert camera.fov_horizontal_rad == pytest.approx(2 * math.atan(640 / 920))
    assert camera.fov_vertical_rad == pytest.approx(2 * math.atan(480 / 920))
    assert camera.intrinsics()[0][2] == 320.0
    apex, right, left = world.camera_frustum()
    assert apex == pytest.approx((5.0, 5.0 + camera.mount_x_m))
    for corner, sign in ((right, -1), (left, 1)):
        angle = math.atan2(corner[1] - apex[1], corner[0] - apex[0])
        assert angle == pytest.approx(math.pi / 2 + sign * camera.fov_horizontal_rad / 2)
        assert corner[1] - apex[1] == pytest.approx(4.0)
    assert np.isfinite(np.array(world.camera_pose())).all()
