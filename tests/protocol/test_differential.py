"""Differential test: the C++ decoder (native, ASan/UBSan) and the Python decoder agree on every byte.

GIVEN 600 seeded streams (random bytes, valid frames with bit flips and byte mutations, frames glued with
garbage, overlong runs, and authentic frames of every message: a valid CRC around a random or mutated
payload, so both payload validators see the same arbitrary lengths and values) WHEN each is decoded by the
C++ FrameDecoder (pdms_decode_tool, rebuilt from the checked-in header first) and the Python one THEN both
deliver the same frames (id, seq, payload bytes) and end with the same eleven counters.
"""

from __future__ import annotations

import random
import subprocess
from pathlib import Path

import pytest
from pdms_testlib import MODEL, native_binary, random_message

import pnav.protocol as proto

MESSAGE_IDS = sorted(m.id for m in MODEL.messages)


def decode_tool() -> Path:
    try:
        return native_binary("pdms_decode_tool")
    except RuntimeError as error:
        pytest.fail(f"building pdms_decode_tool: {error}")


def valid_frame(rng: random.Random) -> bytes:
    return proto.encode_frame(random_message(rng), rng.randrange(256))


def authentic_frame(rng: random.Random) -> bytes:
    """A valid CRC around a random payload of any message, or a valid payload with one byte changed."""
    if rng.randrange(2):
        payload = rng.randbytes(rng.randrange(proto.MAX_PAYLOAD_BYTES + 1))
        return proto.encode_raw_frame(rng.choice(MESSAGE_IDS), rng.randrange(256), payload)
    (frame,) = proto.FrameDecoder().feed(valid_frame(rng))
    buf = bytearray(proto.encode_payload(frame.message))
    buf[rng.randrange(len(buf))] = rng.randrange(256)
    return proto.encode_raw_frame(frame.msg_id, frame.seq, bytes(buf))


def stream(rng: random.Random) -> bytes:
    parts = []
    for _ in range(rng.randrange(1, 12)):
        kind = rng.randrange(6)
        frame = bytearray(valid_frame(rng))
        if kind == 1:
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
        elif kind == 2:
            del frame[rng.randrange(len(frame)) :]
        elif kind == 3:
            frame = bytearray(rng.randbytes(rng.randrange(1, 150)))
        elif kind == 4:
            frame = bytearray(b"\x11" * rng.randrange(60, 200) + b"\x00")
        elif kind == 5:
            frame = bytearray(authentic_frame(rng))
        parts.append(bytes(frame))
    return b"".join(parts)


def test_cpp_and_python_decoders_agree(tmp_path: Path) -> None:
    rng = random.Random(4242)
    streams = [stream(rng) for _ in range(600)]
    paths = []
    for index, data in enumerate(streams):
        path = tmp_path / f"s{index}.bin"
        path.write_bytes(data)
        paths.append(str(path))
    result = subprocess.run([str(decode_tool()), *paths], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    cpp: list[list[str]] = []
    for line in result.stdout.splitlines():
        if line.startswith("file "):
            cpp.append([])
        else:
            cpp[-1].append(line)
    assert len(cpp) == len(streams)
    total_frames = 0
    totals = proto.DecoderCounters()
    for data, cpp_lines in zip(streams, cpp, strict=True):
        decoder = proto.FrameDecoder()
        frames = decoder.feed(data)
        total_frames += len(frames)
        py_lines = [f"frame {int(f.msg_id)} {f.seq} {proto.encode_payload(f.message).hex()}" for f in frames]
        py_lines.append("counters " + " ".join(str(v) for v in decoder.counters.as_dict().values()))
        assert py_lines == cpp_lines, data.hex()
        for name, value in decoder.counters.as_dict().items():
            setattr(totals, name, getattr(totals, name) + value)
    # The streams reached every outcome the two decoders must agree on.
    assert total_frames > 300
    for name in ("cobs_errors", "crc_errors", "overruns", "short_frames", "bad_payload", "unknown_ids"):
        assert getattr(totals, name) > 0, name
