"""The rig's fault knobs, each checked for its effect on the rig's side and at the interfaces the agent
uses (the host's own board link, motor controller and DVFS backend on the rig). The experiment's
scenarios (tests of the agent's reaction, report rows) build on these."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from pnav.dvfs import DvfsError, backend_from_profile
from pnav.errors import PnavError
from pnav.geometry import Twist
from pnav_hil.rig import FaultSpec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host_parts import host_on_rig

pytestmark = pytest.mark.hil


def test_fault_specs_parse_and_bad_ones_say_how_to_write_them() -> None:
    """GIVEN fault specs as --fault takes them WHEN parsed THEN name, time, duration and options come out,
    with the defaults (2 s unplugged, 5 s of person); AND a bad spec is one clear error each."""
    assert FaultSpec.parse("serial-unplug@12").end_s == 14.0
    assert FaultSpec.parse("person-ahead@8+4,distance_m=1.0") == FaultSpec(
        "person-ahead", 8.0, 4.0, None, 1.0
    )
    assert FaultSpec.parse("drive-heartbeat@3,node_id=2").node_id == 2
    assert FaultSpec.parse("can-vanish@5").end_s is None
    for text, message in [
        ("teleport@1", "unknown fault 'teleport'"),
        ("board-reset", "has no time"),
        ("board-reset@soon", "not one"),
        ("can-vanish@5+0", "lasting 0.0 s"),
        ("board-reset@1,speed=3", "fault option 'speed=3'"),
    ]:
        with pytest.raises(PnavError, match=message):
            FaultSpec.parse(text)


def test_a_board_reset_reboots_the_firmware_and_its_relays_fall_to_their_boot_state(
    tmp_path: Path, firmware_elf: Path
) -> None:
    """GIVEN the robot driving with the motors relay on WHEN the board resets at 1 s THEN the firmware boots
    again (the harness counts a reset, the host link sees DEVICE_INFO with a new boot), the motors relay
    falls to its boot state (off), so the drives lose their DC bus and the body coasts to rest."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("board-reset", 1.0),))
    try:
        host.drive(Twist(0.15, 0.0, 0.0), 0.8)
        assert host.rig.relays["motors"] and not host.link.resets
        host.drive(Twist(0.15, 0.0, 0.0), 0.3)
        assert host.rig.board is not None and host.rig.board.stats().resets == 1
        assert host.rig.relays["motors"] is False
        assert not any(drive.power_stage_on for drive in host.rig.drives.bank.drives.values())
        host.drive(Twist(0.15, 0.0, 0.0), 1.0)
        assert host.link.resets
        record = host.rig.faults.records[0]
        assert (record.name, record.at_s, record.until_s) == ("board-reset", 1.0, 1.0)
    finally:
        host.close()


def test_an_unplugged_serial_port_is_gone_for_two_seconds(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN the host's link on the board's pty WHEN the USB cable is pulled at 1 s THEN the link path is
    gone and no telemetry arrives, and the board falls back to its safe relays (motors off); 2 s later the
    port is back at the same path and the host's link reconnects by itself and streams again."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("serial-unplug", 1.0),))
    board = host.rig.board
    assert board is not None
    try:
        host.drive(Twist(0.0, 0.0, 0.0), 1.2)
        assert not board.link_path.exists() and not board.plugged
        count = len(host.samples)
        host.drive(Twist(0.0, 0.0, 0.0), 1.0)
        assert len(host.samples) == count
        assert host.rig.relays["motors"] is False  # the host's heartbeats stopped reaching it
        host.drive(Twist(0.0, 0.0, 0.0), 3.0)  # the link retries with backoff, then handshakes again
        assert board.link_path.exists() and board.plugged
        assert len(host.samples) > count + 50
        record = host.rig.faults.records[0]
        assert record.until_s == pytest.approx(3.0)
    finally:
        host.close()


def test_a_drive_that_stops_its_heartbeat(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN both drives sending heartbeats WHEN drive 1 stops its heartbeat at 1 s for 1 s THEN it sends
    none meanwhile (drive 2 goes on), so the host's controller reports drive 1 lost; afterwards it beats
    again."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("drive-heartbeat", 1.0, 1.0, node_id=1),))
    drives = host.rig.drives.bank.drives
    try:
        host.drive(Twist(0.1, 0.0, 0.0), 1.5, refused_ok=True)
        quiet_since = drives[1].last_heartbeat_s
        assert quiet_since is not None and quiet_since <= 1.0
        assert drives[2].last_heartbeat_s is not None and drives[2].last_heartbeat_s > 1.3
        status = host.controller.step()
        assert [(fault.node_id, fault.reason) for fault in status.faults] == [(1, "heartbeat lost")]
        host.drive(Twist(0.0, 0.0, 0.0), 1.0, refused_ok=True)
        assert drives[1].last_heartbeat_s is not None and drives[1].last_heartbeat_s > 2.0
        assert host.rig.faults.records[0].detail == {"node_id": 1}
    finally:
        host.close()


def test_a_vanished_can_adapter_silences_the_bus_both_ways(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN the host driving the drives WHEN its CAN adapter vanishes at 1 s for 1.5 s THEN nothing passes
    either way: the drives lose the host's heartbeat and stop by themselves, the host loses every drive;
    once it is back the drives are heard again."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("can-vanish", 1.0, 1.5),))
    bank = host.rig.drives.bank
    try:
        host.drive(Twist(0.15, 0.0, 0.0), 2.0, refused_ok=True)
        states = bank.wheel_states()
        assert all(state.host_losses == 1 for state in states)
        assert all(state.velocity_rpm == 0.0 for state in states)
        status = host.controller.step()
        # Whichever of its two watches (TPDO 200 ms, heartbeat 300 ms) noticed first.
        assert {fault.reason.split(" (")[0] for fault in status.faults} <= {"heartbeat lost", "TPDO stale"}
        assert sorted(fault.node_id for fault in status.faults) == [1, 2]
        host.drive(Twist(0.0, 0.0, 0.0), 1.0, refused_ok=True)
        readings = host.controller.backend.readings()
        assert all(r.heartbeat_age_s is not None and r.heartbeat_age_s < 0.3 for r in readings.values())
    finally:
        host.close()


def test_refused_dvfs_writes(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN the host's DVFS backend on the virtual Jetson WHEN the clock files refuse writes from 0.5 s for
    1 s THEN setting a frequency fails with the backend's one-line DvfsError (reading still works), and the
    Jetson keeps its clocks; afterwards a write goes through."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("dvfs-refused", 0.5, 1.0),))
    rig = host.rig
    try:
        with backend_from_profile(rig.profile, "virtual", root=rig.jetson_root, watchdog_s=None) as backend:
            host.drive(Twist(0.0, 0.0, 0.0), 0.6)
            with pytest.raises(DvfsError, match=r"cannot write|failed"):
                backend.set_frequencies(1190.4, 420.75)
            assert backend.state() is not None
            host.drive(Twist(0.0, 0.0, 0.0), 0.3)
            assert rig.robot.truth.jetson[-1].cpu_mhz > 1190.4
            host.drive(Twist(0.0, 0.0, 0.0), 1.0)
            backend.set_frequencies(1190.4, 420.75)
            host.drive(Twist(0.0, 0.0, 0.0), 0.2)
            assert rig.robot.truth.jetson[-1].cpu_mhz == 1190.4
        # governor, min, max and setspeed of every CPU cluster; governor, min, max and set_freq of the GPU.
        assert len(rig.faults.records[0].detail["files"]) == 4 * len(rig.robot.jetson.sysfs.policies()) + 4
    finally:
        host.close()


def test_a_person_steps_in_front_of_the_robot(tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN the robot driving down an empty lane (true TTC beyond the horizon) WHEN a person steps in
    0.8 m ahead at 1.5 s for 2 s THEN the scans show them, the true TTC falls to the time the robot needs to
    reach them, and once they leave the lane is clear again."""
    host = host_on_rig(tmp_path, firmware_elf, faults=(FaultSpec("person-ahead", 1.5, 2.0),), people=0)
    rig = host.rig
    try:
        host.drive(Twist(0.1, 0.0, 0.0), 1.0)
        assert rig.clock.now_s() < 1.5
        assert all(math.isinf(scan.ttc_s) for scan in rig.robot.truth.scans[-2:])
        host.drive(Twist(0.1, 0.0, 0.0), 0.8)
        record = rig.faults.records[0]
        x, y = record.detail["x_m"], record.detail["y_m"]
        scan = rig.robot.truth.scans[-1]
        gap_m = math.hypot(x - scan.true_pose[0], y - scan.true_pose[1]) - 0.25 - 0.22
        assert scan.ttc_s == pytest.approx(gap_m / 0.1, rel=0.15)
        host.drive(Twist(0.0, 0.0, 0.0), 2.0)
        assert rig.robot.world.people_circles().shape[0] == 0
        assert record.until_s == pytest.approx(3.5)
    finally:
        host.close()
