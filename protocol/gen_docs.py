"""Fills the GENERATED regions of docs/protocol.md (constants, enums, message tables) from the definition."""

from __future__ import annotations

import re

from gen_python import _crc_init
from pdms_model import FRAME_OVERHEAD_BYTES, Model

SKELETON = """\
# PDMS wire protocol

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
    ]
    for c in model.constants:
        from pdms_model import camel_to_k

        rows.append(f"| `{c.name.upper()}` / `{camel_to_k(c.name)}` | {c.value} | {_cell(c.doc)} |")
    return "\n".join(rows) + "\n"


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
    regions = {"constants": _constants(model), "enums": _enums(model), "messages": _messages(model)}

    def replace(match: re.Match[str]) -> str:
        name = match.group(2)
        if name not in regions:
            return match.group(0)
        return match.group(1) + regions[name] + match.group(4)

    return REGION.sub(replace, current)
