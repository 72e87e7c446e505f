"""The DDS set-up: Cyclone configurations (this machine's loopback, a robot's network, the environment a ROS
2 node reads), ROS 2's names, the `ros2` spec's options, and the one-line error without cyclonedds."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from pnav.errors import PnavError
from pnav.profile import Section
from pnav.ros.ros2.dds import DdsConfig, reply_topic, request_topic, ros_topic_of, topic_name
from pnav.ros.ros2.inputs import Ros2Inputs, Ros2Settings


def test_loopback_configuration_never_leaves_the_machine() -> None:
    """GIVEN the loopback configuration WHEN written for Cyclone THEN it names 127.0.0.1 as the only
    interface and the only peer, turns multicast off, and sets the lease asked for."""
    xml = DdsConfig.loopback(7, lease_s=3.0).xml()
    assert '<NetworkInterface address="127.0.0.1"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<Peers><Peer address="127.0.0.1"/></Peers>' in xml
    assert "<LeaseDuration>3s</LeaseDuration>" in xml
    assert xml.count("<Peer ") == 1 and xml.count("<NetworkInterface") == 1


def test_a_robots_network_configuration() -> None:
    """GIVEN a robot whose Nav2 computer and Jetson share eth0 WHEN its configuration is written THEN the
    interface goes by name, each peer is listed, multicast is off; a configuration that could discover
    nothing (no multicast, no peers) is refused in one line."""
    xml = DdsConfig(
        domain_id=30, interfaces=("eth0",), peers=("192.168.1.20", "192.168.1.21"), multicast=False
    ).xml()
    assert '<NetworkInterface name="eth0"/>' in xml
    assert '<Peer address="192.168.1.20"/><Peer address="192.168.1.21"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    with pytest.raises(PnavError, match="nothing would be discovered"):
        DdsConfig(domain_id=0, multicast=False)
    with pytest.raises(PnavError, match="domain id 233 is out of range"):
        DdsConfig.loopback(233)


def test_the_environment_a_ros2_node_reads(tmp_path: Path) -> None:
    """GIVEN ROS_DOMAIN_ID, CYCLONEDDS_URI and ROS_LOCALHOST_ONLY as a ROS 2 user sets them WHEN the
    configuration is taken from them THEN the same domain and file are used (shared with Nav2's
    rmw_cyclonedds); localhost-only gives loopback; a wrong domain or a missing file is one line."""
    robot_file = tmp_path / "cyclonedds.xml"
    robot_file.write_text(DdsConfig.loopback(12).xml())
    config = DdsConfig.from_environment({"ROS_DOMAIN_ID": "12", "CYCLONEDDS_URI": f"file://{robot_file}"})
    assert (config.domain_id, config.uri) == (12, f"file://{robot_file}")
    assert config.cyclone_config() == f"file://{robot_file}"
    local = DdsConfig.from_environment({"ROS_LOCALHOST_ONLY": "1"})
    assert local.domain_id == 0 and not local.multicast and local.peers == ("127.0.0.1",)
    assert DdsConfig.from_environment({}).multicast
    with pytest.raises(PnavError, match="ROS_DOMAIN_ID='x' is not a number"):
        DdsConfig.from_environment({"ROS_DOMAIN_ID": "x"})
    with pytest.raises(PnavError, match="not a file"):
        DdsConfig(uri=f"file://{tmp_path / 'missing.xml'}").cyclone_config()


def test_ros2_names_on_dds() -> None:
    """GIVEN ROS names WHEN mapped to DDS THEN topics get rt/, a service's request and reply rq/...Request
    and rr/...Reply (rmw_cyclonedds' names); a name that is not fully qualified is refused."""
    assert topic_name("/scan") == "rt/scan"
    assert request_topic("/amcl/set_parameters") == "rq/amcl/set_parametersRequest"
    assert reply_topic("/amcl/set_parameters") == "rr/amcl/set_parametersReply"
    assert (
        ros_topic_of("rt/pnav/mode") == "/pnav/mode" and ros_topic_of("DCPSParticipant") == "DCPSParticipant"
    )
    with pytest.raises(PnavError, match="not a fully qualified ROS name"):
        topic_name("scan")


def test_spec_options_and_the_profile_table() -> None:
    """GIVEN the profile's [ros2] table and a spec WHEN parsed THEN the spec wins, types are checked, an
    unknown key or a bad number is one line naming the key; peers build a unicast configuration."""
    table = Section("robot.toml", "ros2", {"domain": 4, "scan": "/base_scan", "detector": ""})
    settings = Ros2Settings.parse("domain=9,amcl=/localization/amcl,parameter_timeout_s=2.5", table)
    assert (settings.domain, settings.scan, settings.detector) == (9, "/base_scan", "")
    assert settings.amcl == "/localization/amcl" and settings.parameter_timeout_s == 2.5
    assert "camera" not in settings.topics() and settings.topics()["scan"] == "/base_scan"
    with pytest.raises(PnavError, match="'speed=3' is not KEY=VALUE of a known key"):
        Ros2Settings.parse("speed=3")
    with pytest.raises(PnavError, match="domain='two' is not a number"):
        Ros2Settings.parse("domain=two")
    with pytest.raises(PnavError, match=r"ros2\.colour is not a known key"):
        Ros2Settings.parse("", Section("robot.toml", "ros2", {"colour": "red"}))
    config = Ros2Inputs(Ros2Settings.parse("domain=3,peers=10.0.0.2+10.0.0.3,interface=wlan0")).dds_config()
    assert (config.domain_id, config.peers, config.interfaces, config.multicast) == (
        3,
        ("10.0.0.2", "10.0.0.3"),
        ("wlan0",),
        False,
    )
    env_config = Ros2Inputs(
        Ros2Settings(), environ={"ROS_DOMAIN_ID": "21", "ROS_LOCALHOST_ONLY": "1"}
    ).dds_config()
    assert env_config.domain_id == 21 and env_config.peers == ("127.0.0.1",)


def test_without_cyclonedds_the_error_names_the_extra() -> None:
    """GIVEN a Python where cyclonedds cannot be imported WHEN the ros2 layer is asked for THEN importing
    pnav.ros.ros2 (and the inputs module) still works, and using it is one line naming
    `pip install 'pnav[ros2]'`."""
    script = textwrap.dedent(
        """
        import sys
        sys.modules["cyclonedds"] = None  # import cyclonedds now raises ImportError
        import pnav.ros, pnav.ros.ros2, pnav.ros.ros2.inputs
        from pnav.errors import PnavError
        try:
            import pnav.ros.ros2.msgs
        except PnavError as error:
            print(error)
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 1
    assert "ROS 2 needs the cyclonedds package" in lines[0] and "pip install 'pnav[ros2]'" in lines[0]
