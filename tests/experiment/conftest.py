"""Experiment tests: rerun and matplotlib write under XDG folders (and MPLCONFIGDIR), so each test gets
its own inside its tmp_path and nothing lands in the user's home."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:  # the helpers beside the tests (experiment_bags)
    sys.path.insert(0, HERE)


def _hil_fixtures() -> object:
    """tests/hil/conftest.py, whose firmware fixture (built when missing) the rig's runs need too."""
    path = Path(HERE).parent / "hil" / "conftest.py"
    spec = importlib.util.spec_from_file_location("pnav_tests_hil_fixtures", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


firmware_elf = _hil_fixtures().firmware_elf  # type: ignore[attr-defined]


@pytest.fixture(autouse=True)
def private_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "xdg-config"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg-data"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path / "matplotlib"))
