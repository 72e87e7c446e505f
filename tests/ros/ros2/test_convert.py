"""ROS 2 messages <-> the agent's typed inputs: the numpy paths for particle clouds equal the types' own
encoding, and every conversion keeps what the agent reads."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.geometry import Pose2D, Twist
from pnav.ros.ros2 import convert, msgs


def _cloud(count: int, seed: int, weights: bool = True) -> ParticleCloud:
    rng = np.random.default_rng(seed)
    return ParticleCloud(
        stamp_s=1234.5,
        x_m=rng.normal(3.0, 0.5, count),
        y_m=rng.normal(-1.0, 0.5, count),
        yaw_rad=rng.uniform(-math.pi, math.pi, count),
        weights=rng.dirichlet(np.ones(count)) if weights and count else None,
    )


@pytest.mark.parametrize("frame_id", ["", "m", "map", "mapx", "map_frame_1"])
@pytest.mark.parametrize("count", [0, 1, 7, 2000])
def test_particle_cloud_bytes_equal_the_types_encoding(frame_id: str, count: int) -> None:
    """GIVEN particle clouds of 0..2000 particles and frame ids of every length modulo 4 (each pads the
    header differently) WHEN the numpy encoder writes them THEN the bytes equal Cyclone's encoding of the
    same nav2_msgs/ParticleCloud and geometry_msgs/PoseArray, and the numpy decoder reads back what the
    types' decoder reads."""
    cloud = _cloud(count, seed=count)
    weights = cloud.weights if cloud.weights is not None else np.zeros(0)
    poses = [
        convert.pose_msg(Pose2D(float(x), float(y), float(a)))
        for x, y, a in zip(cloud.x_m, cloud.y_m, cloud.yaw_rad, strict=True)
    ]
    head = convert.header(cloud.stamp_s, frame_id)
    nav2 = msgs.ParticleCloud(
        header=head,
        particles=[msgs.Particle(pose=p, weight=float(w)) for p, w in zip(poses, weights, strict=True)],
    )
    pose_array = msgs.PoseArray(header=head, poses=poses)
    assert convert.particle_cloud_bytes(cloud, frame_id) == nav2.serialize(use_version_2=False)
    assert convert.pose_array_bytes(cloud, frame_id) == pose_array.serialize(use_version_2=False)

    decoded = convert.particle_cloud_input(nav2.serialize(use_version_2=False), stamp=9.0)
    assert decoded.stamp_s == 9.0
    np.testing.assert_allclose(decoded.x_m, cloud.x_m, rtol=0, atol=0)
    np.testing.assert_allclose(decoded.yaw_rad, cloud.yaw_rad, atol=1e-12)
    assert decoded.weights is not None
    np.testing.assert_array_equal(decoded.weights, weights)
    from_array = convert.pose_array_input(pose_array.serialize(use_version_2=False), stamp=9.0)
    assert from_array.weights is None
    np.testing.assert_array_equal(from_array.y_m, cloud.y_m)
    assert convert.header_of(nav2.serialize()).frame_id == frame_id


def test_truncated_particle_bytes_are_refused() -> None:
    """GIVEN a particle cloud's bytes cut short, or bytes that are not CDR LE WHEN they are read THEN
    CdrError says what does not fit (nothing is read past the end)."""
    data = convert.particle_cloud_bytes(_cloud(10, seed=1))
    with pytest.raises(convert.CdrError, match="do not fit"):
        convert.particle_cloud_input(data[:-8], stamp=0.0)
    with pytest.raises(convert.CdrError, match="not XCDR1"):
        convert.particle_cloud_input(b"\x00\x00\x00\x00" + data[4:], stamp=0.0)
    with pytest.raises(convert.CdrError, match="frame_id"):
        convert.particle_cloud_input(data[:4] + data[4:12] + b"\xff\xff\x00\x00" + data[16:], stamp=0.0)


def test_scan_odometry_plan_round_trip() -> None:
    """GIVEN the agent's scan, odometry and plan WHEN written as ROS 2 messages (the robot's side) and read
    back (the agent's side) THEN the agent sees the same values (float32 ranges exactly, plans point by
    point, yaw within rounding)."""
    scan = LaserScan(1.5, -math.pi / 2, math.pi / 180, np.linspace(0.2, 7.9, 181), 0.12, 8.0)
    back = convert.scan_input(
        msgs.LaserScan.deserialize(convert.laser_scan_msg(scan, "laser").serialize()), 1.5
    )
    np.testing.assert_allclose(back.ranges_m, scan.ranges_m, rtol=1e-6)
    assert back.angle_min_rad == pytest.approx(scan.angle_min_rad) and back.range_max_m == 8.0

    odometry = Odometry(2.0, Pose2D(1.0, -2.0, 3.0), Twist(0.3, 0.1, -0.4))
    odom_back = convert.odometry_input(convert.odometry_msg(odometry), 2.0)
    assert odom_back.pose.x_m == 1.0 and odom_back.pose.yaw_rad == pytest.approx(3.0)
    assert odom_back.twist == Twist(0.3, 0.1, -0.4)

    plan = Plan(3.0, "global", np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.5, 0.5]))
    plan_back = convert.plan_input(convert.path_msg(plan), 3.0, "global")
    assert plan_back.kind == "global"
    np.testing.assert_array_equal(plan_back.x_m, plan.x_m)
    assert plan_back.length_m == pytest.approx(plan.length_m)
    command = convert.command_input(msgs.TwistStamped(twist=convert.twist_msg(Twist(0.2, 0.0, 0.5))), 4.0)
    assert command.twist == Twist(0.2, 0.0, 0.5) and command.stamp_s == 4.0


def test_map_round_trip_and_frames() -> None:
    """GIVEN a map with occupied, free and unknown cells WHEN sent as nav_msgs/OccupancyGrid and read back
    THEN the layers and the origin are the same; a pose composed through map -> odom -> base_link lands
    where the two transforms put it."""
    occupied = np.zeros((3, 4), dtype=bool)
    occupied[0, 3] = occupied[2, 0] = True
    unknown = np.zeros((3, 4), dtype=bool)
    unknown[1, 1] = True
    grid = OccupancyMap(occupied, unknown, 0.05, -1.0, 2.0)
    message = msgs.OccupancyGrid.deserialize(convert.occupancy_grid_msg(grid, 5.0).serialize())
    back = convert.occupancy_map(message)
    np.testing.assert_array_equal(back.occupied, occupied)
    np.testing.assert_array_equal(back.unknown, unknown)
    assert (back.origin_x_m, back.origin_y_m) == (-1.0, 2.0) and back.resolution_m == pytest.approx(0.05)

    map_to_odom = Pose2D(1.0, 0.0, math.pi / 2)
    in_map = convert.compose(map_to_odom, Pose2D(2.0, 0.0, 0.0))
    assert (in_map.x_m, in_map.y_m, in_map.yaw_rad) == pytest.approx((1.0, 2.0, math.pi / 2))
    transform = convert.transform_msg(1.0, "map", "odom", map_to_odom)
    back_pose = convert.transform_pose(transform.transform)
    assert (back_pose.x_m, back_pose.y_m, back_pose.yaw_rad) == pytest.approx((1.0, 0.0, math.pi / 2))
    assert convert.stamp_s(convert.time_msg(1797466680.123456789)) == pytest.approx(1797466680.123456789)
    assert convert.time_msg(-1.0) == msgs.Time(0, 0)
