"""Properties of the rail and latency model over the whole Xavier tables and any task mix."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from pnav_sim.jetson import RAILS, TaskSet, operating_point
from pnav_sim.jetson.model import CPU_AVAILABLE_KHZ, GPU_AVAILABLE_HZ

CPU_LEVELS_MHZ = [khz / 1000.0 for khz in CPU_AVAILABLE_KHZ]
GPU_LEVELS_MHZ = [hz / 1e6 for hz in GPU_AVAILABLE_HZ]

task_sets = st.builds(
    TaskSet,
    amcl_rate_hz=st.sampled_from([0.0, 5.0, 10.0, 20.0]),
    amcl_particles=st.integers(500, 3000),
    amcl_beams=st.integers(30, 360),
    costmap_rate_hz=st.sampled_from([0.0, 2.0, 5.0, 10.0]),
    controller_frequency_hz=st.sampled_from([0.0, 10.0, 20.0, 30.0]),
    detector_rate_hz=st.floats(0.0, 30.0),
    yolo_wait_ms=st.floats(0.0, 200.0),
    background_cores=st.floats(0.0, 6.0),
)


@settings(max_examples=40)
@given(
    tasks=task_sets,
    cpu_index=st.integers(0, len(CPU_LEVELS_MHZ) - 2),
    gpu_mhz=st.sampled_from(GPU_LEVELS_MHZ),
)
def test_power_never_falls_when_the_cpu_clock_rises(tasks: TaskSet, cpu_index: int, gpu_mhz: float) -> None:
    """GIVEN any task mix and GPU level
    WHEN the CPU clock rises by one table step
    THEN every rail is finite and non-negative, P_ES does not fall and no CPU task gets slower."""
    low = operating_point(CPU_LEVELS_MHZ[cpu_index], gpu_mhz, tasks)
    high = operating_point(CPU_LEVELS_MHZ[cpu_index + 1], gpu_mhz, tasks)
    for point in (low, high):
        assert all(math.isfinite(point.rails_mw[rail]) and point.rails_mw[rail] >= 0.0 for rail in RAILS)
    assert high.power_w >= low.power_w - 1e-9
    for task in ("amcl", "costmap", "planner"):
        assert high.load.tasks[task].latency_ms <= low.load.tasks[task].latency_ms + 1e-9


@settings(max_examples=40)
@given(
    tasks=task_sets,
    gpu_index=st.integers(0, len(GPU_LEVELS_MHZ) - 2),
    cpu_mhz=st.sampled_from(CPU_LEVELS_MHZ),
)
def test_power_never_falls_when_the_gpu_clock_rises(tasks: TaskSet, gpu_index: int, cpu_mhz: float) -> None:
    """GIVEN any task mix and CPU level
    WHEN the GPU clock rises by one table step
    THEN P_ES does not fall, the detector gets no slower and the GPU is never more than fully busy."""
    low = operating_point(cpu_mhz, GPU_LEVELS_MHZ[gpu_index], tasks)
    high = operating_point(cpu_mhz, GPU_LEVELS_MHZ[gpu_index + 1], tasks)
    assert high.power_w >= low.power_w - 1e-9
    assert high.load.tasks["detector"].latency_ms <= low.load.tasks["detector"].latency_ms + 1e-9
    assert 0.0 <= high.load.gpu_utilisation <= 1.0 and 0.0 <= low.load.core_utilisation <= 1.0
