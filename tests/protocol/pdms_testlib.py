"""Test helpers: the PDMS definition (protocol/pdms_model.py) and hypothesis strategies built from it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

import pnav.protocol as proto

REPO_ROOT = Path(__file__).resolve().parents[2]
PROTOCOL_DIR = REPO_ROOT / "protocol"
if str(PROTOCOL_DIR) not in sys.path:
    sys.path.insert(0, str(PROTOCOL_DIR))

import pdms_model  # noqa: E402

MODEL = pdms_model.load_model(PROTOCOL_DIR / "pdms.toml")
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
