"""Virtual drives behind a virtual slcan adapter, all in this process: what `pnav drives` runs.

Inside, the drives and the adapter share a python-can `virtual` channel (one process only, as python-can's
virtual interface is); the outside world reaches them through the adapter's pty.

Fault knobs on the link to a host on the same `virtual` channel: `host_bus_off()` plays the host's CAN
controller going bus-off as Linux SocketCAN reports it (an error frame with the bus-off class; from then on
nothing the host sends reaches the drives and nothing the drives send reaches the host) and
`host_bus_restarted()` its automatic restart (an error frame with the restarted class, traffic flows again).
For a host behind the slcan adapter the adapter's own `bus_off()` / `bus_on()` do the same, silently, as
python-can's slcan interface reports no bus state.
"""

from __future__ import annotations

import itertools
import os
import threading
from pathlib import Path

import can
import canopen
from can.typechecking import CanFilter

from pnav.clock import Clock
from pnav.motors.can_errors import ERR_BUS_OFF, ERR_RESTARTED, error_frame
from pnav.motors.cia402 import NOTIFIER_CYCLE_S
from pnav.profile import Profile
from pnav_sim.drives.bank import DriveBank
from pnav_sim.drives.slcan_adapter import VirtualSlcanAdapter

_CHANNELS = itertools.count()


def private_channel() -> str:
    """A python-can virtual channel name no other rig in this process uses."""
    return f"pnav-drives-{os.getpid()}-{next(_CHANNELS)}"


# python-can filters pass a frame that matches any filter: one for extended id 0, which no CANopen frame
# uses, passes nothing.
RECEIVE_NOTHING: list[CanFilter] = [{"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}]


class _DrivesNetwork(canopen.Network):  # type: ignore[misc]
    """The drives' side of the bus; while `cut` nothing they send leaves it."""

    def __init__(self) -> None:
        super().__init__()
        self.cut = False

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if not self.cut:
            super().send_message(can_id, data, remote)


class VirtualDriveRig:
    def __init__(
        self,
        profile: Profile,
        clock: Clock,
        *,
        node_ids: list[int] | None = None,
        slcan_path: Path | None = None,
        with_adapter: bool = True,
        channel: str | None = None,
        rpdo_event_timer: bool = True,
    ) -> None:
        self.channel = channel or private_channel()
        self.clock = clock
        self.network = _DrivesNetwork()
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        self.network.connect(interface="virtual", channel=self.channel)
        assert self.network.bus is not None
        self._drives_bus: can.BusABC = self.network.bus
        self.bank = DriveBank(profile, self.network, clock, node_ids, rpdo_event_timer=rpdo_event_timer)
        self.adapter: VirtualSlcanAdapter | None = None
        self._slcan_path = slcan_path
        self._with_adapter = with_adapter
        if with_adapter:
            self._adapter_bus = can.Bus(interface="virtual", channel=self.channel)
            self.adapter = VirtualSlcanAdapter(self._adapter_bus, slcan_path)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def report_bus_error(self, classes: int, controller: int = 0) -> None:
        """An error frame from the host's CAN controller driver (pnav.motors.can_errors classes and
        controller flags): every other reader on the channel gets it, the drives do not."""
        self._drives_bus.send(error_frame(classes, controller))

    def host_bus_off(self) -> None:
        """The host's CAN controller goes bus-off: its driver reports it, then the link is dead both ways."""
        self.report_bus_error(ERR_BUS_OFF)
        self.network.cut = True
        self._drives_bus.set_filters(RECEIVE_NOTHING)

    def host_bus_restarted(self) -> None:
        """The host's CAN controller restarts (SocketCAN restart-ms): traffic flows again, and it says so."""
        self._drives_bus.set_filters(None)
        self.network.cut = False
        self.report_bus_error(ERR_RESTARTED)

    def host_link_cut(self) -> None:
        """The host's CAN adapter vanishes (pulled out): nothing passes either way and nothing says so.
        Behind the slcan adapter its pty goes away as well; on the `virtual` channel the link falls silent."""
        if self._with_adapter:
            if self.adapter is not None:
                self.adapter.close()
                self.adapter = None
        else:
            self.network.cut = True
            self._drives_bus.set_filters(RECEIVE_NOTHING)

    def host_link_restored(self) -> None:
        """The adapter is back: a new pty at the same link path, or traffic flows again on the channel."""
        if self._with_adapter:
            if self.adapter is None:
                self.adapter = VirtualSlcanAdapter(self._adapter_bus, self._slcan_path)
        else:
            self._drives_bus.set_filters(None)
            self.network.cut = False

    def start_realtime(self, tick_s: float = 0.005) -> None:
        """Step the drives in real time on a thread (the clock must be a real one)."""
        self._thread = threading.Thread(
            target=self.bank.run_realtime, args=(self._stop, tick_s), name="drives", daemon=True
        )
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.adapter is not None:
            self.adapter.close()
        if self._with_adapter:
            self._adapter_bus.shutdown()
        self.network.disconnect()
