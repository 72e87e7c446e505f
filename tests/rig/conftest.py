"""Fixtures of the rig tests: the product firmware and the harness come from tests/hil's fixtures (loaded
from there, one definition); `host`: the host's board link and motor controller on a rig (host_parts.py)."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from host_parts import HostOnRig, host_on_rig

_HIL_CONFTEST = Path(__file__).resolve().parent.parent / "hil" / "conftest.py"
_spec = importlib.util.spec_from_file_location("pnav_tests_hil_conftest", _HIL_CONFTEST)
assert _spec is not None and _spec.loader is not None
_hil = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_hil)

firmware_elf = _hil.firmware_elf
harness_path = _hil.harness_path


@pytest.fixture
def host(tmp_path: Path, firmware_elf: Path) -> Iterator[HostOnRig]:
    made = host_on_rig(tmp_path, firmware_elf)
    try:
        yield made
    finally:
        made.close()
