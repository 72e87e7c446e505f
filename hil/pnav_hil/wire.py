"""A lock-step host on the wire of a VirtualBoard: sends PDMS frames with the generated codec
(pnav.protocol), advances simulated time, and keeps every received frame with its position in the
board's output stream and the simulated time by which it had arrived.

This is a test and measurement client, not the product link (pnav.link): it does exactly what it is
told, so HIL tests can look at the board's behaviour frame by frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from pnav import protocol as wire
from pnav.errors import PnavError
from pnav_hil.board import VirtualBoard
from pnav_hil.client import PtyClient

T = TypeVar("T")
HEARTBEAT_PERIOD_US = wire.HEARTBEAT_PERIOD_MS * 1000.0


@dataclass(frozen=True)
class Received:
    message: Any
    seq: int
    start_offset: int  # offset of the frame's first byte in the board->host stream
    t_us: float  # simulated time at the end of the step in which the frame arrived (an upper bound)


class WireHost:
    def __init__(self, board: VirtualBoard, client: PtyClient | None = None) -> None:
        self.board = board
        self.client = client if client is not None else PtyClient(board.link_path)
        self.decoder = wire.FrameDecoder()
        self.received: list[Received] = []
        self._pending = b""
        self._pending_offset = 0
        self._seq = 0
        self.frames_sent = 0
        self._request_id = 0
        self.heartbeats = True
        self.last_heartbeat_us: float | None = None  # simulated time the last HEARTBEAT was written
        self._next_heartbeat_us = 0.0

    def close(self) -> None:
        self.client.close()

    # ------------------------------------------------------------------ sending

    def next_request_id(self) -> int:
        self._request_id = self._request_id % 0xFFFF + 1
        return self._request_id

    def send(self, message: Any) -> None:
        self.client.write(wire.encode_frame(message, self._seq))
        self._seq = (self._seq + 1) & 0xFF
        self.frames_sent += 1

    def send_raw(self, data: bytes) -> None:
        self.client.write(data)

    # ------------------------------------------------------------------ time

    def _decode_new(self) -> list[Received]:
        data = self._pending + self.client.take()
        base = self._pending_offset
        out: list[Received] = []
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                break
            for frame in self.decoder.feed(data[start : end + 1]):
                out.append(Received(frame.message, frame.seq, base + start, self.board.now_us))
            start = end + 1
        self._pending = data[start:]
        self._pending_offset = base + start
        self.received.extend(out)
        return out

    def run_us(self, duration_us: float, step_us: float = 10_000.0) -> list[Received]:
        """Advances duration_us in steps, sending a HEARTBEAT every period while heartbeats are on."""
        end_us = self.board.now_us + duration_us
        out: list[Received] = []
        while self.board.now_us < end_us - 1e-6:
            if self.heartbeats and self.board.now_us >= self._next_heartbeat_us:
                self.send(wire.Heartbeat(host_uptime_ms=int(self.board.now_us / 1000) & 0xFFFFFFFF))
                self.last_heartbeat_us = self.board.now_us
                self._next_heartbeat_us = self.board.now_us + HEARTBEAT_PERIOD_US
            step = min(step_us, end_us - self.board.now_us)
            if self.heartbeats:
                step = min(step, max(self._next_heartbeat_us - self.board.now_us, 1.0))
            self.board.advance_us(step, self.client)
            out.extend(self._decode_new())
        return out

    def run_until(
        self, predicate: Callable[[Received], bool], limit_us: float, step_us: float = 1_000.0
    ) -> Received | None:
        """Advances until a received frame satisfies predicate (returned), or limit_us passed (None)."""
        end_us = self.board.now_us + limit_us
        while self.board.now_us < end_us - 1e-6:
            for item in self.run_us(min(step_us, end_us - self.board.now_us), step_us):
                if predicate(item):
                    return item
        return None

    # ------------------------------------------------------------------ conversations

    def of_type(self, cls: type[T], since: int = 0) -> list[T]:
        return [r.message for r in self.received[since:] if isinstance(r.message, cls)]

    def command(self, message: Any, limit_us: float = 300_000.0, step_us: float = 1_000.0) -> Received:
        """Sends a command (its request_id must be set) and runs until its ACK or NAK arrives."""
        request_id = message.request_id
        self.send(message)
        answer = self.run_until(
            lambda r: isinstance(r.message, (wire.Ack, wire.Nak)) and r.message.request_id == request_id,
            limit_us,
            step_us,
        )
        if answer is None:
            raise PnavError(
                f"no ACK/NAK for {type(message).__name__} #{request_id}", "check the board is alive"
            )
        return answer

    def handshake(self, limit_us: float = 300_000.0) -> wire.DeviceInfo:
        """HELLO with this host's version and hash; returns the DEVICE_INFO that answers it."""
        request_id = self.next_request_id()
        mark = len(self.received)
        answer = self.command(
            wire.Hello(
                request_id=request_id,
                protocol_version=wire.PROTOCOL_VERSION,
                definition_hash=wire.DEFINITION_HASH,
            ),
            limit_us,
        )
        if not isinstance(answer.message, wire.Ack):
            raise PnavError(f"the board refused HELLO: {answer.message}", "check protocol version and hash")
        infos = [i for i in self.of_type(wire.DeviceInfo, mark) if i.request_id == request_id]
        return infos[-1]
