"""What passes between the virtual robot and the agent's RobotInputs: the robot's outputs, each held until
the simulated time it reaches the agent, and the navigation settings the agent applies.

The channel holds data only (events, settings): a RobotInputs built on it reaches no part of the
simulation, so an agent that holds one holds no ground truth.
"""

from __future__ import annotations

import heapq
import itertools
import threading
from dataclasses import dataclass, field

from pnav.agent.inputs import RobotInputs
from pnav.errors import PnavError
from pnav_sim.robot.events import InputEvent, NavigationSettings
from pnav_sim.robot.latency import StackSettings


@dataclass(order=True)
class _Pending:
    deliver_s: float
    seq: int
    event: InputEvent = field(compare=False)


@dataclass(frozen=True)
class AppliedSettings:
    """One apply(): when, what was asked, and why it was refused (empty: accepted)."""

    stamp_s: float
    requested: NavigationSettings
    refused: str = ""


class RobotChannel:
    """Outbox (events by delivery time) and settings gate of one virtual robot; thread-safe."""

    def __init__(self, lidar_beams: int, settings: StackSettings | None = None) -> None:
        self.lidar_beams = lidar_beams
        self._settings = settings or StackSettings()
        self._pending: list[_Pending] = []
        self._seq = itertools.count()
        self._lock = threading.Lock()
        self.applied: list[AppliedSettings] = []
        self.delivered = 0

    # The robot's side.
    def put(self, deliver_s: float, event: InputEvent) -> None:
        with self._lock:
            heapq.heappush(self._pending, _Pending(deliver_s, next(self._seq), event))

    @property
    def settings(self) -> StackSettings:
        with self._lock:
            return self._settings

    # The agent's side.
    def due(self, now_s: float) -> list[InputEvent]:
        """Everything that has reached the agent by now_s and was not taken yet, in stamp order (ties in
        the order the robot produced them)."""
        taken: list[_Pending] = []
        with self._lock:
            while self._pending and self._pending[0].deliver_s <= now_s + 1e-9:
                taken.append(heapq.heappop(self._pending))
            self.delivered += len(taken)
        taken.sort(key=lambda pending: (pending.event.stamp_s, pending.seq))
        return [pending.event for pending in taken]

    def next_delivery_s(self) -> float | None:
        with self._lock:
            return self._pending[0].deliver_s if self._pending else None

    def apply(self, stamp_s: float, settings: NavigationSettings) -> AppliedSettings:
        """Takes the settings when every value is in the robot's range (from the robot's next step on);
        otherwise none of them, and the record says why."""
        with self._lock:
            try:
                self._settings = self._settings.merged(settings, self.lidar_beams)
                record = AppliedSettings(stamp_s, settings)
            except PnavError as error:
                record = AppliedSettings(stamp_s, settings, str(error))
            self.applied.append(record)
        return record


class SimRobotInputs(RobotInputs):
    """The agent's RobotInputs on a virtual robot in this process (the lock-step rig): open(), poll(now_s),
    apply(settings), close(). poll() returns what the robot's stack has delivered by now_s."""

    spec = "sim (in-process)"
    name = "sim (in-process)"

    def __init__(self, channel: RobotChannel) -> None:
        self._channel = channel
        self._open = False
        self._now_s = 0.0

    def open(self) -> None:
        self._open = True

    def poll(self, now_s: float) -> list[InputEvent]:
        if not self._open:
            raise PnavError("the robot inputs are not open", "call open() first")
        self._now_s = now_s
        return self._channel.due(now_s)

    def apply(self, settings: NavigationSettings) -> bool:
        """True when the robot took the settings; a refusal is recorded (channel.applied) with its reason."""
        return not self._channel.apply(self._now_s, settings).refused

    def close(self) -> None:
        self._open = False
