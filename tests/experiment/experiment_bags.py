"""Bags of known contents written by pnav's own recorder (pnav.recording), for the table computations.

This is a unit-test input, not a run: the board's telemetry and the Jetson's rails are constant per
phase, so every mean the tables compute is known exactly. The real runs (the rig) are tested end to end
in test_experiment_run.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from pnav.board_profile import load_board_profile
from pnav.geometry import Twist
from pnav.jetson.power import JetsonPower
from pnav.power.meter import BoardSample, PowerMeter
from pnav.recording import open_recorder

CONTROL_PERIOD_S = 0.02
BOARD_PERIOD_S = 0.01
JETSON_PERIOD_S = 0.1
MOTOR_VOLTAGE_MV = 24000


@dataclass(frozen=True)
class Phase:
    """seconds of constant readings: the motor current on the board and the Jetson's rails (mW)."""

    seconds: float
    motor_ma: int
    rails_mw: dict[str, float]
    cpu_mhz: float = 2265.6
    gpu_mhz: float = 1377.0


def motor_w(phase: Phase) -> float:
    return phase.motor_ma * MOTOR_VOLTAGE_MV / 1e6


def write_bag(
    path: Path, phases: list[Phase], start_s: float = 1.0, *, with_drive_topics: bool = True
) -> Path:
    """Donkey's board profile (motor_24v: current on A0, voltage on A4); one control cycle per 20 ms with
    a straight command and its feedback, telemetry every 10 ms, a tegrastats reading every 100 ms."""
    board = load_board_profile("donkey")
    meter = PowerMeter(board)
    relays = {relay.index: relay.name for relay in board.relays}
    twist = Twist(0.2, 0.0, 0.0)
    now_s = start_s
    board_seq = 0
    ticks_per_control = round(CONTROL_PERIOD_S / BOARD_PERIOD_S)
    ticks_per_jetson = round(JETSON_PERIOD_S / BOARD_PERIOD_S)
    with open_recorder(path, None, relays) as recorder:
        for phase in phases:
            for tick in range(round(phase.seconds / BOARD_PERIOD_S)):
                stamp_ns = round(now_s * 1e9)
                if with_drive_topics and tick % ticks_per_control == 0:
                    recorder.command(stamp_ns, twist)
                    recorder.drive_feedback(stamp_ns, ["front_left"] * 4, [400.0] * 4, [0.5] * 4, twist)
                if tick % ticks_per_jetson == 0:
                    recorder.jetson_clocks(stamp_ns, [phase.cpu_mhz] * 8, [0.5] * 8, phase.gpu_mhz, 0.5)
                    recorder.jetson(stamp_ns, JetsonPower("tegrastats", dict(phase.rails_mw)))
                sample = BoardSample(
                    round(now_s * 1e6), board_seq, {0: phase.motor_ma, 4: MOTOR_VOLTAGE_MV}, now_s
                )
                meter.update(sample)
                recorder.power(stamp_ns + 1_000_000, sample, meter.snapshot(now_s, with_stats=False))
                board_seq += 1
                now_s = round(now_s + BOARD_PERIOD_S, 9)
    return path


def is_close(a: float, b: float, tolerance: float = 1e-3) -> bool:
    return math.isclose(a, b, rel_tol=tolerance, abs_tol=tolerance)
