"""Writes the shared test vectors (protocol/vectors/*.json) and their C++ form (protocol/tests/vectors.inc).

The frames and the expected results are computed here by a deliberately plain reference implementation
(bit-by-bit CRC, byte-by-byte COBS, field-by-field packing straight from the definition) that shares no code
with the generated codecs, so both codecs are checked against an independent reading of the spec.
"""

from __future__ import annotations

import json
import random
from typing import Any

from pdms_model import CRC_BYTES, HEADER_BYTES, INT_TYPES, Field, Message, Model

COUNTER_NAMES = (
    "frames_ok",
    "cobs_errors",
    "short_frames",
    "overruns",
    "unknown_ids",
    "crc_errors",
    "bad_version",
    "bad_payload",
    "sequence_gaps_host_to_board",
    "sequence_gaps_board_to_host",
    "bytes_skipped",
)


# ---------------------------------------------------------------- reference implementation


def ref_crc16(data: bytes, crc: int = 0xFFFF) -> int:
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def ref_cobs_encode(data: bytes) -> bytes:
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(byte)
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def ref_cobs_decode(data: bytes) -> bytes | None:
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            return None
        out += data[i + 1 : i + code]
        i += code
        if i < len(data) and code != 0xFF:
            out.append(0)
    return bytes(out)


def ref_int_bytes(value: int, wire: str) -> bytes:
    size, _, _, signed = INT_TYPES[wire]
    return value.to_bytes(size, "little", signed=signed)


def ref_payload(message: Message, values: dict[str, Any]) -> bytes:
    out = bytearray()
    for f in message.fixed_fields:
        value = values[f.name]
        if f.is_char:
            out += value.encode("ascii").ljust(f.count, b"\0")
        elif f.is_array:
            for item in value:
                out += ref_int_bytes(item, f.wire)
        else:
            out += ref_int_bytes(int(value), f.wire)
    if message.masked_fields:
        mask = values[str(message.masked_fields[0].mask)]
        for i in range(message.masked_count):
            if mask >> i & 1:
                for f in message.masked_fields:
                    out += ref_int_bytes(values[f.name][i], f.wire)
    return bytes(out)


def ref_raw_frame(version: int, msg_id: int, seq: int, payload: bytes, crc_extra: int | None) -> bytes:
    body = bytes((version, msg_id, seq)) + payload
    prefix = b"" if crc_extra is None else bytes((crc_extra,))
    crc = ref_crc16(prefix + body)
    return body + bytes((crc >> 8, crc & 0xFF))


def ref_frame(message: Message, seq: int, values: dict[str, Any], model: Model) -> bytes:
    raw = ref_raw_frame(model.version, message.id, seq, ref_payload(message, values), message.crc_extra)
    return ref_cobs_encode(raw) + b"\0"


def _field_ok(f: Field, raw: int) -> bool:
    if f.enum is not None:
        if f.enum.flags:
            return raw & ~f.enum.all_bits == 0
        return raw in {v.value for v in f.enum.values}
    return f.lo <= raw <= f.hi


def ref_decode_payload(message: Message, payload: bytes) -> dict[str, Any] | None:
    pos = 0
    values: dict[str, Any] = {}

    def take(wire: str) -> int:
        nonlocal pos
        size, _, _, signed = INT_TYPES[wire]
        value = int.from_bytes(payload[pos : pos + size], "little", signed=signed)
        pos += size
        return value

    if len(payload) < message.fixed_bytes:
        return None
    for f in message.fixed_fields:
        if f.is_char:
            raw = payload[pos : pos + f.count]
            pos += f.count
            text = raw.rstrip(b"\0")
            if b"\0" in text or any(not 0x20 <= c <= 0x7E for c in text):
                return None
            values[f.name] = text.decode("ascii")
        elif f.is_array:
            items = [take(f.wire) for _ in range(f.count)]
            if not all(_field_ok(f, item) for item in items):
                return None
            values[f.name] = items
        else:
            raw_value = take(f.wire)
            if f.is_bool:
                if raw_value > 1:
                    return None
                values[f.name] = raw_value == 1
            elif not _field_ok(f, raw_value):
                return None
            else:
                values[f.name] = raw_value
    if message.masked_fields:
        mask = values[str(message.masked_fields[0].mask)]
        if mask >> message.masked_count:
            return None
        count = bin(mask).count("1")
        if len(payload) != message.fixed_bytes + message.masked_element_bytes * count:
            return None
        for f in message.masked_fields:
            values[f.name] = [0] * f.count
        for i in range(message.masked_count):
            if mask >> i & 1:
                for f in message.masked_fields:
                    item = take(f.wire)
                    if not _field_ok(f, item):
                        return None
                    values[f.name][i] = item
    elif len(payload) != message.fixed_bytes:
        return None
    return values


class RefDecoder:
    """The documented decoder behaviour, written for clarity rather than speed."""

    def __init__(self, model: Model) -> None:
        self.model = model
        self.by_id = {m.id: m for m in model.messages}
        self.counters = dict.fromkeys(COUNTER_NAMES, 0)
        self.frames: list[dict[str, Any]] = []
        self.last_seq: dict[str, int] = {}
        self.pending = bytearray()
        self.discarding = False
        self.max_encoded = model.max_frame_bytes - 1

    def feed(self, data: bytes) -> None:
        for byte in data:
            if byte == 0:
                if self.discarding:
                    self.discarding = False
                elif self.pending:
                    self._finish(bytes(self.pending))
                self.pending = bytearray()
            elif self.discarding:
                self.counters["bytes_skipped"] += 1
            elif len(self.pending) == self.max_encoded:
                self.counters["overruns"] += 1
                self.counters["bytes_skipped"] += len(self.pending) + 1
                self.discarding = True
                self.pending = bytearray()
            else:
                self.pending.append(byte)

    def _reject(self, counter: str, size: int) -> None:
        self.counters[counter] += 1
        self.counters["bytes_skipped"] += size

    def _finish(self, part: bytes) -> None:
        raw = ref_cobs_decode(part)
        if raw is None:
            return self._reject("cobs_errors", len(part))
        if len(raw) < HEADER_BYTES + CRC_BYTES:
            return self._reject("short_frames", len(part))
        message = self.by_id.get(raw[1])
        if message is None:
            return self._reject("unknown_ids", len(part))
        if ref_crc16(bytes((message.crc_extra,)) + raw) != 0:
            return self._reject("crc_errors", len(part))
        if raw[0] != self.model.version:
            return self._reject("bad_version", len(part))
        values = ref_decode_payload(message, raw[HEADER_BYTES:-CRC_BYTES])
        if values is None:
            return self._reject("bad_payload", len(part))
        seq = raw[2]
        last = self.last_seq.get(message.direction)
        if last is not None and seq != (last + 1) & 0xFF:
            self.counters[f"sequence_gaps_{message.direction}"] += 1
        self.last_seq[message.direction] = seq
        self.counters["frames_ok"] += 1
        self.frames.append({"message": message.name, "seq": seq, "fields": values})
        return None


# ---------------------------------------------------------------- the vectors


def _value(f: Field, style: str, salt: int) -> Any:
    if f.is_char:
        text = {"min": "", "max": "Z" * f.count, "typical": f"rail_{salt}"}[style]
        return text[: f.count]
    if f.is_bool:
        return {"min": False, "max": True, "typical": salt % 2 == 1}[style]
    if f.enum is not None:
        members = [v.value for v in f.enum.values]
        if f.enum.flags:
            return {"min": 0, "max": f.enum.all_bits, "typical": members[salt % len(members)]}[style]
        return {"min": members[0], "max": members[-1], "typical": members[salt % len(members)]}[style]

    def one(k: int) -> int:
        if style == "min":
            return f.lo
        if style == "max":
            return f.hi
        span = f.hi - f.lo
        return f.lo + span * ((37 * k + 11) % 97) // 96

    if f.is_array:
        return [one(salt + i) for i in range(f.count)]
    return one(salt)


def _values(message: Message, style: str, mask: int | None = None) -> dict[str, Any]:
    values = {f.name: _value(f, style, i + message.id) for i, f in enumerate(message.fields)}
    if message.masked_fields:
        mask_name = str(message.masked_fields[0].mask)
        if mask is not None:
            values[mask_name] = mask
        for f in message.masked_fields:
            values[f.name] = [v if values[mask_name] >> i & 1 else 0 for i, v in enumerate(values[f.name])]
    return values


def valid_vectors(model: Model) -> list[dict[str, Any]]:
    vectors: list[dict[str, Any]] = []
    for message in model.messages:
        cases: list[tuple[str, dict[str, Any], int]] = [
            ("min", _values(message, "min"), 0),
            ("typical", _values(message, "typical"), (message.id * 7) & 0xFF),
            ("max", _values(message, "max"), 0xFF),
        ]
        if message.masked_fields:
            cases.append(("mask_none", _values(message, "typical", mask=0x00), 1))
            cases.append(("mask_a5", _values(message, "typical", mask=0xA5), 2))
            cases.append(("mask_one", _values(message, "max", mask=0x80), 3))
        for style, values, seq in cases:
            frame = ref_frame(message, seq, values, model)
            check = ref_decode_payload(message, ref_cobs_decode(frame[:-1])[HEADER_BYTES:-CRC_BYTES])  # type: ignore[index]
            assert check == values, (message.name, style, check, values)
            vectors.append(
                {
                    "name": f"{message.name.lower()}_{style}",
                    "message": message.name,
                    "seq": seq,
                    "fields": values,
                    "frame_hex": frame.hex(),
                }
            )
    return vectors


def _flip(frame: bytes, raw_index: int, bit: int) -> bytes:
    raw = bytearray(ref_cobs_decode(frame[:-1]) or b"")
    raw[raw_index] ^= 1 << bit
    return ref_cobs_encode(bytes(raw)) + b"\0"


def invalid_vectors(model: Model) -> list[dict[str, Any]]:
    by_name = model.messages_by_name
    rng = random.Random(20261213)

    def frame(name: str, seq: int, **overrides: Any) -> bytes:
        message = by_name[name]
        values = _values(message, "typical")
        values.update(overrides)
        return ref_frame(message, seq, values, model)

    def raw_frame(
        name: str, seq: int, payload: bytes, version: int | None = None, extra: bool = True
    ) -> bytes:
        message = by_name[name]
        raw = ref_raw_frame(
            model.version if version is None else version,
            message.id,
            seq,
            payload,
            message.crc_extra if extra else None,
        )
        return ref_cobs_encode(raw) + b"\0"

    def payload(name: str, **overrides: Any) -> bytes:
        message = by_name[name]
        values = _values(message, "typical")
        values.update(overrides)
        return ref_payload(message, values)

    good = frame("ACK", 10)
    telemetry = frame("TELEMETRY", 20)
    garbage = bytes(rng.randrange(1, 256) for _ in range(23))
    cases: list[tuple[str, str, bytes, str | None]] = [
        ("empty_input", "No bytes at all.", b"", None),
        ("only_delimiters", "Delimiters alone are empty frames: ignored, not errors.", b"\0\0\0", None),
        (
            "leading_delimiters",
            "0x00 before a frame (a sender resynchronising) changes nothing.",
            b"\0\0" + good,
            None,
        ),
        ("bad_crc", "Last CRC bit flipped.", _flip(telemetry, -1, 0) + good, "crc_errors"),
        (
            "bit_flip_payload",
            "One payload bit flipped.",
            _flip(telemetry, HEADER_BYTES + 4, 3) + good,
            "crc_errors",
        ),
        (
            "bit_flip_version",
            "A bit of the version byte flipped: the CRC catches it.",
            _flip(good, 0, 1) + good,
            "crc_errors",
        ),
        (
            "bit_flip_id",
            "The id changed into another known id: CRC_EXTRA and CRC catch it.",
            _flip(good, 1, 0) + good,
            "crc_errors",
        ),
        (
            "crc_without_extra",
            "A peer that does not mix in CRC_EXTRA (another definition) is refused.",
            raw_frame("SET_RELAYS", 3, payload("SET_RELAYS"), extra=False) + good,
            "crc_errors",
        ),
        (
            "truncated_payload",
            "Payload one byte short, CRC recomputed: wrong length for the message.",
            raw_frame("SET_LIMITS", 4, payload("SET_LIMITS")[:-1]) + good,
            "bad_payload",
        ),
        (
            "truncated_encoded",
            "A frame cut off mid-way by the delimiter of the next one.",
            telemetry[:30] + b"\0" + good,
            None,
        ),
        (
            "short_frame",
            "Two bytes are less than header and CRC.",
            ref_cobs_encode(b"\x01\x46") + b"\0" + good,
            "short_frames",
        ),
        ("cobs_error", "A code byte points past the delimiter.", b"\x09\x01\x02\0" + good, "cobs_errors"),
        (
            "overlong",
            "200 bytes without a delimiter: dropped up to the next 0x00.",
            bytes([0x55] * 200) + b"\0" + good,
            "overruns",
        ),
        (
            "longest_not_overlong",
            "MAX_FRAME_BYTES - 1 encoded bytes is the longest frame: garbage of that length is "
            "a CRC/COBS error, not an overrun.",
            bytes([0x44] * (model.max_frame_bytes - 1)) + b"\0" + good,
            None,
        ),
        (
            "one_past_longest",
            "MAX_FRAME_BYTES encoded bytes is an overrun.",
            bytes([0x44] * model.max_frame_bytes) + b"\0" + good,
            "overruns",
        ),
        (
            "zero_inside",
            "A 0x00 inserted inside a frame splits it into two rejected pieces.",
            telemetry[:12] + b"\0" + telemetry[12:] + good,
            None,
        ),
        (
            "unknown_id",
            "A frame with an id the definition does not have (valid CRC without CRC_EXTRA).",
            ref_cobs_encode(ref_raw_frame(model.version, 0x7E, 1, b"\x01\x02", None)) + b"\0" + good,
            "unknown_ids",
        ),
        (
            "wrong_version",
            "Protocol version + 1 with a valid CRC.",
            raw_frame("ACK", 5, payload("ACK"), version=model.version + 1) + good,
            "bad_version",
        ),
        (
            "garbage_between_frames",
            "Seeded random garbage between two delimiters.",
            good + garbage + b"\0" + frame("ACK", 11),
            None,
        ),
        (
            "garbage_glued_to_frame",
            "Garbage with no delimiter before a frame takes that frame with it; the next one is decoded.",
            good + garbage + frame("ACK", 11) + frame("ACK", 12),
            None,
        ),
        (
            "out_of_range",
            "CONFIGURE_STREAM.rate_hz above its maximum, valid CRC.",
            raw_frame("CONFIGURE_STREAM", 6, payload("CONFIGURE_STREAM", rate_hz=2000)) + good,
            "bad_payload",
        ),
        (
            "bad_enum",
            "SET_CALIBRATION.sensor not a SensorType.",
            raw_frame("SET_CALIBRATION", 7, payload("SET_CALIBRATION", sensor=0x77)) + good,
            "bad_payload",
        ),
        (
            "bad_flags",
            "CLEAR_FAULTS.fault_mask with an undefined bit.",
            raw_frame("CLEAR_FAULTS", 8, payload("CLEAR_FAULTS", fault_mask=0x8000)) + good,
            "bad_payload",
        ),
        (
            "bad_bool",
            "RELAY_INFO.active_low = 2.",
            raw_frame("RELAY_INFO", 9, payload("RELAY_INFO", active_low=2)) + good,
            "bad_payload",
        ),
        (
            "bad_text",
            "DEVICE_INFO.board_name with a control character.",
            raw_frame("DEVICE_INFO", 1, payload("DEVICE_INFO", board_name="ab\x01")) + good,
            "bad_payload",
        ),
        (
            "text_nul_inside",
            "DEVICE_INFO.board_name with characters after its NUL.",
            raw_frame("DEVICE_INFO", 1, payload("DEVICE_INFO")[:-12] + b"ab\0cd" + b"\0" * 7) + good,
            "bad_payload",
        ),
        (
            "mask_length_mismatch",
            "TELEMETRY whose channel_mask promises one more channel than the payload holds.",
            raw_frame("TELEMETRY", 21, payload("TELEMETRY", channel_mask=0xFF)[:-6]) + good,
            "bad_payload",
        ),
        (
            "reboot_without_magic",
            "REBOOT with a wrong confirm value is refused by the codec.",
            raw_frame("REBOOT", 2, payload("REBOOT", confirm=0x1234)) + good,
            "bad_payload",
        ),
        (
            "sequence_gap",
            "TELEMETRY seq 20, 21, 23: one gap board -> host; host frames have their own sequence.",
            frame("TELEMETRY", 20)
            + frame("TELEMETRY", 21)
            + frame("HEARTBEAT", 200)
            + frame("TELEMETRY", 23)
            + frame("HEARTBEAT", 201),
            None,
        ),
        ("sequence_wrap", "seq 255 then 0 is no gap.", frame("ACK", 255) + frame("ACK", 0), None),
        ("sequence_repeat", "The same seq twice is a gap.", frame("ACK", 5) + frame("ACK", 5), None),
        ("unterminated", "A valid frame without its delimiter is not delivered (yet).", good[:-1], None),
    ]
    vectors: list[dict[str, Any]] = []
    for name, description, data, expect in cases:
        ref = RefDecoder(model)
        ref.feed(data)
        if expect is not None:
            assert ref.counters[expect] >= 1, (name, ref.counters)
        vectors.append(
            {
                "name": name,
                "description": description,
                "input_hex": data.hex(),
                "expected_frames": ref.frames,
                "expected_counters": ref.counters,
            }
        )
    return vectors


# ---------------------------------------------------------------- C++ form


def _cpp_bytes(data: bytes) -> str:
    return ", ".join(f"0x{b:02X}" for b in data) if data else "0x00"


def _cpp_int(value: int, wire: str) -> str:
    signed = INT_TYPES[wire][3]
    if wire.endswith("32"):
        return f"{value}L" if signed else f"{value}UL"
    return f"static_cast<int{wire[1:]}_t>({value})" if signed else f"{value}u"


def _cpp_assign(f: Field, value: Any) -> str:
    if f.is_char:
        text = str(value).replace("\\", "\\\\").replace('"', '\\"')
        return f'memcpy(m.{f.name}, "{text}", {len(value) + 1});'
    if f.is_array:
        items = ", ".join(_cpp_int(v, f.wire) for v in value)
        return f"{{ const {_ctype(f.wire)} v[] = {{{items}}}; memcpy(m.{f.name}, v, sizeof v); }}"
    if f.is_bool:
        return f"m.{f.name} = {'true' if value else 'false'};"
    if f.enum is not None and not f.enum.flags:
        return f"m.{f.name} = static_cast<pdms::{f.enum.name}>({value});"
    return f"m.{f.name} = {_cpp_int(int(value), f.wire)};"


def _ctype(wire: str) -> str:
    return ("int" if wire.startswith("i") else "uint") + wire[1:] + "_t"


def render_inc(model: Model, valid: list[dict[str, Any]], invalid: list[dict[str, Any]]) -> str:
    out = [
        "// GENERATED by protocol/generate.py from protocol/pdms.toml: do not edit; run `make generate`.",
        "// Included by protocol/tests/test_vectors.cpp after check_valid<T>() and the case structs.",
        "",
    ]
    names = []
    for index, v in enumerate(valid):
        message = model.messages_by_name[v["message"]]
        frame = bytes.fromhex(v["frame_hex"])
        out.append(f"static const uint8_t kValidFrame{index}[] = {{{_cpp_bytes(frame)}}};")
        out.append(f"static bool valid_{index}(std::string* why) {{")
        out.append(f"  const uint8_t* frame = kValidFrame{index};")
        out.append(f"  pdms::{message.camel} m{{}};")
        for f in message.fields:
            out.append(f"  {_cpp_assign(f, v['fields'][f.name])}")
        out.append(f"  return check_valid(m, {v['seq']}, frame, sizeof kValidFrame{index}, why);")
        out.append("}")
        names.append((v["name"], f"valid_{index}"))
    out.append("")
    out.append("static const ValidCase kValidCases[] = {")
    for index, (name, fn) in enumerate(names):
        out.append(f'    {{"{name}", {fn}, kValidFrame{index}, sizeof kValidFrame{index}}},')
    out.append("};")
    out.append("")
    for index, v in enumerate(invalid):
        data = bytes.fromhex(v["input_hex"])
        out.append(f"static const uint8_t kInvalidInput{index}[] = {{{_cpp_bytes(data)}}};")
        frames = v["expected_frames"]
        ids = [model.messages_by_name[f["message"]].id for f in frames]
        seqs = [f["seq"] for f in frames]
        out.append(f"static const uint8_t kInvalidIds{index}[] = {{{_cpp_bytes(bytes(ids))}}};")
        out.append(f"static const uint8_t kInvalidSeqs{index}[] = {{{_cpp_bytes(bytes(seqs))}}};")
    out.append("")
    out.append("static const InvalidCase kInvalidCases[] = {")
    for index, v in enumerate(invalid):
        size = len(bytes.fromhex(v["input_hex"]))
        counters = ", ".join(f"{v['expected_counters'][name]}u" for name in COUNTER_NAMES)
        out.append(
            f'    {{"{v["name"]}", kInvalidInput{index}, {size}, kInvalidIds{index}, kInvalidSeqs{index}, '
            f"{len(v['expected_frames'])}, {{{counters}}}}},"
        )
    out.append("};")
    out.append("")
    return "\n".join(out) + "\n"


def render(model: Model) -> tuple[str, str, str]:
    valid = valid_vectors(model)
    invalid = invalid_vectors(model)
    head = {
        "generated_by": "protocol/generate.py from protocol/pdms.toml (reference code: gen_vectors.py)",
        "protocol_version": model.version,
        "definition_hash": f"0x{model.definition_hash:08X}",
        "counter_names": list(COUNTER_NAMES),
    }
    valid_doc = dict(head, vectors=valid)
    invalid_doc = dict(head, vectors=invalid)
    return (
        json.dumps(valid_doc, indent=1) + "\n",
        json.dumps(invalid_doc, indent=1) + "\n",
        render_inc(model, valid, invalid),
    )
