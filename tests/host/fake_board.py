"""A TEST DOUBLE of the PDMS board for link tests that need behaviour the real firmware cannot be asked
for on demand (a lost ACK, a board with another definition hash, a silent hang) or that must run
without the simavr rig. It speaks the real protocol through the real pnav.protocol codec over a real
pty pair (os.openpty) with a stable symlink, like the HIL harness. The HIL tests in test_link_hil.py
run the same scenarios against the real firmware.

It is minimal on purpose: HELLO -> DEVICE_INFO, CHANNEL_INFO, RELAY_INFO, ACK; commands are ACKed and
deduplicated by request id (with per-type execution counts); TELEMETRY at the configured rate carries
the channel values set by the test, exactly (no sensor model).
"""

from __future__ import annotations

import os
import threading
import time
import tty
from collections import Counter
from pathlib import Path
from typing import Any

from pnav import protocol as wire

CHANNELS = [
    (0, wire.SensorType.INA169, wire.ChannelUnit.MILLIAMP, "motor_24v"),
    (1, wire.SensorType.ACS712_05B, wire.ChannelUnit.MILLIAMP, "input_12v"),
    (2, wire.SensorType.ACS712_05B, wire.ChannelUnit.MILLIAMP, "hub_5v"),
    (3, wire.SensorType.ACS712_05B, wire.ChannelUnit.MILLIAMP, "compute_19v5"),
    (4, wire.SensorType.DIVIDER, wire.ChannelUnit.MILLIVOLT, "motor_24v"),
    (5, wire.SensorType.DIVIDER, wire.ChannelUnit.MILLIVOLT, "input_12v"),
    (6, wire.SensorType.DIVIDER, wire.ChannelUnit.MILLIVOLT, "compute_19v5"),
    (7, wire.SensorType.DIVIDER, wire.ChannelUnit.MILLIVOLT, "hub_5v"),
]
RELAYS = [(0, "motors"), (1, "lidar"), (2, "camera"), (3, "compute")]


class FakeBoard:
    def __init__(self, link: Path, definition_hash: int = wire.DEFINITION_HASH) -> None:
        self.link = link
        self.definition_hash = definition_hash
        self.values = {0: 1500, 1: 3000, 2: 1200, 3: 1400, 4: 24000, 5: 12000, 6: 19500, 7: 5000}
        self.relay_state = 0b1110
        self.executed: Counter[str] = Counter()
        self.duplicates: Counter[str] = Counter()
        self.drop_acks: Counter[str] = Counter()  # message name -> ACKs to swallow
        self.silent = False
        self.answers: dict[int, list[Any]] = {}
        self.connected = False
        self.rate_hz = 0
        self.channel_mask = 0
        self.skip_seq_once = False
        self.device_us = 0
        self.sample_seq = 0
        self.hellos = 0
        self._seq = 0
        self._next_window_us = 0
        self._last_now_s: float | None = None
        self.bytes_written = 0
        self.total_written = 0
        self.master: int | None = None
        self._slave: int | None = None
        self._decoder = wire.FrameDecoder()
        self.plug()

    # ------------------------------------------------------------------ wiring

    def plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self.master, self._slave = master, slave
        self.bytes_written = 0
        self._decoder = wire.FrameDecoder()
        if self.link.is_symlink() or self.link.exists():
            self.link.unlink()
        self.link.symlink_to(os.ttyname(slave))

    def unplug(self) -> None:
        if self.link.is_symlink():
            self.link.unlink()
        for fd in (self.master, self._slave):
            if fd is not None:
                os.close(fd)
        self.master = self._slave = None
        self.connected = False

    def reset(self) -> None:
        """Like a DTR reset: state lost, boot announcement sent."""
        self.connected = False
        self.rate_hz = 0
        self.answers.clear()
        self.device_us = 0
        self.sample_seq = 0
        self._next_window_us = 0
        self._send(self._device_info(0))

    def close(self) -> None:
        self.unplug()

    # ------------------------------------------------------------------ protocol

    def _send(self, message: Any) -> bytes:
        frame = wire.encode_frame(message, self._seq)
        self._seq = (self._seq + 1) & 0xFF
        self._write(frame)
        return frame

    def _write(self, data: bytes) -> None:
        if self.master is None or self.silent:
            return
        os.write(self.master, data)
        self.bytes_written += len(data)
        self.total_written += len(data)

    def _device_info(self, request_id: int) -> Any:
        return wire.DeviceInfo(
            request_id=request_id,
            protocol_version=wire.PROTOCOL_VERSION,
            definition_hash=self.definition_hash,
            firmware_major=1,
            firmware_minor=0,
            firmware_patch=0,
            build_id=0x1234ABCD,
            reset_cause=wire.ResetCause.EXTERNAL,
            channel_count=len(CHANNELS),
            relay_count=len(RELAYS),
            board_name="fake",
        )

    def _hello(self, message: Any) -> None:
        self.hellos += 1
        rid = message.request_id
        self._send(self._device_info(rid))
        if self.definition_hash != wire.DEFINITION_HASH or message.definition_hash != self.definition_hash:
            self._send(
                wire.Nak(
                    request_id=rid,
                    command_id=wire.MsgId.HELLO,
                    result=wire.ResultCode.HASH_MISMATCH,
                    field_index=2,
                )
            )
            return
        for index, sensor, unit, rail in CHANNELS:
            self._send(
                wire.ChannelInfo(request_id=rid, channel=index, sensor=sensor, unit=unit, rail_name=rail)
            )
        for index, name in RELAYS:
            self._send(
                wire.RelayInfo(
                    request_id=rid,
                    relay=index,
                    name=name,
                    pin=22 + index,
                    active_low=True,
                    boot_on=index > 0,
                    safe_on=index > 0,
                )
            )
        self._send(wire.Ack(request_id=rid, command_id=wire.MsgId.HELLO))
        self.connected = True

    def _command(self, msg_id: int, message: Any) -> None:
        name = wire.MsgId(msg_id).name
        rid = message.request_id
        if not self.connected:
            self._send(
                wire.Nak(
                    request_id=rid,
                    command_id=msg_id,
                    result=wire.ResultCode.NOT_CONNECTED,
                    field_index=wire.NO_FIELD,
                )
            )
            return
        if rid in self.answers:
            self.duplicates[name] += 1
            for reply in self.answers[rid]:
                self._send(reply)
            return
        self.executed[name] += 1
        replies: list[Any] = []
        if msg_id == wire.MsgId.SET_RELAYS:
            self.relay_state = (self.relay_state & ~message.relay_mask) | (
                message.relay_state & message.relay_mask
            )
        elif msg_id == wire.MsgId.CONFIGURE_STREAM:
            self.rate_hz = message.rate_hz
            self.channel_mask = message.channel_mask
            self._next_window_us = self.device_us + (1_000_000 // self.rate_hz if self.rate_hz else 0)
        elif msg_id == wire.MsgId.GET_CONFIG:
            replies.append(
                wire.Config(
                    request_id=rid,
                    rate_hz=self.rate_hz,
                    averaging_samples=4,
                    channel_mask=self.channel_mask,
                    heartbeat_timeout_ms=500,
                )
            )
        replies.append(wire.Ack(request_id=rid, command_id=msg_id))
        self.answers[rid] = replies
        for index, reply in enumerate(replies):
            if index == len(replies) - 1 and self.drop_acks[name] > 0:
                self.drop_acks[name] -= 1
                continue
            self._send(reply)

    def step(self, now_s: float) -> None:
        """Read what the host sent, answer it, and stream telemetry up to now_s (device time)."""
        if self._last_now_s is not None:
            self.device_us += round((now_s - self._last_now_s) * 1e6)
        self._last_now_s = now_s
        if self.master is None:
            return
        try:
            data = os.read(self.master, 65536)
        except (BlockingIOError, OSError):
            data = b""
        for frame in self._decoder.feed(data):
            if self.silent:
                continue
            if frame.msg_id == wire.MsgId.HELLO:
                self._hello(frame.message)
            elif frame.msg_id != wire.MsgId.HEARTBEAT:
                self._command(frame.msg_id, frame.message)
        if not (self.connected and self.rate_hz) or self.silent:
            return
        period_us = 1_000_000 // self.rate_hz
        while self._next_window_us <= self.device_us:
            if self.skip_seq_once:
                self.skip_seq_once = False
                self.sample_seq += 1
            values = tuple(self.values.get(i, 0) if self.channel_mask >> i & 1 else 0 for i in range(8))
            self._send(
                wire.Telemetry(
                    timestamp_us=self._next_window_us & 0xFFFFFFFF,
                    sample_seq=self.sample_seq,
                    window_samples=4,
                    relay_state=self.relay_state,
                    fault_flags=wire.FaultFlags(0),
                    channel_mask=self.channel_mask,
                    mean_milli=values,
                    min_milli=values,
                    max_milli=values,
                )
            )
            self.sample_seq += 1
            self._next_window_us += period_us


class LockstepClock:
    """sleep_s advances time, steps the fake board, then waits until the host's port holds every byte
    the board wrote (the pty delivers asynchronously): runs are deterministic."""

    def __init__(self, fake: FakeBoard) -> None:
        self.fake = fake
        self.now = 0.0
        self.board: Any = None
        self._transport: Any = None
        self._base = 0

    def now_s(self) -> float:
        return self.now

    def sleep_s(self, duration_s: float) -> None:
        transport = None if self.board is None else self.board.transport
        if transport is not self._transport:
            self._transport = transport
            self._base = self.fake.total_written
        self.now += max(duration_s, 0.0)
        self.fake.step(self.now)
        if transport is not None and self.fake.master is not None:
            transport.wait_received(self.fake.total_written - self._base, timeout_s=5.0)


class RealtimeFake:
    """Runs the fake board in a thread on the wall clock, for tests of the pnav command in a subprocess."""

    def __init__(self, fake: FakeBoard) -> None:
        self.fake = fake
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        deadline = time.monotonic() + 60.0
        while not self._stop.is_set() and time.monotonic() < deadline:
            self.fake.step(time.monotonic())
            time.sleep(0.001)

    def __enter__(self) -> RealtimeFake:
        self._thread.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
