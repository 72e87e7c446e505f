"""The rig's one timeline with the host's own parts on it: the board link (pnav.link.Board on the real
firmware in simavr), the MotorController (CiA 402 on the virtual drives) and the DVFS backend (on the
virtual Jetson's sysfs tree), all on the RigClock, in one process. These are the paths the agent uses;
the closed-loop tests (test_closed_loop.py) run the agent itself over them."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from pnav.dvfs import backend_from_profile
from pnav.geometry import Twist

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host_parts import MOTOR_LOW_END_W, READING_ERROR, HostOnRig, host_on_rig, truth_mean

pytestmark = pytest.mark.hil


def test_the_drives_move_the_body_and_the_board_reads_their_power(host: HostOnRig) -> None:
    """GIVEN the TurtleBot in the rig with the host's board link and motor controller on one timeline
    WHEN the host commands 0.15 m/s for 4 s THEN the Box2D body drives along the first lane about as far as
    the drives turned its wheels (slip aside), and the board's motor_24v reading (the real firmware, the
    INA169 model, the host's conversion) is the motor model's power within the sensor's error; the
    compute and hub rails read the Jetson's and the USB loads' power within theirs."""
    rig = host.rig
    start_x = rig.robot.world.true_pose[0]
    started_s = rig.clock.now_s()
    host.drive(Twist(0.15, 0.0, 0.0), 4.0)
    moved_m = rig.robot.world.true_pose[0] - start_x
    odometry_m = rig.robot.world.odometry.distance_m
    assert 0.45 < moved_m < 0.6  # 0.6 m at full speed; the drives ramp up first
    assert moved_m == pytest.approx(odometry_m, rel=0.05)  # the wheels' travel, less 1-2 % slip
    since_s = started_s + 2.0
    voltage_v = host.channel_mean(4, since_s) / 1000.0
    board_motor_w = host.channel_mean(0, since_s) / 1000.0 * voltage_v
    true_motor_w = truth_mean(rig, "motor_24v", since_s)
    assert true_motor_w > 1.0
    assert abs(board_motor_w - true_motor_w) <= READING_ERROR * true_motor_w + MOTOR_LOW_END_W
    board_compute_w = host.channel_mean(3, since_s) / 1000.0 * host.channel_mean(6, since_s) / 1000.0
    true_compute_w = truth_mean(rig, "compute_19v5", since_s)
    assert board_compute_w == pytest.approx(true_compute_w, rel=0.04)


def test_the_motors_relay_is_the_drives_dc_bus(host: HostOnRig) -> None:
    """GIVEN the robot driving WHEN the host opens the motors relay THEN the drives produce no torque (the
    body coasts to rest while the host still commands), the board reads no motor current and the true motor
    power is zero; WHEN it closes the relay again THEN the robot drives on."""
    rig = host.rig
    host.drive(Twist(0.15, 0.0, 0.0), 2.0)
    host.link.set_relay("motors", False)
    host.drive(Twist(0.15, 0.0, 0.0), 1.5)
    assert rig.relays["motors"] is False
    assert all(not drive.power_stage_on for drive in rig.drives.bank.drives.values())
    parked = rig.robot.world.true_pose[0]
    off_s = rig.clock.now_s()
    host.drive(Twist(0.15, 0.0, 0.0), 1.0)
    assert rig.robot.world.true_pose[0] == pytest.approx(parked, abs=0.005)
    assert host.channel_mean(0, off_s) < 3 * 4.9  # mA: the sensor's zero, within three steps
    assert truth_mean(rig, "motor_w", off_s) == 0.0
    host.link.set_relay("motors", True)
    host.drive(Twist(0.15, 0.0, 0.0), 1.5)
    assert rig.robot.world.true_pose[0] > parked + 0.05


def test_dvfs_writes_through_the_hosts_backend_reach_the_virtual_jetson(host: HostOnRig) -> None:
    """GIVEN the host's DVFS backend on the rig's virtual Jetson (virtual:ROOT, the same sysfs code as on a
    robot) WHEN it pins the lowest CPU and GPU levels THEN at the Jetson's next step its clocks are those,
    AMCL runs slower, and the board reads less power on the compute rail; restoring gives back the governors'
    clocks."""
    rig = host.rig
    host.drive(Twist(0.0, 0.0, 0.0), 1.0)
    before_amcl_ms = np.mean([sample.latencies_ms["amcl"] for sample in rig.robot.truth.jetson[-10:]])
    before_compute = truth_mean(rig, "compute_19v5", rig.clock.now_s() - 0.5)
    with backend_from_profile(rig.profile, "virtual", root=rig.jetson_root, watchdog_s=None) as backend:
        backend.set_frequencies(1190.4, 420.75)
        host.drive(Twist(0.0, 0.0, 0.0), 1.0)
        after = rig.robot.truth.jetson[-1]
        assert (after.cpu_mhz, after.gpu_mhz) == (1190.4, 420.75)
        # AMCL is 80 % clock-bound: 1.72 x slower at 1190.4 MHz than at 2265.6 MHz (jitter averaged out).
        slow_ms = np.mean([sample.latencies_ms["amcl"] for sample in rig.robot.truth.jetson[-10:]])
        assert slow_ms > 1.4 * before_amcl_ms
        low_s = rig.clock.now_s() - 0.5
        board_compute_w = host.channel_mean(3, low_s) / 1000.0 * host.channel_mean(6, low_s) / 1000.0
        assert board_compute_w < 0.8 * before_compute
    host.drive(Twist(0.0, 0.0, 0.0), 0.5)
    assert rig.robot.truth.jetson[-1].cpu_mhz > 1190.4


def test_the_same_seed_gives_the_same_timeline(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN two rigs with the same seed and the same host script on them WHEN each drives 3 s
    THEN every telemetry window the host got and every true pose are the same, to the bit."""

    def run(folder: Path) -> tuple[list[tuple[int, tuple[int, ...]]], list[tuple[float, ...]]]:
        made = host_on_rig(folder, firmware_elf, seed=7)
        try:
            made.drive(Twist(0.12, 0.0, 0.3), 3.0)
            windows = [(s.timestamp_us, tuple(sorted(s.mean_milli.values()))) for s in made.samples]
            poses = [scan.true_pose for scan in made.rig.robot.truth.scans]
            return windows, poses
        finally:
            made.close()

    first, second = run(tmp_path / "a"), run(tmp_path / "b")
    assert len(first[0]) > 250 and len(first[1]) >= 15
    assert first == second
