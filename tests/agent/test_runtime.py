"""The Agent in lock-step on real parts: the real firmware in simavr, the virtual CiA 402 drives over canopen,
the virtual Jetson's sysfs tree and tegrastats lines, a Box2D world (tests/agent/agent_rig.py).

One run of the pnav policy in an open hall (module fixture) answers most questions: the drives turn, the
clocks written to sysfs follow the coordinator, the robot's stack gets the settings, the recording opens
and `pnav train` learns from it, and the safe exit leaves the drives quick-stopped, the clocks restored and
the motor relay off. Shorter runs without the board check the other policies, determinism and faults."""

from __future__ import annotations

import io
import math
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_reading import read_bag

sys.path.insert(0, str(Path(__file__).resolve().parent))
from agent_rig import LockStepRig, open_hall, sysfs_settings, with_agent_keys

from pnav.agent.inputs import InputEvent, NavigationSettings, RobotInputs
from pnav.agent.runtime import Agent, PoseKeeper, cloud_estimate, compose, inverse
from pnav.agent.types import ParticleCloud
from pnav.errors import PnavError
from pnav.geometry import Pose2D
from pnav.profile import Profile, load_profile
from pnav_hil.paths import default_firmware

HALL_RUN_S = 30.0
CPU_LEVELS_KHZ = {1190400, 1420800, 1651200, 1881600, 2035200, 2188800, 2265600}


def firmware() -> Path:
    elf = default_firmware()
    if not elf.is_file():
        pytest.fail(f"{elf} is missing; build it with `make firmware` (make test does)")
    return elf


@dataclass
class HallRun:
    rig: LockStepRig
    agent: Agent
    inputs: Any
    bag: Path
    boot: dict[str, str]
    during: list[dict[str, str]] = field(default_factory=list)
    relay_during: list[bool] = field(default_factory=list)
    decisions: list[tuple[float, float]] = field(default_factory=list)
    after: dict[str, str] = field(default_factory=dict)
    relay_after: bool | None = None
    drive_states_after: list[str] = field(default_factory=list)
    wheel_rpm_after: list[float] = field(default_factory=list)
    start_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory) -> Iterator[HallRun]:
    tmp = tmp_path_factory.mktemp("hall")
    rig = LockStepRig("donkey", firmware(), tmp=tmp, world=open_hall(), seed=3)
    try:
        inputs = rig.inputs()
        bag = tmp / "bag"
        agent = rig.agent(rig.options("pnav", inputs=inputs, record=bag))
        run = HallRun(rig, agent, inputs, bag, sysfs_settings(rig.jetson), start_pose=rig.world.true_pose)
        with agent:
            for _ in range(int(HALL_RUN_S)):
                agent.run(duration_s=1.0)
                run.during.append(sysfs_settings(rig.jetson))
                assert rig.board is not None
                run.relay_during.append(rig.board.relay_states()["motors"])
                decision = agent.last_decision
                if decision is not None:
                    run.decisions.append((decision.cpu_mhz, decision.gpu_mhz))
        run.end_pose = rig.world.true_pose
        run.after = sysfs_settings(rig.jetson)
        assert rig.board is not None
        # What the board does next on its own time line: the relay state the agent left.
        rig.board.advance_us(50_000)
        run.relay_after = rig.board.relay_states()["motors"]
        states = rig.drives.bank.wheel_states()
        run.drive_states_after = [state.state for state in states]
        run.wheel_rpm_after = [state.velocity_rpm for state in states]
        yield run
    finally:
        rig.close()


def test_pnav_drives_the_robot_towards_its_goal(hall: HallRun) -> None:
    """GIVEN the agent on the real firmware, the virtual drives and Jetson, and the world's stack
    WHEN it runs the pnav policy for 30 simulated seconds THEN it commanded the drives over canopen (the
    wheels turned), the body moved towards the first goal 20 m ahead, and the status counts its work."""
    status = hall.agent.status
    assert hall.rig.record.max_wheel_rpm > 1000.0
    moved_m = hall.end_pose[0] - hall.start_pose[0]
    assert moved_m > 5.0, moved_m
    assert abs(hall.end_pose[1] - hall.start_pose[1]) < 1.0
    assert status.commands > 200 and status.scans >= 5 * HALL_RUN_S - 2
    assert status.decisions == status.scans
    assert hall.agent.warnings == [] or all("datasheet defaults" in w for w in hall.agent.warnings)


def test_pnav_writes_the_coordinators_clocks_to_sysfs(hall: HallRun) -> None:
    """GIVEN the same run WHEN the coordinator saves power in the open hall THEN the CPU and GPU limits in
    the virtual Jetson's sysfs were pinned (min = max) to the decision's lowest pair, below the boot
    maximum; the robot's stack was handed the power-saving settings; the Jetson's rails fell."""
    pinned = [
        snapshot
        for snapshot in hall.during
        if snapshot["policy0/scaling_min_freq"] == snapshot["policy0/scaling_max_freq"]
        and snapshot["gpu/min_freq"] == snapshot["gpu/max_freq"]
    ]
    assert len(pinned) >= len(hall.during) - 3, hall.during
    saving = [s for s in pinned if int(s["policy0/scaling_max_freq"]) < 2265600]
    assert saving, "the coordinator never lowered the clocks"
    assert all(int(s[f"policy{p}/scaling_max_freq"]) in CPU_LEVELS_KHZ for s in pinned for p in (0, 2, 4, 6))
    assert (2188.8, 420.75) in hall.decisions  # the lowest GPU at the CPU that keeps the tasks' pace
    modes = load_profile("donkey").section("coordinator")
    for mode in ("power_saving", "performance"):
        table = modes.section(mode)
        keys = ("max_particles", "amcl_beams", "yolo_wait_ms", "controller_frequency_hz")
        assert NavigationSettings(*(table.get_int(key) for key in keys)) in hall.inputs.applied


def test_the_safe_exit_restores_clocks_stops_drives_and_opens_the_relay(hall: HallRun) -> None:
    """GIVEN the run's end WHEN the agent closes THEN every governor and limit is as it was at boot, the
    drives hold a quick stop at rest (not just disabled), and the motor relay, on throughout the run, is
    off."""
    assert hall.after == hall.boot
    assert all(hall.relay_during)
    assert hall.relay_after is False
    assert hall.drive_states_after == ["QUICK STOP ACTIVE"] * 4
    assert all(abs(rpm) < 5.0 for rpm in hall.wheel_rpm_after)


def test_the_recording_holds_what_the_experiment_and_train_read(hall: HallRun) -> None:
    """GIVEN the run's bag WHEN read with rosbags' AnyReader THEN it holds the board's motor rail while the
    wheels turned, the Jetson's rails and clocks per tegrastats line, the TTC at the scan rate, each
    decision with its clocks, the commands and the drives' feedback, the inputs and the agent's events, in
    time order."""
    topics = read_bag(hall.bag)
    for topic in (
        "/pdms/power",
        "/pdms/relays",
        "/jetson/power",
        "/jetson/clocks",
        "/scan",
        "/particlecloud",
        "/map",
        "/pnav/goals",
        "/plan",
        "/local_plan",
        "/cmd_vel",
        "/drives/feedback",
        "/pnav/monitors",
        "/pnav/decision",
        "/pnav/events",
        "/pdms/link",
    ):
        assert topics.get(topic), topic
    monitors = [message for _, message in topics["/pnav/monitors"]]
    assert abs(len(monitors) - 5 * HALL_RUN_S) <= 3
    decisions = [message for _, message in topics["/pnav/decision"]]
    assert {d.mode for d in decisions} == {"power_saving", "performance"}
    saving = [d for d in decisions if d.mode == "power_saving"]
    assert all(d.requested_cpu_mhz == pytest.approx(d.cpu_mhz) for d in saving)
    assert all(d.policy == "pnav" and d.settings_accepted for d in decisions)
    motor = [
        rail.power_w
        for _, sample in topics["/pdms/power"]
        for rail in sample.rails
        if rail.rail == "motor_24v"
    ]
    assert max(motor) > 15.0 and min(motor) < 1.0  # driving, and after the relay opened
    assert len(topics["/jetson/power"]) >= 9 * HALL_RUN_S
    kinds = [message.kind for _, message in topics["/pnav/events"]]
    assert kinds[0] in ("warning", "motor_relay", "started") and kinds[-1] == "stopped"
    assert "drives_stopped" in kinds and "dvfs_restored" in kinds and "motor_relay" in kinds
    states = [dict(zip(m.names, (bool(on) for on in m.on), strict=True)) for _, m in topics["/pdms/relays"]]
    assert any(state["motors"] for state in states) and not states[-1]["motors"]


def test_pnav_train_reads_every_series_of_the_agents_bag(hall: HallRun) -> None:
    """GIVEN the run's bag WHEN `pnav train` reads it THEN it finds every series it fits from (commands,
    feedback, the board's motor rail, the Jetson's rails and clocks), aligned in time; a 30 s run under the
    pnav policy (two clock pairs) is too little to fit alone, and the fit says so in one line (a training
    set needs the clocks swept: `pnav sim profile`, which `pnav train` takes alongside the agent's bags)."""
    from pnav.agent.training import TrainingError, read_recording, train

    recording = read_recording(hall.bag, "motor_24v")
    assert len(recording.command_s) > 300 and len(recording.feedback_s) > 5 * len(recording.command_s) // 4
    assert float(np.max(recording.motor_w)) > 15.0
    assert set(recording.jetson_rails_w) >= {"CPU", "GPU", "SOC", "VDDRQ", "SYS5V"}
    assert len(recording.jetson_s) >= 9 * HALL_RUN_S
    assert float(np.min(recording.cpu_mhz)) < 2200.0 and float(np.max(recording.cpu_mhz)) > 2260.0
    assert float(np.min(recording.gpu_mhz)) < 430.0 and float(np.max(recording.gpu_mhz)) > 1370.0
    assert recording.end_s - recording.start_s == pytest.approx(HALL_RUN_S, abs=1.0)
    with pytest.raises(TrainingError) as error:
        train([hall.bag], load_profile("donkey"))
    message = str(error.value)
    assert ("clock levels" in message or "too little data" in message) and "\n" not in message


# ------------------------------------------------------------------------------- runs without a board


def boardless(profile: str = "donkey", **keys: Any) -> Profile:
    return with_agent_keys(load_profile(profile), optional=["board"], **keys)


def run_agent(
    tmp: Path, policy: str, seconds: int, **options: Any
) -> tuple[LockStepRig, Agent, Any, list[dict[str, str]]]:
    """A lock-step run without the board; the sysfs settings after each simulated second."""
    rig = LockStepRig(boardless(), None, tmp=tmp, world=open_hall(), seed=5)
    inputs = rig.inputs()
    agent = rig.agent(rig.options(policy, inputs=inputs, **options))
    during = []
    with agent:
        for _ in range(seconds):
            agent.run(duration_s=1.0)
            during.append(sysfs_settings(rig.jetson))
    return rig, agent, inputs, during


@pytest.mark.parametrize("policy", ["default", "udvfs"])
def test_the_baselines_run_without_a_power_model_and_leave_the_knobs_alone(
    tmp_path: Path, policy: str
) -> None:
    """GIVEN no power model WHEN the agent runs the SP baselines THEN it drives with the plain planner
    (theta 0), makes no decisions and hands the robot no settings; under default the governors keep the
    clocks (sysfs as at boot), under udvfs its levels are held (min = max) from its first period on."""
    boot: dict[str, str] = {}
    rig, agent, inputs, during = run_agent(tmp_path, policy, 4, power_model=None, record=tmp_path / "bag")
    try:
        boot = sysfs_settings(rig.jetson)
        assert agent.coordinator is None and agent.status.decisions == 0
        assert agent.planner is not None and agent.planner.settings.theta_power == 0.0
        assert inputs.applied == []
        assert rig.record.max_wheel_rpm > 500.0
        topics = read_bag(tmp_path / "bag")
        assert "/pnav/decision" not in topics and topics["/pnav/monitors"] and topics["/cmd_vel"]
        if policy == "default":
            assert all(snapshot == boot for snapshot in during)
        else:
            assert all(
                snapshot["policy0/scaling_min_freq"] == snapshot["policy0/scaling_max_freq"]
                for snapshot in during
            )
            assert all(snapshot["gpu/min_freq"] == snapshot["gpu/max_freq"] for snapshot in during)
    finally:
        rig.close()


def test_a_lockstep_run_is_deterministic(tmp_path: Path) -> None:
    """GIVEN two lock-step runs of the pnav policy on the same seed WHEN they record THEN the commands and
    the decisions are the same, message for message."""
    runs = []
    for index in range(2):
        folder = tmp_path / f"run{index}"
        folder.mkdir()
        rig, _, _, _ = run_agent(folder, "pnav", 4, record=folder / "bag")
        rig.close()
        topics = read_bag(folder / "bag")
        runs.append(
            (
                [(stamp, m.twist.linear.x, m.twist.angular.z) for stamp, m in topics["/cmd_vel"]],
                [
                    (stamp, m.mode, m.cpu_mhz, m.gpu_mhz, m.velocity_cap_mps)
                    for stamp, m in topics["/pnav/decision"]
                ],
                [(stamp, m.ttc_window_s) for stamp, m in topics["/pnav/monitors"]],
            )
        )
    assert runs[0] == runs[1]
    assert len(runs[0][0]) > 50


def test_no_thread_of_the_agent_runs_in_lockstep(tmp_path: Path) -> None:
    """GIVEN a lock-step agent WHEN it runs THEN it started no link thread, no DVFS watchdog and no
    tegrastats reader (only the CAN library's receivers, which the rig's clock lets settle)."""
    rig = LockStepRig(boardless(), None, tmp=tmp_path, world=open_hall(), seed=5)
    try:
        agent = rig.agent(rig.options("pnav", inputs=rig.inputs()))
        with agent:
            agent.run(duration_s=1.0)
            names = {thread.name for thread in threading.enumerate()}
        assert agent.link is None
        assert not names & {"pnav-board-link", "pnav-dvfs-watchdog", "tegrastats-stream", "tegrastats"}
    finally:
        rig.close()


class FailingInputs(RobotInputs):
    """A robot stack that breaks after `after` polls (a fault of the agent's own side)."""

    name = "failing"

    def __init__(self, inner: RobotInputs, after: int) -> None:
        self.inner = inner
        self.after = after
        self.polls = 0
        self.closed = False

    def open(self) -> None:
        self.inner.open()

    def poll(self, now_s: float) -> list[InputEvent]:
        self.polls += 1
        if self.polls > self.after:
            raise RuntimeError("the stack's node crashed")
        return self.inner.poll(now_s)

    def apply(self, settings: NavigationSettings) -> bool:
        return self.inner.apply(settings)

    def close(self) -> None:
        self.closed = True


def test_an_exception_mid_run_still_leaves_the_robot_safe(tmp_path: Path) -> None:
    """GIVEN the agent driving under pnav WHEN an exception escapes a step THEN it propagates, and the
    safe exit ran first: drives quick-stopped at rest, clocks restored, inputs closed, the bag readable
    with its last events."""
    rig = LockStepRig(boardless(), None, tmp=tmp_path, world=open_hall(), seed=5)
    try:
        boot = sysfs_settings(rig.jetson)
        inputs = FailingInputs(rig.inputs(), after=150)
        agent = rig.agent(rig.options("pnav", inputs=inputs, record=tmp_path / "bag"))
        with pytest.raises(RuntimeError, match="crashed"), agent:
            agent.run(duration_s=10.0)
        assert rig.record.max_wheel_rpm > 500.0
        assert sysfs_settings(rig.jetson) == boot
        assert [state.state for state in rig.drives.bank.wheel_states()] == ["QUICK STOP ACTIVE"] * 4
        assert inputs.closed
        kinds = [message.kind for _, message in read_bag(tmp_path / "bag")["/pnav/events"]]
        assert kinds[-3:] == ["drives_stopped", "dvfs_restored", "stopped"]
    finally:
        rig.close()


def test_the_status_line_names_mode_clocks_ttc_and_power(tmp_path: Path) -> None:
    """GIVEN an agent not quiet WHEN it runs 2.5 s THEN it printed a status line each second with the
    policy and mode, both clocks, the TTC and the rail powers; quiet, it prints nothing."""
    for quiet in (False, True):
        stream = io.StringIO()
        folder = tmp_path / str(quiet)
        folder.mkdir()
        rig = LockStepRig(boardless(), None, tmp=folder, world=open_hall(), seed=5)
        try:
            agent = rig.agent(rig.options("pnav", inputs=rig.inputs(), quiet=quiet, status_stream=stream))
            with agent:
                agent.run(duration_s=2.5)
        finally:
            rig.close()
        lines = stream.getvalue().splitlines()
        if quiet:
            assert lines == []
            continue
        assert len(lines) == 3, lines
        last = lines[-1]
        for word in (
            "pnav",
            "performance",
            "cpu 2265 MHz",
            "gpu 1377 MHz",
            "ttc",
            "motor",
            "jetson 36",
            "drives",
        ):
            assert word in last, last


def test_policies_that_decide_need_the_power_model(tmp_path: Path) -> None:
    """GIVEN no model file at the profile's model_path WHEN the pnav policy starts THEN one line names the
    file and how to make one (pnav sim profile, pnav train), and nothing was opened."""
    profile = with_agent_keys(load_profile("donkey"), optional=["board"])
    raw = dict(profile.raw)
    raw["power_model"] = {**dict(raw["power_model"]), "model_path": str(tmp_path / "none.json")}
    rig = LockStepRig(Profile(profile.path, raw), None, tmp=tmp_path, world=open_hall())
    try:
        agent = rig.agent(rig.options("pnav+udvfs", power_model=None, inputs=rig.inputs()))
        with pytest.raises(PnavError) as error:
            agent.start()
        message = str(error.value)
        assert "\n" not in message and str(tmp_path / "none.json") in message
        assert "pnav sim profile" in message and "pnav train" in message
        assert agent.dvfs is None and agent.controller is None
    finally:
        rig.close()


# ---------------------------------------------------------------------------------------- the pose


def test_compose_and_inverse_are_the_frame_algebra() -> None:
    """GIVEN poses WHEN composed with their inverse THEN the identity; composition moves a body-frame point
    into the parent frame."""
    a = Pose2D(1.0, 2.0, 0.5)
    b = Pose2D(-0.3, 0.7, -1.2)
    identity = compose(a, inverse(a))
    assert (identity.x_m, identity.y_m, identity.yaw_rad) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    moved = compose(Pose2D(1.0, 0.0, math.pi / 2), Pose2D(1.0, 0.0, 0.0))
    assert (moved.x_m, moved.y_m) == pytest.approx((1.0, 1.0))
    assert compose(compose(a, b), inverse(b)).x_m == pytest.approx(a.x_m)


def test_the_pose_keeper_corrects_odometry_with_the_localization() -> None:
    """GIVEN odometry drifting from the truth and a particle cloud at the truth at t = 1 s WHEN the pose
    is asked for at t = 2 s THEN it is the truth at 1 s moved by the odometry since 1 s; between poses the
    odometry is interpolated."""
    keeper = PoseKeeper()
    for step in range(21):
        t_s = step * 0.1
        keeper.add_odometry(t_s, Pose2D(0.5 * t_s, 0.0, 0.0))  # odometry says 0.5 m/s along x
    halfway = keeper.odometry_at(1.05)
    assert halfway is not None and halfway.x_m == pytest.approx(0.525)
    cloud = ParticleCloud(1.0, np.full(10, 3.0), np.full(10, 4.0), np.full(10, math.pi / 2))
    estimate = cloud_estimate(cloud)
    assert estimate is not None
    keeper.add_estimate(1.0, estimate)
    pose = keeper.map_pose()
    assert pose is not None
    assert (pose.x_m, pose.y_m, pose.yaw_rad) == pytest.approx((3.0, 4.5, math.pi / 2))


class CollectingSink:
    """A sink of the agent's records (what a ROS publisher of its monitors and decisions would be)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.closed = False

    def close(self) -> None:
        self.closed = True

    def __getattr__(self, name: str) -> Any:
        return lambda *args: self.calls.append((name, args))


def test_extra_sinks_get_every_record_without_a_bag(tmp_path: Path) -> None:
    """GIVEN a sink passed in AgentOptions.sinks and no bag WHEN the agent runs 2 s under pnav THEN the sink
    got a monitor record and a decision per scan, the commands and the drives' feedback, and was closed at
    the exit."""
    sink = CollectingSink()
    rig = LockStepRig(boardless(), None, tmp=tmp_path, world=open_hall(), seed=5)
    try:
        agent = rig.agent(rig.options("pnav", inputs=rig.inputs(), sinks=(sink,)))
        with agent:
            agent.run(duration_s=2.0)
    finally:
        rig.close()
    names = [name for name, _ in sink.calls]
    assert names.count("monitors") == names.count("decision") == agent.status.scans >= 9
    assert names.count("command") == agent.status.commands > 0 and "drive_feedback" in names
    assert sink.closed
