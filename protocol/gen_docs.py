"""Fills the GENERATED regions of docs/protocol.md (constants, enums, message tables) from the definition."""

from __future__ import annotations

import re
import zlib

from gen_python import _crc_init
from gen_vectors import ref_cobs_encode, ref_crc16, ref_payload
from pdms_model import (
    CRC_BYTES,
    FRAME_OVERHEAD_BYTES,
    HEADER_BYTES,
    Model,
    crc_extra_text,
    definition_text,
)

SKELETON = """\
# PDMS wire protocol

<!-- BEGIN GENERATED: example -->
<!-- END GENERATED: example -->

<!-- BEGIN GENERATED: constants -->
<!-- END GENERATED: constants -->

<!-- BEGIN GENERATED: enums -->
<!-- END GENERATED: enums -->

<!-- BEGIN GENERATED: messages -->
<!-- END GENERATED: messages -->
"""

REGION = re.compile(r"(<!-- BEGIN GENERATED: (\w+) -->\n)(.*?)(<!-- END GENERATED: \2 -->)", re.S)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _constants(model: Model) -> str:
    rows = [
        "| Name (Python / C++) | Value | Meaning |",
        "|---|---|---|",
        f"| `PROTOCOL_VERSION` / `kProtocolVersion` | {model.version} | Header byte 0 of every frame. |",
        f"| `DEFINITION_HASH` / `kDefinitionHash` | `0x{model.definition_hash:08X}` | "
        "CRC-32 of the canonical definition (ids, names, types, order, ranges, enums); "
        "in HELLO and DEVICE_INFO. |",
        "| `HEADER_BYTES` / `kHeaderBytes` | 3 | version, msg id, seq. |",
        "| `CRC_BYTES` / `kCrcBytes` | 2 | CRC-16/CCITT-FALSE, big-endian. |",
        f"| `FRAME_OVERHEAD_BYTES` / `kFrameOverheadBytes` | {FRAME_OVERHEAD_BYTES} | "
        "header + CRC + COBS code byte + delimiter. |",
        f"| `MAX_PAYLOAD_BYTES` / `kMaxPayloadBytes` | {model.max_payload_bytes} | "
        "Largest payload (TELEMETRY, 8 channels). |",
        f"| `MAX_FRAME_BYTES` / `kMaxFrameBytes` | {model.max_frame_bytes} | "
        "Largest encoded frame with its delimiter. |",
        f"| `MAX_HOST_FRAME_BYTES` / `kMaxHostFrameBytes` | {model.max_host_frame_bytes_actual} | "
        f"Largest host->board frame (limit {model.max_host_frame_bytes}: the Mega's RX ring). |",
        f"| `MAX_ENCODED_BYTES` / `kMaxEncodedBytes` | {model.max_frame_bytes - 1} | "
        "Longest encoded frame without its delimiter: one more byte before a 0x00 is an overrun. |",
        f"| - / `kMaxDecodedBytes` | {HEADER_BYTES + model.max_payload_bytes + CRC_BYTES} | "
        "Longest body (header + payload + CRC): the C++ decoder's buffer. |",
    ]
    for c in model.constants:
        from pdms_model import camel_to_k

        rows.append(f"| `{c.name.upper()}` / `{camel_to_k(c.name)}` | {c.value} | {_cell(c.doc)} |")
    return "\n".join(rows) + "\n"


EXAMPLE_MESSAGE = "SET_RELAYS"
EXAMPLE_SEQ = 0
EXAMPLE_FIELDS = {"request_id": 1, "relay_mask": 0x03, "relay_state": 0x01}


def _hex(data: bytes) -> str:
    return " ".join(f"{b:02X}" for b in data)


def _example(model: Model) -> str:
    """A frame worked through step by step with the plain reference code of gen_vectors.py."""
    m = model.messages_by_name[EXAMPLE_MESSAGE]
    text = crc_extra_text(m)
    crc32 = zlib.crc32(text.encode())
    init = ref_crc16(bytes((m.crc_extra,)))
    header = bytes((model.version, m.id, EXAMPLE_SEQ))
    payload = ref_payload(m, EXAMPLE_FIELDS)
    crc = ref_crc16(header + payload, init)
    body = header + payload + bytes((crc >> 8, crc & 0xFF))
    frame = ref_cobs_encode(body) + b"\0"
    fields = ", ".join(f"{name} = 0x{value:02X}" for name, value in EXAMPLE_FIELDS.items())
    definition = definition_text(model)
    check = ref_crc16(b"123456789")
    lines = [
        f"{m.name} with {fields}, seq {EXAMPLE_SEQ}. Its CRC_EXTRA text is",
        f"`{text}`; the CRC-32 (zlib/IEEE) of it is `0x{crc32:08X}`, and the XOR of",
        f"that value's four bytes is CRC_EXTRA `0x{m.crc_extra:02X}`.",
        "",
        "| Step | Bytes (hex) |",
        "|---|---|",
        f"| CRC init = CRC-16/CCITT-FALSE of the one byte CRC_EXTRA | `0x{init:04X}` |",
        f"| header: version, msg_id, seq | `{_hex(header)}` |",
        f"| payload (little-endian fields) | `{_hex(payload)}` |",
        f"| CRC-16 from the init over header + payload | `0x{crc:04X}`, big-endian: `{_hex(body[-2:])}` |",
        f"| body | `{_hex(body)}` |",
        f"| COBS(body), then the delimiter: the frame on the wire | `{_hex(frame)}` |",
        "",
        "CRC-16/CCITT-FALSE: poly 0x1021, MSB first, not reflected, no final xor; from init 0xFFFF, the",
        f"check value of the ASCII bytes `123456789` is `0x{check:04X}`.",
        "(Python: `binascii.crc_hqx(data, init)`).",
        "",
        "`DEFINITION_HASH` is the CRC-32 (zlib/IEEE) of this text, UTF-8, lines joined by `\\n`, no final",
        f"newline (`0x{zlib.crc32(definition.encode()):08X}`):",
        "",
        "<details><summary>canonical definition text</summary>",
        "",
        "```text",
        definition,
        "```",
        "",
        "</details>",
    ]
    return "\n".join(lines) + "\n"


def _enums(model: Model) -> str:
    out: list[str] = []
    for enum in model.enums.values():
        kind = "flags" if enum.flags else "enum"
        out.append(f"**{enum.name}** ({enum.type}, {kind}): {_cell(enum.doc)}")
        out.append("")
        out.append("| Name | Value | Meaning |")
        out.append("|---|---|---|")
        for v in enum.values:
            value = f"0x{v.value:04X}" if enum.flags else str(v.value)
            out.append(f"| `{v.name.upper()}` | {value} | {_cell(v.doc)} |")
        out.append("")
    return "\n".join(out)


def _messages(model: Model) -> str:
    out = [
        "| Id | Message | Direction | Payload bytes | Frame bytes | CRC_EXTRA |",
        "|---|---|---|---|---|---|",
    ]
    for m in model.messages:
        arrow = "host -> board" if m.direction == "host_to_board" else "board -> host"
        size = f"{m.min_payload_bytes}..{m.max_payload_bytes}" if m.masked_fields else str(m.fixed_bytes)
        frame = (
            f"{m.min_payload_bytes + FRAME_OVERHEAD_BYTES}..{m.max_payload_bytes + FRAME_OVERHEAD_BYTES}"
            if m.masked_fields
            else str(m.fixed_bytes + FRAME_OVERHEAD_BYTES)
        )
        out.append(
            f"| 0x{m.id:02X} | [{m.name}](#{m.name.lower()}) | {arrow} | {size} | {frame} | "
            f"0x{m.crc_extra:02X} (CRC init 0x{_crc_init(m.crc_extra):04X}) |"
        )
    out.append("")
    for m in model.messages:
        arrow = "host -> board" if m.direction == "host_to_board" else "board -> host"
        out.append(f"### {m.name}")
        out.append("")
        out.append(f"Id 0x{m.id:02X}, {arrow}; Python `{m.camel}`, C++ `pdms::{m.camel}`. {_cell(m.doc)}")
        out.append("")
        out.append("| Offset | Field | Type | Unit | Range | Meaning |")
        out.append("|---|---|---|---|---|---|")
        offset = 0
        for f in m.fields:
            if f.mask:
                where = f"{m.fixed_bytes}+"
            else:
                where = str(offset)
                offset += f.wire_bytes
            if f.enum is not None:
                rng = f"{f.enum.name} " + ("bits" if f.enum.flags else "values")
            elif f.is_char:
                rng = "printable ASCII, NUL padded"
            elif f.is_bool:
                rng = "0, 1"
            else:
                rng = f"{f.lo}..{f.hi}"
            doc = f.doc
            if f.mask:
                doc = (doc + " " if doc else "") + (
                    f"Sent for each set bit i of {f.mask}, interleaved per element: "
                    + ", ".join(g.name for g in m.masked_fields)
                    + "."
                )
            out.append(f"| {where} | `{f.name}` | {f.type_text()} | {_cell(f.unit)} | {rng} | {_cell(doc)} |")
        out.append("")
    return "\n".join(out)


def render(model: Model, current: str) -> str:
    regions = {
        "example": _example(model),
        "constants": _constants(model),
        "enums": _enums(model),
        "messages": _messages(model),
    }

    def replace(match: re.Match[str]) -> str:
        name = match.group(2)
        if name not in regions:
            return match.group(0)
        return match.group(1) + regions[name] + match.group(4)

    return REGION.sub(replace, current)
