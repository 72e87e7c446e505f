"""Where the built artefacts of the rig live: the harness binary, its self-test firmware, the product .elf."""

from __future__ import annotations

import os
from pathlib import Path

from pnav.errors import PnavError

REPO_ROOT = Path(__file__).resolve().parent.parent.parent
HARNESS_NAME = "pnav-hil-harness"
# The top-level `make test-native` and `make hil` build here; an engineer's own build dir is the fallback.
HARNESS_BUILD_DIRS = ("native", "native-hil")


def build_dir() -> Path:
    return Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build"))


def _first_existing(candidates: list[Path]) -> Path | None:
    return next((path for path in candidates if path.is_file()), None)


def find_harness() -> Path:
    """The harness binary: $PNAV_HIL_HARNESS, else build/native*/hil/harness/pnav-hil-harness."""
    override = os.environ.get("PNAV_HIL_HARNESS")
    if override:
        if not Path(override).is_file():
            raise PnavError(
                f"PNAV_HIL_HARNESS={override} does not exist", "build it with `make hil` or unset it"
            )
        return Path(override)
    found = _first_existing([build_dir() / d / "hil" / "harness" / HARNESS_NAME for d in HARNESS_BUILD_DIRS])
    if found is None:
        raise PnavError(
            f"the HIL harness is not built (no {HARNESS_NAME} under {build_dir()})", "run `make hil`"
        )
    return found


def find_selftest_firmware() -> Path:
    """The harness's own AVR test program (not the product firmware), built next to the harness."""
    harness = find_harness()
    selftest = harness.parent / "selftest.elf"
    if not selftest.is_file():
        raise PnavError(
            f"no self-test firmware at {selftest}", "run `make hil` (needs avr-gcc: `make setup`)"
        )
    return selftest


def default_firmware() -> Path:
    """The product firmware built by `make firmware`."""
    return build_dir() / "firmware" / "pdms.elf"
