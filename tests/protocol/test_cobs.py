"""The pure-Python COBS fallback gives the same bytes and accept/reject decisions as the C extension."""

from __future__ import annotations

import random

import pytest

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
