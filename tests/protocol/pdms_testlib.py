"""Test helpers: the PDMS definition (protocol/pdms_model.py), the independent reference decoder of
protocol/gen_vectors.py, hypothesis strategies built from the definition, and the native test binaries."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

import pnav.protocol as proto

REPO_ROOT = Path(__file__).resolve().parents[2]
PROTOCOL_DIR = REPO_ROOT / "protocol"
# As tests/conftest.py: `make test` builds into build/native; PNAV_BUILD_DIR moves the whole build tree.
NATIVE_BUILD_DIR = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build")) / "native"
if str(PROTOCOL_DIR) not in sys.path:
    sys.path.insert(0, str(PROTOCOL_DIR))

import gen_vectors  # noqa: E402
import pdms_model  # noqa: E402

MODEL = pdms_model.load_model(PROTOCOL_DIR / "pdms.toml")
ref_decode_payload = gen_vectors.ref_decode_payload
PRINTABLE = "".join(chr(c) for c in range(0x20, 0x7F))


def _random_value(rng: random.Random, f: Any) -> Any:
    if f.is_char:
        return "".join(rng.choice(PRINTABLE) for _ in range(rng.randrange(f.count + 1)))
    if f.is_bool:
        return rng.randrange(2) == 1
    if f.enum is not None:
        cls = getattr(proto, f.enum.name)
        return cls(rng.getrandbits(32) & f.enum.all_bits) if f.enum.flags else rng.choice(list(cls))
    if f.is_array:
        return tuple(rng.randint(f.lo, f.hi) for _ in range(f.count))
    return rng.randint(f.lo, f.hi)


def random_message(rng: random.Random, message_def: Any = None) -> proto.Message:
    """A valid message (of any type when message_def is None) with seeded random values over each field's
    whole range; masked array elements outside the mask are 0, as a decoder gives them back."""
    m = message_def if message_def is not None else rng.choice(MODEL.messages)
    values = {f.name: _random_value(rng, f) for f in m.fields}
    for f in m.masked_fields:
        mask = values[f.mask]
        values[f.name] = tuple(v if mask >> i & 1 else 0 for i, v in enumerate(values[f.name]))
    message: proto.Message = getattr(proto, m.camel)(**values)
    return message


def feed_chunks(decoder: proto.FrameDecoder, data: bytes, sizes: list[int]) -> list[proto.Frame]:
    """Feeds data to decoder in chunks of sizes[0], sizes[1], ... (cycling) and returns the frames."""
    frames: list[proto.Frame] = []
    pos = 0
    index = 0
    while pos < len(data):
        size = sizes[index % len(sizes)]
        frames += decoder.feed(data[pos : pos + size])
        pos += size
        index += 1
    return frames


def field_strategy(f: Any) -> st.SearchStrategy[Any]:
    if f.is_char:
        return st.text(alphabet=PRINTABLE, max_size=f.count)
    if f.is_bool:
        return st.booleans()
    if f.enum is not None:
        cls = getattr(proto, f.enum.name)
        if f.enum.flags:
            return st.sampled_from(f.enum.valid_values()).map(cls)
        return st.sampled_from(list(cls))
    one = st.integers(f.lo, f.hi)
    if f.is_array:
        return st.tuples(*([one] * f.count))
    return one


@st.composite
def message_of(draw: st.DrawFn, message: Any) -> Any:
    values = {f.name: draw(field_strategy(f)) for f in message.fields}
    for f in message.masked_fields:
        mask = values[f.mask]
        values[f.name] = tuple(v if mask >> i & 1 else 0 for i, v in enumerate(values[f.name]))
    return getattr(proto, message.camel)(**values)


def any_message() -> st.SearchStrategy[Any]:
    return st.one_of(*[message_of(m) for m in MODEL.messages])


def native_binary(target: str) -> Path:
    """Builds the native protocol test program `target` (a no-op when fresh, so it always matches the
    checked-in header) in NATIVE_BUILD_DIR, configuring that first if needed; raises RuntimeError naming the
    failed command."""
    commands = [["cmake", "--build", str(NATIVE_BUILD_DIR), "--target", target]]
    if not (NATIVE_BUILD_DIR / "CMakeCache.txt").exists():
        configure = ["cmake", "-S", str(REPO_ROOT), "-B", str(NATIVE_BUILD_DIR), "-G", "Ninja"]
        commands.insert(0, [*configure, "-DCMAKE_BUILD_TYPE=RelWithDebInfo"])
    for command in commands:
        result = subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(command)} failed: {(result.stdout + result.stderr)[-800:]}")
    return NATIVE_BUILD_DIR / "protocol" / "tests" / target
