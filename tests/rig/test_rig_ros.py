"""`pnav rig --ros1` and `pnav rig --ros2`: the rig's robot on a ROS bus, the agent as `pnav agent --ros1` /
`--ros2` in its own process, the loop closed through ROS.

Each run is the short loop of test_closed_loop (the TurtleBot in the office, 1.5 m down the corridor) under
the pnav policy (it sets the stack's parameters), cut at 20 s of simulated time, which is wall time: the
rig runs in real time. Meanwhile a peer no one here wrote publishes /cmd_vel on the rig's bus (ROS 1:
`rostopic pub`; ROS 2: a DDS writer of geometry_msgs/Twist as rclcpp's would be)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

from pnav.agent.inputs import NavigationSettings
from pnav_hil.rig.result import RIG_FILE
from pnav_hil.rig.ros_bridge import Ros2Bridge
from pnav_hil.rig.run import BAG, ROS_FILE, power_model_for
from pnav_sim.robot.channel import RobotChannel

ROS1_TESTS = Path(__file__).resolve().parents[1] / "ros" / "ros1"
if str(ROS1_TESTS) not in sys.path:
    sys.path.insert(0, str(ROS1_TESTS))

from ros1_graph import ROS_BIN, ROS_PYTHON, Process, ros1_installable, ros1_missing, wait_until  # noqa: E402

WAYPOINTS = "1.5 1.25\n3.0 1.25\n"
RUN_SECONDS = 20.0
RIG_START_S = 90.0  # the rig's parts, the roscore or DDS domain, on a loaded machine
RIG_END_S = 180.0  # RUN_SECONDS of real time, then the agent's safe exit
COMMAND_X_M_S = 0.05
START_PARTICLES, START_BEAMS = 3000, 180  # the rig's MCL until the agent sets it (TurtleBot3's launch)


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return power_model_for("turtlebot_waffle", tmp_path_factory.mktemp("models"))


def rig_process(generation: str, out: Path, model: Path) -> Process:
    waypoints = out.parent / "waypoints.txt"
    waypoints.write_text(WAYPOINTS)
    env = {key: value for key, value in os.environ.items() if not key.startswith(("ROS", "CYCLONEDDS"))}
    env["PYTHONUNBUFFERED"] = "1"
    argv = [sys.executable, "-m", "pnav", "rig", f"--{generation}", "--policy", "pnav", "--model", str(model)]
    argv += ["--world", "office", "--waypoints", str(waypoints), "--people", "0", "--seed", "3"]
    argv += ["--max-seconds", f"{RUN_SECONDS:g}", "--out", str(out), "--json"]
    return Process(argv, env, out.parent)


def bus_line(rig: Process) -> str:
    """The rig's start line naming the bus, once the robot is on it."""

    def found() -> str | None:
        if rig.popen.poll() is not None:
            raise AssertionError(f"pnav rig exited ({rig.popen.returncode}): {rig.stderr()[-2000:]}")
        return next((line for line in rig.stderr().splitlines() if "the robot is on" in line), None)

    return str(wait_until(found, RIG_START_S, "pnav rig to put the robot on the bus"))


def finished(rig: Process) -> dict[str, Any]:
    """The rig's --json summary once it exited on its own (bounded)."""
    wait_until(lambda: rig.popen.poll() is not None, RIG_END_S, "pnav rig to finish its run")
    code = rig.stop()
    assert code == 0, rig.stderr()[-3000:]
    return dict(json.loads(rig.stdout()[-1]))


def bag_topics(bag: Path) -> dict[str, list[Any]]:
    found: dict[str, list[Any]] = {}
    with AnyReader([bag]) as reader:
        for connection, _stamp_ns, raw in reader.messages():
            found.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return found


def one_line_error(command: str, *args: str) -> str:
    """`pnav COMMAND ARGS`'s error line, asserted to be one line with exit 2."""
    result = subprocess.run(
        [sys.executable, "-m", "pnav", command, *args], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pnav {command}: error: "), result.stderr
    return lines[0]


def check_closed_loop(out: Path, generation: str, summary: dict[str, Any]) -> dict[str, Any]:
    """What both generations must show: the agent read the robot over ROS and set its stack, and the
    robot moved under the agent's commands."""
    assert summary["agent_error"] == "", (out / "agent.log").read_text()[-3000:]
    assert summary["stop_reason"] == f"time limit {RUN_SECONDS:g} s reached"
    rig = json.loads((out / RIG_FILE).read_text())
    bus = json.loads((out / ROS_FILE).read_text())
    assert bus["generation"] == generation and bus["error"] == ""
    # The agent's process read the robot on the bus: it was started with the bus as its inputs (no socket),
    # the robot's publishers met it, and its bag holds scans, no more than went over the bus.
    assert bus["agent_inputs"][0] == f"--{generation}"
    assert bus["subscribers"]["scan"] >= 1 and bus["subscribers"]["particles"] >= 1
    topics = bag_topics(out / BAG)
    assert 20 <= len(topics["/scan"]) <= bus["published"]["scan"]
    assert {"odom", "particles", "map", "waypoints", "camera"} <= set(bus["published"])
    # Its settings reached the rig's localization and planner: what its decisions asked for arrived over
    # the bus and the channel took it.
    asked = {(d.max_particles, d.amcl_beams) for d in topics["/pnav/decision"]}
    taken = [s for s in rig["settings"] if s["refused"] == ""]
    assert any(s["max_particles"] != START_PARTICLES for s in taken), rig["settings"]
    assert any(s["max_particles"] == particles for s in taken for particles, _ in asked)
    assert bus["parameters"] and all(p["refused"] == "" for p in bus["parameters"])
    # The robot moved (its true pose, the rig's ground truth).
    first, last = rig["scans"][0]["true_pose"], rig["scans"][-1]["true_pose"]
    assert math.dist(first[:2], last[:2]) > 0.2
    # The peer's /cmd_vel was taken and recorded; the wheels stay the agent's (docs/rig.md).
    assert bus["cmd_vel"]["received"] >= 1
    assert bus["cmd_vel"]["last"] == pytest.approx([COMMAND_X_M_S, 0.0, 0.0])
    return bus


@pytest.mark.hil
@pytest.mark.slow
def test_pnav_rig_ros1_closes_the_loop_through_a_private_roscore(
    tmp_path: Path, model: Path, firmware_elf: Path, harness_path: Path
) -> None:
    """GIVEN `pnav rig --ros1` (a private roscore on a free loopback port, the robot as amcl, move_base and
    the drivers publish it, the agent as `pnav agent --ros1`) and `rostopic pub` of /cmd_vel on the rig's
    graph WHEN it runs 20 s THEN the agent read scans over ROS 1 into its bag, its dynamic_reconfigure
    settings reached the rig's MCL and planner, the robot moved, and /cmd_vel was taken."""
    missing = ros1_missing()
    if missing:
        if ros1_installable():
            pytest.fail(f"{missing}; run make setup")
        pytest.skip(f"{missing}, and this machine's package manager offers no ROS 1")
    out = tmp_path / "run"
    rig = rig_process("ros1", out, model)
    publisher: Process | None = None
    try:
        line = bus_line(rig)
        match = re.search(r"at (http://127\.0\.0\.1:\d+) \(a private roscore\)", line)
        assert match, line
        env = {key: value for key, value in os.environ.items() if not key.startswith("ROS")}
        env.update(ROS_MASTER_URI=match[1], ROS_IP="127.0.0.1", ROS_HOME=str(tmp_path / "ros_home"))
        twist = f"{{linear: {{x: {COMMAND_X_M_S}}}}}"
        rostopic_pub = [ROS_PYTHON, str(ROS_BIN / "rostopic"), "pub", "-r", "2"]
        publisher = Process([*rostopic_pub, "/cmd_vel", "geometry_msgs/Twist", twist], env, tmp_path)
        summary = finished(rig)
    finally:
        rig.stop()
        if publisher is not None:
            publisher.stop()
    bus = check_closed_loop(out, "ros1", summary)
    assert bus["bus"].endswith("(a private roscore)")
    assert {p["source"] for p in bus["parameters"]} >= {"/amcl", "/move_base"}


@pytest.mark.hil
@pytest.mark.slow
def test_pnav_rig_ros2_closes_the_loop_through_a_loopback_dds_domain(
    tmp_path: Path, model: Path, firmware_elf: Path, harness_path: Path
) -> None:
    """GIVEN `pnav rig --ros2` (a DDS domain of its own on loopback, multicast off, the robot as Nav2 has
    it, the agent as `pnav agent --ros2`) and a DDS writer of /cmd_vel on that domain WHEN it runs 20 s
    THEN the agent read scans over DDS into its bag, its SetParameters calls reached the rig's MCL and
    planner, the robot moved, and /cmd_vel was taken."""
    pytest.importorskip("cyclonedds")
    from pnav.ros.ros2 import msgs
    from pnav.ros.ros2.dds import NAV2_TOPICS, DdsConfig, Participant, topic_name

    out = tmp_path / "run"
    rig = rig_process("ros2", out, model)
    participant: Participant | None = None
    try:
        line = bus_line(rig)
        match = re.search(r"ROS 2 domain (\d+) \(DDS on loopback", line)
        assert match, line
        participant = Participant(DdsConfig.loopback(int(match[1])))
        writer = participant.writer(topic_name("/cmd_vel"), msgs.Twist, NAV2_TOPICS["/cmd_vel"])
        command = msgs.Twist(linear=msgs.Vector3(x=COMMAND_X_M_S))
        deadline = time.monotonic() + RIG_END_S
        while rig.popen.poll() is None and time.monotonic() < deadline:
            writer.write(command)
            time.sleep(0.5)
        summary = finished(rig)
    finally:
        rig.stop()
        if participant is not None:
            participant.close()
    bus = check_closed_loop(out, "ros2", summary)
    assert "DDS on loopback, multicast off" in bus["bus"]
    assert {p["source"] for p in bus["parameters"]} >= {"/amcl", "/controller_server"}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--ros1", "--ros2"], "argument --ros2: not allowed with argument --ros1"),
        (["--ros1", "ftp://robot:11311"], "--ros1 'ftp://robot:11311' is not a ROS master URI"),
        (["--ros2", "999"], "--ros2 '999' is not a ROS domain id; give 0..232"),
    ],
)
def test_bad_ros_arguments_are_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path) -> None:
    """GIVEN both buses at once, a master URI that is none, or a domain id out of range WHEN `pnav rig`
    starts THEN it exits 2 with one line naming the problem and the fix, before anything runs."""
    assert message in one_line_error("rig", *args, "--policy", "default", "--out", str(tmp_path / "out"))
    assert not (tmp_path / "out" / "rig.json").exists()


def test_the_robot_takes_parameters_in_its_range_and_refuses_one_beyond(tmp_path: Path) -> None:
    """GIVEN the ROS 2 robot's parameter hook on a robot's channel (a 360-beam LiDAR, MCL's 3000 particles)
    WHEN amcl is set to 1000 particles, then to 100 (below MCL's floor of 500), then to the 1000 it holds,
    and the controller to 12.5 Hz THEN 1000 is taken with the other knobs as they stood, 100 is refused
    with the robot's reason (what the SetParameters reply carries) and nothing changes, the echo applies
    nothing, and the rate is taken in whole Hz."""
    channel = RobotChannel(360)
    bridge = Ros2Bridge(channel, lambda: 4.0, offset_s=time.monotonic(), work=tmp_path)
    assert bridge._on_set("/amcl", "max_particles", 1000) is None
    refusal = bridge._on_set("/amcl", "max_particles", 100)
    assert refusal is not None and "max_particles = 100 is out of range" in refusal
    assert bridge._on_set("/amcl", "max_particles", 1000) is None
    assert bridge._on_set("/controller_server", "controller_frequency", 12.5) is None
    assert [(record.requested, record.refused != "") for record in channel.applied] == [
        (NavigationSettings(1000, START_BEAMS, 0, 20), False),
        (NavigationSettings(100, START_BEAMS, 0, 20), True),
        (NavigationSettings(1000, START_BEAMS, 0, 12), False),
    ]
    assert channel.settings.max_particles == 1000 and channel.settings.controller_frequency_hz == 12.0
    assert [taken.source for taken in bridge.taken] == ["/amcl", "/amcl", "/controller_server"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--ros2", "bogus=1"], "inputs spec ros2:bogus=1: 'bogus=1' is not KEY=VALUE of a known key"),
        (["--ros1", "--ros2"], "argument --ros2: not allowed with argument --ros1"),
    ],
)
def test_pnav_agent_ros2_is_inputs_ros2(args: list[str], message: str) -> None:
    """GIVEN `pnav agent --ros2 OPTIONS` (the rig's agent over ROS 2) with an unknown option, or beside
    --ros1 WHEN it starts THEN the ros2 source itself refuses the option (--ros2 is --inputs ros2:OPTIONS),
    or the two sources are refused together: one line, exit 2."""
    parts = ["--board", "none", "--can", "none", "--dvfs", "none", "--jetson", "none", "--policy", "default"]
    assert message in one_line_error("agent", "--profile", "turtlebot_waffle", *parts, *args)
