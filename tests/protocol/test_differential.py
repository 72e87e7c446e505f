"""Differential test: the C++ decoder (native, ASan/UBSan) and the Python decoder agree on every byte.

GIVEN 600 seeded streams (random bytes, valid frames with bit flips and byte mutations, frames glued with
garbage, overlong runs) WHEN each is decoded by the C++ FrameDecoder (pdms_decode_tool) and the Python one
THEN both deliver the same frames (id, seq, payload bytes) and end with the same eleven counters.
"""

from __future__ import annotations

import os
import random
import subprocess
from pathlib import Path

import pytest
from pdms_testlib import REPO_ROOT

import pnav.protocol as proto

NATIVE = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build")) / "native"
TOOL = NATIVE / "protocol" / "tests" / "pdms_decode_tool"


def decode_tool() -> Path:
    if TOOL.exists():
        return TOOL
    for command in (
        [
            "cmake",
            "-S",
            str(REPO_ROOT),
            "-B",
            str(NATIVE),
            "-G",
            "Ninja",
            "-DCMAKE_BUILD_TYPE=RelWithDebInfo",
        ],
        ["cmake", "--build", str(NATIVE), "--target", "pdms_decode_tool"],
    ):
        result = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
        if result.returncode != 0:
            pytest.fail(f"building pdms_decode_tool failed ({' '.join(command)}): {result.stderr[-800:]}")
    return TOOL


def valid_frame(rng: random.Random) -> bytes:
    choice = rng.randrange(3)
    seq = rng.randrange(256)
    if choice == 0:
        mask = rng.randrange(256)
        values = tuple(rng.randrange(-32768, 32768) if mask >> i & 1 else 0 for i in range(8))
        return proto.encode_frame(
            proto.Telemetry(channel_mask=mask, mean_milli=values, max_milli=values), seq
        )
    if choice == 1:
        return proto.encode_frame(
            proto.Nak(request_id=rng.getrandbits(16), result=proto.ResultCode.BUSY), seq
        )
    return proto.encode_frame(
        proto.SetLimits(channel=rng.randrange(8), duration_ms=1 + rng.randrange(60000)), seq
    )


def stream(rng: random.Random) -> bytes:
    parts = []
    for _ in range(rng.randrange(1, 12)):
        kind = rng.randrange(5)
        frame = bytearray(valid_frame(rng))
        if kind == 1:
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
        elif kind == 2:
            del frame[rng.randrange(len(frame)) :]
        elif kind == 3:
            frame = bytearray(rng.randbytes(rng.randrange(1, 150)))
        elif kind == 4:
            frame = bytearray(b"\x11" * rng.randrange(60, 200) + b"\x00")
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
    for data, cpp_lines in zip(streams, cpp, strict=True):
        decoder = proto.FrameDecoder()
        frames = decoder.feed(data)
        total_frames += len(frames)
        py_lines = [f"frame {int(f.msg_id)} {f.seq} {proto.encode_payload(f.message).hex()}" for f in frames]
        py_lines.append("counters " + " ".join(str(v) for v in decoder.counters.as_dict().values()))
        assert py_lines == cpp_lines, data.hex()
    assert total_frames > 300
