"""Our CiA 402 backend against the virtual drives in another process, over python-can's slcan on a pty.

Real parts only: `pnav drives` (canopen LocalNodes, the virtual slcan adapter on a real pty) in a subprocess,
and in the test the MotorController on the Cia402Backend on canopen on python-can's `slcan` interface.
Loops are bounded by a step count (50 Hz cycles), never by open-ended waiting.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from pnav.clock import MonotonicClock
from pnav.motors.controller import ControllerStatus, MotorController
from pnav.motors.interface import CommandRejectedError, MotorError
from pnav.motors.kinematics import Twist
from pnav.profile import load_profile

from .conftest import DrivesProcess, slcan_config

CYCLE_S = 0.02


def run_cycles(
    controller: MotorController,
    cycles: int,
    *,
    twist: Twist | None = None,
    until: Callable[[ControllerStatus], bool] | None = None,
) -> ControllerStatus:
    status = controller.step()
    for _ in range(cycles):
        if twist is not None:
            controller.command(twist)
        time.sleep(CYCLE_S)
        status = controller.step()
        if until is not None and until(status):
            break
    return status


def test_enable_twist_reads_back_wheel_speeds_and_odometry(
    controller: MotorController, drives: DrivesProcess
) -> None:
    """GIVEN four enabled drives WHEN a 0.3 m/s forward twist is held for 1.5 s THEN every wheel reports the
    speed the kinematics asks for, the drives draw current, and odometry has moved forward, not sideways."""
    wanted_rpm = controller.motor_rpm_for(Twist(0.3, 0.0, 0.0))
    assert all(wheel.state == "OPERATION ENABLED" for wheel in controller.step().wheels)
    status = run_cycles(controller, 75, twist=Twist(0.3, 0.0, 0.0))
    for wheel, rpm in zip(status.wheels, wanted_rpm, strict=True):
        assert wheel.velocity_rpm == pytest.approx(rpm, abs=1.0)
        assert wheel.current_ma is not None and wheel.current_ma > 100.0
    assert status.measured.linear_x_m_s == pytest.approx(0.3, abs=0.005)
    assert 0.2 < status.pose.x_m < 0.45
    assert abs(status.pose.y_m) < 0.01 and abs(status.pose.yaw_rad) < 0.01
    remote = {state["node_id"]: state for state in drives.status()}
    assert remote[2]["velocity_rpm"] == pytest.approx(-wanted_rpm[1], abs=1.0)  # front_right mounted mirrored


def test_watchdog_ramps_to_zero_then_quick_stops(controller: MotorController) -> None:
    """GIVEN the robot spinning at 0.5 rad/s WHEN the commands stop THEN after the command timeout the
    set-points ramp down, the wheels stop, and every drive ends in QUICK STOP ACTIVE."""
    run_cycles(controller, 40, twist=Twist(0.0, 0.0, 0.5))
    status = run_cycles(
        controller,
        100,
        until=lambda s: (
            s.mode == "watchdog_stop" and not any(abs(wheel.velocity_rpm) > 0.5 for wheel in s.wheels)
        ),
    )
    assert status.mode == "watchdog_stop"
    status = run_cycles(controller, 5)
    assert all(wheel.state == "QUICK STOP ACTIVE" for wheel in status.wheels)
    assert all(abs(wheel.velocity_rpm) < 0.5 for wheel in status.wheels)
    controller.command(Twist(0.1, 0.0, 0.0))
    assert all(wheel.state == "OPERATION ENABLED" for wheel in run_cycles(controller, 3).wheels)


def test_nan_and_out_of_range_commands_are_rejected_and_never_sent(
    controller: MotorController, drives: DrivesProcess
) -> None:
    """GIVEN the robot driving at 0.2 m/s WHEN NaN, Inf or a too-fast twist is commanded THEN each raises
    CommandRejectedError and the drives keep the last good set-point."""
    good = Twist(0.2, 0.0, 0.0)
    run_cycles(controller, 50, twist=good)
    for bad in (Twist(math.nan, 0.0, 0.0), Twist(0.0, 0.0, math.inf), Twist(5.0, 0.0, 0.0)):
        with pytest.raises(CommandRejectedError):
            controller.command(bad)
    status = run_cycles(controller, 5)
    wanted = controller.motor_rpm_for(good)
    for wheel, rpm in zip(status.wheels, wanted, strict=True):
        assert wheel.velocity_rpm == pytest.approx(rpm, abs=1.0)
    assert all(math.isfinite(state["velocity_rpm"]) for state in drives.status())


def test_drive_fault_stops_the_others_reports_its_code_and_resets(
    controller: MotorController, drives: DrivesProcess
) -> None:
    """GIVEN the robot driving WHEN drive 3 faults with 0x2310 (overcurrent) THEN the controller reports a
    drive
    fault with that code, the others quick-stop, commands are refused; after reset_faults all run again."""
    run_cycles(controller, 25, twist=Twist(0.2, 0.0, 0.0))
    assert drives.ask("fault 3 0x2310") == "ok fault 3"
    status = run_cycles(controller, 50, until=lambda s: s.mode == "fault")
    assert status.mode == "fault"
    assert [(fault.node_id, fault.reason, fault.error_code) for fault in status.faults] == [
        (3, "drive fault", 0x2310)
    ]
    with pytest.raises(MotorError, match="0x2310"):
        controller.command(Twist(0.2, 0.0, 0.0))
    status = run_cycles(controller, 10)
    states = {wheel.node_id: wheel.state for wheel in status.wheels}
    assert states[3] == "FAULT"
    assert {states[1], states[2], states[4]} == {"QUICK STOP ACTIVE"}
    controller.reset_faults()
    status = run_cycles(controller, 25, twist=Twist(0.1, 0.0, 0.0))
    assert status.mode == "running" and not status.faults
    assert all(wheel.state == "OPERATION ENABLED" for wheel in status.wheels)


def test_lost_heartbeat_stops_the_others_and_raises_a_fault(
    controller: MotorController, drives: DrivesProcess
) -> None:
    """GIVEN the robot driving WHEN drive 4 falls silent THEN within the heartbeat timeout plus a few cycles
    the controller reports 'heartbeat lost' for node 4 and quick-stops drives 1-3."""
    run_cycles(controller, 25, twist=Twist(0.2, 0.0, 0.0))
    assert drives.ask("mute 4") == "ok mute 4"
    try:
        status = run_cycles(controller, 60, twist=None, until=lambda s: s.mode == "fault")
        assert status.mode == "fault"
        assert [(fault.node_id, fault.reason) for fault in status.faults] == [(4, "heartbeat lost")]
        status = run_cycles(controller, 10)
        states = {wheel.node_id: wheel.state for wheel in status.wheels}
        assert {states[1], states[2], states[3]} == {"QUICK STOP ACTIVE"}
    finally:
        drives.ask("unmute 4")


def test_every_frame_is_logged_to_blf_and_asc(drives: DrivesProcess, tmp_path: Path) -> None:
    """GIVEN CAN logging to a BLF and then an ASC file WHEN a controller starts and runs a few cycles THEN
    both files hold the host's RPDOs (0x201..0x204) and the drives' TPDOs and heartbeats, readable by
    python-can."""
    for suffix, reader in ((".blf", can.BLFReader), (".asc", can.ASCReader)):
        path = tmp_path / f"bus{suffix}"
        controller = MotorController.from_profile(
            load_profile("donkey"),
            MonotonicClock(),
            can=slcan_config(drives.path),
            bus_options={"sleep_after_open": 0},
            log_path=path,
        )
        controller.start()
        try:
            run_cycles(controller, 10, twist=Twist(0.1, 0.0, 0.0))
        finally:
            controller.shutdown()
        ids = {message.arbitration_id for message in reader(str(path))}
        assert {0x201, 0x202, 0x203, 0x204} <= ids
        assert {0x181, 0x182, 0x183, 0x184} <= ids
        assert 0x701 in ids


def test_an_unplugged_adapter_is_a_motor_error(tmp_path: Path) -> None:
    """GIVEN a controller running over a `pnav drives` adapter WHEN that process dies (the USB adapter is
    unplugged) THEN the next control cycles raise a one-line MotorError naming the bus, not a python-can
    exception."""
    process = DrivesProcess(tmp_path)
    controller = MotorController.from_profile(
        load_profile("donkey"),
        MonotonicClock(),
        can=slcan_config(process.path),
        bus_options={"sleep_after_open": 0},
    )
    controller.start()
    try:
        run_cycles(controller, 5, twist=Twist(0.1, 0.0, 0.0))
        process.process.kill()
        process.process.wait(timeout=10)
        with pytest.raises(MotorError, match="CAN bus error") as caught:
            run_cycles(controller, 50, twist=Twist(0.1, 0.0, 0.0))
        assert "\n" not in str(caught.value)
    finally:
        controller.backend.close()
