"""A pnav Clock driven by a VirtualBoard: the host's code (pnav.link.Board) and the firmware share one
simulated time line. Sleeping advances the board; before the host looks again, every byte each side
wrote has arrived. The host code is the deployed code: only its clock and its port path differ.

This is the one lock-step clock of the rig: tests and experiments that run pnav.link.Board on a
VirtualBoard use it (`BoardLockStepClock(board)`, then `attach(link)` once the link exists)."""

from __future__ import annotations

from typing import Any

from pnav_hil.board import VirtualBoard

# A host that polls with sleep_s(0) must still see time move, or a lock-step loop would spin forever.
MIN_SLEEP_S = 1e-6


class _Opened:
    """The link's transport as a lock-step client. What the board sent before the port was (re)opened
    was flushed by the open (pyserial does so), so only later bytes are waited for."""

    def __init__(self, transport: Any, flushed_bytes: int) -> None:
        self.transport = transport
        self.flushed_bytes = flushed_bytes

    @property
    def bytes_written(self) -> int:
        return int(self.transport.bytes_written)

    @property
    def bytes_received(self) -> int:
        return int(self.transport.bytes_received)

    def wait_received(self, total: int, timeout_s: float = 10.0) -> bool:
        return bool(self.transport.wait_received(total - self.flushed_bytes, timeout_s))


class BoardLockStepClock:
    def __init__(self, board: VirtualBoard, link: Any = None) -> None:
        self.board = board
        self._link: Any = link
        self._client: _Opened | None = None

    def attach(self, link: Any) -> None:
        """The host link (pnav.link.board.Board) whose open transport the clock keeps in step."""
        self._link = link

    def now_s(self) -> float:
        return self.board.now_us / 1e6

    def sleep_s(self, duration_s: float) -> None:
        """Advances the board by duration_s (at least MIN_SLEEP_S), in step with the link's transport."""
        self.begin_s(duration_s)
        self.end()

    def begin_s(self, duration_s: float) -> None:
        """sleep_s in two halves (VirtualBoard.advance_begin): the firmware runs the step in the harness's
        process while the caller does other work that does not touch the link; end() waits for it."""
        transport = getattr(self._link, "transport", None)
        if transport is None:
            self._client = None
        elif self._client is None or self._client.transport is not transport:
            self._client = _Opened(transport, self.board.pty_tx_bytes)
        self.board.advance_begin(max(duration_s, MIN_SLEEP_S) * 1e6, self._client)

    def end(self) -> None:
        self.board.advance_end()
