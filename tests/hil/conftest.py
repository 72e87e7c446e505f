"""Fixtures of the HIL tests: the harness binary, its self-test firmware and the product firmware.

Missing artefacts are built (cmake for the harness, `make firmware` for the .elf). If one cannot be
built, the tests fail with the reason under CI (os.environ["CI"]) and are skipped with it elsewhere.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from pnav_hil.paths import REPO_ROOT, build_dir, default_firmware

HARNESS_TARGETS = ["pnav-hil-harness", "pnav-hil-selftest"]


def _unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(reason, pytrace=False)
    pytest.skip(reason)


def _run(argv: list[str]) -> str:
    result = subprocess.run(argv, cwd=REPO_ROOT, capture_output=True, text=True, timeout=900)
    return "" if result.returncode == 0 else (result.stdout + result.stderr)[-2000:]


@pytest.fixture(scope="session")
def harness_path() -> Path:
    override = os.environ.get("PNAV_HIL_HARNESS")
    if override:
        return Path(override)
    native = build_dir() / "native"
    harness = native / "hil" / "harness" / "pnav-hil-harness"
    if not harness.is_file() or not (harness.parent / "selftest.elf").is_file():
        error = _run(["cmake", "-S", str(REPO_ROOT), "-B", str(native), "-G", "Ninja"]) or _run(
            ["cmake", "--build", str(native), "--target", *HARNESS_TARGETS]
        )
        if error:
            _unavailable(f"cannot build the HIL harness (make hil):\n{error}")
    return harness


@pytest.fixture(scope="session")
def selftest_elf(harness_path: Path) -> Path:
    """The harness's own test program (hil/harness/selftest), NOT the product firmware."""
    elf = harness_path.parent / "selftest.elf"
    if not elf.is_file():
        _unavailable(f"no self-test firmware at {elf} (needs avr-gcc: make setup)")
    return elf


@pytest.fixture(scope="session")
def firmware_elf() -> Path:
    """The product firmware, exactly the binary that is flashed (build/firmware/pdms.elf)."""
    elf = Path(os.environ.get("PNAV_FIRMWARE_ELF", default_firmware()))
    if not elf.is_file():
        if not (REPO_ROOT / "firmware" / "firmware.mk").is_file():
            _unavailable(f"no {elf} and no firmware/firmware.mk to build it with")
        error = _run(["make", "firmware"])
        if error or not elf.is_file():
            _unavailable(f"`make firmware` did not produce {elf}:\n{error}")
    return elf
