"""The rig's one simulated timeline, and the door through which the agent waits on it.

`RigClock` is a pnav.clock.Clock whose sleep_s advances every part of the rig, one world step at a time,
through the lock-step mechanisms that already exist: the drives through DriveLockStepClock (the CAN bus
settles before and after each of its ticks, so every frame is handled at the simulated time it was sent),
the board through BoardLockStepClock (the harness waits for every byte the host wrote, and the host gets
every byte the board sent, before the step ends), and in between the world and the robot's stack. Sleeps
shorter than a step add up: time moves in whole steps, so every part sees the same instants on every run.

`ClockDoor` is the clock the agent holds. The agent runs in its own thread; each sleep_s hands the duration
to the rig's thread and waits until the rig has advanced (the two threads take turns, never run together).
The agent so holds no reference to the simulation: only a door, its inputs and its ports and files.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from typing import Any

from pnav.errors import PnavError
from pnav_hil.lockstep import BoardLockStepClock
from pnav_sim.drives.lockstep import DriveLockStepClock

# A host that polls with sleep_s(0) must still see time move: each such sleep counts this much.
MIN_SLEEP_S = 0.001
EPSILON_S = 1e-9
# How long the agent waits for one step of the rig in real time before it gives up (a harness that died
# answers at once with its error; this bounds only a rig that hangs).
STEP_REPLY_TIMEOUT_S = 300.0


class RigError(PnavError):
    """The rig failed while the agent waited on it."""


class RigClock:
    """Advances board, drives and world together, one step at a time. Within a step: the `before` stages
    (the board's rail currents), then the firmware runs the step in the harness's process while the drives
    and the `during` stages (the world and the robot's stack) run here, then the `after` stages (what
    follows from the board: relays, faults, the ground truth). The firmware so sees each step's rail
    currents as they stood at the step's start."""

    def __init__(
        self,
        step_s: float,
        *,
        drives: DriveLockStepClock | None,
        board: BoardLockStepClock | None,
        before: Sequence[Callable[[], None]] = (),
        during: Sequence[Callable[[], None]] = (),
        after: Sequence[Callable[[], None]] = (),
    ) -> None:
        self.step_s = step_s
        self.drives = drives
        self.board = board
        self.before = list(before)
        self.during = list(during)
        self.after = list(after)
        self.steps = 0
        self._carry_s = 0.0

    def now_s(self) -> float:
        return self.steps * self.step_s

    def sleep_s(self, duration_s: float) -> None:
        self._carry_s += max(duration_s, MIN_SLEEP_S)
        while self._carry_s >= self.step_s - EPSILON_S:
            self._carry_s -= self.step_s
            self.step()

    def step(self) -> None:
        """One world step of every part."""
        for stage in self.before:
            stage()
        if self.board is not None:
            self.board.begin_s(self.step_s)
        try:
            if self.drives is not None:
                self.drives.sleep_s(self.step_s)
            for stage in self.during:
                stage()
        finally:
            if self.board is not None:
                self.board.end()
        self.steps += 1
        for stage in self.after:
            stage()


_CLOSE = object()


class ClockDoor:
    """The agent's Clock: now_s() is the rig's time as of the last step; sleep_s() lets the rig advance."""

    def __init__(
        self, requests: queue.SimpleQueue[Any], replies: queue.SimpleQueue[Any], now_s: float
    ) -> None:
        self._requests = requests
        self._replies = replies
        self._now_s = now_s
        self._broken: BaseException | None = None

    def now_s(self) -> float:
        return self._now_s

    def sleep_s(self, duration_s: float) -> None:
        if self._broken is not None:
            raise RigError(f"the rig stopped: {self._broken}", "see the rig's error above") from self._broken
        self._requests.put(duration_s)
        try:
            reply = self._replies.get(timeout=STEP_REPLY_TIMEOUT_S)
        except queue.Empty:
            self._broken = TimeoutError(f"no step within {STEP_REPLY_TIMEOUT_S:g} s")
            raise RigError("the rig did not advance", "the machine is overloaded or the rig hung") from None
        if isinstance(reply, BaseException):
            self._broken = reply
            raise RigError(f"the rig failed: {reply}", "see the rig's error above") from reply


class DoorKeeper:
    """The rig's side of the door: a thread that advances `clock` for each sleep the agent asks for."""

    def __init__(self, clock: RigClock) -> None:
        self.clock = clock
        self._requests: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._replies: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.door = ClockDoor(self._requests, self._replies, clock.now_s())
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._serve, name="rig-timeline", daemon=True)

    def start(self) -> ClockDoor:
        self._thread.start()
        return self.door

    def _serve(self) -> None:
        while True:
            request = self._requests.get()
            if request is _CLOSE:
                return
            if self.error is not None:
                self._replies.put(self.error)
                continue
            try:
                self.clock.sleep_s(float(request))
            except BaseException as error:  # handed to the agent's thread, which raises it
                self.error = error
                self._replies.put(error)
                continue
            # The agent's time moves before it wakes: a callback on another of its threads then stamps
            # with the new time, never a mixture.
            self.door._now_s = self.clock.now_s()
            self._replies.put(None)

    def close(self) -> None:
        if self._thread.is_alive():
            self._requests.put(_CLOSE)
            self._thread.join(timeout=STEP_REPLY_TIMEOUT_S)
