"""A pnav Clock driven by a VirtualBoard: the host's code (pnav.link.Board) and the firmware share one
simulated time line. Sleeping advances the board; before the host looks again, every byte each side
wrote has arrived. The host code is the deployed code: only its clock and its port path differ."""

from __future__ import annotations

from typing import Any

from pnav_hil.board import VirtualBoard


class LockStepClock:
    def __init__(self, board: VirtualBoard) -> None:
        self.board = board
        self._link: Any = None

    def attach(self, link: Any) -> None:
        """The host link whose open transport (if any) the clock keeps in step with the board."""
        self._link = link

    def now_s(self) -> float:
        return self.board.now_us / 1e6

    def sleep_s(self, duration_s: float) -> None:
        if duration_s <= 0:
            return
        transport = getattr(self._link, "transport", None)
        self.board.advance_us(duration_s * 1e6, transport)
