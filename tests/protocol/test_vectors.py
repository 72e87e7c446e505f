"""The Python codec against every shared vector in protocol/vectors/ (the C++ codec passes the same ones).

GIVEN a valid vector WHEN its fields are encoded THEN the bytes equal the vector's frame, AND decoding the
frame gives the fields back. GIVEN an invalid input WHEN fed (whole, byte by byte, in odd chunks) THEN the
delivered frames and every counter equal the vector's expectation.
"""

from __future__ import annotations

import json
from typing import Any

import pytest
from pdms_testlib import MODEL, REPO_ROOT, feed_chunks

import pnav.protocol as proto

VALID = json.loads((REPO_ROOT / "protocol" / "vectors" / "valid.json").read_text())
INVALID = json.loads((REPO_ROOT / "protocol" / "vectors" / "invalid.json").read_text())


def build(name: str, fields: dict[str, Any]) -> Any:
    message = MODEL.messages_by_name[name]
    values: dict[str, Any] = {}
    for f in message.fields:
        value = fields[f.name]
        if f.enum is not None:
            value = getattr(proto, f.enum.name)(value)
        elif f.is_array:
            value = tuple(value)
        values[f.name] = value
    return getattr(proto, message.camel)(**values)


def test_vectors_match_this_definition() -> None:
    assert VALID["definition_hash"] == f"0x{proto.DEFINITION_HASH:08X}"
    assert VALID["protocol_version"] == proto.PROTOCOL_VERSION
    assert {v["message"] for v in VALID["vectors"]} == {m.name for m in MODEL.messages}


@pytest.mark.parametrize("vector", VALID["vectors"], ids=lambda v: v["name"])
def test_valid_vector(vector: dict[str, Any]) -> None:
    message = build(vector["message"], vector["fields"])
    frame = bytes.fromhex(vector["frame_hex"])
    assert proto.encode_frame(message, vector["seq"]) == frame
    decoder = proto.FrameDecoder()
    frames = decoder.feed(frame)
    assert frames == [proto.Frame(proto.MsgId[vector["message"]], vector["seq"], message)]
    assert decoder.counters.frames_ok == 1 and decoder.counters.rejected == 0


def feed_in(data: bytes, sizes: list[int]) -> tuple[list[tuple[str, int, dict[str, Any]]], dict[str, int]]:
    decoder = proto.FrameDecoder()
    frames = feed_chunks(decoder, data, sizes)
    got = [(f.msg_id.name, f.seq, proto.message_to_dict(f.message)) for f in frames]
    return got, decoder.counters.as_dict()


def expected_frames(vector: dict[str, Any]) -> list[tuple[str, int, dict[str, Any]]]:
    out = []
    for frame in vector["expected_frames"]:
        message = build(frame["message"], frame["fields"])
        out.append((frame["message"], frame["seq"], proto.message_to_dict(message)))
    return out


@pytest.mark.parametrize("vector", INVALID["vectors"], ids=lambda v: v["name"])
def test_invalid_vector(vector: dict[str, Any]) -> None:
    data = bytes.fromhex(vector["input_hex"])
    want = (expected_frames(vector), vector["expected_counters"])
    assert feed_in(data, [max(len(data), 1)]) == want
    assert feed_in(data, [1]) == want
    assert feed_in(data, [3, 7, 64, 1, 200]) == want


def test_a_frame_of_another_version_tells_which_version_the_peer_speaks() -> None:
    # GIVEN the wrong_version vector (a valid CRC around version PROTOCOL_VERSION + 1)
    vector = next(v for v in INVALID["vectors"] if v["name"] == "wrong_version")
    decoder = proto.FrameDecoder()
    assert decoder.last_bad_version is None
    # WHEN fed THEN it is dropped as bad_version and its version byte is kept for the mismatch report
    decoder.feed(bytes.fromhex(vector["input_hex"]))
    assert decoder.counters.bad_version == 1
    assert decoder.last_bad_version == proto.PROTOCOL_VERSION + 1
