"""RobotInputs: the registry by spec string (built-in bag:PATH, plugins through the `pnav.inputs` entry-point
group), the bag replay paced by the agent's clock, and the settings' checks."""

from __future__ import annotations

import math
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from input_bags import write_room_bag

from pnav.agent.inputs import (
    BagReplayInputs,
    CameraFrame,
    Goals,
    InputContext,
    MapUpdate,
    NavigationSettings,
    RobotInputs,
    create_inputs,
    inputs_kinds,
)
from pnav.agent.types import LaserScan, Odometry, ParticleCloud
from pnav.clock import ManualClock
from pnav.errors import PnavError
from pnav.profile import load_profile

PUBLIC_BAGS = Path(__file__).resolve().parents[1] / "data" / "bags"


def context() -> InputContext:
    return InputContext(load_profile("donkey"), ManualClock())


def test_bag_replays_at_the_pace_of_the_clock_on_its_time_line(tmp_path: Path) -> None:
    """GIVEN a ROS 2 bag written with rosbags (map, goals, scans, odometry, particles over 4 s, its clock
    in 2023) WHEN the replay is polled every 0.1 s of an agent clock that starts at 50 s THEN every
    message comes out once, when the clock has moved as far as the bag, in stamp order, stamped on the
    agent's clock; each odometry message also gives a camera frame; the map and the goal come first."""
    counts = write_room_bag(tmp_path / "room", seconds=4.0)
    inputs = create_inputs(f"bag:{tmp_path / 'room'}", context())
    assert isinstance(inputs, BagReplayInputs)
    inputs.open()
    seen: list[object] = []
    late: list[float] = []
    now_s = 50.0
    for _ in range(60):
        events = inputs.poll(now_s)
        stamps = [event.stamp_s for event in events]
        assert stamps == sorted(stamps)
        assert all(stamp <= now_s + 1e-9 for stamp in stamps)
        late += [now_s - stamp for stamp in stamps]
        seen += events
        now_s += 0.1
    inputs.close()
    assert inputs.finished and inputs.refused == 0
    assert isinstance(seen[0], MapUpdate) and isinstance(seen[1], Goals)
    assert seen[0].stamp_s == 50.0
    assert seen[1].waypoints[0].x_m == pytest.approx(9.0) and not seen[1].loop
    assert seen[0].map.occupied[0, 5] and not seen[0].map.occupied[60, 60]
    by_type = {
        kind: [event for event in seen if isinstance(event, kind)]
        for kind in (LaserScan, Odometry, ParticleCloud, CameraFrame)
    }
    assert len(by_type[LaserScan]) == counts["/scan"] == 20
    assert len(by_type[Odometry]) == len(by_type[CameraFrame]) == counts["/odom"] == 80
    assert len(by_type[ParticleCloud]) == counts["/particlecloud"] == 8
    assert max(late) < 0.1 + 1e-6
    last_odometry = by_type[Odometry][-1]
    assert last_odometry.stamp_s == pytest.approx(50.0 + 3.95 + 0.001, abs=1e-6)
    assert by_type[LaserScan][0].ranges_m[180] == pytest.approx(9.0, abs=1e-4)


def test_a_public_ros1_bag_replays_too() -> None:
    """GIVEN a ROS 1 bag of a Stage robot (public data) WHEN replayed on a clock at 0 s THEN its scans and
    odometry come out stamped from 0 s on, the camera frames with the odometry."""
    inputs = create_inputs(f"bag:{PUBLIC_BAGS / 'stage_base_scan.bag'}", context())
    with inputs:
        events = inputs.poll(0.0) + inputs.poll(1.0)
    scans = [event for event in events if isinstance(event, LaserScan)]
    odometry = [event for event in events if isinstance(event, Odometry)]
    frames = [event for event in events if isinstance(event, CameraFrame)]
    assert scans and odometry and len(frames) == len(odometry)
    assert min(event.stamp_s for event in events) == 0.0
    assert max(event.stamp_s for event in events) <= 1.0


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("nope:x", ("unknown inputs spec 'nope:x'", "bag")),
        (":x", ("names no kind",)),
        ("bag:", ("names no bag",)),
    ],
)
def test_a_bad_spec_is_one_line_naming_the_kinds(spec: str, words: tuple[str, ...]) -> None:
    """GIVEN a spec of no known kind, without a kind, or bag: without a path WHEN looked up THEN one line
    names the problem and what to give."""
    with pytest.raises(PnavError) as error:
        create_inputs(spec, context())
    message = str(error.value)
    assert "\n" not in message and "bag:" in message
    for word in words:
        assert word in message


def test_a_missing_bag_fails_at_open_in_one_line(tmp_path: Path) -> None:
    """GIVEN bag:PATH of a file that does not exist WHEN opened THEN one line names the file."""
    inputs = create_inputs(f"bag:{tmp_path / 'absent.bag'}", context())
    with pytest.raises(PnavError) as error:
        inputs.open()
    assert "absent.bag" in str(error.value) and "\n" not in str(error.value)


PLUGIN = """
from pnav.agent.inputs import RobotInputs


class EchoInputs(RobotInputs):
    name = "echo"

    def __init__(self, argument, context):
        self.argument = argument
        self.profile_name = context.profile.name
        self.settings = []

    def open(self):
        pass

    def poll(self, now_s):
        return []

    def apply(self, settings):
        self.settings.append(settings)
        return True

    def close(self):
        pass


def factory(argument, context):
    return EchoInputs(argument, context)


def not_inputs(argument, context):
    return object()
"""


@pytest.fixture
def plugin_dist(tmp_path: Path) -> Path:
    """An installed distribution (a dist-info folder on sys.path) that registers three `pnav.inputs` kinds:
    echo (works), hollow (builds no RobotInputs) and broken (its module does not import)."""
    (tmp_path / "echo_inputs.py").write_text(PLUGIN, encoding="utf-8")
    info = tmp_path / "echo_inputs-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: echo-inputs\nVersion: 1.0\n", encoding="utf-8"
    )
    (info / "entry_points.txt").write_text(
        textwrap.dedent(
            """\
            [pnav.inputs]
            echo = echo_inputs:factory
            hollow = echo_inputs:not_inputs
            broken = no_such_module_here:factory
            """
        ),
        encoding="utf-8",
    )
    sys.path.insert(0, str(tmp_path))
    try:
        yield tmp_path
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("echo_inputs", None)


def test_a_plugin_kind_loads_through_the_entry_point_group(plugin_dist: Path) -> None:
    """GIVEN a distribution registering `echo` in pnav.inputs WHEN "echo:hello" is looked up THEN its
    factory builds the source with the spec's argument and the agent's context; the kinds list it."""
    assert {"bag", "echo", "hollow", "broken"} <= set(inputs_kinds())
    inputs = create_inputs("echo:hello", context())
    assert isinstance(inputs, RobotInputs)
    assert inputs.argument == "hello" and inputs.profile_name == "donkey"
    assert inputs.apply(NavigationSettings(500, 30, 200, 10))


@pytest.mark.parametrize(("kind", "word"), [("broken", "cannot be loaded"), ("hollow", "not a RobotInputs")])
def test_a_broken_plugin_is_one_line(plugin_dist: Path, kind: str, word: str) -> None:
    """GIVEN a kind whose module does not import, or whose factory builds something else WHEN looked up
    THEN one line names the kind and the fix, no traceback."""
    with pytest.raises(PnavError) as error:
        create_inputs(f"{kind}:x", context())
    assert word in str(error.value) and kind in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize(
    "values",
    [(0, 30, 200, 10), (500, 0, 200, 10), (500, 30, -1, 10), (500, 30, 200, 0), (500, 30, 200, math.inf)],
)
def test_navigation_settings_out_of_range_are_refused(values: tuple[float, ...]) -> None:
    """GIVEN a setting outside its range (or not a whole number) WHEN made THEN one line names it."""
    with pytest.raises(PnavError) as error:
        NavigationSettings(*values)
    assert "navigation setting" in str(error.value)
