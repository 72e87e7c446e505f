"""The stable messages promise (docs/protocol.md, "Stable messages"): from protocol version 1 as released,
HELLO, DEVICE_INFO and NAK keep their id, direction, fields (names, types, order, ranges) and so their
CRC_EXTRA, and their enums keep every version-1 value, so peers built from different definitions can still
read them to report the mismatch. The pins below ARE the promise: a test here failing means a change broke
it. Do not update a pin to make it pass; put the new information into a new message instead.
"""

from __future__ import annotations

import re
import struct
import zlib
from binascii import crc_hqx
from pathlib import Path
from typing import Any

import cobs.cobs
import pytest
from pdms_testlib import MODEL, PROTOCOL_DIR, REPO_ROOT, pdms_model

import pnav.protocol as proto

PROMISE = (
    "HELLO, DEVICE_INFO and NAK are the stable messages: from protocol version 1 as released their id, "
    "direction, fields (names, types, order, ranges), CRC_EXTRA and version-1 enum values never change, "
    "so peers of other definitions can still read them and report a mismatch (docs/protocol.md, "
    '"Stable messages"). Revert the change and put new information into a new message.'
)

# (id, direction, CRC_EXTRA, [(field, type as in the message tables, min, max)]) as of version 1's release.
STABLE: dict[str, tuple[int, str, int, list[tuple[str, str, int, int]]]] = {
    "HELLO": (
        0x01,
        "host_to_board",
        0xCF,
        [
            ("request_id", "u16", 0, 0xFFFF),
            ("protocol_version", "u8", 0, 0xFF),
            ("definition_hash", "u32", 0, 0xFFFFFFFF),
        ],
    ),
    "DEVICE_INFO": (
        0x40,
        "board_to_host",
        0xB3,
        [
            ("request_id", "u16", 0, 0xFFFF),
            ("protocol_version", "u8", 0, 0xFF),
            ("definition_hash", "u32", 0, 0xFFFFFFFF),
            ("firmware_major", "u8", 0, 0xFF),
            ("firmware_minor", "u8", 0, 0xFF),
            ("firmware_patch", "u8", 0, 0xFF),
            ("build_id", "u32", 0, 0xFFFFFFFF),
            ("reset_cause", "ResetCause", 0, 0xFF),
            ("channel_count", "u8", 0, 8),
            ("relay_count", "u8", 0, 8),
            ("board_name", "char[12]", 0, 0xFF),
            ("config_source", "ConfigSource", 0, 0xFF),
        ],
    ),
    "NAK": (
        0x47,
        "board_to_host",
        0xAD,
        [
            ("request_id", "u16", 0, 0xFFFF),
            ("command_id", "u8", 0, 0xFF),
            ("result", "ResultCode", 0, 0xFF),
            ("field_index", "u8", 0, 0xFF),
        ],
    ),
}

# Every value of version 1; later versions may add values, never renumber or drop one.
STABLE_ENUMS: dict[str, dict[str, int]] = {
    "ResultCode": {
        "ok": 0,
        "bad_length": 1,
        "out_of_range": 2,
        "not_connected": 3,
        "busy": 4,
        "unknown_command": 5,
        "eeprom_error": 6,
        "hash_mismatch": 7,
        "version_mismatch": 8,
        "fault_active": 9,
    },
    "ResetCause": {"power_on": 1, "external": 2, "brown_out": 4, "watchdog": 8, "jtag": 16, "software": 32},
    "ConfigSource": {"eeprom": 0, "defaults_eeprom_blank": 1, "defaults_eeprom_invalid": 2},
}

HEADER = (REPO_ROOT / "firmware" / "lib" / "pnav_protocol" / "pdms_protocol.h").read_text()


def promise_violations(model: Any) -> list[str]:
    """Every way model breaks the promise, one line each (empty when it keeps it)."""
    problems: list[str] = []
    messages = {m.name: m for m in model.messages}
    for name, (msg_id, direction, crc_extra, fields) in STABLE.items():
        m = messages.get(name)
        if m is None:
            problems.append(f"{name} is gone")
            continue
        if (m.id, m.direction) != (msg_id, direction):
            problems.append(f"{name} is 0x{m.id:02X} {m.direction}, was 0x{msg_id:02X} {direction}")
        now = [(f.name, f.type_text(), f.lo, f.hi) for f in m.fields]
        if now != fields:
            problems.append(f"{name} fields are {now}, were {fields}")
        if m.crc_extra != crc_extra:
            problems.append(f"{name} CRC_EXTRA is 0x{m.crc_extra:02X}, was 0x{crc_extra:02X}")
    for enum_name, values in STABLE_ENUMS.items():
        enum = model.enums.get(enum_name)
        now_values = {} if enum is None else {v.name: v.value for v in enum.values}
        for value_name, number in values.items():
            if now_values.get(value_name) != number:
                problems.append(
                    f"{enum_name}.{value_name} is {now_values.get(value_name)}, was {number} in version 1"
                )
    return problems


def test_the_definition_keeps_the_promise() -> None:
    # GIVEN protocol/pdms.toml WHEN compared with the version-1 pins THEN nothing of the promise changed
    problems = promise_violations(MODEL)
    assert not problems, PROMISE + "\n" + "\n".join(problems)


@pytest.mark.parametrize("name", sorted(STABLE))
def test_the_generated_codecs_carry_the_pinned_crc_extra_and_id(name: str) -> None:
    # GIVEN a stable message's pinned id and CRC_EXTRA
    msg_id, _, crc_extra, fields = STABLE[name]
    # WHEN the documented recipe is applied to the pinned field list, and the generated codecs are read
    text = f"{name}|" + ";".join(f"{field}:{type_text}" for field, type_text, _, _ in fields)
    folded = zlib.crc32(text.encode())
    recipe = (folded ^ (folded >> 8) ^ (folded >> 16) ^ (folded >> 24)) & 0xFF
    camel = "".join(part.capitalize() for part in name.split("_"))
    k_name = "k" + camel
    cpp_crc = re.search(rf"kCrcExtra{camel} = 0x([0-9A-F]{{2}});", HEADER)
    cpp_id = re.search(rf"^  {k_name} = 0x([0-9A-F]{{2}}),$", HEADER, re.M)
    # THEN the pins are self-consistent and both codecs use them
    assert recipe == crc_extra, f"the pinned CRC_EXTRA of {name} does not follow from its pinned fields"
    assert proto.CRC_EXTRA[proto.MsgId[name]] == crc_extra, PROMISE
    assert int(proto.MsgId[name]) == msg_id, PROMISE
    assert cpp_crc is not None and int(cpp_crc.group(1), 16) == crc_extra, PROMISE
    assert cpp_id is not None and int(cpp_id.group(1), 16) == msg_id, PROMISE


def independent_frame(msg_id: int, crc_extra: int, seq: int, payload: bytes, version: int = 1) -> bytes:
    """A frame built from the documented envelope alone, with the cobs package and binascii."""
    body = bytes((version, msg_id, seq)) + payload
    crc = crc_hqx(body, crc_hqx(bytes((crc_extra,)), 0xFFFF))
    return bytes(cobs.cobs.encode(body + crc.to_bytes(2, "big"))) + b"\x00"


CASES: list[tuple[str, Any, bytes]] = [
    (
        "HELLO",
        proto.Hello(request_id=0x1234, protocol_version=1, definition_hash=0x1B8E7CE5),
        struct.pack("<HBI", 0x1234, 1, 0x1B8E7CE5),
    ),
    (
        "DEVICE_INFO",
        proto.DeviceInfo(
            request_id=7,
            protocol_version=1,
            definition_hash=0xDEADBEEF,
            firmware_major=1,
            firmware_minor=2,
            firmware_patch=3,
            build_id=0x0A0B0C0D,
            reset_cause=proto.ResetCause.WATCHDOG,
            channel_count=8,
            relay_count=8,
            board_name="pdms-mega",
            config_source=proto.ConfigSource.DEFAULTS_EEPROM_INVALID,
        ),
        struct.pack("<HBIBBBIBBB12sB", 7, 1, 0xDEADBEEF, 1, 2, 3, 0x0A0B0C0D, 8, 8, 8, b"pdms-mega", 2),
    ),
    (
        "NAK",
        proto.Nak(request_id=9, command_id=0x01, result=proto.ResultCode.HASH_MISMATCH, field_index=2),
        struct.pack("<HBBB", 9, 0x01, 7, 2),
    ),
]


@pytest.mark.parametrize(("name", "message", "payload"), CASES, ids=[c[0] for c in CASES])
def test_each_stable_message_has_its_version_1_bytes(name: str, message: Any, payload: bytes) -> None:
    # GIVEN a stable message and its version-1 payload packed by hand from the pinned field list
    msg_id, _, crc_extra, _ = STABLE[name]
    expected = independent_frame(msg_id, crc_extra, 5, payload)
    # WHEN the generated codec encodes it THEN the frame is byte for byte the version-1 frame
    assert proto.encode_frame(message, 5) == expected, PROMISE
    # AND a decoder reads the version-1 frame back as the same message
    frames = proto.FrameDecoder().feed(expected)
    assert [f.message for f in frames] == [message], PROMISE


@pytest.mark.parametrize(("name", "message", "payload"), CASES, ids=[c[0] for c in CASES])
def test_a_stable_message_of_another_version_is_a_version_mismatch_not_a_crc_error(
    name: str, message: Any, payload: bytes
) -> None:
    # GIVEN the same message framed by a peer that speaks protocol version 2
    msg_id, _, crc_extra, _ = STABLE[name]
    frame = independent_frame(msg_id, crc_extra, 0, payload, version=2)
    # WHEN this decoder reads it
    decoder = proto.FrameDecoder()
    frames = decoder.feed(frame)
    # THEN it passes the CRC and is refused for its version, which the decoder remembers for the report
    assert frames == []
    assert (decoder.counters.crc_errors, decoder.counters.bad_version) == (0, 1), PROMISE
    assert decoder.last_bad_version == 2


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (
            (
                '  { name = "config_source", type = "ConfigSource", '
                'doc = "Since boot; a successful SAVE_CONFIG makes it eeprom." },\n',
                "",
            ),
            ["DEVICE_INFO fields", "DEVICE_INFO CRC_EXTRA is 0x"],
        ),
        (
            ('{ name = "hash_mismatch", value = 7', '{ name = "hash_mismatch", value = 10'),
            ["ResultCode.hash_mismatch is 10, was 7"],
        ),
        (
            (
                '{ name = "relay_count", type = "u8", min = 0, max = 8 }',
                '{ name = "relay_count", type = "u8" }',
            ),
            ["DEVICE_INFO fields"],
        ),
    ],
    ids=["pre-release DEVICE_INFO", "renumbered result code", "widened range"],
)
def test_a_broken_promise_is_reported(tmp_path: Path, edit: tuple[str, str], words: list[str]) -> None:
    # GIVEN a definition with one change to a stable message (the first: DEVICE_INFO before config_source)
    text = (PROTOCOL_DIR / "pdms.toml").read_text()
    assert edit[0] in text, edit[0]
    changed = tmp_path / "pdms.toml"
    changed.write_text(text.replace(edit[0], edit[1], 1))
    # WHEN checked against the pins
    problems = "\n".join(promise_violations(pdms_model.load_model(changed)))
    # THEN the change is named
    for word in words:
        assert word in problems


def test_the_document_states_the_pinned_values() -> None:
    # GIVEN docs/protocol.md's "Stable messages" section WHEN read THEN it quotes each pinned id and CRC_EXTRA
    doc = (REPO_ROOT / "docs" / "protocol.md").read_text()
    section = doc.split("## Stable messages", 1)[1].split("\n## ", 1)[0]
    for name, (msg_id, _, crc_extra, _) in STABLE.items():
        assert f"{name} (0x{msg_id:02X}" in section
        assert f"{name} `0x{crc_extra:02X}`" in section
