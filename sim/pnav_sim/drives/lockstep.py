"""Lock-step time for drives and host in one process: the host's sleeps advance the drives' simulation.

The host code (MotorController, Cia402Backend) only ever waits through its injected Clock; with a
LockstepClock each wait steps the DriveBank tick by tick, and after each tick waits (in real time) until the
in-process bus (python-can `virtual`) has handed every frame of that tick to its receivers, so simulated
time runs much faster than real time and each frame arrives in the tick it was sent in.
"""

from __future__ import annotations

import time

from can.interfaces import virtual

from pnav.clock import ManualClock
from pnav_sim.drives.bank import DriveBank

DELIVERY_LIMIT_S = 0.5


class LockstepClock(ManualClock):
    def __init__(self, tick_s: float = 0.002, delivery_wait_s: float = 0.0002) -> None:
        super().__init__()
        self.tick_s = tick_s
        self.delivery_wait_s = delivery_wait_s
        self.bank: DriveBank | None = None
        self.channel: str | None = None
        self._carry_s = 0.0

    def attach(self, bank: DriveBank, channel: str | None = None) -> None:
        """Step `bank` as time advances; wait for the virtual `channel`'s queues to drain after each tick."""
        self.bank = bank
        self.channel = channel

    def _await_delivery(self) -> None:
        deadline_s = time.monotonic() + DELIVERY_LIMIT_S
        queues = virtual.channels.get(self.channel, []) if self.channel is not None else []
        while any(not queue.empty() for queue in queues) and time.monotonic() < deadline_s:
            time.sleep(0.00005)
        # The receiver has taken the last frame off its queue; give its callbacks time to finish.
        time.sleep(self.delivery_wait_s)

    def sleep_s(self, duration_s: float) -> None:
        if duration_s <= 0:
            # A busy-wait on this clock still has to make progress.
            duration_s = self.tick_s
        self._carry_s += duration_s
        while self._carry_s >= self.tick_s - 1e-12:
            self._carry_s -= self.tick_s
            self.advance_s(self.tick_s)
            if self.bank is not None:
                self.bank.step(self.tick_s)
            self._await_delivery()
