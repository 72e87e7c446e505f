"""Fuzzing the Python FrameDecoder with seeded random and mutated inputs (the C++ one runs 1M under ASan in
ctest).

GIVEN inputs of five kinds (random bytes, valid frames with bit flips, byte-level mutations, frames glued
with garbage, and authentic frames: a valid CRC around a random or mutated payload of any message), each
followed by 0x00 and a probe frame, WHEN fed to one long-lived decoder THEN nothing raises, every delivered
frame re-encodes to exactly its bytes, an authentic frame is delivered exactly when the independent
reference decoder of protocol/gen_vectors.py accepts its payload, the probe after every input is decoded,
and corrupted frames are accepted no more often than a 16-bit CRC allows. The default run uses 50,000 inputs;
the `slow` test runs 1,000,000 when PNAV_SLOW_TESTS=1 (about a minute), and `make bench` reports a
1,000,000-input run too.
"""

from __future__ import annotations

import os
import random

import pytest
from pdms_testlib import MODEL, random_message, ref_decode_payload

import pnav.protocol as proto

MESSAGES = sorted(MODEL.messages, key=lambda m: m.id)


def make_valid(rng: random.Random) -> bytes:
    """A valid frame of any message, random values over each field's range, any seq."""
    return proto.encode_frame(random_message(rng), rng.randrange(256))


def make_authentic(rng: random.Random) -> tuple[bytes, bool]:
    """A frame with a valid CRC around a random payload, or a valid payload with a byte flipped and/or its
    length off by one; and whether the reference decoder accepts that payload."""
    if rng.randrange(2):
        message_def = rng.choice(MESSAGES)
        payload = rng.randbytes(rng.randrange(proto.MAX_PAYLOAD_BYTES + 1))
    else:
        valid = proto.FrameDecoder().feed(make_valid(rng))[0].message
        message_def = MODEL.messages_by_name[valid.MSG_ID.name]
        buf = bytearray(proto.encode_payload(valid))
        if buf and rng.randrange(2):
            buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
        resize = rng.randrange(4)
        if resize == 0 and buf:
            del buf[-1]
        elif resize == 1 and len(buf) < proto.MAX_PAYLOAD_BYTES:
            buf.append(rng.randrange(256))
        payload = bytes(buf)
    accept = ref_decode_payload(message_def, payload) is not None
    return proto.encode_raw_frame(message_def.id, rng.randrange(256), payload), accept


def fuzz(inputs: int, seed: int) -> dict[str, int]:
    rng = random.Random(seed)
    decoder = proto.FrameDecoder()
    probe_message = proto.Ack(request_id=0xABCD)
    probe = b"\x00" + proto.encode_frame(probe_message, 0)
    stats = dict.fromkeys(
        (
            "flipped",
            "flipped_accepted",
            "noncanonical",
            "resync_failures",
            "delivered",
            "authentic",
            "authentic_accepted",
            "authentic_mismatches",
        ),
        0,
    )
    for n in range(inputs):
        kind = n % 5
        corrupted = False
        accept: bool | None = None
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
        elif kind == 3:
            data, accept = make_authentic(rng)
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
        if accept is not None:
            stats["authentic"] += 1
            stats["authentic_accepted"] += len(frames)
            stats["authentic_mismatches"] += len(frames) != int(accept)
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
    assert stats["authentic_mismatches"] == 0
    # every rejection path was exercised, and authentic frames took both ways often
    for counter in ("cobs_errors", "crc_errors", "overruns", "short_frames", "unknown_ids"):
        assert stats[f"counter_{counter}"] > 0, counter
    assert stats["authentic_accepted"] * 10 > stats["authentic"]
    assert stats["counter_bad_payload"] * 10 > stats["authentic"]


def test_fuzz_50k() -> None:
    check(fuzz(50_000, seed=20261213))


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("PNAV_SLOW_TESTS") != "1", reason="set PNAV_SLOW_TESTS=1 (about 1 min)")
def test_fuzz_1m() -> None:
    check(fuzz(1_000_000, seed=20261214))
