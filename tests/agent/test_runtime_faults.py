"""The agent in lock-step through faults of its parts (tests/agent/agent_rig.py): the board reset and the
serial cable pulled for 2 s, a drive whose heartbeat stops, a DVFS write the kernel refuses. Each ends in a
defined state, the agent goes on where it can, and the recording says what happened."""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).resolve().parent))
from agent_rig import LockStepRig, open_hall, sysfs_settings, with_agent_keys

from pnav.agent.inputs import Goals, InputEvent, NavigationSettings, RobotInputs
from pnav.agent.types import LaserScan, ParticleCloud
from pnav.geometry import Pose2D
from pnav.profile import load_profile
from pnav_hil.paths import default_firmware


def events(bag: Path) -> list[tuple[int, str, str]]:
    found = []
    with AnyReader([bag]) as reader:
        connections = [connection for connection in reader.connections if connection.topic == "/pnav/events"]
        for connection, stamp_ns, raw in reader.messages(connections=connections):
            message: Any = reader.deserialize(raw, connection.msgtype)
            found.append((stamp_ns, message.kind, message.text))
    return found


def test_the_board_reset_and_unplugged_comes_back_with_the_motor_relay_on(tmp_path: Path) -> None:
    """GIVEN the agent driving on the real firmware WHEN the board resets (its relays back at their boot
    state, motors off), and later its cable is pulled for 2 s (the board's failsafe opens the relay) THEN
    each time the agent reconnects by itself and switches the motor relay on again, without stopping its
    loop, and the recording counts the reconnects."""
    rig = LockStepRig("donkey", default_firmware(), tmp=tmp_path, world=open_hall(), seed=4)
    try:
        assert rig.board is not None
        agent = rig.agent(rig.options("pnav", inputs=rig.inputs(), record=tmp_path / "bag"))
        relay: list[bool] = []
        with agent:
            agent.run(duration_s=2.0)
            relay.append(rig.board.relay_states()["motors"])
            rig.board.reset()
            agent.run(duration_s=0.05)
            relay.append(rig.board.relay_states()["motors"])
            agent.run(duration_s=3.0)
            relay.append(rig.board.relay_states()["motors"])
            rig.board.unplug()
            agent.run(duration_s=2.0)
            relay.append(rig.board.relay_states()["motors"])
            rig.board.plug()
            agent.run(duration_s=4.0)
            relay.append(rig.board.relay_states()["motors"])
            steps = agent.status.steps
        assert relay == [True, False, True, False, True]
        assert steps >= (2.0 + 0.05 + 3.0 + 2.0 + 4.0) / 0.02 - 5
        kinds = [kind for _, kind, _ in events(tmp_path / "bag")]
        assert kinds.count("board_connected") == 2
        assert kinds.count("board_reset") >= 1
        texts = [text for _, kind, text in events(tmp_path / "bag") if kind == "motor_relay"]
        assert texts.count("SET_RELAYS motors=on acknowledged") == 2 and texts[-1] == "motors off"
    finally:
        rig.close()


def boardless_rig(tmp_path: Path, **agent_keys: Any) -> LockStepRig:
    return LockStepRig(
        with_agent_keys(load_profile("donkey"), optional=["board"], **agent_keys),
        None,
        tmp=tmp_path,
        world=open_hall(),
        seed=6,
    )


def test_a_drive_that_falls_silent_stops_the_robot_until_it_is_heard_again(tmp_path: Path) -> None:
    """GIVEN the agent driving WHEN one drive stops talking for 1 s (a lost node) THEN the controller
    quick-stops every drive and refuses commands; once the drive is heard again the agent resets the faults
    (every drive_reset_period_s) and the robot drives on; the recording has the fault and the reset."""
    rig = boardless_rig(tmp_path)
    try:
        agent = rig.agent(rig.options("pnav", inputs=rig.inputs(), record=tmp_path / "bag"))
        with agent:
            agent.run(duration_s=3.0)
            assert agent.status.drives == "running"
            rig.drives.bank.drives[3].muted = True
            agent.run(duration_s=1.0)
            assert agent.status.drives == "fault"
            stopped = [state.state for state in rig.drives.bank.wheel_states()]
            x_before = rig.world.true_pose[0]
            rig.drives.bank.drives[3].muted = False
            agent.run(duration_s=4.0)
            assert agent.status.drives == "running"
            assert rig.world.true_pose[0] > x_before + 0.5
        assert stopped.count("QUICK STOP ACTIVE") >= 3
        kinds = [kind for _, kind, _ in events(tmp_path / "bag")]
        assert "drive_fault" in kinds and "drives_ok" in kinds
        resets = [text for _, kind, text in events(tmp_path / "bag") if kind == "drives_reset"]
        assert resets[-1] == "faults cleared, drives enabled"
    finally:
        rig.close()


def test_a_refused_dvfs_write_is_recorded_and_the_loop_goes_on(tmp_path: Path) -> None:
    """GIVEN the agent saving power under pnav WHEN the kernel starts refusing the CPU's max_freq file (it is
    not writable any more) THEN each decision that needs a write records the DVFS error, the governors are
    put back as far as they can be, the robot keeps driving; once the file is back the clocks are held again
    and the exit restores them all."""
    rig = boardless_rig(tmp_path)
    try:
        boot = sysfs_settings(rig.jetson)
        target = rig.jetson.sysfs.policy_dir(6) / "scaling_max_freq"
        agent = rig.agent(rig.options("pnav", inputs=rig.inputs(), record=tmp_path / "bag"))
        with agent:
            agent.run(duration_s=2.0)  # performance: the fastest pair held
            saved = target.read_text()
            # Writing a folder fails as a refused write does (EISDIR); the virtual Jetson, which would fail to
            # read it, holds still meanwhile.
            rig.jetson_frozen = True
            target.unlink()
            target.mkdir()
            x_before = rig.world.true_pose[0]
            agent.run(duration_s=4.0)  # power saving wants lower clocks: every write of policy6 fails
            refused = [text for _, kind, text in events_so_far(agent) if kind == "dvfs_error"]
            moved_m = rig.world.true_pose[0] - x_before
            target.rmdir()
            target.write_text(saved)
            rig.jetson_frozen = False
            agent.run(duration_s=2.0)
            errors = agent.status.dvfs_errors
            held = sysfs_settings(rig.jetson)
        assert len(refused) == 1 and "scaling_max_freq" in refused[0] and "restoring" in refused[0], refused[
            :3
        ]
        assert errors >= 10  # a refusal at each decision that wanted the lower pair
        assert moved_m > 1.0
        assert (
            held["policy0/scaling_min_freq"]
            == held["policy0/scaling_max_freq"]
            != boot["policy0/scaling_max_freq"]
        )
        assert sysfs_settings(rig.jetson) == boot
    finally:
        target = rig.jetson.sysfs.policy_dir(6) / "scaling_max_freq"
        if target.is_dir():
            shutil.rmtree(target)
        rig.close()


def events_so_far(agent: Any) -> list[tuple[int, str, str]]:
    """The events recorded so far (the bag is readable while it is written: checkpointed every second)."""
    agent.recorder.checkpoint()
    return events(agent.options.record)


class BadInputs(RobotInputs):
    """The world's stack, with bad messages mixed in every poll: a scan with NaN angles, a particle cloud
    with no particles, a scan stamped 10 s ahead (another clock), goals that are not finite."""

    name = "bad"

    def __init__(self, inner: RobotInputs) -> None:
        self.inner = inner

    def open(self) -> None:
        self.inner.open()

    def poll(self, now_s: float) -> list[InputEvent]:
        nan = math.nan
        bad: list[InputEvent] = [
            LaserScan(now_s, nan, nan, np.ones(10), 0.1, 10.0),
            ParticleCloud(now_s, np.zeros(0), np.zeros(0), np.zeros(0)),
            LaserScan(now_s + 10.0, -1.0, 0.1, np.ones(10), 0.1, 10.0),
            Goals(now_s, (Pose2D(nan, 0.0, 0.0),), False),
        ]
        return self.inner.poll(now_s) + bad

    def apply(self, settings: NavigationSettings) -> bool:
        return self.inner.apply(settings)

    def close(self) -> None:
        self.inner.close()


def test_inputs_the_parts_refuse_are_dropped_counted_and_recorded_once(tmp_path: Path) -> None:
    """GIVEN a robot stack that mixes bad messages into every poll WHEN the agent runs 3 s THEN it drives
    on (the good goals stand), counts every refused input, and records each kind of refusal once."""
    rig = boardless_rig(tmp_path)
    try:
        agent = rig.agent(rig.options("pnav", inputs=BadInputs(rig.inputs()), record=tmp_path / "bag"))
        with agent:
            agent.run(duration_s=3.0)
            assert agent.goals and agent.goals[0].x_m == 25.0
        assert rig.record.max_wheel_rpm > 500.0
        assert agent.status.inputs_refused == 4 * agent.status.steps
        refused = [text for _, kind, text in events(tmp_path / "bag") if kind == "input_refused"]
        assert (
            len(refused) == len(set(refused)) and 4 <= len(refused) <= 6
        )  # the stamps in the texts vary little
        assert any("not finite" in text for text in refused) and any("future" in text for text in refused)
        assert any("no particles" in text for text in refused)
    finally:
        rig.close()


class GoalsOffTheMap(BadInputs):
    """The world's stack, its goals moved off the map: the planner fails every cycle, for good."""

    name = "off-the-map"

    def poll(self, now_s: float) -> list[InputEvent]:
        return [
            Goals(event.stamp_s, (Pose2D(500.0, 500.0, 0.0),), False) if isinstance(event, Goals) else event
            for event in self.inner.poll(now_s)
        ]


def test_a_goal_that_cannot_be_reached_is_recorded_once_not_every_cycle(tmp_path: Path) -> None:
    """GIVEN a goal off the map (the planner fails on every cycle while the drives take its stop commands)
    WHEN the agent runs 2 s THEN the robot holds still and the failure is recorded once (it was recorded on
    every planner cycle: 5,907 events in one experiment case)."""
    rig = boardless_rig(tmp_path)
    try:
        agent = rig.agent(rig.options("pnav", inputs=GoalsOffTheMap(rig.inputs()), record=tmp_path / "bag"))
        with agent:
            agent.run(duration_s=2.0)
            assert agent.status.planner == "FAILED" and agent.status.commands > 20
        failed = [text for _, kind, text in events(tmp_path / "bag") if kind == "goal_failed"]
        assert len(failed) == 1 and "outside the map" in failed[0], failed
        assert rig.record.max_wheel_rpm < 1.0
    finally:
        rig.close()


@pytest.mark.parametrize("retry_s", [2.0, 0.0])
def test_a_failed_goal_is_tried_again_after_goal_retry_s(tmp_path: Path, retry_s: float) -> None:
    """GIVEN a goal the planner cannot reach (off the map; in the warehouse a person standing on a
    waypoint failed the goal, and the patrol ended there) WHEN the agent runs 7 s with goal_retry_s = 2
    THEN after each failure it holds still for 2 s and tries the goal again (a goal_retry event each time;
    the failure, the same each time, recorded once); with goal_retry_s = 0 it fails and stays failed."""
    rig = boardless_rig(tmp_path, goal_retry_s=retry_s)
    try:
        agent = rig.agent(rig.options("pnav", inputs=GoalsOffTheMap(rig.inputs()), record=tmp_path / "bag"))
        with agent:
            agent.run(duration_s=7.0)
        recorded = events(tmp_path / "bag")
        failed = [stamp_ns / 1e9 for stamp_ns, kind, _ in recorded if kind == "goal_failed"]
        retries = [stamp_ns / 1e9 for stamp_ns, kind, _ in recorded if kind == "goal_retry"]
        if retry_s > 0:
            assert len(retries) == 3 and len(failed) == 1, (failed, retries)
            gaps = np.diff([failed[0], *retries])
            assert np.all((gaps >= retry_s) & (gaps <= retry_s + 0.1)), gaps
        else:
            assert retries == [] and len(failed) == 1
        assert rig.record.max_wheel_rpm < 1.0
    finally:
        rig.close()
