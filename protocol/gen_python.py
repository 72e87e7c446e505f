"""Writes host/pnav/protocol/generated.py: dataclasses, enums, encoders and the streaming decoder."""

from __future__ import annotations

import textwrap

from pdms_model import FRAME_OVERHEAD_BYTES, STRUCT_CODES, Enum, Field, Message, Model


def _upper(name: str) -> str:
    return name.upper()


def _wrap(text: str, indent: str, width: int = 104) -> list[str]:
    return textwrap.wrap(text, width=width - len(indent), initial_indent="", subsequent_indent="") or [""]


def _py_type(f: Field) -> str:
    if f.is_array:
        return "tuple[int, ...]"
    if f.is_char:
        return "str"
    if f.is_bool:
        return "bool"
    if f.enum is not None:
        return f.enum.name
    return "int"


def _default_int(f: Field) -> int:
    if f.default is not None:
        return f.default
    return min(max(0, f.lo), f.hi)


def _default(f: Field) -> str:
    if f.is_array:
        return "(" + ", ".join([str(_default_int(f))] * f.count) + ",)"
    if f.is_char:
        return '""'
    if f.is_bool:
        return "False"
    if f.enum is not None:
        if f.enum.flags:
            return f"_{_snake_upper(f.enum.name)}_NONE"
        value = f.default if f.default is not None else f.enum.values[0].value
        member = next(v for v in f.enum.values if v.value == value)
        return f"{f.enum.name}.{_upper(member.name)}"
    return str(_default_int(f))


def _struct_code(f: Field) -> str:
    if f.is_char:
        return f"{f.count}s"
    code = STRUCT_CODES[f.wire]
    return code * f.count if f.is_array else code


def _range_text(f: Field) -> str:
    return f"{f.lo}..{f.hi}"


def _render_enum(enum: Enum) -> list[str]:
    base = "IntFlag" if enum.flags else "IntEnum"
    lines = [f"class {enum.name}({base}):"]
    doc = enum.doc or enum.name
    lines.append(f'    """{doc}"""')
    lines.append("")
    for v in enum.values:
        value = f"0x{v.value:04X}" if enum.flags else str(v.value)
        lines.append(f"    {_upper(v.name)} = {value}")
    lines.append("")
    lines.append("")
    if enum.flags:
        lines.append(f"_{_snake_upper(enum.name)}_NONE = {enum.name}(0)")
        lines.append("")
        lines.append("")
    return lines


def _field_doc(f: Field) -> str:
    parts = [f.type_text()]
    if f.unit:
        parts.append(f.unit)
    if f.narrowed:
        parts.append(_range_text(f))
    text = f"{f.name} ({', '.join(parts)})"
    if f.doc:
        text += f": {f.doc}"
    return text


def _render_dataclass(m: Message) -> list[str]:
    arrow = "host -> board" if m.direction == "host_to_board" else "board -> host"
    lines = ["@dataclass(frozen=True, slots=True)", f"class {m.camel}:"]
    doc = [f"{m.name} (0x{m.id:02X}, {arrow}): {m.doc}"]
    lines.append('    """' + "\n    ".join(_wrap(doc[0], "    ")))
    lines.append("")
    lines.append("    Fields:")
    for f in m.fields:
        wrapped = textwrap.wrap(_field_doc(f), width=96)
        lines.append(f"        {wrapped[0]}")
        for rest in wrapped[1:]:
            lines.append(f"            {rest}")
    lines.append('    """')
    lines.append("")
    lines.append(f"    MSG_ID: ClassVar[MsgId] = MsgId.{m.name}")
    dir_member = "HOST_TO_BOARD" if m.direction == "host_to_board" else "BOARD_TO_HOST"
    lines.append(f"    DIRECTION: ClassVar[Direction] = Direction.{dir_member}")
    lines.append("")
    for f in m.fields:
        lines.append(f"    {f.name}: {_py_type(f)} = {_default(f)}")
    lines.append("")
    lines.append("")
    return lines


def _check_call(m: Message, f: Field, expr: str) -> str:
    where = f'"{m.camel}.{f.name}"'
    if f.is_char:
        return f"_check_text({where}, {expr}, {f.count})"
    if f.is_bool:
        return f"_check_bool({where}, {expr})"
    if f.enum is not None:
        if f.enum.flags:
            return f"_check_flags({where}, {expr}, {f.enum.all_bits})"
        return f"_check_enum({where}, {expr}, {f.enum.name})"
    unit = f", {f.unit!r}" if f.unit else ""
    if f.is_array:
        return f"_check_array({where}, {expr}, {f.count}, {f.lo}, {f.hi}{unit})"
    return f"_check_int({where}, {expr}, {f.lo}, {f.hi}{unit})"


def _render_codec(m: Message) -> list[str]:
    lname = m.name.lower()
    fixed = m.fixed_fields
    fmt = "<" + "".join(_struct_code(f) for f in fixed)
    lines = [f'_S_{m.name} = struct.Struct("{fmt}")']
    if m.masked_fields:
        elem = "".join(STRUCT_CODES[f.wire] for f in m.masked_fields)
        lines.append(
            f'_S_{m.name}_MASKED = tuple(struct.Struct("<" + "{elem}" * k) '
            f"for k in range({m.masked_count + 1}))"
        )
    lines.append("")
    lines.append("")
    # encoder
    lines.append(f"def _encode_{lname}(m: {m.camel}) -> bytes:")
    args = []
    for f in fixed:
        call = _check_call(m, f, f"m.{f.name}")
        if f.is_array:
            lines.append(f"    {f.name} = {call}")
            args.append(f"*{f.name}")
        else:
            args.append(call)
    if m.masked_fields:
        mask = m.masked_fields[0].mask
        lines.append(f"    payload = _S_{m.name}.pack(")
        for a in args:
            lines.append(f"        {a},")
        lines.append("    )")
        for f in m.masked_fields:
            lines.append(f"    {f.name} = {_check_call(m, f, f'm.{f.name}')}")
        if m.masked_count < 8:
            lines.append(f"    if m.{mask} >> {m.masked_count}:")
            lines.append(
                f'        raise EncodeError(f"{m.camel}.{mask} = {{m.{mask}}} is out of range '
                f'0..{(1 << m.masked_count) - 1}")'
            )
        lines.append(f"    indices = _BIT_INDICES[m.{mask}]")
        lines.append("    values: list[int] = []")
        lines.append("    for i in indices:")
        lines.append("        values += (" + ", ".join(f"{f.name}[i]" for f in m.masked_fields) + ",)")
        lines.append(f"    return payload + _S_{m.name}_MASKED[len(indices)].pack(*values)")
    else:
        if args:
            lines.append(f"    return _S_{m.name}.pack(")
            for a in args:
                lines.append(f"        {a},")
            lines.append("    )")
        else:
            lines.append('    return b""')
    lines.append("")
    lines.append("")
    # decoder
    lines.append(f"def _decode_{lname}(b: bytes, n: int) -> {m.camel} | None:")
    if m.masked_fields:
        lines.append(f"    if n < {m.fixed_bytes}:")
    else:
        lines.append(f"    if n != {m.fixed_bytes}:")
    lines.append("        return None")
    names: list[str] = []
    if fixed:
        lines.append(f"    v = _S_{m.name}.unpack_from(b, 3)")
    pos = 0
    for f in fixed:
        if f.is_array:
            expr = f"v[{pos}:{pos + f.count}]"
            pos += f.count
        else:
            expr = f"v[{pos}]"
            pos += 1
        if f.is_char:
            lines.append(f"    {f.name} = _text({expr})")
            lines.append(f"    if {f.name} is None:")
            lines.append("        return None")
        elif f.is_bool:
            lines.append(f"    if {expr} > 1:")
            lines.append("        return None")
            lines.append(f"    {f.name} = {expr} == 1")
        elif f.enum is not None:
            table = f"_{_snake_upper(f.enum.name)}_BY_VALUE"
            lines.append(f"    {f.name} = {table}.get({expr})")
            lines.append(f"    if {f.name} is None:")
            lines.append("        return None")
        else:
            lines.append(f"    {f.name} = {expr}")
            conds = _py_range_conds(f, f.name)
            if conds and f.is_array:
                lines.append(f"    if any({' or '.join(_py_range_conds(f, 'x'))} for x in {f.name}):")
                lines.append("        return None")
            elif conds:
                lines.append(f"    if {' or '.join(conds)}:")
                lines.append("        return None")
        names.append(f.name)
    if m.masked_fields:
        mask = m.masked_fields[0].mask
        stride = len(m.masked_fields)
        if m.masked_count < 8:
            lines.append(f"    if {mask} >> {m.masked_count}:")
            lines.append("        return None")
        lines.append(f"    indices = _BIT_INDICES[{mask}]")
        lines.append("    k = len(indices)")
        lines.append(f"    if n != {m.fixed_bytes} + {m.masked_element_bytes} * k:")
        lines.append("        return None")
        lines.append(f"    w = _S_{m.name}_MASKED[k].unpack_from(b, {3 + m.fixed_bytes})")
        lines.append(f"    if k == {m.masked_count}:")
        for j, f in enumerate(m.masked_fields):
            lines.append(f"        {f.name} = w[{j}::{stride}]")
        lines.append("    else:")
        for f in m.masked_fields:
            lines.append(f"        {f.name}_list = [0] * {m.masked_count}")
        lines.append("        for j, i in enumerate(indices):")
        for j, f in enumerate(m.masked_fields):
            offset = f" + {j}" if j else ""
            lines.append(f"            {f.name}_list[i] = w[{stride} * j{offset}]")
        for f in m.masked_fields:
            lines.append(f"        {f.name} = tuple({f.name}_list)")
        for f in m.masked_fields:
            conds = _py_range_conds(f, "x")
            if conds:
                lines.append(f"    if any({' or '.join(conds)} for x in {f.name}):")
                lines.append("        return None")
            names.append(f.name)
    if names:
        lines.append(f"    return {m.camel}(")
        for name in names:
            lines.append(f"        {name},")
        lines.append("    )")
    else:
        lines.append("    del b")
        lines.append(f"    return {m.camel}()")
    lines.append("")
    lines.append("")
    return lines


def _snake_upper(camel: str) -> str:
    out = ""
    for i, ch in enumerate(camel):
        if ch.isupper() and i:
            out += "_"
        out += ch.upper()
    return out


def _py_range_conds(f: Field, expr: str) -> list[str]:
    lo, hi = f.narrowed_bounds()
    return ([] if lo is None else [f"{expr} < {lo}"]) + ([] if hi is None else [f"{expr} > {hi}"])


HELPERS = '''
class EncodeError(ValueError):
    """A message cannot be encoded: the text names the field and its allowed range."""


def _check_int(where: str, value: object, lo: int, hi: int, unit: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise EncodeError(f"{where} must be an integer in {lo}..{hi}, got {value!r}")
    if not lo <= value <= hi:
        suffix = f" {unit}" if unit else ""
        raise EncodeError(f"{where} = {value} is out of range {lo}..{hi}{suffix}")
    return value


def _check_array(where: str, value: object, count: int, lo: int, hi: int, unit: str = "") -> tuple[int, ...]:
    if not isinstance(value, (tuple, list)) or len(value) != count:
        raise EncodeError(f"{where} must be a sequence of {count} integers in {lo}..{hi}, got {value!r}")
    for index, item in enumerate(value):
        _check_int(f"{where}[{index}]", item, lo, hi, unit)
    return tuple(value)


def _check_bool(where: str, value: object) -> int:
    if not isinstance(value, bool) and value not in (0, 1):
        raise EncodeError(f"{where} must be a bool (True/False), got {value!r}")
    return 1 if value else 0


def _check_enum(where: str, value: object, enum: type[IntEnum]) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value not in enum._value2member_map_:
        allowed = ", ".join(f"{member.name}={member.value}" for member in enum)
        raise EncodeError(f"{where} = {value!r} is not a {enum.__name__} (allowed: {allowed})")
    return int(value)


def _check_flags(where: str, value: object, all_bits: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0 or value & ~all_bits:
        raise EncodeError(f"{where} = {value!r} has bits outside the defined flags {all_bits:#x}")
    return int(value)


def _check_text(where: str, value: object, size: int) -> bytes:
    if not isinstance(value, str) or len(value) > size or not (value.isascii() and value.isprintable()):
        raise EncodeError(f"{where} must be up to {size} printable ASCII characters, got {value!r}")
    return value.encode("ascii")


def _text(raw: bytes) -> str | None:
    text = raw.rstrip(b"\\x00")
    if b"\\x00" in text or not text.isascii():
        return None
    decoded = text.decode("ascii")
    return decoded if decoded.isprintable() else None


_F = TypeVar("_F", bound=IntFlag)


def _flag_table(enum: type[_F], all_bits: int) -> dict[int, _F]:
    values = [0]
    for member in enum:
        values += [value | member.value for value in values]
    return {value: enum(value) for value in values if not value & ~all_bits}


_BIT_INDICES = tuple(tuple(i for i in range(8) if mask >> i & 1) for mask in range(256))
'''

DECODER = '''
class Frame(NamedTuple):
    """One valid frame: its message id, sequence number and decoded message."""

    msg_id: MsgId
    seq: int
    message: Message


@dataclass(slots=True)
class DecoderCounters:
    """What a FrameDecoder saw. A rejected frame increments exactly one error counter (checked in the order
    overrun, cobs, short, unknown id, crc, version, payload) and adds its encoded length to bytes_skipped."""

    frames_ok: int = 0
    cobs_errors: int = 0
    short_frames: int = 0
    overruns: int = 0
    unknown_ids: int = 0
    crc_errors: int = 0
    bad_version: int = 0
    bad_payload: int = 0
    sequence_gaps_host_to_board: int = 0
    sequence_gaps_board_to_host: int = 0
    bytes_skipped: int = 0

    @property
    def sequence_gaps(self) -> int:
        return self.sequence_gaps_host_to_board + self.sequence_gaps_board_to_host

    @property
    def rejected(self) -> int:
        return (
            self.cobs_errors
            + self.short_frames
            + self.overruns
            + self.unknown_ids
            + self.crc_errors
            + self.bad_version
            + self.bad_payload
        )

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


class FrameDecoder:
    """Streaming decoder: feed() any chunk of received bytes, get the complete valid frames in it.

    Frames are split at 0x00; a frame longer than MAX_FRAME_BYTES is an overrun and is dropped up to the
    next delimiter (memory stays bounded whatever arrives). Sequence gaps are counted per direction for
    frames that passed every check. last_bad_version is the version byte of the last frame rejected as
    bad_version (its CRC was good): the protocol version the peer speaks, for a clear mismatch report.
    """

    def __init__(self) -> None:
        self.counters = DecoderCounters()
        self.last_bad_version: int | None = None
        self._pending = b""
        self._discarding = False
        self._last_seq: list[int | None] = [None, None]

    def reset(self) -> None:
        """Drop a partly received frame (counters and sequence state stay)."""
        self._pending = b""
        self._discarding = False

    @property
    def pending_bytes(self) -> int:
        """Bytes of a frame whose delimiter has not arrived yet."""
        return len(self._pending)

    def reset_sequence(self) -> None:
        """Forget the last sequence numbers, e.g. after the peer restarted."""
        self._last_seq = [None, None]

    def feed(self, data: bytes) -> list[Frame]:
        frames: list[Frame] = []
        counters = self.counters
        if self._discarding:
            end = data.find(0)
            if end < 0:
                counters.bytes_skipped += len(data)
                return frames
            counters.bytes_skipped += end
            self._discarding = False
            data = data[end + 1 :]
        if self._pending:
            data = self._pending + data
        parts = data.split(b"\\x00")
        tail = parts.pop()
        if len(tail) > MAX_ENCODED_BYTES:
            counters.overruns += 1
            counters.bytes_skipped += len(tail)
            self._discarding = True
            tail = b""
        self._pending = tail
        last_seq = self._last_seq
        append = frames.append
        for part in parts:
            size = len(part)
            if not size:
                continue
            if size > MAX_ENCODED_BYTES:
                counters.overruns += 1
                counters.bytes_skipped += size
                continue
            try:
                b = cobs_decode(part)
            except CobsError:
                counters.cobs_errors += 1
                counters.bytes_skipped += size
                continue
            n = len(b) - HEADER_BYTES - CRC_BYTES
            if n < 0:
                counters.short_frames += 1
                counters.bytes_skipped += size
                continue
            entry = _DISPATCH[b[1]]
            if entry is None:
                counters.unknown_ids += 1
                counters.bytes_skipped += size
                continue
            msg_id, crc_init, direction, decoder = entry
            if crc_hqx(b, crc_init):
                counters.crc_errors += 1
                counters.bytes_skipped += size
                continue
            if b[0] != PROTOCOL_VERSION:
                self.last_bad_version = b[0]
                counters.bad_version += 1
                counters.bytes_skipped += size
                continue
            message = decoder(b, n)
            if message is None:
                counters.bad_payload += 1
                counters.bytes_skipped += size
                continue
            seq = b[2]
            last = last_seq[direction]
            if last is not None and seq != (last + 1) & 0xFF:
                if direction:
                    counters.sequence_gaps_board_to_host += 1
                else:
                    counters.sequence_gaps_host_to_board += 1
            last_seq[direction] = seq
            append(Frame(msg_id, seq, message))
        counters.frames_ok += len(frames)
        return frames


def encode_payload(message: Message) -> bytes:
    """The payload bytes of message (no header, CRC or COBS); raises EncodeError for out-of-range fields."""
    encoder = _ENCODERS.get(type(message))
    if encoder is None:
        raise EncodeError(f"{message!r} is not a PDMS message; use one of the dataclasses of pnav.protocol")
    return encoder(message)


def encode_raw_frame(
    msg_id: int, seq: int, payload: bytes, version: int = PROTOCOL_VERSION, crc_extra: int | None = None
) -> bytes:
    """A frame with any header and payload, not checked: for tests and fault injection."""
    crc_init = _CRC_INIT.get(msg_id, 0xFFFF) if crc_extra is None else crc_hqx(bytes((crc_extra,)), 0xFFFF)
    body = bytes((version & 0xFF, msg_id & 0xFF, seq & 0xFF)) + payload
    return cobs_encode(body + crc_hqx(body, crc_init).to_bytes(2, "big")) + b"\\x00"


def encode_frame(message: Message, seq: int) -> bytes:
    """One complete frame of message (COBS, trailing 0x00); raises EncodeError naming a bad field."""
    payload = encode_payload(message)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= 0xFF:
        raise EncodeError(f"seq = {seq!r} is out of range 0..255")
    msg_id = message.MSG_ID
    body = bytes((PROTOCOL_VERSION, msg_id, seq)) + payload
    return cobs_encode(body + crc_hqx(body, _CRC_INIT[msg_id]).to_bytes(2, "big")) + b"\\x00"
'''


def render(model: Model) -> str:
    out: list[str] = []
    add = out.append
    add('"""GENERATED by protocol/generate.py from protocol/pdms.toml: do not edit; run `make generate`.')
    add("")
    add("PDMS wire protocol codec: enums, one frozen dataclass per message, encode_frame() and the streaming")
    add("FrameDecoder. The frame layout and link behaviour are in docs/protocol.md.")
    add('"""')
    add("")
    add("from __future__ import annotations")
    add("")
    add("import struct")
    add("from binascii import crc_hqx")
    add("from collections.abc import Callable")
    add("from dataclasses import dataclass")
    add("from enum import IntEnum, IntFlag")
    add("from typing import Any, ClassVar, NamedTuple, TypeVar")
    add("")
    add("from pnav.protocol.cobs import CobsError, cobs_decode, cobs_encode")
    add("")
    add(f"PROTOCOL_VERSION = {model.version}")
    add(f"DEFINITION_HASH = 0x{model.definition_hash:08X}")
    add("HEADER_BYTES = 3")
    add("CRC_BYTES = 2")
    add(f"FRAME_OVERHEAD_BYTES = {FRAME_OVERHEAD_BYTES}")
    add(f"MAX_PAYLOAD_BYTES = {model.max_payload_bytes}")
    add(f"MAX_FRAME_BYTES = {model.max_frame_bytes}")
    add(f"MAX_HOST_FRAME_BYTES = {model.max_host_frame_bytes_actual}")
    add("MAX_ENCODED_BYTES = MAX_FRAME_BYTES - 1")
    for c in model.constants:
        add(f"{_upper(c.name)} = {c.value}")
    add("")
    add("")
    add("class MsgId(IntEnum):")
    add('    """Message ids."""')
    add("")
    for m in model.messages:
        add(f"    {m.name} = 0x{m.id:02X}")
    add("")
    add("")
    add("class Direction(IntEnum):")
    add('    """Who sends a message; each direction has its own sequence numbers."""')
    add("")
    add("    HOST_TO_BOARD = 0")
    add("    BOARD_TO_HOST = 1")
    add("")
    add("")
    for enum in model.enums.values():
        out.extend(_render_enum(enum))
    out.extend(HELPERS.strip("\n").splitlines())
    add("")
    for enum in model.enums.values():
        table = f"_{_snake_upper(enum.name)}_BY_VALUE"
        if enum.flags:
            add(f"{table} = _flag_table({enum.name}, {enum.all_bits})")
        else:
            add(f"{table}: dict[int, {enum.name}] = {{member.value: member for member in {enum.name}}}")
    add("")
    add("")
    for m in model.messages:
        out.extend(_render_dataclass(m))
    add("Message = " + " | ".join(m.camel for m in model.messages))
    add("")
    add("")
    for m in model.messages:
        out.extend(_render_codec(m))
    add("_ENCODERS: dict[type, Callable[[Any], bytes]] = {")
    for m in model.messages:
        add(f"    {m.camel}: _encode_{m.name.lower()},")
    add("}")
    add("_CRC_INIT: dict[int, int] = {")
    for m in model.messages:
        add(f"    MsgId.{m.name}: 0x{_crc_init(m.crc_extra):04X},  # CRC_EXTRA 0x{m.crc_extra:02X}")
    add("}")
    add("CRC_EXTRA: dict[MsgId, int] = {")
    for m in model.messages:
        add(f"    MsgId.{m.name}: 0x{m.crc_extra:02X},")
    add("}")
    add("MESSAGE_TYPES: dict[MsgId, type[Message]] = {")
    for m in model.messages:
        add(f"    MsgId.{m.name}: {m.camel},")
    add("}")
    add("_Decoder = Callable[[bytes, int], Message | None]")
    add("_DISPATCH: list[tuple[MsgId, int, int, _Decoder] | None] = [None] * 256")
    for m in model.messages:
        d = 0 if m.direction == "host_to_board" else 1
        add(
            f"_DISPATCH[0x{m.id:02X}] = "
            f"(MsgId.{m.name}, _CRC_INIT[MsgId.{m.name}], {d}, _decode_{m.name.lower()})"
        )
    out.extend(DECODER.rstrip("\n").splitlines())
    public = [
        "PROTOCOL_VERSION",
        "DEFINITION_HASH",
        "HEADER_BYTES",
        "CRC_BYTES",
        "FRAME_OVERHEAD_BYTES",
        "MAX_PAYLOAD_BYTES",
        "MAX_FRAME_BYTES",
        "MAX_HOST_FRAME_BYTES",
        "MAX_ENCODED_BYTES",
        *(_upper(c.name) for c in model.constants),
        "MsgId",
        "Direction",
        *model.enums,
        "EncodeError",
        *(m.camel for m in model.messages),
        "Message",
        "CRC_EXTRA",
        "MESSAGE_TYPES",
        "Frame",
        "DecoderCounters",
        "FrameDecoder",
        "encode_payload",
        "encode_raw_frame",
        "encode_frame",
    ]
    add("")
    add("")
    add("__all__ = [")
    for name in sorted(public, key=lambda n: (not n.isupper(), n.islower(), n)):
        add(f'    "{name}",')
    add("]")
    return "\n".join(out) + "\n"


def _crc_init(crc_extra: int) -> int:
    from binascii import crc_hqx

    return crc_hqx(bytes((crc_extra,)), 0xFFFF)
