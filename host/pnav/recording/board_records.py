"""What the board link's events become in a recording: one job shared by `pnav record` and `pnav agent`.

`BoardRecords.on_event(event)` runs where the link's listeners run (the link thread, or the caller's loop in
lock-step) and never blocks: it only builds a record (a tuple) for the caller to queue; `write(recorder,
item)` writes it later from the thread that owns the recorder. Windows in which the board completed no
conversion (window_samples 0) are not power samples: only a relay change they carry is recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pnav.link.core import Connected, FaultReceived, LinkLost, TelemetryReceived
from pnav.recording.records import FaultRecord

BoardRecord = tuple[Any, ...]


class BoardRecords:
    """Board events -> records. stamp_ns() gives the receive time of the event being handled; with
    link_log, connects and link losses become ("log", text) records too."""

    def __init__(self, board: Any, stamp_ns: Callable[[], int], *, link_log: bool = False) -> None:
        self.board = board
        self.stamp_ns = stamp_ns
        self.link_log = link_log
        self.relay_state: int | None = None
        self.received = 0  # windows with a measurement (written or dropped by the caller's queue)
        self.windows = 0  # power records written

    def on_event(self, event: Any) -> BoardRecord | None:
        if isinstance(event, TelemetryReceived):
            sample = event.sample
            item: BoardRecord | None = None
            if not sample.is_empty:
                self.received += 1
                board = self.board
                snapshot = board.meter.snapshot(board.clock.now_s(), with_stats=False)
                item = ("power", self.stamp_ns(), sample, snapshot)
            elif sample.relay_state != self.relay_state:
                item = ("relays", self.stamp_ns(), sample.relay_state)
            self.relay_state = sample.relay_state
            return item
        if isinstance(event, FaultReceived):
            fault = event.fault
            record = FaultRecord(
                event.device_timestamp_us,
                fault.kind.name.lower(),
                fault.channel,
                fault.value_milli,
                fault.relay_state,
                int(fault.fault_flags),
            )
            return ("fault", self.stamp_ns(), record)
        if self.link_log and isinstance(event, Connected):
            board = self.board
            return (
                "log",
                self.stamp_ns(),
                f"connected to board {event.info.device.board_name!r} on {board.port}",
            )
        if self.link_log and isinstance(event, LinkLost):
            return ("log", self.stamp_ns(), f"link lost: {event.reason}")
        return None

    def write(self, recorder: Any, item: BoardRecord) -> str | None:
        """Write one record; a ("log", ...) record is not written but returned as its text."""
        kind = item[0]
        if kind == "power":
            recorder.power(item[1], item[2], item[3])
            self.windows += 1
        elif kind == "relays":
            recorder.relays(item[1], item[2])
        elif kind == "fault":
            recorder.fault(item[1], item[2])
        elif kind == "log":
            text: str = item[2]
            return text
        return None
