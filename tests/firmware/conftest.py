"""Fixtures for the firmware checks: the built .elf, and scripted runs of it on the HIL harness
(board_run.py, through pnav_hil.VirtualBoard)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest


def _load_runner() -> ModuleType:
    path = Path(__file__).resolve().parent / "board_run.py"
    spec = importlib.util.spec_from_file_location("pdms_board_run", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


runner = _load_runner()


@pytest.fixture(scope="session")
def firmware_elf() -> Path:
    elf: Path = runner.FIRMWARE_ELF
    if not elf.exists() or not runner.FIRMWARE_HEX.exists():
        pytest.fail(f"{elf} is missing; build it with `make firmware` (make test does)")
    return elf


@pytest.fixture(scope="session")
def run_board(firmware_elf: Path) -> object:
    """board_run.run_board: a scripted lock-step run of the firmware on the HIL harness."""
    return runner.run_board


@pytest.fixture
def new_script() -> type:
    """The HostScript class (test modules cannot import conftest under --import-mode=importlib)."""
    return runner.HostScript
