"""`pnav agent --ros1` as its own process beside a robot's stack on a private roscore: the robot side
(pnav.ros.ros1.robot: scan, odometry, tf, particles, plans, map, amcl's and move_base's dynamic_reconfigure
servers) at the TurtleBot3's 5 Hz scan rate, the agent under the pnav policy with a power model trained
here by `pnav sim profile` and `pnav train`. ROS's own tools watch: rostopic hz and echo, rosparam,
dynamic_reconfigure's client, rosbag record. Then the roscore vanishes and returns under the running agent."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from ros1_graph import ROS_PYTHON, Process, RosGraph, wait_until

from pnav.profile import PROFILES_DIR

WAIT_S = 60.0
SCAN_HZ = 5.0
PARTS_LEFT_OUT = '["board", "drives", "dvfs", "jetson"]'  # the test is about ROS: the rest runs elsewhere


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A TurtleBot Waffle profile that lets the agent run on its ROS inputs alone, and a power model
    trained for it from the virtual robot's profiling run."""
    folder = tmp_path_factory.mktemp("agent_ros1")
    text = (PROFILES_DIR / "turtlebot_waffle.toml").read_text(encoding="utf-8")
    text = re.sub(r'delay_table = "([^"]+)"', lambda m: f'delay_table = "{PROFILES_DIR / m.group(1)}"', text)
    text, count = re.subn(r"(?m)^optional = \[.*\]$", f"optional = {PARTS_LEFT_OUT}", text, count=1)
    assert count == 1, "the profile's [agent] optional line moved"
    profile = folder / "turtlebot_waffle.toml"
    profile.write_text(text, encoding="utf-8")
    model = folder / "model.json"
    for args in (
        ("sim", "profile", "--profile", "turtlebot_waffle", "--out", str(folder / "profiling")),
        ("train", "--bag", str(folder / "profiling"), "--profile", "turtlebot_waffle", "--out", str(model)),
    ):
        done = subprocess.run(
            [sys.executable, "-m", "pnav", *args], capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr[-2000:]
    return profile, model


def start_agent(graph: RosGraph, trained: tuple[Path, Path], *extra: str) -> Process:
    profile, model = trained
    return graph.pnav(
        "agent",
        "--profile",
        str(profile),
        "--ros1",
        "retry=0.5",
        "--policy",
        "pnav",
        "--model",
        str(model),
        "--dvfs",
        "none",
        "--jetson",
        "none",
        "--can",
        "none",
        "--board",
        "none",
        *extra,
    )


def echo(graph: RosGraph, topic: str) -> str:
    result = graph.run(graph.tool("rostopic", "echo", "-n", "1", topic), timeout_s=WAIT_S)
    assert result.returncode == 0, result.stderr[-1000:]
    return result.stdout


def data(text: str) -> str:
    match = re.search(r"data: (.*)", text)
    assert match, text
    return match.group(1).strip().strip('"')


def rate_hz(graph: RosGraph, topic: str) -> float:
    hz = graph.spawn(graph.tool("rostopic", "hz", "-w", "10", topic))
    rates: list[float] = []

    def three_windows() -> bool:
        rates[:] = [float(m) for m in re.findall(r"average rate: ([0-9.]+)", "\n".join(hz.stdout()))]
        return len(rates) >= 3

    wait_until(three_windows, WAIT_S, f"rostopic hz to measure {topic}")
    hz.stop()
    return rates[-1]


@pytest.fixture
def robot(ros_graph: RosGraph) -> Iterator[Process]:
    # The walls come 5 mm nearer per scan (2.5 cm/s): the TTC falls slowly for the whole test.
    process = ros_graph.ready_peer("robot_side_peer.py", str(SCAN_HZ), "100000", "", "0.005")
    yield process


def test_agent_on_ros1_beside_the_stack(
    ros_graph: RosGraph, robot: Process, trained: tuple[Path, Path], tmp_path: Path
) -> None:
    """GIVEN the robot's stack at 5 Hz WHEN pnav agent --ros1 runs under the pnav policy THEN rostopic hz
    sees /time_to_collision at the scan rate, /pnav/mode and /yolo_wait carry its decision, amcl's server
    holds the max_particles the agent decided (dynamic_reconfigure's client and rosparam read it back),
    /pnav/yolo_wait is on the parameter server, rosbag records the agent's topics (rosbags opens the bag),
    and SIGTERM ends it with exit 0."""
    agent = start_agent(ros_graph, trained)
    ros_graph.wait_for_topic("/pnav/mode", WAIT_S)
    bag = tmp_path / "agent.bag"
    topics = ["/scan", "/time_to_collision", "/fov_overlap", "/amcl_confidence", "/dwa_status", "/pnav/mode"]
    recorder = ros_graph.spawn(ros_graph.tool("rosbag", "record", "-O", str(bag), *topics))

    assert abs(rate_hz(ros_graph, "/time_to_collision") - SCAN_HZ) < 0.2 * SCAN_HZ  # one per scan
    assert data(echo(ros_graph, "/pnav/mode")) in ("performance", "power_saving")
    assert data(echo(ros_graph, "/dwa_status")) in ("PLANNING", "RUNNING")
    particles = int(data(echo(ros_graph, "/pnav/max_particles")))
    yolo_wait = int(data(echo(ros_graph, "/yolo_wait")))

    def amcl_holds() -> bool:
        reader = ros_graph.peer("reconfigure_reader.py", "/amcl", python=ROS_PYTHON)
        line = reader.wait_line(lambda text: text.startswith("{"), WAIT_S, "amcl's configuration")
        reader.stop()
        return bool(json.loads(line)["max_particles"] == particles)

    wait_until(amcl_holds, WAIT_S, f"amcl's server to hold max_particles {particles}")
    assert ros_graph.run(ros_graph.tool("rosparam", "get", "/amcl/max_particles")).stdout.strip() == str(
        particles
    )
    assert any(f'"max_particles": {particles}' in line for line in robot.stdout() if '"settings"' in line)
    assert ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/yolo_wait")).stdout.strip() == str(
        yolo_wait
    )

    assert recorder.stop(signal.SIGINT) == 0
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    assert (
        types["/time_to_collision"] == "std_msgs/msg/Float32" and types["/pnav/mode"] == "std_msgs/msg/String"
    )
    assert counts["/time_to_collision"] >= 5 and counts["/scan"] >= 5

    assert agent.stop(signal.SIGTERM, timeout_s=WAIT_S) == 0
    assert "stopped after" in agent.stderr()


def test_agent_keeps_running_while_the_master_is_away_and_registers_again(
    ros_graph: RosGraph, robot: Process, trained: tuple[Path, Path]
) -> None:
    """GIVEN pnav agent --ros1 deciding beside the stack WHEN the roscore stops THEN the agent runs on (it
    keeps reading the scans it has a connection for: its TTC goes on falling as the wall comes closer, and it
    says the master is gone);
    WHEN the roscore returns THEN it registers again: a new rostopic gets /pnav/mode and amcl's
    max_particles is written back to the parameter server; SIGTERM ends it with exit 0."""
    agent = start_agent(ros_graph, trained)
    ros_graph.wait_for_topic("/pnav/mode", WAIT_S)
    assert data(echo(ros_graph, "/pnav/mode")) in ("performance", "power_saving")

    ros_graph.stop_master()
    wait_until(lambda: "is gone" in agent.stderr(), WAIT_S, "the agent to say the master is gone")
    lines_before = len(agent.stderr().splitlines())

    def ttc_while_away() -> list[float]:
        lines = agent.stderr().splitlines()[lines_before:]
        return [float(m) for line in lines for m in re.findall(r"\| ttc ([0-9.]+) s", line)]

    # The scans still come over the connection made before: the TTC (the robot's wall coming closer) moves.
    wait_until(lambda: len(set(ttc_while_away())) >= 3, WAIT_S, "3 different TTCs while the master is away")
    assert ttc_while_away()[-1] < ttc_while_away()[0]
    assert agent.popen.poll() is None

    ros_graph.start_master()
    wait_until(lambda: "is back" in agent.stderr(), WAIT_S, "the agent to register again")
    assert data(echo(ros_graph, "/pnav/mode")) in ("performance", "power_saving")
    wait_until(
        lambda: ros_graph.run(ros_graph.tool("rosparam", "get", "/pnav/yolo_wait")).returncode == 0,
        WAIT_S,
        "/pnav/yolo_wait written back",
    )
    particles = data(echo(ros_graph, "/pnav/max_particles"))

    def amcl_parameter() -> str:
        return ros_graph.run(ros_graph.tool("rosparam", "get", "/amcl/max_particles")).stdout.strip()

    wait_until(
        lambda: amcl_parameter() == particles, WAIT_S, "amcl's max_particles back on the parameter server"
    )
    assert agent.stop(signal.SIGTERM, timeout_s=WAIT_S) == 0
