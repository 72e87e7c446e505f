"""The virtual slcan adapter on a real pty: python-can's own `slcan` client, and raw bytes on the wire."""

from __future__ import annotations

import dataclasses
import os
import select
import time
from collections.abc import Iterator

import can
import pytest

from pnav_sim.drives.lockstep import settle
from pnav_sim.drives.rig import private_channel
from pnav_sim.drives.slcan_adapter import VirtualSlcanAdapter, decode_frame, encode_frame


@dataclasses.dataclass
class BusSide:
    """The adapter, and another node on its bus: `node` sends, `received` gets what it hears (through a
    Notifier, so `settle` can tell when the bus is quiet)."""

    adapter: VirtualSlcanAdapter
    node: can.BusABC
    received: can.BufferedReader
    channel: str


@pytest.fixture
def bus_side() -> Iterator[BusSide]:
    channel = private_channel()
    adapter_bus = can.Bus(interface="virtual", channel=channel)
    other_node = can.Bus(interface="virtual", channel=channel)
    received = can.BufferedReader()
    notifier = can.Notifier(other_node, [received], timeout=0.1)
    adapter = VirtualSlcanAdapter(adapter_bus)
    try:
        yield BusSide(adapter, other_node, received, channel)
    finally:
        adapter.close()
        notifier.stop()
        adapter_bus.shutdown()
        other_node.shutdown()


def read_until(fd: int, wanted: bytes, timeout_s: float = 2.0) -> bytes:
    data = b""
    deadline_s = time.monotonic() + timeout_s
    while wanted not in data and time.monotonic() < deadline_s:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            data += os.read(fd, 4096)
    return data


def test_python_can_slcan_client_exchanges_frames_with_the_bus(bus_side: BusSide) -> None:
    """GIVEN the adapter in front of a bus WHEN python-can's slcan client sends a frame and a bus node answers
    THEN each side receives the other's frame unchanged, and the client's bitrate command was understood."""
    adapter, node = bus_side.adapter, bus_side.node
    client = can.Bus(interface="slcan", channel=adapter.path, bitrate=500000, sleep_after_open=0)
    try:
        client.send(
            can.Message(
                arbitration_id=0x601, data=bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]), is_extended_id=False
            )
        )
        received = bus_side.received.get_message(2.0)
        assert received is not None and received.arbitration_id == 0x601
        assert bytes(received.data) == bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0])
        assert adapter.bitrate == 500000 and adapter.is_open
        node.send(can.Message(arbitration_id=0x581, data=b"\x4b\x41\x60\x00\x27\x02", is_extended_id=False))
        answer = None
        deadline_s = time.monotonic() + 2.0
        while answer is None and time.monotonic() < deadline_s:
            answer = client.recv(0.1)
        assert answer is not None and answer.arbitration_id == 0x581
        assert bytes(answer.data) == b"\x4b\x41\x60\x00\x27\x02"
    finally:
        client.shutdown()
    deadline_s = time.monotonic() + 2.0
    while adapter.is_open and time.monotonic() < deadline_s:
        time.sleep(0.01)
    assert not adapter.is_open  # python-can sends C at shutdown


def test_raw_commands_in_one_write_and_frames_only_while_open(bus_side: BusSide) -> None:
    """GIVEN a raw pty client WHEN bus frames arrive before 'O' THEN none reach the client; WHEN 'S6', 'O'
    and a frame come in one write THEN all three are applied; a malformed frame gets BEL; after 'C'
    nothing flows."""
    adapter, node = bus_side.adapter, bus_side.node
    fd = os.open(adapter.path, os.O_RDWR | os.O_NOCTTY)
    try:
        node.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        settle(bus_side.channel)  # the adapter has taken the frame and is waiting for the next
        assert adapter.frames_to_host == 0 and adapter.frames_dropped == 0
        os.write(fd, b"S6\rO\rt2022AB01\r")
        received = bus_side.received.get_message(2.0)
        assert (
            received is not None and received.arbitration_id == 0x202 and bytes(received.data) == b"\xab\x01"
        )
        node.send(can.Message(arbitration_id=0x182, data=b"\x02\x03", is_extended_id=False))
        assert b"t18220203\r" in read_until(fd, b"t18220203\r")
        os.write(fd, b"t20\r")
        assert b"\a" in read_until(fd, b"\a")
        os.write(fd, b"C\r")
        assert read_until(fd, b"\r").endswith(b"\r")  # the adapter acknowledged the close
        assert not adapter.is_open
        forwarded = adapter.frames_to_host
        node.send(can.Message(arbitration_id=0x183, data=b"\x04", is_extended_id=False))
        settle(bus_side.channel)
        assert adapter.frames_to_host == forwarded
    finally:
        os.close(fd)


def test_a_host_that_stops_reading_makes_the_adapter_drop_frames_not_block_the_bus(bus_side: BusSide) -> None:
    """GIVEN a client that opened the channel and then reads nothing WHEN far more bus frames arrive than the
    pty can buffer THEN the adapter keeps taking them off the bus (the channel settles), forwards what fits,
    and counts every other one as dropped."""
    adapter, node = bus_side.adapter, bus_side.node
    fd = os.open(adapter.path, os.O_RDWR | os.O_NOCTTY)
    try:
        os.write(fd, b"O\r")
        assert read_until(fd, b"\r") == b"\r" and adapter.is_open
        frames = 5000  # 5000 * 22 bytes of slcan text: well beyond a pty's buffer
        for number in range(frames):
            node.send(can.Message(arbitration_id=0x180 + number % 4, data=bytes(8), is_extended_id=False))
        settle(bus_side.channel)
        assert adapter.frames_dropped > 0
        assert adapter.frames_to_host + adapter.frames_dropped == frames
    finally:
        os.close(fd)


def test_frame_text_round_trips() -> None:
    """GIVEN standard, extended and remote frames WHEN encoded to slcan text and decoded THEN equal."""
    for message in (
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=b"\x00\xff" * 4, is_extended_id=True),
        can.Message(arbitration_id=0x701, is_remote_frame=True, dlc=1, is_extended_id=False),
    ):
        text = encode_frame(message).decode()
        assert text.endswith("\r") and "\n" not in text
        back = decode_frame(text[:-1])
        assert message.equals(back, timestamp_delta=None)
