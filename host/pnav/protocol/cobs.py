"""COBS encode/decode: the `cobs` C extension when installed, else a pure-Python fallback (same results).

cobs_decode raises CobsError (the extension's DecodeError, or PyCobsError for the fallback).
"""

from __future__ import annotations

from collections.abc import Callable


class PyCobsError(ValueError):
    """Bytes that are not a valid COBS encoding (a code byte points past the end, or a zero inside)."""


def _py_encode(data: bytes) -> bytes:
    out = bytearray([0])
    code_pos = 0
    code = 1
    for byte in data:
        if byte == 0:
            out[code_pos] = code
            code_pos = len(out)
            out.append(0)
            code = 1
            continue
        out.append(byte)
        code += 1
        if code == 0xFF:
            out[code_pos] = code
            code_pos = len(out)
            out.append(0)
            code = 1
    out[code_pos] = code
    return bytes(out)


def _py_decode(data: bytes) -> bytes:
    out = bytearray()
    index = 0
    size = len(data)
    while index < size:
        code = data[index]
        if code == 0:
            raise PyCobsError("zero byte inside a COBS frame")
        end = index + code
        if end > size:
            raise PyCobsError("not enough input bytes for length code")
        block = data[index + 1 : end]
        if 0 in block:
            raise PyCobsError("zero byte inside a COBS frame")
        out += block
        index = end
        if code != 0xFF and index < size:
            out.append(0)
    return bytes(out)


def _load() -> tuple[Callable[[bytes], bytes], Callable[[bytes], bytes], type[Exception], bool]:
    try:
        from cobs import cobs as extension
    except ImportError:  # pragma: no cover - the extension is a declared dependency
        return _py_encode, _py_decode, PyCobsError, False
    return extension.encode, extension.decode, extension.DecodeError, True


# The extension's own error type is used as is: wrapping its decode in Python would halve decoder speed.
cobs_encode, cobs_decode, CobsError, HAVE_EXTENSION = _load()
py_cobs_encode = _py_encode
py_cobs_decode = _py_decode
