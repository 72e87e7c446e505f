"""Fuzzing the Python FrameDecoder with seeded random and mutated inputs (the C++ one runs 1M under ASan in
ctest).

GIVEN inputs of four kinds (random bytes, valid frames with bit flips, byte-level mutations, frames glued
with garbage), each followed by 0x00 and a probe frame, WHEN fed to one long-lived decoder THEN nothing
raises, every delivered frame re-encodes to exactly its bytes, the probe after every input is decoded, and
corrupted frames are accepted no more often than a 16-bit CRC allows. The default run uses 50,000 inputs;
the `slow` test runs 1,000,000 when PNAV_SLOW_TESTS=1 (about 50 s), and `make bench` reports a
1,000,000-input run too.
"""

from __future__ import annotations

import os
import random

import pytest

import pnav.protocol as proto


def make_valid(rng: random.Random) -> bytes:
    seq = rng.randrange(256)
    kind = rng.randrange(4)
    if kind == 0:
        mask = rng.randrange(256)
        values = tuple(rng.randrange(-32768, 32768) if mask >> i & 1 else 0 for i in range(8))
        message: proto.Message = proto.Telemetry(
            timestamp_us=rng.getrandbits(32),
            sample_seq=rng.getrandbits(32),
            channel_mask=mask,
            mean_milli=values,
            min_milli=values,
            max_milli=values,
        )
    elif kind == 1:
        message = proto.Ack(request_id=rng.getrandbits(16), command_id=rng.getrandbits(8))
    elif kind == 2:
        message = proto.SetRelays(request_id=rng.getrandbits(16), relay_mask=rng.getrandbits(8))
    else:
        message = proto.DeviceInfo(
            board_name="".join(chr(rng.randrange(0x20, 0x7F)) for _ in range(rng.randrange(13)))
        )
    return proto.encode_frame(message, seq)


def fuzz(inputs: int, seed: int) -> dict[str, int]:
    rng = random.Random(seed)
    decoder = proto.FrameDecoder()
    probe_message = proto.Ack(request_id=0xABCD)
    probe = b"\x00" + proto.encode_frame(probe_message, 0)
    stats = {"flipped": 0, "flipped_accepted": 0, "noncanonical": 0, "resync_failures": 0, "delivered": 0}
    for n in range(inputs):
        kind = n % 4
        corrupted = False
        if kind == 0:
            data = bytes(
                0 if rng.random() < 1 / 64 else rng.randrange(1, 256) for _ in range(rng.randrange(280))
            )
        elif kind == 1:
            original = make_valid(rng)
            buf = bytearray(original)
            for _ in range(rng.randrange(1, 4)):
                buf[rng.randrange(len(buf) - 1)] ^= 1 << rng.randrange(8)
            data = bytes(buf)
            corrupted = data != original
        elif kind == 2:
            buf = bytearray(make_valid(rng))
            at = rng.randrange(len(buf))
            op = rng.randrange(4)
            if op == 0:
                buf[at] = rng.randrange(256)
            elif op == 1:
                buf.insert(at, rng.randrange(256))
            elif op == 2:
                del buf[at]
            else:
                del buf[at:]
            data = bytes(buf)
        else:
            data = b"".join(
                rng.randbytes(rng.randrange(8)) + make_valid(rng) for _ in range(rng.randrange(1, 4))
            )
        # The probe's leading 0x00 ends whatever the input left open: what it completes belongs to the input.
        frames = decoder.feed(data + probe[:1])
        tail = decoder.feed(probe[1:])
        for frame in frames:
            again = proto.encode_frame(frame.message, frame.seq)
            if again not in data + b"\x00":
                stats["noncanonical"] += 1
        stats["delivered"] += len(frames)
        if corrupted:
            stats["flipped"] += 1
            stats["flipped_accepted"] += bool(frames)
        if tail != [proto.Frame(proto.MsgId.ACK, 0, probe_message)]:
            stats["resync_failures"] += 1
    stats.update({f"counter_{k}": v for k, v in decoder.counters.as_dict().items()})
    return stats


def check(stats: dict[str, int]) -> None:
    assert stats["noncanonical"] == 0
    assert stats["resync_failures"] == 0
    assert stats["flipped_accepted"] * 10000 <= stats["flipped"]
    # every rejection path was exercised
    for counter in ("cobs_errors", "crc_errors", "overruns", "short_frames", "unknown_ids"):
        assert stats[f"counter_{counter}"] > 0, counter


def test_fuzz_50k() -> None:
    check(fuzz(50_000, seed=20261213))


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("PNAV_SLOW_TESTS") != "1", reason="set PNAV_SLOW_TESTS=1 (about 50 s)")
def test_fuzz_1m() -> None:
    check(fuzz(1_000_000, seed=20261214))
