"""The virtual Jetson's API: seeded jitter, the collision predictor's delays, profile input, bad input."""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from pathlib import Path

import pytest

from pnav.profile import Profile, ProfileError
from pnav_sim.jetson import PROFILED_CPU_MHZ, PROFILED_GPU_MHZ, TASKS, TaskSet, VirtualJetson


def _run(seed: int, steps: int = 50) -> tuple[list[dict[str, float]], list[str]]:
    latencies: list[dict[str, float]] = []
    lines: list[str] = []
    with VirtualJetson(seed=seed) as device:
        for index in range(steps):
            state = device.step(0.2, TaskSet(detector_rate_hz=3.0 if index > steps // 2 else 6.0))
            latencies.append(state.latencies_ms)
            lines.append(device.tegrastats_line())
    return latencies, lines


def test_same_seed_same_result_other_seed_other_jitter() -> None:
    """GIVEN two virtual Jetsons with seed 5 and one with seed 6, driven through the same 50 steps
    WHEN their latencies and tegrastats lines are recorded
    THEN seed 5 twice gives identical records; seed 6 gives other latencies but the same powers (jitter
    touches latencies only)."""
    first, first_lines = _run(5)
    again, again_lines = _run(5)
    other, other_lines = _run(6)
    assert first == again
    assert first_lines == again_lines
    assert first != other
    assert first_lines == other_lines


def test_jitter_is_bounded_by_the_worst_case_and_centred_on_the_mean() -> None:
    """GIVEN 2000 steps at 1420.8 / 624.75 MHz
    WHEN every task's latency samples are collected
    THEN each sample lies within the worst case of the delay table (and above the mirrored lower bound),
    and their mean is the model's mean within 1 %."""
    samples: dict[str, list[float]] = {task: [] for task in TASKS}
    with VirtualJetson(seed=9) as device:
        device.set_frequencies(1420.8, 624.75)
        for _ in range(2000):
            device.step(0.01)
            for task in TASKS:
                samples[task].append(device.task_latency_ms(task))
        worst = {task: device.load.tasks[task].worst_latency_ms for task in TASKS}
        mean = {task: device.mean_task_latency_ms(task) for task in TASKS}
    for task in TASKS:
        assert max(samples[task]) <= worst[task] + 1e-9
        assert min(samples[task]) >= mean[task] * mean[task] / worst[task] * 0.95
        assert statistics.fmean(samples[task]) == pytest.approx(mean[task], rel=0.01)
        assert statistics.pstdev(samples[task]) > 0.02 * mean[task]


def test_delay_table_covers_the_grid_for_the_collision_predictor() -> None:
    """GIVEN the virtual Jetson's delay table for the default tasks
    WHEN it is inspected
    THEN it has the 7 x 6 pairs; dt1 = max(AMCL, detector); dt1 falls with the GPU clock and dt2, dt3 with
    the CPU clock only; worst >= average everywhere; and P_ES is cheapest at the lowest pair."""
    with VirtualJetson(seed=1) as device:
        table = device.delay_table()
        at_pair = {(row.cpu_mhz, row.gpu_mhz): row for row in table}
        device.set_frequencies(1881.6, 828.75)
        device.step(0.1)
        current = device.delays()
        amcl = device.mean_task_latency_ms("amcl")
        detector = device.mean_task_latency_ms("detector")
    assert len(table) == 42
    assert set(at_pair) == {(cpu, gpu) for cpu in PROFILED_CPU_MHZ for gpu in PROFILED_GPU_MHZ}
    assert current.dt1_avg_ms == pytest.approx(max(amcl, detector))
    assert current.dt1_avg_ms == pytest.approx(at_pair[(1881.6, 828.75)].dt1_avg_ms)
    for row in table:
        assert row.dt1_worst_ms >= row.dt1_avg_ms
        assert row.dt2_worst_ms > row.dt2_avg_ms
        assert row.dt3_worst_ms > row.dt3_avg_ms
    for cpu in PROFILED_CPU_MHZ:
        dt1 = [at_pair[(cpu, gpu)].dt1_avg_ms for gpu in PROFILED_GPU_MHZ]
        assert dt1 == sorted(dt1, reverse=True)
        assert len({round(at_pair[(cpu, gpu)].dt2_avg_ms, 9) for gpu in PROFILED_GPU_MHZ}) == 1
    for gpu in PROFILED_GPU_MHZ:
        dt2 = [at_pair[(cpu, gpu)].dt2_avg_ms for cpu in PROFILED_CPU_MHZ]
        dt3 = [at_pair[(cpu, gpu)].dt3_avg_ms for cpu in PROFILED_CPU_MHZ]
        assert dt2 == sorted(dt2, reverse=True) and dt3 == sorted(dt3, reverse=True)
    cheapest = min(table, key=lambda row: row.power_w)
    assert (cheapest.cpu_mhz, cheapest.gpu_mhz) == (PROFILED_CPU_MHZ[0], PROFILED_GPU_MHZ[0])
    low_spread = at_pair[(1190.4, 420.75)].dt2_worst_ms / at_pair[(1190.4, 420.75)].dt2_avg_ms
    top_spread = at_pair[(2265.6, 1377.0)].dt2_worst_ms / at_pair[(2265.6, 1377.0)].dt2_avg_ms
    assert low_spread > top_spread  # extreme cases widen as the clock drops


def test_state_serialises_to_json() -> None:
    """GIVEN one step of the default pipeline
    WHEN its state is turned into JSON and back
    THEN the rails, clocks and task rates survive unchanged."""
    with VirtualJetson(seed=4) as device:
        state = device.step(0.1)
    decoded = json.loads(json.dumps(state.to_json()))
    assert decoded["rails_mw"] == state.rails_mw
    assert decoded["core_mhz"] == list(state.core_mhz)
    assert decoded["power_w"] == pytest.approx(sum(state.rails_mw.values()) / 1000.0)
    assert decoded["task_rates_hz"]["amcl"] == pytest.approx(5.0)


def test_pnav_knobs_move_power_and_delays() -> None:
    """GIVEN the top clocks
    WHEN pNav's power-saving knobs are applied (yolo_wait 200 ms, 500 particles)
    THEN the detector runs slower, the GPU rail and the total fall, and AMCL gets faster."""
    with VirtualJetson(seed=1) as device:
        device.set_frequencies(2265.6, 1377.0)
        base = device.step(0.1)
        saving = device.step(0.1, TaskSet(yolo_wait_ms=200.0, amcl_particles=500))
    assert saving.load.tasks["detector"].rate_hz < 0.6 * base.load.tasks["detector"].rate_hz
    assert saving.rails_mw["GPU"] < 0.7 * base.rails_mw["GPU"]
    assert saving.power_w < base.power_w - 3.0
    assert saving.load.tasks["amcl"].latency_ms < base.load.tasks["amcl"].latency_ms


def test_overload_stretches_the_cpu_tasks() -> None:
    """GIVEN the pipeline at the lowest profiled CPU clock with a heavy background load
    WHEN the demand exceeds the eight cores
    THEN the CPU is saturated and the CPU tasks' latencies stretch beyond their unloaded values."""
    light = TaskSet(background_cores=1.0)
    heavy = TaskSet(background_cores=4.0)
    with VirtualJetson(seed=1) as device:
        device.set_frequencies(1190.4, 828.75)
        unloaded = device.step(0.1, light)
        loaded = device.step(0.1, heavy)
    assert loaded.load.cpu_stretch > 1.0
    assert loaded.load.core_utilisation == pytest.approx(1.0)
    assert loaded.load.tasks["costmap"].latency_ms > unloaded.load.tasks["costmap"].latency_ms


def test_profile_jetson_table_configures_the_device(profile_with: Callable[..., Profile]) -> None:
    """GIVEN the shipped Donkey profile with a 3-level GPU table and a lighter background load
    WHEN the virtual Jetson is built from its [jetson] table
    THEN the delay table spans 7 x 3 pairs and the background load is the profile's."""
    profile = profile_with("donkey", jetson={"gpu_freqs_mhz": [420, 828, 1377], "background_load_cores": 1.0})
    with VirtualJetson(profile.section("jetson"), seed=1) as device:
        assert device.config.gpu_levels_mhz == (420.75, 828.75, 1377.0)
        assert device.tasks.background_cores == 1.0
        assert len(device.delay_table()) == 21


@pytest.mark.parametrize(
    ("table", "message"),
    [
        (
            {"cpu_freqs_mhz": [1190.4, 1700]},
            r"jetson.cpu_freqs_mhz\[1\] = 1700; CPU frequency 1700 MHz is not",
        ),
        ({"gpu_freqs_mhz": [828.75, 420.75]}, "jetson.gpu_freqs_mhz is not ascending; sort the levels"),
        ({"model": "orin"}, 'jetson.model = "orin" is not allowed; use one of agx_xavier'),
        (
            {"background_load_core": 1.0},
            "jetson.background_load_core is not a known key; use only background",
        ),
        (
            {"background_load_cores": 9.0},
            r"background_load_cores = 9 is out of range; use a value in \[0, 8\]",
        ),
    ],
)
def test_bad_jetson_table_gives_a_one_line_error(
    profile_with: Callable[..., Profile], table: dict[str, object], message: str
) -> None:
    """GIVEN a [jetson] table with one bad key
    WHEN the virtual Jetson reads it
    THEN a ProfileError names the file, the key and the fix."""
    profile = profile_with("turtlebot_waffle", jetson=table)
    with pytest.raises(ProfileError, match=message) as caught:
        VirtualJetson(profile.section("jetson"))
    assert "turtlebot_waffle.toml" in str(caught.value)
    assert "\n" not in str(caught.value)


def test_bad_api_input_is_refused(tmp_path: Path) -> None:
    """GIVEN the API
    WHEN a negative step, an unknown task or an out-of-range TaskSet value is given
    THEN a ValueError or KeyError says what is allowed; and a caller-owned sysfs root survives close()."""
    root = tmp_path / "jetson"
    with VirtualJetson(sysfs_root=root) as device:
        with pytest.raises(ValueError, match="must be a finite number >= 0"):
            device.step(-0.1)
        with pytest.raises(KeyError, match="use one of amcl, costmap, planner, detector"):
            device.task_latency_ms("slam")
    with pytest.raises(ValueError, match=r"yolo_wait_ms = -5.0 is out of range; use a value in \[0, 10000\]"):
        TaskSet(yolo_wait_ms=-5.0)
    assert (root / "sys/devices/system/cpu/cpufreq/policy0/scaling_governor").is_file()
    owned = VirtualJetson()
    owned_root = owned.sysfs_root
    owned.close()
    assert not owned_root.exists()
