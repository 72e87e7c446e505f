"""Virtual Jetson figures: lock-step speed, delay-table time, and the calibration against the paper."""

from __future__ import annotations

import time
from typing import Any

from pnav_sim.jetson import TaskSet, VirtualJetson, delay_table
from pnav_sim.jetson.calibration import report


def _steps_per_second(steps: int = 5000) -> float:
    with VirtualJetson(seed=1) as device:
        device.step(0.01)
        started = time.perf_counter()
        for index in range(steps):
            device.step(0.01, TaskSet(detector_rate_hz=3.0 if index % 1000 < 500 else 6.0))
        return steps / (time.perf_counter() - started)


def run() -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    rate = _steps_per_second()
    results.append(
        {
            "name": "steps per second (10 ms steps, sysfs I/O)",
            "value": rate,
            "unit": "steps/s",
            "target": ">= 5000",
            "note": f"{rate * 0.01:.0f}x real time at 100 Hz",
        }
    )
    started = time.perf_counter()
    rounds = 20
    for _ in range(rounds):
        table = delay_table()
    results.append(
        {
            "name": "delay table 7x6",
            "value": (time.perf_counter() - started) / rounds * 1000.0,
            "unit": "ms",
            "note": f"{len(table)} pairs",
        }
    )
    for figure in report():
        results.append(
            {
                "name": figure.name,
                "value": figure.model,
                "unit": figure.unit,
                "target": f"{figure.paper:g} +-{figure.tolerance_pct:g}%",
                "note": f"{figure.error_pct:+.1f}% vs paper",
            }
        )
    worst = min(delay_table(), key=lambda row: row.power_w)
    results.append(
        {
            "name": "worst-case dt1+dt2+dt3 at the cheapest pair",
            "value": worst.total_worst_ms,
            "unit": "ms",
            "note": f"{worst.cpu_mhz:g}/{worst.gpu_mhz:g} MHz, {worst.power_w:.1f} W",
        }
    )
    return results
