"""Virtual drives behind a virtual slcan adapter, all in this process: what `pnav drives` runs.

Inside, the drives and the adapter share a python-can `virtual` channel (one process only, as python-can's
virtual interface is); the outside world reaches them through the adapter's pty.
"""

from __future__ import annotations

import itertools
import os
import threading
from pathlib import Path

import can
import canopen

from pnav.clock import Clock
from pnav.motors.cia402 import NOTIFIER_CYCLE_S
from pnav.profile import Profile
from pnav_sim.drives.bank import DriveBank
from pnav_sim.drives.slcan_adapter import VirtualSlcanAdapter

_CHANNELS = itertools.count()


def private_channel() -> str:
    """A python-can virtual channel name no other rig in this process uses."""
    return f"pnav-drives-{os.getpid()}-{next(_CHANNELS)}"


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
    ) -> None:
        self.channel = channel or private_channel()
        self.clock = clock
        self.network = canopen.Network()
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        self.network.connect(interface="virtual", channel=self.channel)
        self.bank = DriveBank(profile, self.network, clock, node_ids)
        self.adapter: VirtualSlcanAdapter | None = None
        if with_adapter:
            self._adapter_bus = can.Bus(interface="virtual", channel=self.channel)
            self.adapter = VirtualSlcanAdapter(self._adapter_bus, slcan_path)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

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
            self._adapter_bus.shutdown()
        self.network.disconnect()
