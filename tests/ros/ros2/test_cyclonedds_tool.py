"""The `cyclonedds` command-line tool (Eclipse's, installed with the cyclonedds package: a peer no one here
wrote) lists the agent's topics with their ROS 2 type names and prints their samples."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from pnav.recording.records import DecisionRecord, MonitorRecord
from pnav.ros.ros2.dds import DdsConfig
from pnav.ros.ros2.inputs import Ros2Inputs, Ros2Settings

TOOL_TIMEOUT_S = 60.0
MONITORS = MonitorRecord(
    ttc_s=2.5,
    ttc_window_s=1.25,
    ttc_horizon_s=5.0,
    speed_m_s=0.2,
    fov_overlap=0.75,
    confidence_ratio=40.0,
    plan_status="RUNNING",
    plan_trend="progress",
)
DECISION = DecisionRecord(
    policy="pnav",
    mode="power_saving",
    cpu_mhz=1190.4,
    gpu_mhz=318.75,
    yolo_wait_ms=150,
    max_particles=500,
    amcl_beams=30,
    controller_frequency_hz=10,
    planner_theta=0.5,
    velocity_cap_mps=0.4,
    safe_time_s=3.0,
    constraint_met=True,
    predicted_power_w=9.5,
    reason="locality held",
    requested_cpu_mhz=1190.4,
    requested_gpu_mhz=318.75,
    settings_accepted=False,
)


def tool() -> str:
    found = str(Path(sys.executable).with_name("cyclonedds"))  # the venv's, beside its python
    if not Path(found).exists():
        found = shutil.which("cyclonedds") or found
    if not Path(found).exists():
        pytest.fail("the cyclonedds tool is not installed (it comes with pip install 'pnav[ros2]')")
    return found


@pytest.fixture
def agent(dds_config: DdsConfig) -> Iterator[Ros2Inputs]:
    """The agent's ROS 2 side (its subscriptions and its sink), publishing a scan's monitors and a decision
    ten times a second from a thread, as the agent's loop would."""
    source = Ros2Inputs(Ros2Settings(domain=dds_config.domain_id, config=dds_config.xml()))
    source.open()
    stop = threading.Event()

    def publish() -> None:
        sink = source.sink
        while not stop.is_set():
            sink.monitors(0, time.time_ns(), MONITORS)
            sink.decision(0, time.time_ns(), DECISION)
            stop.wait(0.1)

    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    yield source
    stop.set()
    thread.join(timeout=5)
    source.close()


def run_tool(env: dict[str, str], *args: str, until: str | None) -> str:
    """The tool's output: up to the first line matching `until` (a command that runs until stopped gets
    SIGINT then), or all of it once it exits by itself (until None)."""
    process = subprocess.Popen(
        [tool(), *args, "--suppress-progress-bar", "--color", "none"],
        env={**env, "COLUMNS": "240"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    output: list[str] = []
    found = threading.Event()

    def read() -> None:
        assert process.stdout is not None
        for line in process.stdout:
            output.append(line)
            if until is not None and re.search(until, line):
                found.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    if until is None:
        with contextlib.suppress(subprocess.TimeoutExpired):  # the assertion below says it did not end
            process.wait(timeout=TOOL_TIMEOUT_S)
        found.set()
    else:
        found.wait(TOOL_TIMEOUT_S)
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
    reader.join(timeout=5)
    text = "".join(output)
    assert found.is_set(), f"cyclonedds {' '.join(args)} never printed {until!r}:\n{text[-3000:]}"
    assert until is not None or process.returncode == 0, text[-3000:]
    return text


def test_cyclonedds_ls_lists_the_agents_topics_with_ros2_types(
    agent: Ros2Inputs, dds_env: dict[str, str]
) -> None:
    """GIVEN the agent on the test's domain WHEN `cyclonedds ls` scans it THEN it lists the agent's
    published topics and its subscriptions under their ROS 2 DDS names and type names."""
    text = run_tool(dds_env, "ls", "--id", dds_env["ROS_DOMAIN_ID"], "--runtime", "3s", until=None)
    pairs = set(re.findall(r"(rt/[\w/]+)\b.*?Typename\s*│\s*([\w:]+)", text, flags=re.DOTALL))
    for topic, type_name in (
        ("rt/fov_overlap", "std_msgs::msg::dds_::Float32_"),
        ("rt/time_to_collision", "std_msgs::msg::dds_::Float32_"),
        ("rt/dwa_status", "std_msgs::msg::dds_::String_"),
        ("rt/pnav/mode", "std_msgs::msg::dds_::String_"),
        ("rt/diagnostics", "diagnostic_msgs::msg::dds_::DiagnosticArray_"),
        ("rt/scan", "sensor_msgs::msg::dds_::LaserScan_"),
        ("rt/particle_cloud", "nav2_msgs::msg::dds_::ParticleCloud_"),
    ):
        assert topic in text and type_name in text, f"{topic} {type_name} not listed"
    assert pairs, "no topic with a type name parsed from the listing"


def test_cyclonedds_subscribe_prints_the_agents_samples(agent: Ros2Inputs, dds_env: dict[str, str]) -> None:
    """GIVEN the agent publishing its monitors and decision WHEN `cyclonedds subscribe` reads a monitor and
    a latched decision (the type found over XTypes) THEN it prints the values the agent sent."""
    domain = dds_env["ROS_DOMAIN_ID"]
    overlap = run_tool(
        dds_env, "subscribe", "rt/fov_overlap", "--id", domain, until=r"Float32_\(data=0\.75\)"
    )
    assert "Float32_(data=0.75)" in overlap
    mode = run_tool(
        dds_env, "subscribe", "rt/pnav/mode", "--id", domain, until=r"String_\(data='power_saving'\)"
    )
    assert "String_(data='power_saving')" in mode
