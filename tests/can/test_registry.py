"""The backend registry (names loaded lazily) and the errors a user sees when the bus cannot be opened."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from pnav.clock import MonotonicClock
from pnav.motors.interface import CanConfig, MotorError
from pnav.motors.registry import backend_names, load_backend_class
from pnav.profile import load_profile


def test_backends_load_by_name_and_unknown_names_say_which_exist() -> None:
    """GIVEN the registry WHEN 'cia402' is asked for THEN its class loads; WHEN an unknown name THEN the error
    lists the known ones."""
    assert "cia402" in backend_names()
    assert load_backend_class("cia402").__name__ == "Cia402Backend"
    with pytest.raises(MotorError, match="use one of cia402"):
        load_backend_class("odrive_fantasy")


def test_importing_the_registry_does_not_import_canopen() -> None:
    """GIVEN a fresh interpreter WHEN pnav.motors.registry is imported THEN canopen and can are not (lazy)."""
    code = "import sys, pnav.motors.registry; print('canopen' in sys.modules, 'can' in sys.modules)"
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert result.stdout.split() == ["False", "False"]


def test_a_missing_adapter_is_a_one_line_error(tmp_path: Path) -> None:
    """GIVEN an slcan path with nothing behind it WHEN the controller starts THEN a MotorError names the
    interface and channel and says what to check."""
    from pnav.motors.controller import MotorController

    profile = load_profile("donkey")
    can = dataclasses.replace(
        CanConfig.from_profile(profile), interface="slcan", channel=str(tmp_path / "none")
    )
    controller = MotorController.from_profile(
        profile, MonotonicClock(), can=can, bus_options={"sleep_after_open": 0}
    )
    with pytest.raises(MotorError) as caught:
        controller.start()
    text = str(caught.value)
    assert "cannot open CAN interface slcan channel" in text and "check the adapter" in text
    assert "\n" not in text
