"""docs/protocol.md as a third-party implementer reads it: its worked example and recipes must hold.

GIVEN the text of docs/protocol.md (not the generator) WHEN its worked example frame is fed to the Python
codec, and its CRC_EXTRA and DEFINITION_HASH recipes are applied to the texts it prints, THEN the results
are the frame, CRC_EXTRA, CRC init and hash the codecs use.
"""

from __future__ import annotations

import re
import zlib
from binascii import crc_hqx

from pdms_testlib import REPO_ROOT

import pnav.protocol as proto

DOC = (REPO_ROOT / "docs" / "protocol.md").read_text()
EXAMPLE = DOC.split("<!-- BEGIN GENERATED: example -->", 1)[1].split("<!-- END GENERATED: example -->", 1)[0]


def row(label: str) -> str:
    match = re.search(rf"^\| {re.escape(label)}[^|]*\| (.+) \|$", EXAMPLE, re.M)
    assert match is not None, label
    return match.group(1)


def hex_in(cell: str) -> bytes:
    return bytes.fromhex(cell.strip("`").replace(" ", ""))


def test_the_worked_example_frame_decodes_to_the_message_it_describes() -> None:
    # GIVEN the frame bytes the example prints
    frame = hex_in(row("COBS(body)"))
    # WHEN decoded THEN it is the SET_RELAYS the example's first line describes, and encoding gives it back
    pattern = r"request_id = 0x(\w+), relay_mask = 0x(\w+), relay_state = 0x(\w+), seq (\d+)"
    described = re.search(pattern, EXAMPLE)
    assert described is not None
    values = [int(v, 16) for v in described.groups()[:3]]
    seq = int(described.group(4))
    expected = proto.SetRelays(request_id=values[0], relay_mask=values[1], relay_state=values[2])
    assert proto.FrameDecoder().feed(frame) == [proto.Frame(proto.MsgId.SET_RELAYS, seq, expected)]
    assert proto.encode_frame(expected, seq) == frame
    # AND the body and CRC rows are consistent with the frame: the CRC over the body from the init is 0
    body = hex_in(row("body"))
    init = int(row("CRC init").strip("`"), 16)
    assert crc_hqx(body, init) == 0
    assert body[:3] == hex_in(row("header")) and body[3:-2] == hex_in(row("payload"))


def test_the_documented_crc_extra_recipe_gives_the_codecs_value() -> None:
    # GIVEN the CRC_EXTRA text the example prints WHEN the recipe is applied (crc32, XOR of its four bytes)
    match = re.search(r"CRC_EXTRA text is\n`([^`]+)`", EXAMPLE)
    assert match is not None
    crc32 = zlib.crc32(match.group(1).encode())
    crc_extra = (crc32 ^ crc32 >> 8 ^ crc32 >> 16 ^ crc32 >> 24) & 0xFF
    # THEN it is the CRC_EXTRA of the codec, and the CRC init is the CRC-16 of that one byte
    assert crc_extra == proto.CRC_EXTRA[proto.MsgId.SET_RELAYS]
    assert int(row("CRC init").strip("`"), 16) == crc_hqx(bytes((crc_extra,)), 0xFFFF)
    assert f"0x{crc_hqx(b'123456789', 0xFFFF):04X}" in EXAMPLE  # the CRC-16 check value quoted


def test_the_documented_definition_text_hashes_to_definition_hash() -> None:
    # GIVEN the canonical definition text in the document WHEN hashed as described THEN it is DEFINITION_HASH
    match = re.search(r"```text\n(.*?)\n```", EXAMPLE, re.S)
    assert match is not None
    assert zlib.crc32(match.group(1).encode()) == proto.DEFINITION_HASH
    assert f"0x{proto.DEFINITION_HASH:08X}" in DOC


def test_every_message_constant_and_counter_is_named_in_the_document() -> None:
    # GIVEN the codec's public names THEN a reader of the document finds each of them
    for msg_id in proto.MsgId:
        assert f"### {msg_id.name}" in DOC, msg_id.name
    for name in proto.__all__:
        if name.isupper() and isinstance(getattr(proto, name), int):
            assert f"`{name}`" in DOC, name
    for counter in proto.DecoderCounters().as_dict():
        assert f"`{counter}`" in DOC, counter
    header = (REPO_ROOT / "firmware" / "lib" / "pnav_protocol" / "pdms_protocol.h").read_text()
    top = header.split("enum class MsgId", 1)[0]
    cpp_constants = re.findall(r"^constexpr \w+ (k\w+) =", top, re.M)
    assert len(cpp_constants) > 15
    for name in cpp_constants:
        assert f"`{name}`" in DOC, name
