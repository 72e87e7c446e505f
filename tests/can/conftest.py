"""Fixtures for the CAN tests: a `pnav drives` process behind its pty, and controllers talking to it."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pnav.clock import MonotonicClock
from pnav.motors.controller import MotorController
from pnav.motors.interface import CanConfig
from pnav.profile import load_profile


class DrivesProcess:
    """`pnav drives` in a subprocess: its pty path, and its stdin command channel."""

    def __init__(self, folder: Path) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "pnav", "drives", "--slcan", str(folder / "can0"), "--profile", "donkey"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.process.stdout is not None
        self.path = self.process.stdout.readline().strip()
        assert self.path, "pnav drives printed no pty path"

    def ask(self, line: str) -> str:
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(line + "\n")
        self.process.stdin.flush()
        return self.process.stdout.readline().strip()

    def status(self) -> list[dict[str, Any]]:
        result: list[dict[str, Any]] = json.loads(self.ask("status"))
        return result

    def stop(self) -> int:
        assert self.process.stdin is not None
        self.process.stdin.write("quit\n")
        self.process.stdin.flush()
        return self.process.wait(timeout=10)


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DrivesProcess]:
    process = DrivesProcess(tmp_path_factory.mktemp("drives"))
    try:
        yield process
    finally:
        if process.process.poll() is None:
            try:
                process.stop()
            except subprocess.TimeoutExpired:
                process.process.kill()
                process.process.wait(timeout=5)


def slcan_config(path: str) -> CanConfig:
    return dataclasses.replace(
        CanConfig.from_profile(load_profile("donkey")), interface="slcan", channel=path
    )


@pytest.fixture
def controller(drives: DrivesProcess) -> Iterator[MotorController]:
    """Our CiA 402 backend over python-can's slcan interface on the drives' pty (another process)."""
    clock = MonotonicClock()
    motor_controller = MotorController.from_profile(
        load_profile("donkey"), clock, can=slcan_config(drives.path), bus_options={"sleep_after_open": 0}
    )
    motor_controller.start()
    try:
        yield motor_controller
    finally:
        motor_controller.shutdown()
