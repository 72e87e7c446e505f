"""`pnav agent` as a process, in real time, on the ptys and files a robot would give it: the real firmware
in simavr behind its pty (realtime harness), the virtual CiA 402 drives behind the virtual slcan adapter's
pty, the virtual Jetson's sysfs tree, tegrastats lines on a FIFO, and the robot's inputs from a bag written
with rosbags. SIGTERM leaves the robot safe; each missing part is one line, exit 2."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from agent_rig import sysfs_settings
from input_bags import write_room_bag

from pnav.clock import MonotonicClock
from pnav.profile import PROFILES_DIR, load_profile
from pnav_hil.board import VirtualBoard
from pnav_hil.paths import default_firmware
from pnav_sim.drives.rig import VirtualDriveRig
from pnav_sim.jetson import VirtualJetson

WAIT_S = 90.0
EXIT_S = 30.0
RAIL_PERIOD_S = 0.02
TEGRASTATS_PERIOD_S = 0.1


def profile_copy(folder: Path, name: str = "donkey", **sections: dict[str, Any]) -> Path:
    """The shipped profile with keys of some tables replaced (or added), written to folder/NAME.toml; the
    delay table is named by its absolute path."""
    lines = (PROFILES_DIR / f"{name}.toml").read_text(encoding="utf-8").splitlines()
    out: list[str] = []
    section = ""
    pending: dict[str, dict[str, Any]] = {key: dict(values) for key, values in sections.items()}

    def flush(table: str) -> None:
        for key, value in pending.pop(table, {}).items():
            out.append(f"{key} = {_toml(value)}")

    for line in lines:
        stripped = line.strip()
        if stripped.startswith("[") and not stripped.startswith("[["):
            flush(section)
            section = stripped.strip("[]")
        elif stripped.startswith("[["):
            flush(section)
            section = ""
        key = stripped.split("=", 1)[0].strip() if "=" in stripped and not stripped.startswith("#") else ""
        if key and key in pending.get(section, {}):
            out.append(f"{key} = {_toml(pending[section].pop(key))}")
            continue
        if key == "delay_table":
            out.append(f'delay_table = "{PROFILES_DIR / "delays" / "agx_xavier.toml"}"')
            continue
        out.append(line)
    flush(section)
    path = folder / f"{name}.toml"
    path.write_text("\n".join(out) + "\n", encoding="utf-8")
    return path


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(item) for item in value) + "]"
    return str(value)


# Across processes, frames pass the drives' thread, the adapter's threads, a pty and the host's slcan
# reader: on a loaded 2-core machine that path has stalled for several hundred ms (tests/can/conftest.py).
RELAXED_CAN = {
    "heartbeat_timeout_ms": 1000,
    "tpdo_timeout_ms": 1000,
    "host_heartbeat_timeout_ms": 1000,
    "command_timeout_ms": 1000,
    "sdo_timeout_ms": 5000,
}


def run_pnav(
    *args: str,
    wrap: Callable[[list[str]], list[str]] | None = None,
    timeout_s: float = 120.0,
) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "pnav", *args]
    return subprocess.run(
        command if wrap is None else wrap(command),
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
        cwd="/",
    )


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str, process: Any = None) -> None:
    """Polls predicate() every 50 ms until it holds; fails naming what did not happen (and the process's
    exit, if it died) after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        if process is not None and process.poll() is not None:
            break
        time.sleep(0.05)
    if not predicate():
        died = (
            "" if process is None or process.poll() is None else f" (the agent exited {process.returncode})"
        )
        raise AssertionError(f"{what} did not happen within {timeout_s:g} s{died}")


@dataclass
class Robot:
    """The virtual robot's parts in this process, paced by the wall clock."""

    board: VirtualBoard
    drives: VirtualDriveRig
    jetson: VirtualJetson
    fifo: Path
    inputs: Path
    stop: threading.Event
    threads: list[threading.Thread]

    @property
    def adapter_path(self) -> str:
        assert self.drives.adapter is not None
        return self.drives.adapter.path

    def wheel_rpm(self) -> list[float]:
        return [state.velocity_rpm for state in self.drives.bank.wheel_states()]


@pytest.fixture
def robot(tmp_path: Path) -> Iterator[Robot]:
    firmware = default_firmware()
    if not firmware.is_file():
        pytest.fail(f"{firmware} is missing; build it with `make firmware` (make test does)")
    profile = load_profile("donkey")
    board = VirtualBoard(firmware, tmp_path / "pdms0", realtime=True, profile=profile, seed=2).start()
    drives = VirtualDriveRig(profile, MonotonicClock(), slcan_path=tmp_path / "can0")
    drives.start_realtime()
    root = tmp_path / "jetson"
    root.mkdir()
    jetson = VirtualJetson(profile.section("jetson"), seed=2, sysfs_root=root)
    fifo = tmp_path / "tegrastats.fifo"
    os.mkfifo(fifo)
    inputs = tmp_path / "inputs"
    write_room_bag(inputs, seconds=30.0)
    stop = threading.Event()

    def feed_rails() -> None:  # the motor rail carries the drives' bus current, as on the robot
        while not stop.wait(RAIL_PERIOD_S):
            current_a = sum(state.bus_current_ma for state in drives.bank.wheel_states()) / 1000.0
            try:
                board.set_rail_current("motor_24v", current_a)
            except Exception:  # the harness is going away at the end of the test
                return

    def feed_tegrastats() -> None:
        try:
            with open(fifo, "w", encoding="utf-8") as writer:  # blocks until the agent opened the FIFO
                while not stop.wait(TEGRASTATS_PERIOD_S):
                    writer.write(jetson.tegrastats_line() + "\n")
                    writer.flush()
        except BrokenPipeError:  # the agent has gone: no reader on the FIFO any more
            return

    threads = [
        threading.Thread(target=feed_rails, daemon=True),
        threading.Thread(target=feed_tegrastats, daemon=True),
    ]
    for thread in threads:
        thread.start()
    yield Robot(board, drives, jetson, fifo, inputs, stop, threads)
    stop.set()
    # A reader of our own, so a writer thread still waiting in open() (the agent never came) goes on.
    os.close(os.open(fifo, os.O_RDWR | os.O_NONBLOCK))
    for thread in threads:
        thread.join(timeout=5.0)
    drives.close()
    board.close()
    jetson.close()


@dataclass
class AgentProcess:
    process: subprocess.Popen[str]
    lines: queue.Queue[str]
    reader: threading.Thread

    def stderr(self) -> list[str]:
        """Every stderr line, once the process has exited (the reader has seen the end of the pipe)."""
        self.reader.join(timeout=EXIT_S)
        found = []
        while True:
            try:
                found.append(self.lines.get_nowait())
            except queue.Empty:
                return found

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)


def start_agent(robot: Robot, tmp_path: Path, *extra: str) -> AgentProcess:
    profile = profile_copy(tmp_path, can=RELAXED_CAN)
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pnav",
            "agent",
            "--profile",
            str(profile),
            "--board",
            str(robot.board.link_path),
            "--can",
            f"slcan:{robot.adapter_path}",
            "--dvfs",
            f"virtual:{robot.jetson.sysfs_root}",
            "--jetson",
            f"tegrastats-stream:{robot.fifo}",
            "--inputs",
            f"bag:{robot.inputs}",
            "--policy",
            "udvfs",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert process.stderr is not None
        for line in process.stderr:
            lines.put(line.rstrip("\n"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    return AgentProcess(process, lines, reader)


def test_sigterm_leaves_the_robot_safe_and_the_bag_readable(robot: Robot, tmp_path: Path) -> None:
    """GIVEN `pnav agent` on the board's pty, the drives' slcan pty, the Jetson's sysfs tree, a tegrastats
    FIFO and a bag with a map and a goal, driving under udvfs with the motor relay on and the clocks held
    WHEN it gets SIGTERM THEN it exits 0 within seconds, and: the drives hold a quick stop at rest (as the
    agent read them before it let go of the bus), every governor and limit is back as at boot, the motor
    relay is off (the board said so while the link still ran), and the bag opens and ends with the stop."""
    boot = sysfs_settings(robot.jetson)
    bag = tmp_path / "bag"
    agent = start_agent(robot, tmp_path, "--record", str(bag))
    process = agent.process
    try:
        wait_for(
            lambda: max(abs(rpm) for rpm in robot.wheel_rpm()) > 200.0, WAIT_S, "the wheels turning", process
        )
        wait_for(lambda: robot.board.relay_states()["motors"], WAIT_S, "the motor relay on", process)
        held = sysfs_settings(robot.jetson)
        assert held["policy0/scaling_min_freq"] == held["policy0/scaling_max_freq"]
        assert held != boot
        process.send_signal(signal.SIGTERM)
        code = process.wait(timeout=EXIT_S)
    finally:
        agent.kill()
    stderr = agent.stderr()
    assert code == 0, "\n".join(stderr)
    assert sysfs_settings(robot.jetson) == boot
    assert all(abs(rpm) < 5.0 for rpm in robot.wheel_rpm())
    assert [state.state for state in robot.drives.bank.wheel_states()] == ["QUICK STOP ACTIVE"] * 4
    with AnyReader([bag]) as reader:
        topics = {connection.topic: connection.msgcount for connection in reader.connections}
        events = []
        relays = []
        for connection, _, raw in reader.messages():
            message = reader.deserialize(raw, connection.msgtype)
            if connection.topic == "/pnav/events":
                events.append((message.kind, message.text))
            elif connection.topic == "/pdms/relays":
                relays.append(dict(zip(message.names, (bool(on) for on in message.on), strict=True)))
    assert events[-1][0] == "stopped"
    assert ("drives_stopped", "quick stop: QUICK STOP ACTIVE") in events
    assert ("motor_relay", "motors off") in events
    assert relays[-1]["motors"] is False and any(relay["motors"] for relay in relays)
    for topic in ("/pdms/power", "/jetson/power", "/jetson/clocks", "/cmd_vel", "/drives/feedback", "/scan"):
        assert topics.get(topic, 0) > 0, topic
    status = [line for line in stderr if line.startswith("t ")]
    assert status and all(
        "udvfs" in line and "cpu" in line and "ttc" in line and "motor" in line for line in status
    )


def test_quiet_prints_nothing(robot: Robot, tmp_path: Path) -> None:
    """GIVEN `pnav agent --quiet --duration 3` on the virtual robot WHEN it runs THEN it exits 0 by itself
    and writes nothing on stderr or stdout (no status line, no warning)."""
    agent = start_agent(robot, tmp_path, "--quiet", "--duration", "3")
    try:
        code = agent.process.wait(timeout=WAIT_S)
        out = agent.process.stdout.read() if agent.process.stdout is not None else ""
    finally:
        agent.kill()
    stderr = agent.stderr()
    assert code == 0 and out == "" and stderr == [], stderr


# ----------------------------------------------------------------------------- each part missing


def one_line_error(result: subprocess.CompletedProcess[str], part: str) -> str:
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"pnav agent: error: {part}:"), lines[0]
    return lines[0]


# Every part the test does not look at is left out, so the one it does look at is the first to fail.
WITHOUT = ("--dvfs", "none", "--jetson", "none", "--policy", "default", "--quiet")


def test_no_board_on_the_port(tmp_path: Path) -> None:
    """GIVEN a port where no board answers (nothing there) WHEN the agent starts THEN one line names the
    board, the port and the fix, exit 2."""
    port = str(tmp_path / "ttyACM9")
    line = one_line_error(run_pnav("agent", "--profile", "donkey", "--board", port, *WITHOUT), "board")
    assert "ttyACM9" in line


def test_no_can_adapter(tmp_path: Path) -> None:
    """GIVEN a robot whose profile lets the board be missing WHEN the agent starts on a CAN adapter that
    is not plugged in THEN one line names the CAN drives, the adapter and the fix, exit 2."""
    profile = str(profile_copy(tmp_path, agent={"optional": ["board"]}))
    can = f"slcan:{tmp_path / 'ttyUSB7'}"
    result = run_pnav("agent", "--profile", profile, "--board", "none", "--can", can, *WITHOUT)
    line = one_line_error(result, "CAN drives")
    assert "ttyUSB7" in line and "adapter" in line


def test_unwritable_sysfs(tmp_path: Path, unprivileged: Callable[[list[str]], list[str]]) -> None:
    """GIVEN the virtual Jetson's tree with its files read-only and the agent without root's power to
    write them anyway (as a user the udev rule has not given the files to) WHEN the agent starts THEN one
    line names the file and the udev rule, exit 2, and nothing was written."""
    root = tmp_path / "jetson"
    with VirtualJetson(load_profile("donkey").section("jetson"), seed=1, sysfs_root=root) as jetson:
        boot = sysfs_settings(jetson)
        for path in root.rglob("*"):
            if path.is_file():
                path.chmod(0o444)
        dvfs = ("--dvfs", f"virtual:{root}", "--policy", "udvfs")
        result = run_pnav(
            "agent", "--profile", "donkey", "--board", "/dev/null", *WITHOUT, *dvfs, wrap=unprivileged
        )
        line = one_line_error(result, "DVFS")
        assert "permission denied" in line and "scaling_governor" in line and "udev" in line
        assert sysfs_settings(jetson) == boot


@pytest.mark.parametrize(
    ("arguments", "part", "words"),
    [
        (("--inputs", "nope:x"), "inputs", ("unknown inputs spec 'nope:x'", "bag:PATH")),
        (("--inputs", "bag:/no/such.bag"), "inputs", ("no such bag",)),
        (("--policy", "pnav", "--model", "/no/model.json"), "power model", ("pnav train", "/no/model.json")),
        (("--jetson", "tegrastats-stream:/no/fifo"), "Jetson power", ("does not exist",)),
        (("--dvfs", "virtual"), "DVFS", ("virtual:ROOT",)),
        (("--board", "none"), "board", ("does not list board as optional", "[agent] optional")),
    ],
)
def test_each_missing_part_is_one_line(arguments: tuple[str, ...], part: str, words: tuple[str, ...]) -> None:
    """GIVEN an inputs spec of no kind, a bag that is not there, a model file that is not there, a FIFO
    that is not there, the virtual DVFS backend without its tree, no board on a robot that needs one WHEN
    the agent starts THEN one line names the part and the fix, exit 2."""
    base = ["agent", "--profile", "donkey", "--board", "/dev/null", *WITHOUT]
    line = one_line_error(run_pnav(*base, *arguments), part)
    for word in words:
        assert word in line, line
