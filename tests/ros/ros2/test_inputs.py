"""`ros2` RobotInputs against a Nav2 robot in another process (nav2_peer.py, a stand-in built on the robot
side of pnav.ros.ros2: Nav2 cannot run here), on the test's own loopback DDS domain.

Every wait is on a condition (an event, a matched endpoint, a line of the peer) and bounded in time."""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from ros2_peers import Nav2Peer

from pnav.agent.inputs import CameraFrame, Detections, Goals, MapUpdate, NavigationSettings
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.clock import MonotonicClock
from pnav.errors import PnavError
from pnav.ros.ros2 import msgs
from pnav.ros.ros2.dds import DdsConfig, Participant, topic_name
from pnav.ros.ros2.inputs import OFFSET_STEP_S, ClockOffset, Ros2Inputs, Ros2Settings
from pnav.ros.ros2.parameters import Outcome

WAIT_S = 30.0


@pytest.fixture
def peer(dds_env: dict[str, str]) -> Iterator[Nav2Peer]:
    process = Nav2Peer(dds_env)
    yield process
    process.stop()


@pytest.fixture
def inputs(dds_config: DdsConfig) -> Iterator[Ros2Inputs]:
    source = Ros2Inputs(Ros2Settings(domain=dds_config.domain_id, config=dds_config.xml(), outputs=False))
    source.open()
    yield source
    source.close()


def poll_until(
    source: Ros2Inputs, until: Callable[[list[Any]], bool], timeout_s: float = WAIT_S
) -> list[Any]:
    """Polls like the agent (its clock: monotonic) until `until(events so far)` holds."""
    clock = MonotonicClock()
    events: list[Any] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now_s = clock.now_s()
        batch = source.poll(now_s)
        assert all(event.stamp_s <= now_s for event in batch)
        assert [event.stamp_s for event in batch] == sorted(event.stamp_s for event in batch)
        events += batch
        if until(events):
            return events
        time.sleep(0.005)
    kinds = sorted({type(event).__name__ for event in events})
    raise AssertionError(f"not reached within {timeout_s} s; got {len(events)} events of {kinds}")


def of(events: list[Any], kind: type) -> list[Any]:
    return [event for event in events if isinstance(event, kind)]


def test_the_robots_inputs_arrive_typed_and_stamped(peer: Nav2Peer, inputs: Ros2Inputs) -> None:
    """GIVEN a Nav2 robot publishing with Nav2's QoS, its map and waypoints published before the agent
    joined WHEN the source polls THEN the map and the waypoint loop arrive (transient local), then scans,
    odometry with a camera frame each, weighted particles, both plans and the detector's people, typed;
    stamps are the header stamps on the agent's clock (the scan's age is what the peer's clock says),
    increasing per topic, never after the poll."""

    def enough(events: list[Any]) -> bool:
        plans = of(events, Plan)
        return (
            len(of(events, LaserScan)) >= 5
            and len(of(events, ParticleCloud)) >= 4
            and {plan.kind for plan in plans} == {"global", "local"}
            and bool(of(events, MapUpdate))
            and bool(of(events, Goals))
            and bool(of(events, Detections))
        )

    events = poll_until(inputs, enough)
    grid = of(events, MapUpdate)[0].map
    goals = of(events, Goals)[0]
    assert goals.loop and [(p.x_m, p.y_m) for p in goals.waypoints] == [(1.0, 0.0), (0.5, 0.4)]
    person = of(events, Detections)[-1].people[0]
    assert person[1:] == pytest.approx((0.2, 0.3)) and person[0] > 1.0
    assert grid.occupied.shape == (40, 60) and grid.occupied[0].all() and not grid.occupied[1:-1].any()
    scans = of(events, LaserScan)
    assert len(scans[0].ranges_m) == 360 and np.allclose(scans[0].ranges_m, 2.0, atol=0.1)
    odometry = of(events, Odometry)
    assert len(of(events, CameraFrame)) == len(odometry) and odometry[0].twist.linear_x_m_s == pytest.approx(
        0.2
    )
    clouds = of(events, ParticleCloud)
    with_weights = [cloud for cloud in clouds if cloud.weights is not None]
    without = [cloud for cloud in clouds if cloud.weights is None]
    assert with_weights and without  # /particle_cloud (nav2_msgs) and /particlecloud (PoseArray) both read
    assert len(with_weights[0].x_m) == 200 and with_weights[0].weights.sum() == pytest.approx(1.0)
    for kind in (LaserScan, Odometry):
        stamps = [event.stamp_s for event in of(events, kind)]
        assert stamps == sorted(stamps)
    # The agent's clock is monotonic; the peer stamps with the wall clock: a scan's stamp is when it was
    # taken, so now minus the stamp is its age, small on one machine.
    now = MonotonicClock().now_s()
    assert 0.0 <= now - scans[-1].stamp_s < 10.0
    assert all(state.restamped == 0 and state.dropped_out_of_order == 0 for state in inputs.topics.values())


def test_settings_reach_nav2_as_its_parameters(peer: Nav2Peer, inputs: Ros2Inputs) -> None:
    """GIVEN the robot's amcl, controller_server and detector WHEN the agent applies settings THEN each
    node takes its parameter with the type Nav2 declares (integers; controller_frequency a double), the
    source reports each as set, apply() says True only once all were confirmed, and amcl (whose filter a
    max_particles change re-creates) is sent the last particles' estimate on /initialpose."""
    settings = NavigationSettings(
        max_particles=700, amcl_beams=30, yolo_wait_ms=150, controller_frequency_hz=10
    )
    first = inputs.apply(settings)
    poll_until(inputs, lambda _: inputs.settings_confirmed())
    assert first is False  # nothing is confirmed before the nodes answer
    assert inputs.apply(settings) is True
    taken = peer.taken
    deadline = time.monotonic() + WAIT_S
    while len(taken) < 4 and time.monotonic() < deadline:
        peer.expect(lambda line: "set" in line, 1.0)
    assert sorted(map(tuple, taken)) == [
        ("/amcl", "max_beams", 30),
        ("/amcl", "max_particles", 700),
        ("/controller_server", "controller_frequency", 10.0),
        ("/detector", "yolo_wait_ms", 150),
    ]
    assert isinstance(taken[[t[1] for t in taken].index("controller_frequency")][2], float)
    assert {report.outcome for report in inputs.reports} == {Outcome.SET}
    # Nav2's amcl re-creates its filter on a max_particles change: the last estimate went to /initialpose.
    poll_until(inputs, lambda _: bool(peer.initial_poses))
    assert inputs.initial_poses_sent == 1 and len(peer.initial_poses) == 1
    x, y, frame, variance_x, variance_yaw = peer.initial_poses[0]
    assert x > 0.0 and abs(y) < 0.05  # the robot drives along x at 0.2 m/s, its particles around it
    assert frame == "map" and 0.0 < variance_x < 0.01 and 0.0 < variance_yaw < 0.01


def test_a_silent_parameter_service_is_reported_and_never_assumed_set(
    peer: Nav2Peer, inputs: Ros2Inputs
) -> None:
    """GIVEN the robot's parameter services stop answering WHEN the agent applies settings THEN each call
    is reported unanswered and sent again, and apply() never says the settings were taken."""
    peer.send("silent")
    inputs.settings = Ros2Settings(parameter_timeout_s=0.3)
    for client in inputs._clients.values():
        client.timeout_s, client.retry_s, client.max_retry_s = 0.3, 0.05, 0.1
    settings = NavigationSettings(
        max_particles=600, amcl_beams=20, yolo_wait_ms=50, controller_frequency_hz=20
    )
    # The peer's "silent" arrives in its loop; a call answered before it is fine: wait for the silence.
    inputs.apply(settings)

    def unanswered_twice(_: list[Any]) -> bool:
        return sum(r.outcome is Outcome.UNANSWERED and r.name == "max_particles" for r in inputs.reports) >= 2

    poll_until(inputs, unanswered_twice)
    if peer.taken:  # answered before the silence began: ask for other values, which must stay unconfirmed
        inputs.apply(
            NavigationSettings(max_particles=900, amcl_beams=25, yolo_wait_ms=60, controller_frequency_hz=30)
        )
        count = len(inputs.reports)
        poll_until(
            inputs, lambda _: sum(r.outcome is Outcome.UNANSWERED for r in inputs.reports[count:]) >= 4
        )
    assert inputs.settings_confirmed() is False
    assert any("no reply within 0.3 s" in text for text in inputs.warnings)


def test_a_topic_with_another_type_is_a_one_line_error(dds_config: DdsConfig, inputs: Ros2Inputs) -> None:
    """GIVEN a participant publishing /scan as std_msgs/String (no LaserScan writer there) WHEN the source
    polls THEN one PnavError names the topic and both types."""
    stranger = Participant(dds_config)
    try:
        writer = stranger.writer(topic_name("/scan"), msgs.String, inputs._readers["scan"].qos)
        writer.write(msgs.String("not a scan"))
        with pytest.raises(PnavError) as raised:
            poll_until(inputs, lambda _: False, timeout_s=WAIT_S)
    finally:
        stranger.close()
    text = str(raised.value)
    assert "\n" not in text
    assert "/scan is published as std_msgs/msg/String (std_msgs::msg::dds_::String_)" in text
    assert "the agent reads it as sensor_msgs/msg/LaserScan (sensor_msgs::msg::dds_::LaserScan_)" in text


def test_stamps_in_the_future_and_late_messages(peer: Nav2Peer, inputs: Ros2Inputs) -> None:
    """GIVEN a robot that sends one scan stamped 5 s in the future, later one stamped 1 s before the last
    WHEN the source polls THEN the future one is given its DDS source time (never a stamp after the poll)
    and reported once; the late one is dropped and counted; the scans go on."""
    poll_until(inputs, lambda events: len(of(events, LaserScan)) >= 2)
    peer.send("future")
    poll_until(inputs, lambda _: inputs.topics["scan"].restamped >= 1)
    peer.send("late")
    poll_until(
        inputs,
        lambda events: inputs.topics["scan"].dropped_out_of_order >= 1 and len(of(events, LaserScan)) >= 3,
    )
    assert any(
        re.search(r"/scan is stamped (4\.9|5\.0)\d* s in the future", text) for text in inputs.warnings
    )
    assert any("/scan: a message" in text and "dropped" in text for text in inputs.warnings)
    assert inputs.topics["scan"].restamped == 1


def test_the_robot_vanishes_and_returns(dds_env: dict[str, str], inputs: Ros2Inputs) -> None:
    """GIVEN a robot that is killed (no goodbye on the bus) and started again WHEN the source keeps polling
    THEN the scans stop, the source reports the publishers gone once their lease ends, and the new robot's
    scans arrive without reopening anything."""
    first = Nav2Peer(dds_env)
    try:
        poll_until(inputs, lambda events: len(of(events, LaserScan)) >= 3)
        first.kill()
        poll_until(inputs, lambda _: inputs.topics["scan"].writers == 0)
        assert any("/scan: its publisher is gone" in text for text in inputs.warnings)
    finally:
        first.stop()
    second = Nav2Peer(dds_env)
    try:
        events = poll_until(inputs, lambda events: len(of(events, LaserScan)) >= 3)
        assert inputs.topics["scan"].writers >= 1
        assert of(events, MapUpdate)  # the new robot's map, transient local, reaches the running agent
    finally:
        second.stop()


def test_the_clock_offset_keeps_the_least_late_measurement_and_follows_a_step() -> None:
    """GIVEN offsets measured at each poll, each late by how long the poll took to start (0-8 ms of jitter)
    WHEN two messages 1 ms apart on the robot are stamped across two polls THEN they stay in order (the
    least-late offset is kept, not the newest); WHEN the clock steps by 0.5 s THEN the offset follows."""
    offset = ClockOffset()
    true_offset_s = 100.0
    lateness_s = [0.004, 0.0, 0.008, 0.002, 0.006]
    kept = [offset.update(true_offset_s - late) for late in lateness_s]
    assert kept == [100.0 - 0.004, 100.0, 100.0, 100.0, 100.0]
    first, second = 5.000 + kept[1], 5.001 + kept[2]  # header stamps 1 ms apart, converted in two polls
    assert second > first
    stepped = offset.update(true_offset_s - 0.5)
    assert stepped == true_offset_s - 0.5 and OFFSET_STEP_S < 0.5
