"""Test helpers: the PDMS definition (protocol/pdms_model.py), the independent reference decoder of
protocol/gen_vectors.py, hypothesis strategies built from the definition, and the native test binaries."""

from __future__ import annotations

import os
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
