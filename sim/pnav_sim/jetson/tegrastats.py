"""tegrastats lines in the AGX Xavier format (see the real lines in shared data/tegrastats).

JetPack 5 (default): `MM-DD-YYYY HH:MM:SS RAM u/tMB (lfb NxMMB) SWAP ... CPU [l%@f,...] EMC_FREQ l%@f
GR3D_FREQ l%@[f] VIC_FREQ f APE f <temperatures> GPU cur mW/avg mW CPU ... SYS5V ...`.
JetPack 4 (the paper's): no date, `GR3D_FREQ l%@f`, unitless `cur/avg` powers (mW).
Frequencies are printed in whole MHz truncated from kHz, as tegrastats does (2265.6 -> 2265).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime

from pnav_sim.jetson.model import RAILS

STYLES: tuple[str, ...] = ("jetpack5", "jetpack4")
RAM_TOTAL_MB = {"jetpack5": 30991, "jetpack4": 31760}  # 32 GB AGX Xavier (JP5 line; paper's JP4 line)
SWAP_TOTAL_MB = 15495
EMC_MHZ = 2133
# The thermal zones of an AGX Xavier in the order each release prints them (the real lines).
TEMPERATURE_ORDER = {
    "jetpack5": ("AUX", "CPU", "thermal", "Tboard", "AO", "GPU", "Tdiode", "PMIC"),
    "jetpack4": ("AO", "GPU", "Tboard", "Tdiode", "AUX", "CPU", "thermal", "PMIC"),
}


@dataclass(frozen=True)
class TegrastatsInputs:
    timestamp: datetime | None
    ram_used_mb: int
    cores: Sequence[tuple[float, float] | None]  # (load %, MHz) per core, None = offline
    emc_load_pct: float
    gpu_load_pct: float
    gpu_mhz: float
    temperatures_c: Mapping[str, float]  # every name of TEMPERATURE_ORDER
    rails_mw: Mapping[str, float]
    rails_average_mw: Mapping[str, float]


def _pct(value: float) -> int:
    return round(min(max(value, 0.0), 100.0))


def _temperature(name: str, value: float) -> str:
    text = f"{round(value * 4) / 4:.2f}".rstrip("0").rstrip(".")
    return f"{name}@{text}C"


def format_line(inputs: TegrastatsInputs, style: str = "jetpack5") -> str:
    if style not in STYLES:
        raise ValueError(f"tegrastats style {style!r} is unknown; use one of {', '.join(STYLES)}")
    jp5 = style == "jetpack5"
    parts: list[str] = []
    if jp5 and inputs.timestamp is not None:
        parts.append(inputs.timestamp.strftime("%m-%d-%Y %H:%M:%S"))
    parts.append(f"RAM {inputs.ram_used_mb}/{RAM_TOTAL_MB[style]}MB (lfb 4087x4MB)")
    if jp5:
        parts.append(f"SWAP 0/{SWAP_TOTAL_MB}MB (cached 0MB)")
    cores = ",".join("off" if core is None else f"{_pct(core[0])}%@{int(core[1])}" for core in inputs.cores)
    parts.append(f"CPU [{cores}]")
    parts.append(f"EMC_FREQ {_pct(inputs.emc_load_pct)}%@{EMC_MHZ}")
    gpu_mhz = int(inputs.gpu_mhz)
    parts.append(f"GR3D_FREQ {_pct(inputs.gpu_load_pct)}%@" + (f"[{gpu_mhz}]" if jp5 else f"{gpu_mhz}"))
    if jp5:
        parts.append("VIC_FREQ 1036 APE 150")
    order = TEMPERATURE_ORDER[style]
    parts.extend(_temperature(name, inputs.temperatures_c[name]) for name in order)
    for rail in RAILS:
        current = round(inputs.rails_mw[rail])
        average = round(inputs.rails_average_mw[rail])
        parts.append(f"{rail} {current}mW/{average}mW" if jp5 else f"{rail} {current}/{average}")
    return " ".join(parts)
