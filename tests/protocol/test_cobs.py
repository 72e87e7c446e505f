"""The pure-Python COBS fallback gives the same bytes and accept/reject decisions as the C extension."""

from __future__ import annotations

import random
import subprocess
import sys

import pytest
from pdms_testlib import REPO_ROOT

from pnav.protocol import cobs


def test_extension_is_in_use() -> None:
    # The decoder's speed depends on it; the fallback exists only for machines without a compiler.
    assert cobs.HAVE_EXTENSION


def test_fallback_matches_extension_on_random_data() -> None:
    # GIVEN 3000 seeded random byte strings (with zeros) WHEN encoded/decoded by both THEN the results agree
    rng = random.Random(7)
    for _ in range(3000):
        data = bytes(rng.choice((0, rng.randrange(256))) for _ in range(rng.randrange(0, 600)))
        encoded = cobs.cobs_encode(data)
        assert cobs.py_cobs_encode(data) == encoded
        assert cobs.py_cobs_decode(encoded) == data == cobs.cobs_decode(encoded)


def test_fallback_rejects_what_the_extension_rejects() -> None:
    # GIVEN seeded random zero-free byte strings WHEN decoded THEN both accept or both reject
    rng = random.Random(8)
    for _ in range(3000):
        junk = bytes(
            rng.randrange(1, 256) if rng.random() < 0.7 else rng.randrange(1, 8)
            for _ in range(rng.randrange(1, 80))
        )
        try:
            want: bytes | None = cobs.cobs_decode(junk)
        except cobs.CobsError:
            want = None
        if want is None:
            with pytest.raises(cobs.PyCobsError):
                cobs.py_cobs_decode(junk)
        else:
            assert cobs.py_cobs_decode(junk) == want


FALLBACK_SCRIPT = """
import json, sys
sys.modules["cobs"] = None  # as on a machine where the extension could not be built
import pnav.protocol as proto
from pnav.protocol import cobs
assert not cobs.HAVE_EXTENSION
root = sys.argv[1]
checked = 0
for name in ("valid", "invalid"):
    doc = json.load(open(f"{root}/protocol/vectors/{name}.json"))
    for vector in doc["vectors"]:
        data = bytes.fromhex(vector.get("frame_hex") or vector["input_hex"])
        decoder = proto.FrameDecoder()
        frames = decoder.feed(data)
        want = vector.get("expected_counters")
        if want is None:
            assert len(frames) == 1 and proto.encode_frame(frames[0].message, frames[0].seq) == data
        else:
            assert decoder.counters.as_dict() == want, vector["name"]
            assert len(frames) == len(vector["expected_frames"]), vector["name"]
        checked += 1
print(checked)
"""


def test_decoder_with_the_fallback_passes_every_vector() -> None:
    # GIVEN a Python where the `cobs` extension cannot be imported WHEN pnav.protocol decodes every shared
    # vector THEN the results are the vectors' (in a separate interpreter: this one keeps the extension)
    result = subprocess.run(
        [sys.executable, "-c", FALLBACK_SCRIPT, str(REPO_ROOT)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) > 90
