"""The closed loop: the agent (pnav.agent.runtime.Agent, pnav agent's code unchanged) drives the virtual
robot in the rig under each policy, every watt it measures having travelled the real path (the firmware in
simavr, the host's link and parser). A short loop keeps the suite quick: the TurtleBot from the office's
first waypoint 1.5 m down the corridor and back (about 18 s of simulated time, no people).

Each policy runs once per session (module fixture); the tests read its rig.json (the rig's ground truth)
and the agent's bag (what the host measured)."""

from __future__ import annotations

import gc
import json
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from bag_reading import read_bag

from pnav_hil.rig import RigConfig
from pnav_hil.rig.result import RIG_FILE, RigRun
from pnav_hil.rig.run import BAG, power_model_for, run_rig

pytestmark = pytest.mark.hil

WAYPOINTS = ((1.5, 1.25), (3.0, 1.25))
SEED = 3
POLICY_NAMES = ("default", "udvfs", "pnav", "pnav+udvfs")
# The board's reading of the motor rail against the truth (test_timeline.py): +-2 % and three ADC steps.
READING_ERROR = 0.02
MOTOR_LOW_END_W = 3 * 0.0049 * 24.0


def config(policy: str, firmware: Path, **options: Any) -> RigConfig:
    settings: dict[str, Any] = {"max_seconds": 60.0, **options}
    return RigConfig(
        "turtlebot_waffle",
        "office",
        policy,
        loops=1,
        seed=SEED,
        waypoints=WAYPOINTS,
        people=0,
        firmware=firmware,
        **settings,
    )


@dataclass
class Runs:
    """Each policy's run, made when a test first asks for it."""

    folder: Path
    firmware: Path
    model: Path
    done: dict[str, tuple[RigRun, Path]] = field(default_factory=dict)

    def get(self, policy: str) -> tuple[RigRun, Path]:
        if policy not in self.done:
            out = self.folder / policy.replace("+", "-")
            run = run_rig(config(policy, self.firmware), out, power_model=self.model)
            self.done[policy] = (run, out)
        return self.done[policy]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, firmware_elf: Path) -> Runs:
    folder = tmp_path_factory.mktemp("closed-loop")
    return Runs(folder, firmware_elf, power_model_for("turtlebot_waffle", folder / "models"))


@pytest.mark.parametrize("policy", POLICY_NAMES)
def test_each_policy_drives_the_loop(runs: Runs, policy: str) -> None:
    """GIVEN the agent in the rig under one policy WHEN it drives the loop THEN the robot reaches both
    waypoints in turn (the ground truth: its true pose, not the agent's belief), the run stops because the
    loop is done, the agent ran to its safe exit without an error, and its bag holds its commands."""
    run, out = runs.get(policy)
    assert run.agent_error == ""
    assert run.stop_reason == "1 loop(s) done"
    assert run.loops_completed == 1
    loop = run.loops[0]
    assert len(loop.reached_s) == 2 and loop.finish_s is not None and loop.finish_s < 45.0
    topics = read_bag(out / BAG)
    assert len(topics["/cmd_vel"]) > 100
    # MCL's estimate stayed with the true pose (what the experiment's localization error is made of).
    errors = [math.dist(s.estimate[:2], s.true_pose[:2]) for s in run.scans if s.estimate is not None]
    assert max(errors) < 0.2


def test_the_telemetry_path_carried_the_motor_power(runs: Runs) -> None:
    """GIVEN the SP run WHEN the board's motor_24v readings in the agent's bag (the firmware in simavr, the
    host's link and power meter) are set beside the motor model's true power at the same instants
    THEN they track it within the sensor's error while the robot drives."""
    run, out = runs.get("default")
    power = read_bag(out / BAG)["/pdms/power"]
    truth_t = np.array([sample.stamp_s for sample in run.rails])
    truth_w = np.array([sample.rails_w["motor_24v"] for sample in run.rails])
    pairs = []
    for stamp_ns, message in power:
        rail = next(r for r in message.rails if r.rail == "motor_24v")
        t = stamp_ns / 1e9
        index = int(np.argmin(np.abs(truth_t - t)))
        if abs(truth_t[index] - t) < 0.06 and not math.isnan(rail.power_w):
            pairs.append((rail.power_w, truth_w[index]))
    measured, true = np.array(pairs).T
    assert len(pairs) > 500 and true.max() > 1.5 * true.min()  # it drove, braked and turned
    # Window by window within the band (a window ends up to one step off its truth sample)...
    assert np.mean(np.abs(measured - true) <= READING_ERROR * true + MOTOR_LOW_END_W + 0.1) > 0.95
    # ... and on average within the sensor's error.
    assert abs(measured.mean() - true.mean()) <= READING_ERROR * true.mean() + MOTOR_LOW_END_W


@pytest.mark.parametrize("policy", ["udvfs", "pnav", "pnav+udvfs"])
def test_the_dvfs_writes_reached_the_virtual_jetson(runs: Runs, policy: str) -> None:
    """GIVEN a run whose policy sets clocks WHEN the clocks it requested (the agent's decisions and its
    /jetson/clocks) are set beside the virtual Jetson's own (the rig's truth) THEN the Jetson ran below its
    top clocks (the writes reached its sysfs tree and its governors obeyed), and the agent read the clocks
    back from tegrastats; under SP (default) the governors kept the top clocks all along."""
    run, out = runs.get(policy)
    cpu = [sample.cpu_mhz for sample in run.jetson]
    gpu = [sample.gpu_mhz for sample in run.jetson]
    assert min(cpu) < 2265.6 or min(gpu) < 1377.0
    topics = read_bag(out / BAG)
    # What the agent read back from the tegrastats lines is what the Jetson ran (tegrastats prints whole MHz).
    ran = {(math.floor(c), math.floor(g)) for c, g in zip(cpu, gpu, strict=True)}
    read_back = {
        (math.floor(float(np.nanmax(m.cpu_mhz))), math.floor(m.gpu_mhz)) for _, m in topics["/jetson/clocks"]
    }
    assert read_back <= ran and len(read_back) > 1
    if policy.startswith("pnav"):
        decisions = [message for _, message in topics["/pnav/decision"]]
        saving = [d for d in decisions if d.mode == "power_saving"]
        assert saving and all(d.settings_accepted for d in decisions)
        if policy == "pnav":  # the coordinator's own clocks (pnav+udvfs leaves them to uDVFS)
            held = {round(d.requested_cpu_mhz, 1) for d in saving}
            assert held <= {round(value, 1) for value in cpu}
    sp, _ = runs.get("default")
    sp_tail = sp.jetson[len(sp.jetson) // 4 :]  # past the GPU governor's ramp up from its boot clock
    assert {sample.cpu_mhz for sample in sp_tail} == {2265.6}


def board_and_jetson_w(out: Path) -> tuple[float, float]:
    """The mean robot total from the board (W) and the Jetson's tegrastats total (W), as the host
    measured them."""
    topics = read_bag(out / BAG)
    board = [m.total_power_w for _, m in topics["/pdms/power"] if not math.isnan(m.total_power_w)]
    jetson = [m.total_mw / 1000.0 for _, m in topics["/jetson/power"]]
    return float(np.mean(board)), float(np.mean(jetson))


def test_pnav_uses_less_power_than_sp_on_the_same_seed(runs: Runs) -> None:
    """GIVEN SP (default) and pNav on the same seed and loop WHEN their power is taken from what the host
    measured (the board's total, tegrastats' Jetson rails) THEN pNav's is lower on both, by a wide margin on
    the Jetson (power-saving clocks), and the true total agrees."""
    sp_board, sp_jetson = board_and_jetson_w(runs.get("default")[1])
    pnav_board, pnav_jetson = board_and_jetson_w(runs.get("pnav")[1])
    assert pnav_board < 0.9 * sp_board
    assert pnav_jetson < 0.8 * sp_jetson
    true_sp = np.mean([s.jetson_w for s in runs.get("default")[0].rails])
    true_pnav = np.mean([s.jetson_w for s in runs.get("pnav")[0].rails])
    assert true_pnav < 0.8 * true_sp


def test_the_same_seed_gives_the_same_report_byte_for_byte(runs: Runs, tmp_path: Path) -> None:
    """GIVEN the pNav run WHEN it runs again with the same seed THEN its rig.json is the same, byte for byte
    (every step of every part, the firmware's bytes and the agent's decisions included, is deterministic)."""
    _, first = runs.get("pnav")
    again = run_rig(config("pnav", runs.firmware), tmp_path / "again", power_model=runs.model)
    assert again.loops_completed == 1
    assert (tmp_path / "again" / RIG_FILE).read_bytes() == (first / RIG_FILE).read_bytes()
    decisions = [m.reason for _, m in read_bag(first / BAG)["/pnav/decision"]]
    assert decisions == [m.reason for _, m in read_bag(tmp_path / "again" / BAG)["/pnav/decision"]]


def reachable(root: object, limit: int = 2_000_000) -> Iterator[object]:
    """Every object reachable from root through references (bounded): what root holds. Classes, modules and
    modules' globals are left out: they are the process's, shared by everything in it (a function's
    __globals__ reaches every thread of the process through the threading module)."""
    import types

    shared = {id(vars(module)) for module in list(sys.modules.values()) if module is not None}
    seen = {id(root)}
    todo = [root]
    while todo and len(seen) < limit:
        item = todo.pop()
        yield item
        for child in gc.get_referents(item):
            # type(), not isinstance(): some objects (canopen's placeholder network) raise on any attribute.
            if id(child) in seen or id(child) in shared or issubclass(type(child), (type, types.ModuleType)):
                continue
            seen.add(id(child))
            todo.append(child)


def test_the_agent_sees_no_ground_truth(runs: Runs, tmp_path: Path) -> None:
    """GIVEN the agent in the lock-step rig, running WHEN every object reachable from it is listed (its
    threads' too: the canopen notifiers, the link's buffers) THEN none is a part of the simulation: not the
    world, the robot, its localization, the Jetson model, the drives, the virtual board, the rig or a Box2D
    object; its clock is a door onto the timeline and its inputs are the robot's outputs."""
    import Box2D

    from pnav_hil.board import VirtualBoard
    from pnav_hil.rig import ClockDoor, Rig, RigClock
    from pnav_sim.drives.bank import DriveBank
    from pnav_sim.drives.drive import VirtualDrive
    from pnav_sim.jetson import VirtualJetson
    from pnav_sim.localization.mcl import MonteCarloLocalization
    from pnav_sim.robot.robot import VirtualRobot
    from pnav_sim.world import World

    forbidden = (
        World,
        VirtualRobot,
        MonteCarloLocalization,
        VirtualJetson,
        DriveBank,
        VirtualDrive,
        VirtualBoard,
        Rig,
        RigClock,
        Box2D.b2World,
        Box2D.b2Body,
    )
    seen: dict[str, Any] = {}

    def look(agent: Any) -> None:
        objects = list(reachable(agent))
        seen["count"] = len(objects)
        seen["forbidden"] = sorted(
            {type(item).__name__ for item in objects if issubclass(type(item), forbidden)}
        )
        seen["clock"] = type(agent.raw_clock).__name__
        seen["inputs"] = type(agent.inputs).__name__

    run = run_rig(
        config("default", runs.firmware, max_seconds=3.0),
        tmp_path / "look",
        power_model=runs.model,
        observe=look,
    )
    assert run.agent_error == ""
    assert seen["count"] > 10_000  # the walk went deep: the agent's parts and their data
    assert seen["forbidden"] == []
    assert seen["clock"] == ClockDoor.__name__ and seen["inputs"] == "SimRobotInputs"


def test_realtime_pnav_agent_as_its_own_process_completes_a_short_run(runs: Runs, tmp_path: Path) -> None:
    """GIVEN `pnav rig --realtime`'s run: `pnav agent` as its own process on the board's pty, the virtual
    slcan adapter's pty, virtual:ROOT, a tegrastats FIFO and sim:SOCKET inputs, the rig paced to the wall
    clock WHEN it drives the short loop THEN the loop completes, the agent stops on SIGTERM without an
    error, its bag holds the board's power, the Jetson's and the commands, and the rig kept to the wall
    clock (its simulated time is the elapsed time)."""
    started = time.monotonic()
    run = run_rig(config("default", runs.firmware, realtime=True), tmp_path / "rt", power_model=runs.model)
    elapsed_s = time.monotonic() - started
    assert run.agent_error == "", (tmp_path / "rt" / "agent.log").read_text()[-2000:]
    assert run.loops_completed == 1
    assert run.end_s == pytest.approx(elapsed_s, abs=5.0)  # start-up and shut-down besides the pacing
    topics = read_bag(tmp_path / "rt" / BAG)
    assert {"/pdms/power", "/jetson/power", "/cmd_vel", "/scan"} <= set(topics)
    report = json.loads((tmp_path / "rt" / RIG_FILE).read_text())
    assert report["realtime"] is True
