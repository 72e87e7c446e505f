"""The virtual robot as its agent meets it (pnav_sim.robot): what its stack delivers, when, and what the
agent's settings change. No firmware here: the robot's side of the rig alone, stepped with wheel speeds."""

from __future__ import annotations

import gc
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from pnav.agent.types import LaserScan, Odometry, ParticleCloud
from pnav.profile import load_profile
from pnav_sim.robot.channel import SimRobotInputs
from pnav_sim.robot.detector import Detector
from pnav_sim.robot.events import CameraFrame, Detections, Goals, MapUpdate, NavigationSettings
from pnav_sim.robot.robot import JetsonTruth, RobotConfig, VirtualRobot
from pnav_sim.robot.wire import encode_event
from pnav_sim.world import load_layout
from pnav_sim.world.camera import CameraSpec

STRAIGHT_RPM = [30.0, 30.0]  # 0.1 m/s along the first lane of the TurtleBot3 world


def make_robot(seed: int = 1, **options: Any) -> VirtualRobot:
    return VirtualRobot(
        RobotConfig(load_layout("turtlebot3"), load_profile("turtlebot_waffle"), seed=seed, **options)
    )


@pytest.fixture
def robot() -> Iterator[VirtualRobot]:
    made = make_robot()
    yield made
    made.close()


def drive(robot: VirtualRobot, seconds: float, inputs: SimRobotInputs) -> list[tuple[float, Any]]:
    """Steps the robot straight ahead, polling like an agent after every step: (poll time, event)."""
    seen: list[tuple[float, Any]] = []
    for _ in range(round(seconds / robot.step_s)):
        robot.step(STRAIGHT_RPM)
        seen += [(robot.time_s, event) for event in inputs.poll(robot.time_s)]
    return seen


def latency_at(truth: list[JetsonTruth], stamp_s: float, task: str) -> float:
    """The latency the Jetson gave `task` at stamp_s (its last step at or before then), in s."""
    last = [sample for sample in truth if sample.stamp_s <= stamp_s + 1e-9][-1]
    return last.latencies_ms[task] / 1000.0


def delays(robot: VirtualRobot, kind: type, task: str) -> tuple[list[float], list[float]]:
    inputs = SimRobotInputs(robot.channel)
    inputs.open()
    robot.start()
    # After the start (AMCL's initial cloud goes out at once, with the map).
    seen = [(when, event) for when, event in drive(robot, 3.0, inputs) if event.stamp_s > 0.0]
    measured = [when - event.stamp_s for when, event in seen if isinstance(event, kind)]
    expected = [
        latency_at(robot.truth.jetson, event.stamp_s, task) for _, event in seen if isinstance(event, kind)
    ]
    return measured, expected


@pytest.mark.parametrize(("kind", "task"), [(ParticleCloud, "amcl"), (LaserScan, "costmap")])
def test_outputs_reach_the_agent_late_by_the_jetsons_latency_at_its_clocks(kind: type, task: str) -> None:
    """GIVEN the robot driving at the Jetson's top clocks, and again with them pinned at the lowest levels
    WHEN the agent's inputs are polled after every world step
    THEN each particle cloud (AMCL) and each scan (the local costmap) arrives its task's latency after its
    stamp, to one world step; at the lowest clocks they arrive later."""
    fast, slow = make_robot(), make_robot()
    try:
        slow.jetson.set_frequencies(1190.4, 420.75)
        results = [delays(robot, kind, task) for robot in (fast, slow)]
    finally:
        fast.close()
        slow.close()
    for measured, expected in results:
        assert len(measured) >= 3
        for got, want in zip(measured, expected, strict=True):
            assert want - 1e-9 <= got < want + fast.step_s + 1e-9
    (fast_measured, _), (slow_measured, _) = results
    assert np.mean(slow_measured) > 1.3 * np.mean(fast_measured)


def test_detector_rate_follows_yolo_wait() -> None:
    """GIVEN the robot with people about and its Jetson at the top clocks WHEN the detector runs back to back
    (yolo_wait 0) and with the paper's 200 ms wait THEN its detections come at the Jetson's detector rate:
    about 6 Hz (166 ms of YOLO) and about 2.7 Hz (166 + 200 ms), to the world step of the schedule."""
    rates = []
    for wait_ms in (0, 200):
        robot = make_robot()
        try:
            robot.jetson.set_frequencies(2265.6, 1377.0)
            inputs = SimRobotInputs(robot.channel)
            inputs.open()
            assert inputs.apply(NavigationSettings(3000, 180, wait_ms, 20))
            seen = drive(robot, 5.0, inputs)
            # From the third on: the first run started before the Jetson's next step took the new wait.
            times = [when for when, event in seen if isinstance(event, Detections)][2:]
            rates.append((len(times) - 1) / (times[-1] - times[0]))
            period_s = robot.latency.detector_period_s()
            # The schedule runs on whole world steps: each period ends at the step after it is due.
            steps = math.ceil(period_s / robot.step_s - 1e-9)
            assert rates[-1] == pytest.approx(1.0 / (steps * robot.step_s), rel=0.05)
        finally:
            robot.close()
    assert rates[0] == pytest.approx(6.0, abs=0.3)
    assert rates[1] == pytest.approx(1000.0 / (166.0 + 200.0), abs=0.2)


def test_detections_are_the_people_the_camera_sees() -> None:
    """GIVEN a camera at the origin looking along +x (70 degrees wide, 4 m) and a wall across x = 3
    WHEN people stand ahead, behind, off to the side, beyond the range and behind the wall
    THEN the detector reports only the ones in its field of view with no wall in between."""
    camera = CameraSpec(640, 480, 460.0, 460.0, 4.0, 30.0)
    wall = np.array(
        [[3.0, 1.0, 3.0, -1.0]]
    )  # facing the camera (solid on its left, as the layouts make them)
    detector = Detector(camera, wall, np.random.default_rng(0), position_noise_m=0.0)
    people = np.array(
        [
            [2.0, 0.0, 0.25],  # ahead
            [-2.0, 0.0, 0.25],  # behind
            [1.0, 2.0, 0.25],  # 63 degrees off the axis
            [2.0, 1.2, 0.25],  # 31 degrees off: in view
            [3.5, 0.0, 0.25],  # behind the wall
            [0.0, 4.5, 0.25],  # beyond range and off to the side
        ]
    )
    seen = detector.detect((0.0, 0.0, 0.0), people)
    assert [(x, y) for x, y, _ in seen] == [(2.0, 0.0), (2.0, 1.2)]


def test_settings_the_robot_takes_and_refuses(robot: VirtualRobot) -> None:
    """GIVEN the robot with TurtleBot3's 3000 particles x 180 beams WHEN the agent applies the paper's
    power-saving settings THEN they are taken: AMCL's next clouds have 500 particles and its latency on the
    Jetson drops; WHEN it then asks for 100 particles THEN that is refused with the reason, and nothing
    changes."""
    inputs = SimRobotInputs(robot.channel)
    inputs.open()
    robot.start()
    drive(robot, 1.0, inputs)
    before_ms = robot.jetson.mean_task_latency_ms("amcl")
    assert inputs.apply(NavigationSettings(500, 30, 200, 10))
    seen = drive(robot, 3.0, inputs)
    clouds = [event for _, event in seen if isinstance(event, ParticleCloud)]
    assert clouds and len(clouds[-1].x_m) == 500
    assert robot.jetson.mean_task_latency_ms("amcl") < 0.5 * before_ms
    assert not inputs.apply(NavigationSettings(100, 30, 200, 10))
    refused = robot.channel.applied[-1].refused
    assert "max_particles = 100" in refused and "500..3000" in refused
    drive(robot, 1.0, inputs)
    assert robot.mcl.max_particles == 500


def test_unpowered_lidar_and_camera_deliver_nothing(robot: VirtualRobot) -> None:
    """GIVEN the robot driving WHEN its LiDAR's and camera's relays are open THEN no scan, particle cloud,
    camera frame or detection reaches the agent, while odometry (the base) goes on; powered again, they
    come back."""
    inputs = SimRobotInputs(robot.channel)
    inputs.open()
    robot.start()
    drive(robot, 1.0, inputs)
    robot.set_power(lidar=False, camera=False)
    drive(robot, 0.5, inputs)  # what was already on its way
    dark = [type(event) for _, event in drive(robot, 2.0, inputs)]
    assert set(dark) == {Odometry}
    robot.set_power(lidar=True, camera=True)
    lit = {type(event) for _, event in drive(robot, 2.0, inputs)}
    assert {LaserScan, ParticleCloud, CameraFrame, Detections, Odometry} <= lit


def test_the_map_and_goals_go_out_first_and_the_loop_ends_where_it_starts(robot: VirtualRobot) -> None:
    """GIVEN the TurtleBot3 world, whose loop starts where the robot stands WHEN the robot starts THEN the
    agent gets the map, AMCL's initial particles around the start and the goals at once: the three other
    waypoints, then the first again, as a loop."""
    inputs = SimRobotInputs(robot.channel)
    inputs.open()
    robot.start()
    first = inputs.poll(0.0)
    assert [type(event) for event in first] == [MapUpdate, ParticleCloud, Goals]
    cloud, goals = first[1], first[2]
    assert isinstance(cloud, ParticleCloud) and len(cloud.x_m) == 3000
    assert float(np.mean(cloud.x_m)) == pytest.approx(-1.65, abs=0.05)
    assert isinstance(goals, Goals) and goals.loop
    layout = load_layout("turtlebot3")
    assert [(pose.x_m, pose.y_m) for pose in goals.waypoints] == [*layout.waypoints[1:], layout.waypoints[0]]
    assert first[0].map.occupied.shape == layout.grid.occupied.shape


def reachable(root: object, limit: int = 200_000) -> Iterator[object]:
    """Every object reachable from root through references (bounded)."""
    seen = {id(root)}
    todo = [root]
    while todo and len(seen) < limit:
        item = todo.pop()
        yield item
        for child in gc.get_referents(item):
            if id(child) not in seen and not issubclass(type(child), type):
                seen.add(id(child))
                todo.append(child)


def test_the_inputs_reach_no_part_of_the_simulation(robot: VirtualRobot) -> None:
    """GIVEN the agent's inputs on a driving robot WHEN every object reachable from them is listed THEN
    none is the world, the robot, its localization, its Jetson or a Box2D object: the inputs hold data."""
    import Box2D

    from pnav_sim.jetson import VirtualJetson
    from pnav_sim.localization.mcl import MonteCarloLocalization
    from pnav_sim.world import World

    inputs = SimRobotInputs(robot.channel)
    inputs.open()
    robot.start()
    drive(robot, 1.0, inputs)
    forbidden = (World, VirtualRobot, MonteCarloLocalization, VirtualJetson, Box2D.b2World, Box2D.b2Body)
    found = [type(item).__name__ for item in reachable(inputs) if issubclass(type(item), forbidden)]
    assert found == []
    # The check can fail: the robot itself reaches all of them.
    assert any(isinstance(item, World) for item in reachable(robot))


def test_the_same_seed_gives_the_same_outputs_to_the_bit() -> None:
    """GIVEN two robots with the same seed (and one with another) WHEN both drive 3 s THEN every event the
    agent gets is the same to the bit (compared as their wire bytes), and another seed differs."""

    def run(seed: int) -> list[tuple[float, bytes]]:
        robot = make_robot(seed)
        try:
            inputs = SimRobotInputs(robot.channel)
            inputs.open()
            robot.start()
            return [(when, encode_event(event)) for when, event in drive(robot, 3.0, inputs)]
        finally:
            robot.close()

    first, second, other = run(5), run(5), run(6)
    assert first == second
    assert first != other
    assert math.isclose(first[-1][0], 3.0)
