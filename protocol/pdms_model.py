"""The PDMS definition as checked Python objects, plus the hashes and sizes both codecs are built on."""

from __future__ import annotations

import re
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

HEADER_BYTES = 3  # version, msg id, seq
CRC_BYTES = 2
# COBS adds one code byte for every run of up to 254 bytes; frames here are shorter, so exactly one.
COBS_OVERHEAD_BYTES = 1
DELIMITER_BYTES = 1
FRAME_OVERHEAD_BYTES = HEADER_BYTES + CRC_BYTES + COBS_OVERHEAD_BYTES + DELIMITER_BYTES

INT_TYPES: dict[str, tuple[int, int, int, bool]] = {
    # name: (bytes, min, max, signed)
    "u8": (1, 0, 0xFF, False),
    "u16": (2, 0, 0xFFFF, False),
    "u32": (4, 0, 0xFFFFFFFF, False),
    "i8": (1, -0x80, 0x7F, True),
    "i16": (2, -0x8000, 0x7FFF, True),
    "i32": (4, -0x80000000, 0x7FFFFFFF, True),
}
STRUCT_CODES = {"u8": "B", "u16": "H", "u32": "I", "i8": "b", "i16": "h", "i32": "i"}
CPP_TYPES = {
    "u8": "uint8_t",
    "u16": "uint16_t",
    "u32": "uint32_t",
    "i8": "int8_t",
    "i16": "int16_t",
    "i32": "int32_t",
}
DIRECTIONS = ("host_to_board", "board_to_host")
SNAKE = re.compile(r"^[a-z][a-z0-9_]*$")
UPPER = re.compile(r"^[A-Z][A-Z0-9_]*$")
CAMEL = re.compile(r"^[A-Z][A-Za-z0-9]*$")


@dataclass
class EnumValue:
    name: str
    value: int
    doc: str


@dataclass
class Enum:
    name: str
    type: str
    flags: bool
    doc: str
    values: list[EnumValue]

    @property
    def all_bits(self) -> int:
        bits = 0
        for value in self.values:
            bits |= value.value
        return bits

    def valid_values(self) -> list[int]:
        if not self.flags:
            return [v.value for v in self.values]
        bits = [v.value for v in self.values]
        combos = [0]
        for bit in bits:
            combos += [c | bit for c in combos]
        return sorted(set(combos))


@dataclass
class Field:
    name: str
    type: str  # u8.., bool, char, or an enum name
    wire: str  # the integer wire type (u8 for bool/char)
    count: int  # array length (1 = scalar); for char the string length
    is_array: bool
    mask: str | None
    min: int | None
    max: int | None
    unit: str
    doc: str
    default: int | None
    enum: Enum | None = None

    @property
    def is_char(self) -> bool:
        return self.type == "char"

    @property
    def is_bool(self) -> bool:
        return self.type == "bool"

    @property
    def wire_bytes(self) -> int:
        if self.is_char:
            return self.count
        return INT_TYPES[self.wire][0] * (self.count if self.is_array else 1)

    @property
    def lo(self) -> int:
        if self.is_bool:
            return 0
        return INT_TYPES[self.wire][1] if self.min is None else self.min

    @property
    def hi(self) -> int:
        if self.is_bool:
            return 1
        return INT_TYPES[self.wire][2] if self.max is None else self.max

    def narrowed_bounds(self) -> tuple[int | None, int | None]:
        """(min, max) where narrower than the wire type's, each None when not: the checks a codec needs."""
        tlo, thi = INT_TYPES[self.wire][1], INT_TYPES[self.wire][2]
        return (self.lo if self.lo > tlo else None, self.hi if self.hi < thi else None)

    @property
    def narrowed(self) -> bool:
        """True when the range is narrower than the wire type (a check is needed)."""
        if self.enum is not None or self.is_char:
            return False
        return self.lo > INT_TYPES[self.wire][1] or self.hi < INT_TYPES[self.wire][2]

    def type_text(self) -> str:
        base = f"char[{self.count}]" if self.is_char else self.type
        if self.is_array:
            base += f"[{self.count}]"
        if self.mask:
            base += f" masked by {self.mask}"
        return base


@dataclass
class Message:
    name: str  # UPPER_SNAKE
    id: int
    direction: str
    doc: str
    fields: list[Field]
    crc_extra: int = 0

    @property
    def camel(self) -> str:
        return "".join(part.capitalize() for part in self.name.split("_"))

    @property
    def fixed_fields(self) -> list[Field]:
        return [f for f in self.fields if f.mask is None]

    @property
    def masked_fields(self) -> list[Field]:
        return [f for f in self.fields if f.mask is not None]

    @property
    def fixed_bytes(self) -> int:
        return sum(f.wire_bytes for f in self.fixed_fields)

    @property
    def masked_element_bytes(self) -> int:
        return sum(INT_TYPES[f.wire][0] for f in self.masked_fields)

    @property
    def masked_count(self) -> int:
        return self.masked_fields[0].count if self.masked_fields else 0

    @property
    def max_payload_bytes(self) -> int:
        return self.fixed_bytes + self.masked_element_bytes * self.masked_count

    @property
    def min_payload_bytes(self) -> int:
        return self.fixed_bytes


@dataclass
class Constant:
    name: str
    value: int
    doc: str


@dataclass
class Model:
    version: int
    max_host_frame_bytes: int
    constants: list[Constant]
    enums: dict[str, Enum]
    messages: list[Message]
    definition_hash: int = 0
    source: str = ""
    messages_by_name: dict[str, Message] = field(default_factory=dict)

    @property
    def max_payload_bytes(self) -> int:
        return max(m.max_payload_bytes for m in self.messages)

    @property
    def max_frame_bytes(self) -> int:
        return self.max_payload_bytes + FRAME_OVERHEAD_BYTES

    @property
    def max_host_payload_bytes(self) -> int:
        return max(m.max_payload_bytes for m in self.messages if m.direction == "host_to_board")

    @property
    def max_host_frame_bytes_actual(self) -> int:
        return self.max_host_payload_bytes + FRAME_OVERHEAD_BYTES


def camel_to_k(name: str) -> str:
    """snake or UPPER_SNAKE -> kCamel, keeping an underscore before a part that starts with a digit."""
    out = "k"
    for part in name.lower().split("_"):
        if part[:1].isdigit():
            out += "_" + part
        else:
            out += part.capitalize()
    return out


def _fail(where: str, problem: str) -> ValueError:
    return ValueError(f"{where}: {problem}")


def _int(table: dict[str, Any], key: str, where: str, default: int | None = None) -> int:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, f"`{key}` must be an integer, got {value!r}")
    return value


def _str(table: dict[str, Any], key: str, where: str, default: str | None = None) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise _fail(where, f"`{key}` must be a string, got {value!r}")
    return value


def _check_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _fail(where, f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")


def _parse_enum(raw: dict[str, Any], path: Path) -> Enum:
    name = _str(raw, "name", f"{path}: enum")
    where = f"{path}: enum {name}"
    _check_keys(raw, {"name", "type", "flags", "doc", "values"}, where)
    if not CAMEL.match(name):
        raise _fail(where, "enum names are CamelCase")
    wire = _str(raw, "type", where)
    if wire not in ("u8", "u16", "u32"):
        raise _fail(where, "enum type must be u8, u16 or u32")
    flags = bool(raw.get("flags", False))
    values: list[EnumValue] = []
    for item in raw.get("values", []):
        vname = _str(item, "name", where)
        _check_keys(item, {"name", "value", "doc"}, f"{where}.{vname}")
        if not SNAKE.match(vname):
            raise _fail(where, f"value name {vname!r} must be snake_case")
        value = _int(item, "value", f"{where}.{vname}")
        lo, hi = INT_TYPES[wire][1], INT_TYPES[wire][2]
        if not lo <= value <= hi:
            raise _fail(where, f"{vname} = {value} does not fit {wire}")
        if flags and (value == 0 or value & (value - 1)):
            raise _fail(where, f"flag {vname} = {value:#x} must be a single bit")
        values.append(EnumValue(vname, value, str(item.get("doc", ""))))
    if not values:
        raise _fail(where, "an enum needs at least one value")
    if len({v.value for v in values}) != len(values) or len({v.name for v in values}) != len(values):
        raise _fail(where, "duplicate value or name")
    if flags and len(values) > 12:
        raise _fail(where, "at most 12 flags (the Python decoder tabulates every combination)")
    return Enum(name, wire, flags, str(raw.get("doc", "")), values)


def _parse_field(raw: dict[str, Any], enums: dict[str, Enum], where: str) -> Field:
    name = _str(raw, "name", where)
    where = f"{where}.{name}"
    _check_keys(raw, {"name", "type", "count", "mask", "min", "max", "unit", "doc", "default"}, where)
    if not SNAKE.match(name):
        raise _fail(where, "field names are snake_case")
    type_text = _str(raw, "type", where)
    char_match = re.fullmatch(r"char\[(\d+)\]", type_text)
    enum = None
    if char_match:
        ftype, wire, count = "char", "u8", int(char_match.group(1))
        if not 1 <= count <= 32:
            raise _fail(where, "char[N] needs 1 <= N <= 32")
        if "count" in raw or "mask" in raw:
            raise _fail(where, "char[N] cannot be an array or masked")
        is_array = False
    elif type_text in INT_TYPES:
        ftype, wire = type_text, type_text
    elif type_text == "bool":
        ftype, wire = "bool", "u8"
    elif type_text in enums:
        enum = enums[type_text]
        ftype, wire = type_text, enum.type
    else:
        raise _fail(where, f"unknown type {type_text!r}; use u8..i32, bool, char[N] or an enum name")
    if not char_match:
        is_array = "count" in raw
        count = _int(raw, "count", where, 1)
        if not 1 <= count <= 32:
            raise _fail(where, "count must be 1..32")
    lo = raw.get("min")
    hi = raw.get("max")
    if (lo is not None or hi is not None) and (enum is not None or ftype in ("bool", "char")):
        raise _fail(where, "min/max apply to integer fields only")
    if ftype in INT_TYPES:
        tlo, thi = INT_TYPES[wire][1], INT_TYPES[wire][2]
        if lo is not None and not tlo <= _int(raw, "min", where) <= thi:
            raise _fail(where, f"min {lo} does not fit {wire}")
        if hi is not None and not tlo <= _int(raw, "max", where) <= thi:
            raise _fail(where, f"max {hi} does not fit {wire}")
        if lo is not None and hi is not None and lo > hi:
            raise _fail(where, "min > max")
    mask = raw.get("mask")
    if mask is not None and not is_array:
        raise _fail(where, "mask needs an array field (count)")
    default = raw.get("default")
    return Field(
        name=name,
        type=ftype,
        wire=wire,
        count=count,
        is_array=is_array,
        mask=mask,
        min=lo,
        max=hi,
        unit=str(raw.get("unit", "")),
        doc=str(raw.get("doc", "")),
        default=default,
        enum=enum,
    )


def crc_extra_text(message: Message) -> str:
    """What CRC_EXTRA hashes: `NAME|field:type;field:type...` (types as in type_text())."""
    return f"{message.name}|" + ";".join(f"{f.name}:{f.type_text()}" for f in message.fields)


def fold8(value: int) -> int:
    """XOR of the four bytes of a 32-bit value: CRC_EXTRA is fold8(crc32(crc_extra_text))."""
    return (value ^ (value >> 8) ^ (value >> 16) ^ (value >> 24)) & 0xFF


def definition_text(model: Model) -> str:
    """What DEFINITION_HASH hashes (crc32 of this text, UTF-8): one line for the version, one per enum in
    definition order, one per message in id order."""
    lines = [f"version={model.version}"]
    for enum in model.enums.values():
        lines.append(
            f"enum {enum.name}:{enum.type}:{int(enum.flags)}:"
            + ",".join(f"{v.name}={v.value}" for v in enum.values)
        )
    for message in sorted(model.messages, key=lambda m: m.id):
        lines.append(
            f"msg {message.id}:{message.name}:{message.direction}:"
            + ";".join(f"{f.name}:{f.type_text()}:{f.lo}..{f.hi}" for f in message.fields)
        )
    return "\n".join(lines)


def load_model(path: Path) -> Model:
    text = path.read_text()
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path}: not valid TOML: {error}") from error
    _check_keys(raw, {"protocol", "constants", "enums", "messages"}, str(path))
    proto = raw.get("protocol", {})
    _check_keys(proto, {"version", "max_host_frame_bytes"}, f"{path}: [protocol]")
    version = _int(proto, "version", f"{path}: [protocol]")
    if not 1 <= version <= 255:
        raise _fail(f"{path}: [protocol]", "version must be 1..255")
    max_host = _int(proto, "max_host_frame_bytes", f"{path}: [protocol]")
    constants = []
    for item in raw.get("constants", []):
        cname = _str(item, "name", f"{path}: constant")
        _check_keys(item, {"name", "value", "doc"}, f"{path}: constant {cname}")
        if not SNAKE.match(cname):
            raise _fail(f"{path}: constant {cname}", "constant names are snake_case")
        value = _int(item, "value", f"{path}: constant {cname}")
        if not 0 <= value <= 0xFFFFFFFF:
            raise _fail(f"{path}: constant {cname}", "constants are unsigned 32-bit")
        constants.append(Constant(cname, value, str(item.get("doc", ""))))
    enums: dict[str, Enum] = {}
    for item in raw.get("enums", []):
        enum = _parse_enum(item, path)
        if enum.name in enums or enum.name in ("MsgId", "Direction"):
            raise _fail(f"{path}: enum {enum.name}", "duplicate or reserved enum name")
        enums[enum.name] = enum
    messages: list[Message] = []
    for item in raw.get("messages", []):
        mname = _str(item, "name", f"{path}: message")
        where = f"{path}: message {mname}"
        _check_keys(item, {"name", "id", "direction", "doc", "fields"}, where)
        if not UPPER.match(mname):
            raise _fail(where, "message names are UPPER_SNAKE")
        msg_id = _int(item, "id", where)
        if not 1 <= msg_id <= 0xFE:
            raise _fail(where, "id must be 1..254")
        direction = _str(item, "direction", where)
        if direction not in DIRECTIONS:
            raise _fail(where, f"direction must be one of {', '.join(DIRECTIONS)}")
        fields = [_parse_field(f, enums, where) for f in item.get("fields", [])]
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise _fail(where, "duplicate field name")
        message = Message(mname, msg_id, direction, str(item.get("doc", "")), fields)
        masked = message.masked_fields
        for f in masked:
            mask_field = next((g for g in fields if g.name == f.mask), None)
            if mask_field is None or mask_field.type != "u8" or mask_field.is_array:
                raise _fail(
                    f"{where}.{f.name}", f"mask {f.mask!r} must name a u8 scalar field of the message"
                )
            if f.count > 8 or f.count != masked[0].count or f.mask != masked[0].mask:
                raise _fail(f"{where}.{f.name}", "masked arrays share one mask and one length <= 8")
            if fields.index(mask_field) > min(fields.index(g) for g in masked):
                raise _fail(f"{where}.{f.name}", "the mask field must come before the masked arrays")
        if masked and fields[-len(masked) :] != masked:
            raise _fail(where, "masked arrays must be the last fields")
        for f in fields:
            if f.default is not None and not (isinstance(f.default, int) and f.lo <= f.default <= f.hi):
                raise _fail(f"{where}.{f.name}", f"default must be an integer in {f.lo}..{f.hi}")
        messages.append(message)
    if len({m.id for m in messages}) != len(messages) or len({m.name for m in messages}) != len(messages):
        raise _fail(str(path), "duplicate message id or name")
    if not any(c.name == "no_field" and c.value == 0xFF for c in constants):
        raise _fail(str(path), "constant no_field = 255 is required (the codecs' 'no bad field' index)")
    model = Model(version, max_host, constants, enums, messages, source=str(path))
    for message in messages:
        message.crc_extra = fold8(zlib.crc32(crc_extra_text(message).encode()))
        model.messages_by_name[message.name] = message
    model.definition_hash = zlib.crc32(definition_text(model).encode())
    if model.max_host_frame_bytes_actual > max_host:
        raise _fail(
            str(path),
            f"the largest host->board frame is {model.max_host_frame_bytes_actual} bytes, "
            f"more than max_host_frame_bytes = {max_host}",
        )
    if model.max_payload_bytes + HEADER_BYTES + CRC_BYTES > 253:
        raise _fail(str(path), "frames must stay below 254 bytes before COBS (one code byte of overhead)")
    return model
