"""The virtual drives against a third-party master: canopen's own BaseNode402, not our backend.

In one process on python-can's `virtual` interface (the drives' rig and the master share a channel); the
master loads the drive's exported EDS file, as it would a vendor's.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import canopen
import pytest
from canopen.profiles.p402 import BaseNode402

from pnav.clock import MonotonicClock
from pnav.motors import od402
from pnav.motors.cia402 import NOTIFIER_CYCLE_S
from pnav.profile import load_profile
from pnav_sim.drives.rig import VirtualDriveRig


@pytest.fixture
def rig() -> Iterator[VirtualDriveRig]:
    drives = VirtualDriveRig(load_profile("donkey"), MonotonicClock(), node_ids=[1], with_adapter=False)
    drives.start_realtime(0.002)
    try:
        yield drives
    finally:
        drives.close()


def test_base_node_402_enables_a_drive_in_profile_velocity_and_reads_its_velocity(
    rig: VirtualDriveRig, tmp_path: Path
) -> None:
    """GIVEN one virtual drive and canopen's BaseNode402 built from the drive's EDS WHEN the master sets
    profile
    velocity mode, walks the state machine to OPERATION ENABLED and sends a target velocity in RPDO1 THEN the
    drive reports that mode and state, and its velocity actual reaches the commanded value."""
    eds_path = rig.bank.export_eds(tmp_path)[0]
    assert "[6040]" in eds_path.read_text(encoding="utf-8")
    network = canopen.Network()
    network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
    network.connect(interface="virtual", channel=rig.channel)
    try:
        node = BaseNode402(1, str(eds_path))
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 2.0
        node.TIMEOUT_CHECK_TPDO = 1.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
        node.TIMEOUT_SWITCH_STATE_FINAL = 4.0
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine(read_pdos=True)
        node.nmt.state = "OPERATIONAL"
        node.op_mode = "PROFILED VELOCITY"
        assert node.op_mode == "PROFILED VELOCITY"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        commanded_units = 12345
        node.rpdo[1]["Target velocity"].raw = commanded_units
        node.rpdo[1].transmit()
        deadline_s = time.monotonic() + 5.0
        while (
            node.tpdo_values.get(od402.VELOCITY_ACTUAL) != commanded_units and time.monotonic() < deadline_s
        ):
            node.tpdo[1].wait_for_reception(0.2)
            node.rpdo[1].transmit()
        assert node.tpdo_values[od402.VELOCITY_ACTUAL] == commanded_units
        assert rig.bank.drives[1].velocity_rpm == pytest.approx(
            commanded_units / od402.VELOCITY_UNITS_PER_RPM
        )
        node.state = "SWITCH ON DISABLED"
        assert node.state == "SWITCH ON DISABLED"
    finally:
        network.disconnect()
