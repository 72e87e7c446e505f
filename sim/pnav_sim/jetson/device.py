"""The virtual AGX Xavier: governors on its sysfs tree, the rail model, seeded latency jitter, tegrastats.

Lock-step: time moves only in step(dt_s). Each step (1) reads the sysfs tree back (what a DVFS
backend wrote takes effect here), (2) lets each governor pick its clock from the load of the previous
step, (3) evaluates loads, latencies and rail powers at the new clocks, (4) publishes cur_freq, the
GPU load and /proc/stat. Governors: performance (max), powersave (min), userspace (scaling_setspeed
or userspace/set_freq), schedutil (1.25 x utilisation x current clock, the utilisation being the
PELT signal, which a 100 ms costmap burst drives near 1) and nvhost_podgov (the clock that would
bring the GPU load to 70 %). All clocks are then held within min/max as the kernel does.
"""

from __future__ import annotations

import math
import random
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from types import TracebackType
from typing import Any

from pnav.profile import ProfileError, Section
from pnav_sim.jetson.model import (
    CPU_AVAILABLE_KHZ,
    CPU_CLUSTERS,
    CPU_CORES,
    GPU_AVAILABLE_HZ,
    JITTER_TAIL_SIGMAS,
    PROFILED_CPU_MHZ,
    PROFILED_GPU_MHZ,
    RAILS,
    TASKS,
    XAVIER_RAILS,
    Delays,
    Load,
    OperatingPoint,
    TaskSet,
    compute_load,
    cpu_level_mhz,
    delay_table,
    delays_at,
    gpu_level_mhz,
    rail_power_mw,
)
from pnav_sim.jetson.sysfs import GpuSettings, PolicySettings, SysfsTree, policy_of
from pnav_sim.jetson.tegrastats import TegrastatsInputs, format_line

SCHEDUTIL_HEADROOM = 1.25
PELT_HALF_LIFE_MS = 32.0
PODGOV_TARGET_LOAD = 0.70
DEFAULT_BACKGROUND_CORES = TaskSet().background_cores
# Every key of the profile's [jetson] table (an area that needs another key adds it here).
JETSON_TABLE_KEYS: tuple[str, ...] = ("model", "cpu_freqs_mhz", "gpu_freqs_mhz", "background_load_cores")


@dataclass(frozen=True)
class JetsonConfig:
    """The [jetson] table of a robot profile."""

    cpu_levels_mhz: tuple[float, ...] = PROFILED_CPU_MHZ
    gpu_levels_mhz: tuple[float, ...] = PROFILED_GPU_MHZ
    background_cores: float = DEFAULT_BACKGROUND_CORES

    @classmethod
    def from_section(cls, section: Section) -> JetsonConfig:
        section.reject_unknown(JETSON_TABLE_KEYS)
        section.get_str("model", "agx_xavier", choices=["agx_xavier"])
        cpu = _levels(section, "cpu_freqs_mhz", list(PROFILED_CPU_MHZ), cpu_level_mhz)
        gpu = _levels(section, "gpu_freqs_mhz", list(PROFILED_GPU_MHZ), gpu_level_mhz)
        background = section.get_float(
            "background_load_cores",
            DEFAULT_BACKGROUND_CORES,
            minimum=0.0,
            maximum=float(CPU_CORES),
            unit="cores",
        )
        return cls(cpu, gpu, background)


def _levels(
    section: Section, key: str, default: list[float], snap: Callable[[float], float]
) -> tuple[float, ...]:
    values = section.get_float_list(key, default, minimum=0.0)
    if not values:
        raise ProfileError(
            f"profile {section.source}: {section.where}.{key} is empty", "list the profiled levels"
        )
    result: list[float] = []
    for index, value in enumerate(values):
        try:
            result.append(snap(value))
        except ValueError as error:
            where = f"profile {section.source}: {section.where}.{key}[{index}] = {value:g}"
            raise ProfileError(where, str(error)) from error
    if result != sorted(set(result)):
        raise ProfileError(
            f"profile {section.source}: {section.where}.{key} is not ascending", "sort the levels, no repeats"
        )
    return tuple(result)


@dataclass(frozen=True)
class JetsonState:
    """One step's outcome."""

    time_s: float
    core_mhz: tuple[float | None, ...]
    gpu_mhz: float
    rails_mw: dict[str, float]
    load: Load
    latencies_ms: dict[str, float]

    @property
    def power_w(self) -> float:
        return sum(self.rails_mw.values()) / 1000.0

    def to_json(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "core_mhz": list(self.core_mhz),
            "gpu_mhz": self.gpu_mhz,
            "rails_mw": dict(self.rails_mw),
            "power_w": self.power_w,
            "cpu_utilisation": self.load.core_utilisation,
            "gpu_utilisation": self.load.gpu_utilisation,
            "task_rates_hz": {name: task.rate_hz for name, task in self.load.tasks.items()},
            "latencies_ms": dict(self.latencies_ms),
        }


def _resolve(available: Sequence[int], target: float, low: int, high: int) -> int:
    """Lowest level >= target (CPUFREQ_RELATION_L), kept within [low, high] on the table."""
    inside = [level for level in available if low <= level <= high]
    if not inside:  # limits between two table entries: the level just below the maximum
        below = [level for level in available if level <= high]
        return below[-1] if below else available[0]
    for level in inside:
        if level >= target:
            return level
    return inside[-1]


class VirtualJetson:
    """An AGX Xavier in lock-step: set clocks through sysfs (or set_frequencies), step, read the rails."""

    def __init__(
        self,
        config: JetsonConfig | Section | None = None,
        *,
        seed: int = 0,
        sysfs_root: Path | None = None,
        tasks: TaskSet | None = None,
    ) -> None:
        if isinstance(config, Section):
            config = JetsonConfig.from_section(config)
        self.config = config or JetsonConfig()
        self._owns_root = sysfs_root is None
        root = Path(tempfile.mkdtemp(prefix="pnav-jetson-")) if sysfs_root is None else Path(sysfs_root)
        self.sysfs = SysfsTree(root)
        self._tasks = tasks or TaskSet(background_cores=self.config.background_cores)
        self._rng = random.Random(seed)
        self._time_s = 0.0
        self._energy_mj = dict.fromkeys(RAILS, 0.0)
        self._policy_khz = {cluster[0]: CPU_AVAILABLE_KHZ[-1] for cluster in CPU_CLUSTERS}
        self._gpu_hz = GPU_AVAILABLE_HZ[0]
        self._online = [True] * CPU_CORES
        self._evaluate()
        self._latencies_ms = {name: self._load.tasks[name].latency_ms for name in TASKS}

    # -- lifetime ----------------------------------------------------------------------------------
    @property
    def sysfs_root(self) -> Path:
        return self.sysfs.root

    def close(self) -> None:
        self.sysfs.close()
        if self._owns_root:
            shutil.rmtree(self.sysfs.root, ignore_errors=True)

    def __enter__(self) -> VirtualJetson:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, trace: TracebackType | None
    ) -> None:
        self.close()

    # -- control -----------------------------------------------------------------------------------
    @property
    def tasks(self) -> TaskSet:
        return self._tasks

    def set_tasks(self, tasks: TaskSet) -> None:
        self._tasks = tasks
        self._evaluate()

    def set_frequencies(self, cpu_mhz: float, gpu_mhz: float) -> None:
        """Hold every CPU cluster at cpu_mhz and the GPU at gpu_mhz by writing min = max in sysfs."""
        cpu_khz = round(cpu_level_mhz(cpu_mhz) * 1000)
        gpu_hz = round(gpu_level_mhz(gpu_mhz) * 1e6)
        self.sysfs.pin_frequencies(cpu_khz, gpu_hz)
        self._apply_sysfs(use_governors=False)
        self._evaluate()
        self._publish(0.0)

    def step(self, dt_s: float, tasks: TaskSet | None = None) -> JetsonState:
        """Advance dt_s; tasks, when given, replace the running ones from this step on."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"step dt_s = {dt_s!r} must be a finite number >= 0")
        if tasks is not None:
            self._tasks = tasks
        self._apply_sysfs(use_governors=True)
        self._evaluate()
        for name in TASKS:
            task = self._load.tasks[name]
            z = min(max(self._rng.gauss(0.0, 1.0), -JITTER_TAIL_SIGMAS), JITTER_TAIL_SIGMAS)
            sigma = task.jitter_sigma
            self._latencies_ms[name] = task.latency_ms * math.exp(sigma * z - sigma * sigma / 2.0)
        for rail, power_mw in self._rails_mw.items():
            self._energy_mj[rail] += power_mw * dt_s
        self._time_s += dt_s
        self._publish(dt_s)
        return self.state()

    # -- readings ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._time_s

    @property
    def core_mhz(self) -> tuple[float | None, ...]:
        return tuple(
            self._policy_khz[policy_of(cpu)] / 1000.0 if self._online[cpu] else None
            for cpu in range(CPU_CORES)
        )

    @property
    def cpu_mhz(self) -> float:
        """The highest clock of an online core (what the peripheral jump and the DVFS tables refer to)."""
        return max(mhz for mhz in self.core_mhz if mhz is not None)

    @property
    def gpu_mhz(self) -> float:
        return self._gpu_hz / 1e6

    @property
    def load(self) -> Load:
        return self._load

    def rail_power_mw(self) -> dict[str, float]:
        return dict(self._rails_mw)

    def average_rail_power_mw(self) -> dict[str, float]:
        """Average since boot, as tegrastats prints after the slash (the current value before any step)."""
        if self._time_s <= 0.0:
            return dict(self._rails_mw)
        return {rail: energy / self._time_s for rail, energy in self._energy_mj.items()}

    @property
    def power_w(self) -> float:
        return sum(self._rails_mw.values()) / 1000.0

    def task_latency_ms(self, task: str) -> float:
        """The latest (jittered) latency of amcl, costmap, planner or detector."""
        if task not in self._latencies_ms:
            raise KeyError(f"unknown task {task!r}; use one of {', '.join(TASKS)}")
        return self._latencies_ms[task]

    def mean_task_latency_ms(self, task: str) -> float:
        if task not in self._load.tasks:
            raise KeyError(f"unknown task {task!r}; use one of {', '.join(TASKS)}")
        return self._load.tasks[task].latency_ms

    def delays(self) -> Delays:
        """The collision predictor's delays at the current clocks (all cores at the fastest core's clock)."""
        point = OperatingPoint(self.cpu_mhz, self.gpu_mhz, dict(self._rails_mw), self._load)
        return delays_at(point)

    def delay_table(self, tasks: TaskSet | None = None) -> list[Delays]:
        """Delays and P_ES over the profile's CPU x GPU levels, for the running (or the given) tasks."""
        return delay_table(tasks or self._tasks, self.config.cpu_levels_mhz, self.config.gpu_levels_mhz)

    def state(self) -> JetsonState:
        return JetsonState(
            self._time_s,
            self.core_mhz,
            self.gpu_mhz,
            dict(self._rails_mw),
            self._load,
            dict(self._latencies_ms),
        )

    def tegrastats_line(self, timestamp: datetime | None = None, *, style: str = "jetpack5") -> str:
        rails = self._rails_mw
        busy = self._load.core_utilisation * 100.0
        cores = [None if mhz is None else (busy, mhz) for mhz in self.core_mhz]
        memory_mw = rails["VDDRQ"] - XAVIER_RAILS.vddrq_base_mw
        temperatures = {
            "AUX": 32.0 + 0.35 * self.power_w,
            "CPU": 32.0 + 1.6 * rails["CPU"] / 1000.0 + 0.2 * self.power_w,
            "thermal": 32.0 + 0.5 * self.power_w,
            "Tboard": 31.0 + 0.4 * self.power_w,
            "AO": 32.0 + 0.45 * self.power_w,
            "GPU": 32.0 + 1.2 * rails["GPU"] / 1000.0 + 0.2 * self.power_w,
            "Tdiode": 34.0 + 0.5 * self.power_w,
            "PMIC": 50.0,
        }
        detector_on = self._load.tasks["detector"].rate_hz > 0.0
        inputs = TegrastatsInputs(
            timestamp=timestamp,
            ram_used_mb=2889 + (3600 if detector_on else 0) + int(150 * self._load.cpu_busy_cores),
            cores=cores,
            emc_load_pct=100.0 * memory_mw / 4000.0,
            gpu_load_pct=100.0 * self._load.gpu_utilisation,
            gpu_mhz=self.gpu_mhz,
            temperatures_c=temperatures,
            rails_mw=rails,
            rails_average_mw=self.average_rail_power_mw(),
        )
        return format_line(inputs, style)

    # -- internals ---------------------------------------------------------------------------------
    def _apply_sysfs(self, *, use_governors: bool) -> None:
        self._online = self.sysfs.read_online()
        for policy in self._policy_khz:
            settings = self.sysfs.read_policy(policy)
            target = self._cpu_target_khz(settings, policy) if use_governors else self._policy_khz[policy]
            self._policy_khz[policy] = _resolve(CPU_AVAILABLE_KHZ, target, settings.min_khz, settings.max_khz)
        gpu = self.sysfs.read_gpu()
        target_hz = self._gpu_target(gpu) if use_governors else float(self._gpu_hz)
        self._gpu_hz = _resolve(GPU_AVAILABLE_HZ, target_hz, gpu.min_hz, gpu.max_hz)

    def _cpu_target_khz(self, settings: PolicySettings, policy: int) -> float:
        if settings.governor == "performance":
            return math.inf
        if settings.governor == "powersave":
            return 0.0
        if settings.governor == "userspace":
            return float(settings.setspeed_khz or self._policy_khz[policy])
        bursts_ms = [1000.0 * t.cpu_cores / t.rate_hz for t in self._load.tasks.values() if t.rate_hz > 0.0]
        pelt_peak = 1.0 - math.pow(0.5, max(bursts_ms, default=0.0) / PELT_HALF_LIFE_MS)
        utilisation = max(self._load.core_utilisation, pelt_peak)
        return SCHEDUTIL_HEADROOM * utilisation * self._policy_khz[policy]

    def _gpu_target(self, settings: GpuSettings) -> float:
        if settings.governor == "performance":
            return math.inf
        if settings.governor == "powersave":
            return 0.0
        if settings.governor == "userspace":
            return float(settings.set_freq_hz or self._gpu_hz)
        return self._gpu_hz * self._load.gpu_utilisation / PODGOV_TARGET_LOAD

    def _evaluate(self) -> None:
        cores = self.core_mhz
        self._load = compute_load(cores, self.gpu_mhz, self._tasks)
        self._rails_mw = rail_power_mw(cores, self.gpu_mhz, self._load)

    def _publish(self, dt_s: float) -> None:
        busy = [self._load.core_utilisation if online else 0.0 for online in self._online]
        self.sysfs.publish(self._policy_khz, self._gpu_hz, self._load.gpu_utilisation, busy, dt_s)
