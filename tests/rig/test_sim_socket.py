"""`sim:SOCKET`: the virtual robot's outputs to an agent in another process, over a real Unix socket."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pnav.agent.planner.grid import OccupancyMap
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.profile import load_profile
from pnav_sim.robot.channel import SimRobotInputs
from pnav_sim.robot.events import CameraFrame, Detections, Goals, MapUpdate, NavigationSettings
from pnav_sim.robot.remote import SimSocketInputs
from pnav_sim.robot.robot import RobotConfig, VirtualRobot
from pnav_sim.robot.server import InputServer
from pnav_sim.robot.wire import WireError, decode_event, encode_event, take_message
from pnav_sim.world import load_layout

WAIT_S = 20.0


def wait_until(predicate: Callable[[], bool], timeout_s: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return predicate()
        time.sleep(0.005)
    return True


def every_kind() -> list[object]:
    ranges = np.array([0.5, np.inf, 1.25, np.nan])
    occupied = np.zeros((3, 4), dtype=np.bool_)
    occupied[1, 2] = True
    return [
        LaserScan(1.5, -3.14, 0.01, ranges, 0.12, 3.5),
        Odometry(1.5, Pose2D(0.1, -0.2, 0.3), Twist(0.2, 0.0, -0.5)),
        ParticleCloud(
            1.6, np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([0.1, -0.1]), np.array([0.4, 0.6])
        ),
        ParticleCloud(1.7, np.array([1.0]), np.array([3.0]), np.array([0.1])),
        Plan(1.8, "local", np.array([0.0, 1.0]), np.array([0.0, 0.5])),
        MapUpdate(0.0, OccupancyMap(occupied, np.zeros((3, 4), dtype=np.bool_), 0.05, -1.0, -2.0)),
        Goals(0.0, (Pose2D(1.0, 2.0, 0.0), Pose2D(-1.0, 0.5, 1.0)), True),
        CameraFrame(2.0),
        Detections(2.1, ((1.0, 2.0, 0.25),)),
        Detections(2.2, ()),
    ]


def same(a: object, b: object) -> bool:
    """Field by field, arrays bit for bit (NaN included)."""
    if type(a) is not type(b):
        return False
    for name in a.__dataclass_fields__:  # type: ignore[attr-defined]
        left, right = getattr(a, name), getattr(b, name)
        if isinstance(left, (np.ndarray, OccupancyMap)):
            if isinstance(left, OccupancyMap):
                if not same(left, right):
                    return False
                continue
            if left.dtype != right.dtype or left.tobytes() != right.tobytes():
                return False
        elif left != right:
            return False
    return True


def test_every_event_crosses_the_wire_unchanged_and_stamps_move_onto_the_agents_clock() -> None:
    """GIVEN one of every robot-input event (infinite and NaN ranges, an unweighted cloud, a map)
    WHEN each is encoded with a clock offset and decoded THEN it is the same to the bit, its stamp moved by
    the offset; AND bytes cut anywhere decode only once complete."""
    for event in every_kind():
        buffer = bytearray(encode_event(event, 100.0))
        whole = bytes(buffer)
        for cut in (0, 3, 4, len(whole) // 2, len(whole) - 1):
            assert take_message(bytearray(whole[:cut])) is None
        message = take_message(buffer)
        assert message is not None and not buffer
        decoded = decode_event(*message)
        assert decoded.stamp_s == event.stamp_s + 100.0  # type: ignore[attr-defined]
        assert same(decoded, encode_round_trip(event))


def encode_round_trip(event: object) -> object:
    """The event as it should arrive: the same with its stamp moved by 100 s."""
    from dataclasses import replace

    return replace(event, stamp_s=event.stamp_s + 100.0)  # type: ignore[attr-defined,type-var]


def test_bad_bytes_are_a_clear_error() -> None:
    """GIVEN bytes that are not the sim wire (a huge length, JSON that is not, an unknown event)
    WHEN they are read THEN WireError says what is wrong and what to connect to."""
    with pytest.raises(WireError, match="header of"):
        take_message(bytearray(b"\xff\xff\xff\xff" + b"x" * 8))
    with pytest.raises(WireError, match="does not decode"):
        take_message(bytearray(b"\x00\x00\x00\x03abc"))
    with pytest.raises(WireError, match="unknown sim event type 'Teleport'"):
        decode_event({"kind": "event", "type": "Teleport", "stamp_s": 0.0}, {})


def test_a_remote_agent_gets_what_an_in_process_one_would_and_its_settings_reach_the_robot(
    tmp_path: Path,
) -> None:
    """GIVEN a virtual robot served on a Unix socket, and a twin robot (same seed) read in-process
    WHEN both drive 2 s and an agent connects to the socket late THEN it gets the latched map, goals and
    latest particle cloud first, then every later event the in-process agent gets, identical, with stamps
    moved onto the monotonic clock; AND settings it applies reach the robot (taken, or refused with the
    robot's reason)."""
    profile, layout = load_profile("turtlebot_waffle"), load_layout("turtlebot3")
    served = VirtualRobot(RobotConfig(layout, profile, seed=4))
    twin = VirtualRobot(RobotConfig(layout, profile, seed=4))
    offset_s = 1000.0
    server = InputServer(served.channel, tmp_path / "inputs.sock", lambda: served.time_s, offset_s=offset_s)
    local = SimRobotInputs(twin.channel)
    local.open()
    try:
        server.start()
        for robot in (served, twin):
            robot.start()
        expected: list[object] = []
        got: list[object] = []
        remote = SimSocketInputs(tmp_path / "inputs.sock")
        for step in range(200):
            if step == 20:
                remote.open()
            served.step([30.0, 30.0])
            twin.step([30.0, 30.0])
            polled = local.poll(twin.time_s)
            if step >= 20:
                expected += polled
                got += remote.poll(time.monotonic())  # an agent reads every step
            # The server sends what is due by the robot's time; wait until it has taken it.
            assert wait_until(lambda: (served.channel.next_delivery_s() or 1e9) > served.time_s + 1e-9)
        assert wait_until(
            lambda: bool(got.extend(remote.poll(time.monotonic()))) or len(got) >= server.sent + 3
        )
        # Latched, first: the map, the goals and AMCL's latest cloud (here its initial one).
        assert {type(event) for event in got[:3]} == {MapUpdate, Goals, ParticleCloud}
        assert len(expected) > 100
        assert len(got) - 3 == len(expected)

        # Batches split differently across the socket: compare in stamp order (each poll is stamp-ordered).
        def order(event: object) -> tuple[float, str]:
            return (event.stamp_s, type(event).__name__)  # type: ignore[attr-defined]

        arrived = sorted(got[3:], key=order)
        wanted = sorted((moved(event, offset_s) for event in expected), key=order)
        assert all(same(a, b) for a, b in zip(arrived, wanted, strict=True))
        assert remote.apply(NavigationSettings(500, 30, 200, 10))
        assert wait_until(lambda: served.channel.settings.max_particles == 500)
        assert not remote.apply(NavigationSettings(100, 30, 200, 10))
        assert "max_particles = 100" in remote.refused[-1]
        remote.close()
    finally:
        server.close()
        served.close()
        twin.close()
    assert server.error is None


def moved(event: object, offset_s: float) -> object:
    from dataclasses import replace

    return replace(event, stamp_s=event.stamp_s + offset_s)  # type: ignore[attr-defined,type-var]


def test_an_agent_that_does_not_read_yet_never_holds_the_robot_up(tmp_path: Path) -> None:
    """GIVEN an agent connected but busy starting up (it reads nothing for 3 s of the robot's time, 3000
    particles in every cloud) WHEN the robot drives on THEN the server takes every due event at once all
    along (the robot is never held up) and, when the agent reads at last, it gets every one of them."""
    robot = VirtualRobot(RobotConfig(load_layout("turtlebot3"), load_profile("turtlebot_waffle"), seed=2))
    server = InputServer(robot.channel, tmp_path / "inputs.sock", lambda: robot.time_s)
    remote = SimSocketInputs(tmp_path / "inputs.sock")
    try:
        server.start()
        remote.open()  # before the robot starts: every event goes out as it is due (none latched first)
        robot.start()
        for _ in range(300):
            robot.step([30.0, 30.0])
            assert wait_until(lambda: (robot.channel.next_delivery_s() or 1e9) > robot.time_s + 1e-9, 5.0)
        got: list[object] = []
        assert wait_until(lambda: bool(got.extend(remote.poll(time.monotonic()))) or len(got) >= server.sent)
        assert len(got) == server.sent > 250 and server.dropped_messages == 0 and server.dropped_clients == 0
        assert sum(isinstance(event, ParticleCloud) for event in got) >= 3  # 96 kB each
    finally:
        remote.close()
        server.close()
        robot.close()


def test_no_robot_on_the_socket_is_a_one_line_error(tmp_path: Path) -> None:
    """GIVEN no rig running WHEN an agent opens sim:PATH THEN PnavError names the socket and says to start
    `pnav rig --realtime`."""
    with pytest.raises(PnavError, match=r"cannot reach the virtual robot at .*nothing\.sock") as caught:
        SimSocketInputs(tmp_path / "nothing.sock").open()
    assert "pnav rig --realtime" in str(caught.value.fix)


def test_the_agents_side_loads_without_the_simulation_and_is_registered() -> None:
    """GIVEN a fresh interpreter WHEN it loads the `sim` inputs through the `pnav.inputs` entry point THEN it
    gets sim_inputs_factory, and neither Box2D nor the world, the robot or the Jetson model was imported."""
    code = (
        "import sys\n"
        "from importlib.metadata import entry_points\n"
        "(point,) = [e for e in entry_points(group='pnav.inputs') if e.name == 'sim']\n"
        "factory = point.load()\n"
        "assert factory.__name__ == 'sim_inputs_factory'\n"
        "inputs = factory('/tmp/none.sock', None)\n"
        "loaded = [m for m in sys.modules if m == 'Box2D' or m.startswith(('pnav_sim.world', "
        "'pnav_sim.jetson', 'pnav_sim.robot.robot', 'pnav_sim.localization'))]\n"
        "assert not loaded, loaded\n"
        "print('ok', type(inputs).__name__)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["ok", "SimSocketInputs"]
