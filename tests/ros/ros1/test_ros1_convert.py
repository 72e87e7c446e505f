"""Conversions without a graph: amcl's PoseArray read straight off its bytes equals rospy's decoding run
through pnav's bag conversion; a truncated message is a one-line error; the robot side's messages convert
back to the values they were made from."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import pytest
from ros1_graph import ros1_missing

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan
from pnav.errors import PnavError
from pnav.geometry import Pose2D

pytestmark = pytest.mark.skipif(ros1_missing() is not None, reason=str(ros1_missing()))


def raw(message: Any) -> bytes:
    buffer = io.BytesIO()
    message.serialize(buffer)
    return buffer.getvalue()


def test_particles_read_off_the_bytes_equal_the_decoded_ones() -> None:
    """GIVEN a PoseArray of 500 random poses WHEN read with the numpy view and with rospy + bag_inputs THEN
    x, y and yaw are equal; WHEN a byte is missing THEN a PnavError naming the sizes."""
    from pnav.ros.ros1 import convert

    rng = np.random.default_rng(7)
    poses = [Pose2D(float(x), float(y), float(t)) for x, y, t in rng.uniform(-3, 3, size=(500, 3))]
    data = raw(convert.pose_array_msg(poses, 12.5, "map"))
    fast = convert.particle_cloud_of_raw(data, 1.0)
    slow = convert.to_typed(
        "particles", "geometry_msgs/PoseArray", convert.decode("geometry_msgs/PoseArray", data), 1.0
    )
    assert np.array_equal(fast.x_m, slow.x_m) and np.array_equal(fast.y_m, slow.y_m)  # type: ignore[union-attr]
    assert np.allclose(fast.yaw_rad, slow.yaw_rad, atol=1e-12)  # type: ignore[union-attr]
    assert convert.header_stamp_s(data) == pytest.approx(12.5)
    with pytest.raises(PnavError, match="of 500 poses has"):
        convert.particle_cloud_of_raw(data[:-1], 1.0)


def test_robot_side_messages_convert_back() -> None:
    """GIVEN a scan and a map made into ROS messages by the robot side's converters WHEN converted back THEN
    the ranges, angles and cells are the ones they were made from."""
    from pnav.ros.ros1 import convert

    scan = LaserScan(0.0, -1.0, 0.01, np.linspace(0.5, 2.0, 201), 0.1, 3.5)
    data = raw(convert.laser_scan_msg(scan, 3.0, "base_scan"))
    back = convert.to_typed(
        "scan", "sensor_msgs/LaserScan", convert.decode("sensor_msgs/LaserScan", data), 3.0
    )
    assert isinstance(back, LaserScan)
    assert np.allclose(back.ranges_m, scan.ranges_m, atol=1e-6) and back.angle_increment_rad == pytest.approx(
        0.01
    )
    occupied = np.zeros((4, 6), dtype=bool)
    occupied[1, 2] = True
    unknown = np.zeros_like(occupied)
    unknown[3, 5] = True
    grid = OccupancyMap(occupied, unknown, 0.05, -1.0, 2.0)
    message = convert.decode("nav_msgs/OccupancyGrid", raw(convert.occupancy_grid_msg(grid, 3.0)))
    again = convert.occupancy_map_of(message)
    assert np.array_equal(again.occupied, occupied) and np.array_equal(again.unknown, unknown)
    assert (again.origin_x_m, again.origin_y_m, again.resolution_m) == pytest.approx((-1.0, 2.0, 0.05))
