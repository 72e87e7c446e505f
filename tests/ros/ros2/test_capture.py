"""An MCAP written from live DDS traffic opens with rosbags' AnyReader (a reader no one here wrote), every
message decodes with its ROS 2 type, and the map published before the capture began is in it."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from ros2_peers import Nav2Peer
from rosbags.highlevel import AnyReader

from pnav.errors import PnavError
from pnav.ros.ros2.capture import Ros2Capture
from pnav.ros.ros2.dds import DdsConfig, Participant

WAIT_S = 30.0
EXPECTED = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/particle_cloud": "nav2_msgs/msg/ParticleCloud",
    "/particlecloud": "geometry_msgs/msg/PoseArray",
    "/plan": "nav_msgs/msg/Path",
    "/local_plan": "nav_msgs/msg/Path",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/map": "nav_msgs/msg/OccupancyGrid",
}


@pytest.fixture
def peer(dds_env: dict[str, str]) -> Iterator[Nav2Peer]:
    process = Nav2Peer(dds_env)
    yield process
    process.stop()


def test_live_traffic_to_mcap_opens_with_anyreader(
    peer: Nav2Peer, dds_config: DdsConfig, tmp_path: Path
) -> None:
    """GIVEN a Nav2 robot publishing on the bus (its map sent before the capture started) WHEN the capture
    records every ROS topic it finds until each has messages THEN AnyReader opens the bag, lists the
    topics with their ROS 2 types, and deserializes every message with the bag's own definitions."""
    participant = Participant(dds_config)
    path = tmp_path / "live"
    try:
        with Ros2Capture(participant, path) as capture:
            deadline = time.monotonic() + WAIT_S
            while time.monotonic() < deadline:
                capture.poll()
                if (
                    set(EXPECTED) <= set(capture.counts)
                    and all(capture.counts[topic] >= 3 for topic in EXPECTED if topic != "/map")
                    and capture.counts["/map"] == 1
                ):
                    break
                time.sleep(0.01)
            counts = dict(capture.counts)
    finally:
        participant.close()
    assert counts.get("/map") == 1, counts
    with AnyReader([path]) as reader:
        topics = {topic: info.msgtype for topic, info in reader.topics.items()}
        assert {topic: topics[topic] for topic in EXPECTED} == EXPECTED
        seen: Counter[str] = Counter()
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] += 1
            if connection.topic == "/scan":
                assert len(message.ranges) == 360 and message.header.frame_id == "base_scan"
            elif connection.topic == "/particle_cloud":
                assert len(message.particles) == 200
            elif connection.topic == "/map":
                assert (message.info.width, message.info.height) == (60, 40)
    assert {topic: seen[topic] for topic in counts} == counts


def test_a_capture_never_overwrites(dds_config: DdsConfig, tmp_path: Path) -> None:
    """GIVEN a path that exists WHEN a capture is opened there THEN a one-line error, and the file stays."""
    existing = tmp_path / "bag"
    existing.write_text("keep")
    participant = Participant(dds_config)
    try:
        with pytest.raises(PnavError, match="exists"):
            Ros2Capture(participant, existing)
    finally:
        participant.close()
    assert existing.read_text() == "keep"


def test_pnav_ros2_record_and_config(peer: Nav2Peer, dds_env: dict[str, str], tmp_path: Path) -> None:
    """GIVEN a Nav2 robot on the bus WHEN `pnav ros2 record` runs for 3 s with the environment a ROS 2
    node would have THEN it exits 0 and its bag opens with AnyReader with scans in it; `pnav ros2 config`
    prints a robot's unicast configuration, and refuses --loopback with peers in one line."""
    import subprocess
    import sys

    bag = tmp_path / "cli"
    result = subprocess.run(
        [sys.executable, "-m", "pnav", "ros2", "record", str(bag), "--topic", "/scan", "--duration", "3"],
        env=dds_env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    with AnyReader([bag]) as reader:
        assert set(reader.topics) == {"/scan"}
        assert sum(1 for _ in reader.messages()) >= 5
    config = subprocess.run(
        [sys.executable, "-m", "pnav", "ros2", "config", "--interface", "eth0", "--peer", "192.168.1.20"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert config.returncode == 0
    assert '<NetworkInterface name="eth0"/>' in config.stdout and "<AllowMulticast>false" in config.stdout
    refused = subprocess.run(
        [sys.executable, "-m", "pnav", "ros2", "config", "--loopback", "--peer", "10.0.0.1"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert (
        refused.returncode == 2
        and refused.stderr.count("\n") == 1
        and "--loopback takes no" in refused.stderr
    )
