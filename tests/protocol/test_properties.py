"""Hypothesis properties of the Python codec (derandomized profile from tests/conftest.py).

Every message round-trips; every single-bit flip and every truncation of a valid frame is rejected; after
garbage the decoder resynchronises at the next delimiter and loses no following frame; how the bytes are
chunked never changes the result.
"""

from __future__ import annotations

from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from pdms_testlib import MODEL, any_message, feed_chunks, message_of

import pnav.protocol as proto

seqs = st.integers(0, 255)


@settings(max_examples=40)
@given(data=st.data())
def test_every_message_round_trips(data: st.DataObject) -> None:
    # GIVEN any value of every message type WHEN encoded and decoded THEN it comes back equal
    for message_def in MODEL.messages:
        message = data.draw(message_of(message_def), label=message_def.name)
        seq = data.draw(seqs)
        frame = proto.encode_frame(message, seq)
        assert len(frame) <= proto.MAX_FRAME_BYTES
        if message_def.direction == "host_to_board":
            assert len(frame) <= proto.MAX_HOST_FRAME_BYTES <= 64
        assert frame.count(0) == 1 and frame.endswith(b"\x00")
        assert proto.FrameDecoder().feed(frame) == [proto.Frame(message.MSG_ID, seq, message)]


def no_frames(data: bytes) -> bool:
    decoder = proto.FrameDecoder()
    return decoder.feed(data) == [] and decoder.counters.frames_ok == 0


@settings(max_examples=60)
@given(message=any_message(), seq=seqs)
def test_every_single_bit_flip_is_rejected(message: Any, seq: int) -> None:
    # GIVEN a valid frame WHEN any one bit before the delimiter is flipped THEN no frame is delivered
    frame = proto.encode_frame(message, seq)
    for index in range(len(frame) - 1):
        for bit in range(8):
            corrupted = bytearray(frame)
            corrupted[index] ^= 1 << bit
            assert no_frames(bytes(corrupted)), (frame.hex(), index, bit)


@settings(max_examples=60)
@given(message=any_message(), seq=seqs)
def test_every_truncation_is_rejected(message: Any, seq: int) -> None:
    # GIVEN a valid frame WHEN cut after any number of bytes and terminated THEN no frame is delivered
    frame = proto.encode_frame(message, seq)
    for cut in range(1, len(frame) - 1):
        assert no_frames(frame[:cut] + b"\x00"), (frame.hex(), cut)


@settings(max_examples=100)
@given(
    garbage=st.binary(max_size=300),
    messages=st.lists(any_message(), min_size=1, max_size=5),
    first_seq=seqs,
)
def test_resynchronises_after_garbage_and_loses_no_following_frame(
    garbage: bytes, messages: list[Any], first_seq: int
) -> None:
    # GIVEN arbitrary garbage, then a delimiter, then valid frames
    frames = [proto.encode_frame(m, (first_seq + i) & 0xFF) for i, m in enumerate(messages)]
    decoder = proto.FrameDecoder()
    decoder.feed(garbage + b"\x00")
    # WHEN the frames follow THEN every one of them is delivered, in order
    got = decoder.feed(b"".join(frames))
    assert [f.message for f in got] == messages
    assert decoder.counters.frames_ok == len(messages)


@settings(max_examples=100)
@given(
    parts=st.lists(st.one_of(any_message(), st.binary(min_size=1, max_size=90)), min_size=1, max_size=8),
    cuts=st.lists(st.integers(1, 97), min_size=1, max_size=10),
)
def test_chunking_never_changes_the_result(parts: list[Any], cuts: list[int]) -> None:
    # GIVEN a stream of frames and garbage WHEN fed whole or in arbitrary chunks THEN the result is the same
    stream = b"".join(p if isinstance(p, bytes) else proto.encode_frame(p, 7) for p in parts)
    whole = proto.FrameDecoder()
    want = whole.feed(stream)
    chunked = proto.FrameDecoder()
    got = feed_chunks(chunked, stream, cuts)
    assert got == want
    assert chunked.counters == whole.counters
    assert chunked.pending_bytes == whole.pending_bytes
