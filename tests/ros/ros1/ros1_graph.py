"""A private ROS 1 graph per test: a roscore on a free loopback port, the ROS 1 tools run with the system
interpreter (their `#!/usr/bin/env python3` would pick another python), processes in their own sessions
(stopped with SIGINT to their group, as a terminal's Ctrl-C would), output read line by line, waits on
conditions with a deadline.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROS_PYTHON = "/usr/bin/python3"  # Debian's ROS 1 is built for the system interpreter
ROS_BIN = Path("/usr/bin")
HERE = Path(__file__).resolve().parent
PEERS = HERE / "peers"
MASTER_START_S = 20.0  # roscore takes 1-2 s on a quiet machine; much more when 8 helpers build at once
STOP_S = 10.0
PROCESS_START_S = 30.0


def ros1_missing() -> str | None:
    """Why ROS 1 cannot run here (None when it can)."""
    for tool in ("roscore", "rostopic", "rosparam", "rosbag"):
        if not (ROS_BIN / tool).exists():
            return f"ROS 1's {tool} is not installed (make setup installs Debian's ROS 1 packages)"
    for module in ("rospy", "dynamic_reconfigure", "sensor_msgs", "nav_msgs"):
        if importlib.util.find_spec(module) is None:
            return f"{module} does not import in this venv (make setup makes it with --system-site-packages)"
    return None


def ros1_installable() -> bool:
    """Whether this machine's package manager offers Debian's ROS 1 (then a missing one is a set-up fault)."""
    try:
        policy = subprocess.run(
            ["apt-cache", "policy", "python3-rospy"], capture_output=True, text=True, timeout=30, check=False
        ).stdout
    except (OSError, subprocess.TimeoutExpired):
        return False
    return "Candidate:" in policy and "Candidate: (none)" not in policy


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_until(condition: Callable[[], Any], timeout_s: float, what: str, interval_s: float = 0.05) -> Any:
    """The first truthy value of condition() within timeout_s, else AssertionError naming `what`."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(interval_s)


class Process:
    """A child in its own session whose stdout lines are collected as they come."""

    def __init__(self, args: Sequence[str], env: dict[str, str], cwd: Path, stdin: bool = False) -> None:
        self.args = list(args)
        self.popen = subprocess.Popen(
            self.args,
            env=env,
            cwd=cwd,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._readers = [
            threading.Thread(target=self._read, args=(self.popen.stdout, self.lines), daemon=True),
            threading.Thread(target=self._read, args=(self.popen.stderr, self.errors), daemon=True),
        ]
        for reader in self._readers:
            reader.start()

    def _read(self, stream: Any, into: list[str]) -> None:
        for line in stream:
            with self._lock:
                into.append(line.rstrip("\n"))

    def stdout(self) -> list[str]:
        with self._lock:
            return list(self.lines)

    def stderr(self) -> str:
        with self._lock:
            return "\n".join(self.errors)

    def json_lines(self) -> list[dict[str, Any]]:
        found = []
        for line in self.stdout():
            if line.startswith("{"):
                found.append(json.loads(line))
        return found

    def send(self, command: dict[str, Any]) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write(json.dumps(command) + "\n")
        self.popen.stdin.flush()

    def wait_line(self, predicate: Callable[[str], bool], timeout_s: float, what: str) -> str:
        def found() -> str | None:
            if self.popen.poll() is not None and not any(predicate(line) for line in self.stdout()):
                raise AssertionError(
                    f"{self.args[1:3]} exited ({self.popen.returncode}) before {what}: "
                    f"{self.stderr()[-2000:]}"
                )
            return next((line for line in self.stdout() if predicate(line)), None)

        return str(wait_until(found, timeout_s, what))

    def send_signal(self, signum: int) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signum)

    def stop(self, signum: int = signal.SIGINT, timeout_s: float = STOP_S) -> int:
        """Signal the process group and wait; SIGKILL if it does not end in timeout_s."""
        self.send_signal(signum)
        try:
            self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.send_signal(signal.SIGKILL)
            self.popen.wait(timeout_s)
        for reader in self._readers:
            reader.join(timeout_s)
        return int(self.popen.returncode)


class RosGraph:
    """One private ROS 1 graph: its roscore on 127.0.0.1:port and the processes started on it."""

    def __init__(self, base: Path, repo_root: Path) -> None:
        self.base = base
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = {key: value for key, value in os.environ.items() if not key.startswith("ROS")}
        self.env.update(
            ROS_MASTER_URI=self.uri,
            ROS_IP="127.0.0.1",
            ROS_HOME=str(base / "ros_home"),
            ROS_LOG_DIR=str(base / "ros_log"),
            PYTHONUNBUFFERED="1",
        )
        self.repo_root = repo_root
        self.master: Process | None = None
        self.processes: list[Process] = []

    def master_pid(self) -> int | None:
        try:
            proxy = xmlrpc.client.ServerProxy(self.uri)
            code, _, pid = proxy.getPid("/pnav_test")
        except OSError:
            return None
        return int(pid) if code == 1 else None

    def start_master(self) -> None:
        self.master = Process(
            [ROS_PYTHON, str(ROS_BIN / "roscore"), "-p", str(self.port)], self.env, self.base
        )
        wait_until(self._master_up, MASTER_START_S, f"roscore on port {self.port}")

    def _master_up(self) -> bool:
        if self.master is not None and self.master.popen.poll() is not None:
            raise AssertionError(f"roscore exited: {self.master.stderr()[-2000:]}")
        # rosout registering /rosout_agg tells that roslaunch finished starting the core
        if self.master_pid() is None:
            return False
        try:
            _, _, topics = xmlrpc.client.ServerProxy(self.uri).getPublishedTopics("/pnav_test", "")
        except OSError:
            return False
        return any(name == "/rosout_agg" for name, _ in topics)

    def stop_master(self) -> None:
        if self.master is not None:
            self.master.stop()
            wait_until(lambda: self.master_pid() is None, STOP_S, "roscore to stop answering")

    def tool(self, name: str, *args: str) -> list[str]:
        return [ROS_PYTHON, str(ROS_BIN / name), *args]

    def run(self, args: Sequence[str], timeout_s: float = 30.0) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(args),
            env=self.env,
            cwd=self.base,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
            start_new_session=True,
        )

    def spawn(self, args: Sequence[str], stdin: bool = False) -> Process:
        process = Process(args, self.env, self.base, stdin=stdin)
        self.processes.append(process)
        return process

    def peer(self, script: str, *args: str, stdin: bool = False, python: str = ROS_PYTHON) -> Process:
        """One of peers/*.py; ROS_PYTHON for rospy-only peers, sys.executable for those that use pnav."""
        return self.spawn([python, str(PEERS / script), *args], stdin=stdin)

    def inputs_node(self, options: str = "") -> Process:
        """pnav's ros1 RobotInputs in its own process (peers/pnav_inputs_node.py), once it is open."""
        node = self.peer("pnav_inputs_node.py", options, stdin=True, python=sys.executable)
        node.wait_line(lambda line: '"ready"' in line or "open_error" in line, PROCESS_START_S, "pnav's node")
        return node

    def ready_peer(self, script: str, *args: str, python: str = sys.executable) -> Process:
        """A peer that prints {"ready": true} once it is on the graph."""
        process = self.peer(script, *args, stdin=True, python=python)
        process.wait_line(lambda line: '"ready"' in line, PROCESS_START_S, f"{script} to be ready")
        return process

    def pnav(self, *args: str, stdin: bool = False) -> Process:
        return self.spawn([sys.executable, "-m", "pnav", *args], stdin=stdin)

    def published_topics(self) -> dict[str, str]:
        _, _, topics = xmlrpc.client.ServerProxy(self.uri).getPublishedTopics("/pnav_test", "")
        return {name: ros_type for name, ros_type in topics}

    def wait_for_topic(self, topic: str, timeout_s: float = 30.0) -> str:
        return str(
            wait_until(lambda: self.published_topics().get(topic), timeout_s, f"a publisher of {topic}")
        )

    def close(self) -> None:
        for process in reversed(self.processes):
            process.stop()
        if self.master is not None:
            self.master.stop()
