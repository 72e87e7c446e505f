"""The experiment's PNG figures (matplotlib's Agg canvas: no display, no global pyplot state, the same
bytes for the same data):

- power_per_rail.png: per case, the mean power of each rail stacked, beside the paper's bar.
- timeline_<case>.png: per case, the power over time (motor rail, the Jetson's rails, total), the mode
  (power saving shaded) and the CPU and GPU clocks.
- ttc.png: the agent's TTC over time in every case, against t_d.
- latency.png: box plots of each task's latency per case.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pnav_hil.experiment import paper
from pnav_hil.experiment.series import GroundTruth, Measured, Series
from pnav_hil.experiment.tables import JETSON_RAILS, CaseResult, latency_samples_ms

DPI = 100
RAIL_COLOURS = {
    "GPU": "#4c72b0",
    "CPU": "#dd8452",
    "SOC": "#55a868",
    "VDDRQ": "#8172b3",
    "SYS5V": "#937860",
    "Motor": "#c44e52",
}
CASE_COLOURS = {"SP": "#c44e52", "SP+uDVFS": "#dd8452", "pNav+uDVFS": "#4c72b0", "pNav": "#55a868"}
SMOOTHING_S = 1.0  # power over time is shown as 1 s means (the board streams at 100 Hz)


@dataclass(frozen=True)
class CaseData:
    """One case's run as the figures need it."""

    slug: str
    result: CaseResult
    measured: Measured
    truth: GroundTruth


def _figure(width_in: float, height_in: float, rows: int = 1, sharex: bool = False) -> tuple[Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(rows, 1, sharex=sharex)
    return figure, axes


def _save(figure: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png", metadata={"Software": None})
    return path


def power_per_rail(cases: Sequence[CaseData], path: Path) -> Path:
    figure, axes = _figure(8.0, 4.5)
    labels: list[str] = []
    positions: list[float] = []
    for index, case in enumerate(cases):
        name = case.result.case
        for offset, source in ((-0.2, "run"), (0.2, "paper")):
            bottom = 0.0
            for rail in (*JETSON_RAILS, "Motor"):
                if source == "run":
                    value = case.result.power_w["motor" if rail == "Motor" else rail]
                else:
                    value = paper.POWER_W[rail].get(name, math.nan)
                value = value if math.isfinite(value) else 0.0
                axes.bar(
                    index + offset,
                    value,
                    width=0.38,
                    bottom=bottom,
                    color=RAIL_COLOURS[rail],
                    alpha=1.0 if source == "run" else 0.45,
                    label=rail if index == 0 and source == "run" else None,
                    edgecolor="white",
                    linewidth=0.5,
                )
                bottom += value
            axes.text(index + offset, bottom + 0.5, f"{bottom:.1f}", ha="center", va="bottom", fontsize=8)
        labels.append(f"{name}\nrun | paper")
        positions.append(index)
    axes.set_xticks(positions, labels)
    axes.set_ylabel("mean power (W)")
    axes.set_title("Power per rail: this run (solid) and the paper (pale)")
    axes.legend(loc="upper right", fontsize=8, ncols=3)
    axes.grid(axis="y", alpha=0.3)
    return _save(figure, path)


def _means(
    series: Series, start_s: float, width_s: float
) -> tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]]:
    """Means over consecutive windows of width_s (windows without a sample are left out)."""
    if not len(series):
        return np.zeros(0), np.zeros(0)
    bins = np.floor((series.t_s - start_s) / width_s).astype(np.int64)
    keep = np.isfinite(series.values)
    bins, values = bins[keep], series.values[keep]
    if not len(bins):
        return np.zeros(0), np.zeros(0)
    unique, inverse = np.unique(bins, return_inverse=True)
    sums = np.bincount(inverse, weights=values)
    counts = np.bincount(inverse)
    return start_s + (unique + 0.5) * width_s, sums / counts


def _step_sum(parts: Sequence[Series]) -> Series:
    """The sum of several series at the times of the first (each held at its newest value)."""
    if not parts or not len(parts[0]):
        return Series()
    times = parts[0].t_s
    total = np.zeros(len(times))
    for part in parts:
        if not len(part):
            continue
        index = np.searchsorted(part.t_s, times, side="right") - 1
        total += np.where(index >= 0, part.values[np.maximum(index, 0)], np.nan)
    return Series(times, total)


def timeline(case: CaseData, path: Path) -> Path:
    figure, (power_axes, clock_axes) = _figure(9.0, 5.5, rows=2, sharex=True)
    measured = case.measured
    start_s = case.result.window_s[0]
    jetson = _step_sum([measured.jetson_rail_w(rail) for rail in JETSON_RAILS])
    motor_t, motor_w = _means(measured.motor_w, start_s, SMOOTHING_S)
    jetson_t, jetson_w = _means(jetson, start_s, SMOOTHING_S)
    power_axes.plot(motor_t, motor_w, color=RAIL_COLOURS["Motor"], label="motor rail (board)")
    power_axes.plot(jetson_t, jetson_w, color=RAIL_COLOURS["GPU"], label="Jetson rails (tegrastats)")
    if len(motor_t) and len(jetson_t):
        total = np.interp(motor_t, jetson_t, jetson_w) + motor_w
        power_axes.plot(motor_t, total, color="black", label="total")
    saving = measured.power_saving
    for begin, end in _intervals(saving, case.result.window_s[1]):
        power_axes.axvspan(begin, end, color="#55a868", alpha=0.12, linewidth=0)
    if len(saving):
        power_axes.axvspan(math.nan, math.nan, color="#55a868", alpha=0.12, label="power-saving mode")
    for loop in case.truth.loops:
        if loop.finish_s is not None:
            power_axes.axvline(loop.finish_s, color="grey", linestyle=":", linewidth=1)
    power_axes.set_ylabel("power (W), 1 s means")
    power_axes.set_title(f"{case.result.case}: power, mode and clocks (dotted: a loop finished)")
    power_axes.legend(loc="upper right", fontsize=8)
    power_axes.grid(alpha=0.3)
    cpu, gpu = measured.cpu_mhz, measured.gpu_mhz
    clock_axes.step(cpu.t_s, cpu.values, where="post", color=RAIL_COLOURS["CPU"], label="CPU (highest core)")
    clock_axes.step(gpu.t_s, gpu.values, where="post", color=RAIL_COLOURS["GPU"], label="GPU")
    clock_axes.set_ylabel("clock (MHz)")
    clock_axes.set_xlabel("time (s, simulated)")
    clock_axes.legend(loc="upper right", fontsize=8)
    clock_axes.grid(alpha=0.3)
    return _save(figure, path)


def _intervals(flags: Series, end_s: float) -> list[tuple[float, float]]:
    """The spans where a 0/1 series holds 1."""
    spans: list[tuple[float, float]] = []
    begin: float | None = None
    for stamp, value in zip(flags.t_s, flags.values, strict=True):
        if value >= 0.5 and begin is None:
            begin = float(stamp)
        elif value < 0.5 and begin is not None:
            spans.append((begin, float(stamp)))
            begin = None
    if begin is not None:
        spans.append((begin, max(begin, end_s)))
    return spans


def ttc(cases: Sequence[CaseData], path: Path) -> Path:
    figure, axes = _figure(9.0, 4.5)
    t_d = max((case.result.t_d_s for case in cases), default=math.nan)
    for case in cases:
        series = case.measured.ttc_s
        values = np.where(np.isfinite(series.values), series.values, np.nan)
        name = case.result.case
        axes.plot(series.t_s, values, color=CASE_COLOURS.get(name), linewidth=1, label=name)
    if math.isfinite(t_d):
        axes.axhline(t_d, color="black", linestyle="--", linewidth=1.2, label=f"t_d = {t_d:g} s")
    axes.set_xlabel("time (s, simulated)")
    axes.set_ylabel("TTC (s); gaps: nothing within the horizon")
    axes.set_title("Time to collision as the agent computed it, per scan")
    axes.set_ylim(bottom=0.0)
    axes.legend(loc="upper right", fontsize=8)
    axes.grid(alpha=0.3)
    return _save(figure, path)


def latency(cases: Sequence[CaseData], path: Path) -> Path:
    figure, all_axes = _figure(9.0, 7.0, rows=len(paper.TASKS))
    for axes, task in zip(np.atleast_1d(all_axes), paper.TASKS, strict=True):
        data, names = [], []
        for case in cases:
            samples = latency_samples_ms(case.measured, case.truth)[task]
            data.append(samples if len(samples) else np.array([math.nan]))
            names.append(case.result.case)
        axes.boxplot(data, orientation="horizontal", tick_labels=names, showfliers=False)
        for index, name in enumerate(names, start=1):
            reference = paper.LATENCY_MS[task].get(name)
            if reference is not None:
                axes.plot(reference, index, marker="D", color="black", markersize=4)
        axes.set_title(f"{task} latency (ms); diamond: the paper's mean", fontsize=9)
        axes.grid(axis="x", alpha=0.3)
    return _save(figure, path)


def write_figures(cases: Sequence[CaseData], folder: Path) -> list[tuple[str, str]]:
    """Writes every figure into folder; returns (file name, caption) of each, in report order."""
    written = [
        (
            power_per_rail(cases, folder / "power_per_rail.png"),
            "Mean power per rail and case, beside the paper's",
        ),
        (ttc(cases, folder / "ttc.png"), "The agent's TTC over time in every case, against t_d"),
        (latency(cases, folder / "latency.png"), "Task latencies per case (the virtual Jetson's samples)"),
    ]
    for case in cases:
        written.append(
            (
                timeline(case, folder / f"timeline_{case.slug}.png"),
                f"{case.result.case}: power, mode and clocks",
            )
        )
    return [(path.name, caption) for path, caption in written]
