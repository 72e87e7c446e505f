"""The Jetson AGX Xavier model: frequency tables, task loads, task latencies and rail powers.

Pure functions of (per-core CPU MHz, GPU MHz, TaskSet): no state, no I/O, no randomness. The
calibration (which paper figure fixes which constant) is written down in docs/virtual-jetson.md and
in the package docstring; the constants below carry the figure they come from in their comment.

Structure (the paper's Eq. 1): P_ES = F1(f_cpu) + F2(f_gpu) + F3(f_cpu, f_gpu) with
  F1 = CPU rail  = online cores x leakage x V_cpu^2 + k_cpu x sum(core utilisation x f x V_cpu^2)
  F2 = GPU rail  = idle + k_gpu x GPU utilisation x f_gpu x V_gpu^2
  F3 = SOC + VDDRQ + SYS5V: a base, a step when any CPU core runs above 2.0 GHz, terms linear in
       f_gpu and in the memory traffic of the busy GPU and CPU. CV (the DLA/PVA rail) stays 0.
Task times scale as t_ref x (s x f_ref / f + 1 - s), s being the share of the work bound by the clock.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

# The tables of a real AGX Xavier (JetPack 4/5): cpufreq in kHz, GPU devfreq in Hz.
CPU_AVAILABLE_KHZ: tuple[int, ...] = tuple(115200 + 76800 * step for step in range(29))
GPU_AVAILABLE_HZ: tuple[int, ...] = (
    114750000,
    216750000,
    318750000,
    420750000,
    522750000,
    624750000,
    675750000,
    828750000,
    905250000,
    1032750000,
    1198500000,
    1236750000,
    1338750000,
    1377000000,
)
CPU_LEVELS_MHZ: tuple[float, ...] = tuple(khz / 1000.0 for khz in CPU_AVAILABLE_KHZ)
GPU_LEVELS_MHZ: tuple[float, ...] = tuple(hz / 1e6 for hz in GPU_AVAILABLE_HZ)
# The 7 CPU and 6 GPU levels the paper profiles (a subset of the tables above).
PROFILED_CPU_MHZ: tuple[float, ...] = (1190.4, 1420.8, 1651.2, 1881.6, 2035.2, 2188.8, 2265.6)
PROFILED_GPU_MHZ: tuple[float, ...] = (420.75, 624.75, 828.75, 1032.75, 1198.5, 1377.0)
CPU_CORES = 8
CPU_CLUSTERS: tuple[tuple[int, ...], ...] = ((0, 1), (2, 3), (4, 5), (6, 7))
CPU_MAX_MHZ = CPU_AVAILABLE_KHZ[-1] / 1000.0
GPU_MAX_MHZ = GPU_AVAILABLE_HZ[-1] / 1e6
# Task costs are given at these clocks (the top levels, where a loaded ROS pipeline runs under schedutil).
CPU_REF_MHZ = CPU_MAX_MHZ
GPU_REF_MHZ = GPU_MAX_MHZ
# Paper, Sec. power predictor: peripheral power "jumps when the CPU frequency exceeds 2.0GHz".
PERIPHERAL_JUMP_CPU_MHZ = 2000.0
# A frequency names the level within this distance (levels are 38 MHz apart or more).
LEVEL_MATCH_MHZ = 2.0
RAILS: tuple[str, ...] = ("GPU", "CPU", "SOC", "CV", "VDDRQ", "SYS5V")
TASKS: tuple[str, ...] = ("amcl", "costmap", "planner", "detector")

# Voltage/frequency curves (assumed shapes: a floor, then rising to the top level; convex on the GPU).
CPU_VOLTAGE_V: tuple[tuple[float, float], ...] = ((115.2, 0.62), (1190.4, 0.75), (2265.6, 1.05))
GPU_VOLTAGE_V: tuple[tuple[float, float], ...] = (
    (114.75, 0.60),
    (420.75, 0.62),
    (828.75, 0.75),
    (1198.5, 0.90),
    (1377.0, 1.00),
)


def _interpolate(points: Sequence[tuple[float, float]], x: float) -> float:
    if x <= points[0][0]:
        return points[0][1]
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return points[-1][1]


def cpu_voltage_v(cpu_mhz: float) -> float:
    return _interpolate(CPU_VOLTAGE_V, cpu_mhz)


def gpu_voltage_v(gpu_mhz: float) -> float:
    return _interpolate(GPU_VOLTAGE_V, gpu_mhz)


def _level_mhz(levels_mhz: Sequence[float], mhz: float, unit: str) -> float:
    for level in levels_mhz:
        if abs(level - mhz) <= LEVEL_MATCH_MHZ:
            return level
    listed = ", ".join(f"{level:g}" for level in levels_mhz)
    raise ValueError(f"{unit} frequency {mhz:g} MHz is not an AGX Xavier level; use one of {listed}")


def cpu_level_mhz(cpu_mhz: float) -> float:
    """The available CPU level a frequency names (within LEVEL_MATCH_MHZ: 1190 names 1190.4)."""
    return _level_mhz(CPU_LEVELS_MHZ, cpu_mhz, "CPU")


def gpu_level_mhz(gpu_mhz: float) -> float:
    """The available GPU level a frequency names (within LEVEL_MATCH_MHZ: 420 names 420.75)."""
    return _level_mhz(GPU_LEVELS_MHZ, gpu_mhz, "GPU")


@dataclass(frozen=True)
class TaskCost:
    """One activation of a ROS node at CPU_REF_MHZ / GPU_REF_MHZ.

    latency_ms None: the latency is the CPU time plus the GPU time, and the node is serial (its next
    activation waits for the previous one). A given latency_ms spans several activations (pipelined):
    only the CPU time limits the rate.
    """

    cpu_ms: float
    cpu_clock_share: float
    gpu_ms: float = 0.0
    gpu_clock_share: float = 0.0
    latency_ms: float | None = None
    latency_clock_share: float = 0.0
    jitter_sigma: float = 0.05


# AMCL: paper latency table, SP column 40.608 ms, at the TurtleBot3 defaults (3000 particles, 180 beams);
# 4 ms per update is fixed (resampling bookkeeping, tf), the rest scales with particles x beams.
AMCL_FIXED_MS = 4.0
AMCL_PER_PARTICLE_BEAM_MS = (40.608 - AMCL_FIXED_MS) / (3000 * 180)
AMCL_CLOCK_SHARE = 0.8
# Local costmap: paper SP 101.043 ms per update; 30 % memory bound (inflation over the grid).
COSTMAP = TaskCost(cpu_ms=101.043, cpu_clock_share=0.7, jitter_sigma=0.06)
# Local planner (DWA): paper SP latency 565.647 ms (from a new costmap to the local plan, spanning
# several control cycles); each control cycle costs 30 ms of one core (assumed).
PLANNER = TaskCost(
    cpu_ms=30.0, cpu_clock_share=0.8, latency_ms=565.647, latency_clock_share=0.6, jitter_sigma=0.08
)
# YOLOv3: 150 ms on the GPU at 1377 MHz plus 16 ms of CPU pre/post-processing: 6 Hz back to back,
# the paper's top detection rate (36.5 W at 6 Hz).
DETECTOR = TaskCost(cpu_ms=16.0, cpu_clock_share=0.8, gpu_ms=150.0, gpu_clock_share=0.9, jitter_sigma=0.04)
# Jitter widens as the clock drops (the paper: extreme-case delays depend strongly on the frequencies).
JITTER_TAIL_SIGMAS = 3.0


@dataclass(frozen=True)
class TaskSet:
    """What runs on the Jetson: the ROS navigation stack and the detector, with pNav's knobs."""

    amcl_rate_hz: float = 5.0  # one update per LiDAR scan (RPLiDAR at 5 Hz in the paper)
    amcl_particles: int = 3000  # max_particles, pNav range [500, 3000]
    amcl_beams: int = 180  # laser_max_beams of the TurtleBot3 AMCL launch file
    costmap_rate_hz: float = 5.0
    controller_frequency_hz: float = 10.0  # pNav: {10, 20, 30}
    detector_rate_hz: float = 6.0  # 0 stops the detector
    yolo_wait_ms: float = 0.0  # pNav: [0, 200]
    background_cores: float = 2.5  # rest of the system (drivers, tf, ROS master), in cores at 2265.6 MHz

    def __post_init__(self) -> None:
        checks: list[tuple[str, float, float, float]] = [
            ("amcl_rate_hz", self.amcl_rate_hz, 0.0, 100.0),
            ("amcl_particles", self.amcl_particles, 1, 100000),
            ("amcl_beams", self.amcl_beams, 1, 10000),
            ("costmap_rate_hz", self.costmap_rate_hz, 0.0, 100.0),
            ("controller_frequency_hz", self.controller_frequency_hz, 0.0, 100.0),
            ("detector_rate_hz", self.detector_rate_hz, 0.0, 60.0),
            ("yolo_wait_ms", self.yolo_wait_ms, 0.0, 10000.0),
            ("background_cores", self.background_cores, 0.0, float(CPU_CORES)),
        ]
        for name, value, low, high in checks:
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(
                    f"TaskSet.{name} = {value!r} is out of range; use a value in [{low:g}, {high:g}]"
                )


@dataclass(frozen=True)
class TaskLoad:
    rate_hz: float
    latency_ms: float
    worst_latency_ms: float
    jitter_sigma: float
    cpu_cores: float
    gpu_busy: float


@dataclass(frozen=True)
class Load:
    tasks: dict[str, TaskLoad]
    cpu_busy_cores: float  # over all online cores, background included
    core_utilisation: float  # per online core, 0..1
    gpu_utilisation: float  # 0..1
    cpu_stretch: float  # >1 when the CPU demand exceeds the online cores


@dataclass(frozen=True)
class RailCoefficients:
    """The linear constants of the rail model (fitted to the paper's figures, see docs)."""

    gpu_idle_mw: float
    gpu_mw_per_busy_mhz_v2: float
    cpu_leak_mw_per_core_v2: float
    cpu_mw_per_busy_core_mhz_v2: float
    soc_base_mw: float
    soc_jump_mw: float
    soc_mw_per_busy_gpu_mhz: float
    vddrq_base_mw: float
    vddrq_mw_per_busy_gpu_mhz: float
    vddrq_mw_per_core_work: float
    sys5v_base_mw: float
    sys5v_jump_mw: float
    sys5v_mw_per_gpu_mhz: float


# calibration.fit_rail_coefficients() on the figures listed in calibration.py (a test keeps them in step).
XAVIER_RAILS = RailCoefficients(
    gpu_idle_mw=731.4,
    gpu_mw_per_busy_mhz_v2=11.98,
    cpu_leak_mw_per_core_v2=44.95,
    cpu_mw_per_busy_core_mhz_v2=0.8886,
    soc_base_mw=1822.0,
    soc_jump_mw=592.6,
    soc_mw_per_busy_gpu_mhz=2.207,
    vddrq_base_mw=126.8,
    vddrq_mw_per_busy_gpu_mhz=1.159,
    vddrq_mw_per_core_work=348.6,
    sys5v_base_mw=2767.0,
    sys5v_jump_mw=860.6,
    sys5v_mw_per_gpu_mhz=0.7008,
)


def _scaled(ms: float, clock_share: float, ref_mhz: float, mhz: float) -> float:
    return ms * (clock_share * ref_mhz / mhz + 1.0 - clock_share)


def _jitter_sigma(task: TaskCost, cpu_mhz: float, gpu_mhz: float) -> float:
    if task.gpu_ms > task.cpu_ms:
        return task.jitter_sigma * GPU_REF_MHZ / gpu_mhz
    return task.jitter_sigma * CPU_REF_MHZ / cpu_mhz


def worst_case_factor(sigma: float) -> float:
    """The upper bound of the seeded jitter: latency x exp(3 sigma - sigma^2 / 2)."""
    return math.exp(JITTER_TAIL_SIGMAS * sigma - sigma * sigma / 2.0)


def _task_costs(tasks: TaskSet) -> dict[str, tuple[TaskCost, float]]:
    amcl_ms = AMCL_FIXED_MS + AMCL_PER_PARTICLE_BEAM_MS * tasks.amcl_particles * tasks.amcl_beams
    amcl = TaskCost(cpu_ms=amcl_ms, cpu_clock_share=AMCL_CLOCK_SHARE, jitter_sigma=0.05)
    return {
        "amcl": (amcl, tasks.amcl_rate_hz),
        "costmap": (COSTMAP, tasks.costmap_rate_hz),
        "planner": (PLANNER, tasks.controller_frequency_hz),
        "detector": (DETECTOR, tasks.detector_rate_hz),
    }


def _task_load(
    task: TaskCost, rate_hz: float, wait_ms: float, cpu_mhz: float, gpu_mhz: float, stretch: float
) -> TaskLoad:
    cpu_ms = _scaled(task.cpu_ms, task.cpu_clock_share, CPU_REF_MHZ, cpu_mhz) * stretch
    gpu_ms = _scaled(task.gpu_ms, task.gpu_clock_share, GPU_REF_MHZ, gpu_mhz)
    if task.latency_ms is None:
        latency_ms = cpu_ms + gpu_ms
        serial_ms = latency_ms
    else:
        latency_ms = _scaled(task.latency_ms, task.latency_clock_share, CPU_REF_MHZ, cpu_mhz) * stretch
        serial_ms = cpu_ms + gpu_ms
    sigma = _jitter_sigma(task, cpu_mhz, gpu_mhz)
    worst_ms = latency_ms * worst_case_factor(sigma)
    if rate_hz <= 0.0:
        return TaskLoad(0.0, latency_ms, worst_ms, sigma, 0.0, 0.0)
    period_ms = max(1000.0 / rate_hz, serial_ms + wait_ms)
    effective_hz = 1000.0 / period_ms
    return TaskLoad(
        rate_hz=effective_hz,
        latency_ms=latency_ms,
        worst_latency_ms=worst_ms,
        jitter_sigma=sigma,
        cpu_cores=effective_hz * cpu_ms / 1000.0,
        gpu_busy=effective_hz * gpu_ms / 1000.0,
    )


def _mean_online_mhz(core_mhz: Sequence[float | None]) -> tuple[float, int]:
    online = [mhz for mhz in core_mhz if mhz is not None]
    if not online:
        raise ValueError("no CPU core is online; cpu0 cannot go offline")
    return sum(online) / len(online), len(online)


def compute_load(core_mhz: Sequence[float | None], gpu_mhz: float, tasks: TaskSet) -> Load:
    """Task rates, latencies and CPU/GPU utilisation for per-core clocks (None = core offline)."""
    cpu_mhz, online = _mean_online_mhz(core_mhz)
    costs = _task_costs(tasks)
    stretch = 1.0
    for _ in range(2):  # second pass only when the first one overloads the online cores
        loads = {
            name: _task_load(
                cost, rate, tasks.yolo_wait_ms if name == "detector" else 0.0, cpu_mhz, gpu_mhz, stretch
            )
            for name, (cost, rate) in costs.items()
        }
        background = tasks.background_cores * CPU_REF_MHZ / cpu_mhz * stretch
        demand = background + sum(load.cpu_cores for load in loads.values())
        if demand <= online or stretch > 1.0:
            break
        stretch = demand / online
    busy = min(demand, float(online))
    gpu_busy = min(1.0, sum(load.gpu_busy for load in loads.values()))
    return Load(loads, busy, busy / online, gpu_busy, stretch)


def rail_power_mw(
    core_mhz: Sequence[float | None],
    gpu_mhz: float,
    load: Load,
    coefficients: RailCoefficients = XAVIER_RAILS,
) -> dict[str, float]:
    """Power of each tegrastats rail in mW."""
    c = coefficients
    online = [mhz for mhz in core_mhz if mhz is not None]
    jump = 1.0 if max(online) > PERIPHERAL_JUMP_CPU_MHZ else 0.0
    cpu_mw = sum(
        c.cpu_leak_mw_per_core_v2 * cpu_voltage_v(mhz) ** 2
        + c.cpu_mw_per_busy_core_mhz_v2 * load.core_utilisation * mhz * cpu_voltage_v(mhz) ** 2
        for mhz in online
    )
    busy_gpu_mhz = load.gpu_utilisation * gpu_mhz
    # An idle GPU is rail-gated: tegrastats shows GPU 0/0 on an idle Xavier.
    gpu_mw = 0.0
    if load.gpu_utilisation > 0.0:
        gpu_mw = c.gpu_idle_mw + c.gpu_mw_per_busy_mhz_v2 * busy_gpu_mhz * gpu_voltage_v(gpu_mhz) ** 2
    soc_mw = c.soc_base_mw + c.soc_jump_mw * jump + c.soc_mw_per_busy_gpu_mhz * busy_gpu_mhz
    vddrq_mw = c.vddrq_base_mw + c.vddrq_mw_per_busy_gpu_mhz * busy_gpu_mhz
    # DRAM traffic follows the work done (busy cores x clock), not the busy time.
    cpu_mhz = sum(online) / len(online)
    vddrq_mw += c.vddrq_mw_per_core_work * load.cpu_busy_cores * cpu_mhz / CPU_REF_MHZ
    sys5v_mw = c.sys5v_base_mw + c.sys5v_jump_mw * jump + c.sys5v_mw_per_gpu_mhz * gpu_mhz
    return {"GPU": gpu_mw, "CPU": cpu_mw, "SOC": soc_mw, "CV": 0.0, "VDDRQ": vddrq_mw, "SYS5V": sys5v_mw}


@dataclass(frozen=True)
class OperatingPoint:
    """The model at one uniform frequency pair: rails, loads and the collision predictor's delays."""

    cpu_mhz: float
    gpu_mhz: float
    rails_mw: dict[str, float]
    load: Load
    power_w: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "power_w", sum(self.rails_mw.values()) / 1000.0)


def operating_point(
    cpu_mhz: float,
    gpu_mhz: float,
    tasks: TaskSet | None = None,
    coefficients: RailCoefficients = XAVIER_RAILS,
) -> OperatingPoint:
    """All eight cores at cpu_mhz, the GPU at gpu_mhz (both must be Xavier levels)."""
    cpu = cpu_level_mhz(cpu_mhz)
    gpu = gpu_level_mhz(gpu_mhz)
    cores: list[float | None] = [cpu] * CPU_CORES
    load = compute_load(cores, gpu, tasks or TaskSet())
    return OperatingPoint(cpu, gpu, rail_power_mw(cores, gpu, load, coefficients), load)


@dataclass(frozen=True)
class Delays:
    """The collision predictor's delays at one frequency pair (paper Eq. safe time), in ms.

    dt1 = max(SLAM (AMCL, CPU clock), detector (GPU clock)), dt2 = local costmap update (CPU),
    dt3 = local planner (CPU); average and worst case (the upper bound of the jitter).
    """

    cpu_mhz: float
    gpu_mhz: float
    dt1_avg_ms: float
    dt1_worst_ms: float
    dt2_avg_ms: float
    dt2_worst_ms: float
    dt3_avg_ms: float
    dt3_worst_ms: float
    power_w: float

    @property
    def total_avg_ms(self) -> float:
        return self.dt1_avg_ms + self.dt2_avg_ms + self.dt3_avg_ms

    @property
    def total_worst_ms(self) -> float:
        return self.dt1_worst_ms + self.dt2_worst_ms + self.dt3_worst_ms

    def to_json(self) -> dict[str, float]:
        return {
            "cpu_mhz": self.cpu_mhz,
            "gpu_mhz": self.gpu_mhz,
            "dt1_avg_ms": self.dt1_avg_ms,
            "dt1_worst_ms": self.dt1_worst_ms,
            "dt2_avg_ms": self.dt2_avg_ms,
            "dt2_worst_ms": self.dt2_worst_ms,
            "dt3_avg_ms": self.dt3_avg_ms,
            "dt3_worst_ms": self.dt3_worst_ms,
            "power_w": self.power_w,
        }


def delays_at(point: OperatingPoint) -> Delays:
    tasks = point.load.tasks
    amcl, detector = tasks["amcl"], tasks["detector"]
    detector_on = detector.rate_hz > 0.0
    return Delays(
        cpu_mhz=point.cpu_mhz,
        gpu_mhz=point.gpu_mhz,
        dt1_avg_ms=max(amcl.latency_ms, detector.latency_ms if detector_on else 0.0),
        dt1_worst_ms=max(amcl.worst_latency_ms, detector.worst_latency_ms if detector_on else 0.0),
        dt2_avg_ms=tasks["costmap"].latency_ms,
        dt2_worst_ms=tasks["costmap"].worst_latency_ms,
        dt3_avg_ms=tasks["planner"].latency_ms,
        dt3_worst_ms=tasks["planner"].worst_latency_ms,
        power_w=point.power_w,
    )


def delay_table(
    tasks: TaskSet | None = None,
    cpu_levels_mhz: Sequence[float] = PROFILED_CPU_MHZ,
    gpu_levels_mhz: Sequence[float] = PROFILED_GPU_MHZ,
    coefficients: RailCoefficients = XAVIER_RAILS,
) -> list[Delays]:
    """Delays and P_ES over the profiled grid (7 x 6 on the Xavier), CPU-major order."""
    return [
        delays_at(operating_point(cpu, gpu, tasks, coefficients))
        for cpu in cpu_levels_mhz
        for gpu in gpu_levels_mhz
    ]
