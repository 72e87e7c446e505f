"""Lock-step time for drives and host in one process: the host's sleeps advance the drives' simulation.

The host code (MotorController, Cia402Backend) only ever waits through its injected Clock; with a
LockstepClock each wait steps the DriveBank tick by tick and gives the in-process bus (python-can `virtual`)
a moment to deliver the frames of that tick before the next one, so simulated time runs much faster
than real time and the host sees the drives exactly as often as on a real bus.
"""

from __future__ import annotations

import time

from pnav.clock import ManualClock
from pnav_sim.drives.bank import DriveBank


class LockstepClock(ManualClock):
    def __init__(self, tick_s: float = 0.002, delivery_wait_s: float = 0.0003) -> None:
        super().__init__()
        self.tick_s = tick_s
        self.delivery_wait_s = delivery_wait_s
        self.bank: DriveBank | None = None
        self._carry_s = 0.0

    def attach(self, bank: DriveBank) -> None:
        self.bank = bank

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
            time.sleep(self.delivery_wait_s)
