"""The virtual Jetson's sysfs tree: laid out as on an AGX Xavier, and what is written there takes effect."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from pnav_sim.jetson import TaskSet, VirtualJetson

CPU_ROOT = Path("sys/devices/system/cpu")
GPU_DIR = Path("sys/devices/17000000.gv11b/devfreq/17000000.gv11b")
IDLE = TaskSet(
    amcl_rate_hz=0.0,
    costmap_rate_hz=0.0,
    controller_frequency_hz=0.0,
    detector_rate_hz=0.0,
    background_cores=0.3,
)


@pytest.fixture
def jetson(tmp_path: Path) -> Iterator[VirtualJetson]:
    with VirtualJetson(seed=3, sysfs_root=tmp_path / "root") as device:
        yield device


def _read(root: Path, relative: Path | str) -> str:
    return (root / relative).read_text(encoding="ascii").strip()


def _write(root: Path, relative: Path | str, value: object) -> None:
    (root / relative).write_text(f"{value}\n", encoding="ascii")


def _steps(device: VirtualJetson, count: int = 5, tasks: TaskSet | None = None) -> None:
    for _ in range(count):
        device.step(0.1, tasks)


def test_tree_is_laid_out_as_on_a_xavier(jetson: VirtualJetson) -> None:
    """GIVEN a fresh virtual Jetson
    WHEN its tree is inspected
    THEN every cpuN/cpufreq links to its cluster's policy, the tables are the Xavier's (kHz, Hz), the default
    governors are schedutil and nvhost_podgov, and /sys/class/devfreq names the GPU."""
    root = jetson.sysfs_root
    for cpu in range(8):
        link = root / CPU_ROOT / f"cpu{cpu}" / "cpufreq"
        assert link.is_symlink()
        assert link.resolve() == (root / CPU_ROOT / "cpufreq" / f"policy{cpu - cpu % 2}").resolve()
        for name in ("scaling_governor", "scaling_min_freq", "scaling_max_freq", "cpuinfo_min_freq"):
            assert (link / name).is_file()
    cpu0 = root / CPU_ROOT / "cpu0" / "cpufreq"
    levels = [int(value) for value in _read(cpu0, "scaling_available_frequencies").split()]
    assert len(levels) == 29 and levels[0] == 115200 and levels[-1] == 2265600
    assert {1190400, 1420800, 1651200, 1881600, 2035200, 2188800, 2265600} <= set(levels)
    assert _read(cpu0, "cpuinfo_max_freq") == "2265600"
    assert _read(cpu0, "scaling_governor") == "schedutil"
    assert _read(cpu0, "affected_cpus") == "0 1"
    gpu_levels = [int(value) for value in _read(root, GPU_DIR / "available_frequencies").split()]
    assert {420750000, 624750000, 828750000, 1032750000, 1198500000, 1377000000} <= set(gpu_levels)
    assert _read(root, GPU_DIR / "governor") == "nvhost_podgov"
    assert (root / "sys/class/devfreq/17000000.gv11b").resolve() == (root / GPU_DIR).resolve()
    assert (root / "sys/devices/17000000.gv11b/load").is_file()
    assert _read(root, CPU_ROOT / "online") == "0-7"
    assert _read(root, "proc/stat").startswith("cpu ")


def test_scaling_max_freq_write_changes_the_cluster_clock_and_power(jetson: VirtualJetson) -> None:
    """GIVEN the default pipeline under schedutil, at the top clock after a few steps
    WHEN scaling_max_freq = 1420800 is written through cpu3's link (cluster 2-3) and through all policies
    THEN cpu2 and cpu3 run at 1420.8 MHz, the others stay at the top, scaling_cur_freq reports it and the
    CPU rail drops once all clusters are capped."""
    root = jetson.sysfs_root
    _steps(jetson)
    assert jetson.core_mhz == (2265.6,) * 8
    top_cpu_mw = jetson.rail_power_mw()["CPU"]
    _write(root, CPU_ROOT / "cpu3/cpufreq/scaling_max_freq", 1420800)
    _steps(jetson, 1)
    assert jetson.core_mhz[2:4] == (1420.8, 1420.8)
    assert jetson.core_mhz[0] == 2265.6 and jetson.core_mhz[7] == 2265.6
    assert _read(root, CPU_ROOT / "cpufreq/policy2/scaling_cur_freq") == "1420800"
    for policy in (0, 4, 6):
        _write(root, CPU_ROOT / f"cpufreq/policy{policy}/scaling_max_freq", 1420800)
    _steps(jetson, 1)
    assert jetson.cpu_mhz == 1420.8
    assert jetson.rail_power_mw()["CPU"] < 0.8 * top_cpu_mw
    assert jetson.mean_task_latency_ms("costmap") > 1.2 * 101.0


def test_devfreq_max_freq_write_changes_the_gpu_clock(jetson: VirtualJetson) -> None:
    """GIVEN YOLOv3 at 6 Hz driving nvhost_podgov to 1377 MHz
    WHEN max_freq = 624750000 is written to the Xavier's devfreq folder
    THEN cur_freq becomes 624750000, the GPU load file reports the busier GPU and the GPU rail drops."""
    root = jetson.sysfs_root
    _steps(jetson, 10)
    assert jetson.gpu_mhz == 1377.0
    fast_gpu_mw = jetson.rail_power_mw()["GPU"]
    _write(root, GPU_DIR / "max_freq", 624750000)
    _steps(jetson, 2)
    assert jetson.gpu_mhz == 624.75
    assert _read(root, GPU_DIR / "cur_freq") == "624750000"
    load_permille = int(_read(root, "sys/devices/17000000.gv11b/load"))
    assert load_permille == round(1000 * jetson.load.gpu_utilisation)
    assert load_permille > 950
    assert jetson.rail_power_mw()["GPU"] < 0.4 * fast_gpu_mw


def test_userspace_governors_take_their_set_speed(jetson: VirtualJetson) -> None:
    """GIVEN the userspace governor on policy0 and on the GPU
    WHEN scaling_setspeed and userspace/set_freq are written
    THEN the clocks follow them (and setspeed shows <unsupported> again after leaving userspace)."""
    root = jetson.sysfs_root
    policy0 = root / CPU_ROOT / "cpufreq/policy0"
    _write(policy0, "scaling_governor", "userspace")
    _steps(jetson, 1)
    _write(policy0, "scaling_setspeed", 1036800)
    _write(root, GPU_DIR / "governor", "userspace")
    _write(root, GPU_DIR / "userspace/set_freq", 318750000)
    _steps(jetson, 1)
    assert jetson.core_mhz[:2] == (1036.8, 1036.8)
    assert jetson.gpu_mhz == 318.75
    _write(policy0, "scaling_governor", "performance")
    _steps(jetson, 1)
    assert jetson.core_mhz[0] == 2265.6
    assert _read(policy0, "scaling_setspeed") == "<unsupported>"


def test_governors_follow_the_load(jetson: VirtualJetson) -> None:
    """GIVEN the default governors
    WHEN the pipeline runs, then the detector drops to 3 Hz, then only a light background load is left
    THEN schedutil holds the CPU at the top under 100 ms costmap bursts, nvhost_podgov lowers the GPU at
    3 Hz, and both fall to low clocks when idle; powersave pins the minimum."""
    _steps(jetson, 10)
    assert jetson.cpu_mhz == 2265.6 and jetson.gpu_mhz == 1377.0
    _steps(jetson, 10, TaskSet(detector_rate_hz=3.0))
    assert 420.0 < jetson.gpu_mhz < 1377.0
    assert jetson.load.gpu_utilisation < 0.8
    _steps(jetson, 30, IDLE)
    assert jetson.cpu_mhz < 700.0
    assert jetson.gpu_mhz == 114.75
    assert jetson.rail_power_mw()["GPU"] == 0.0
    _write(jetson.sysfs_root, CPU_ROOT / "cpufreq/policy0/scaling_governor", "powersave")
    _steps(jetson, 1)
    assert jetson.core_mhz[0] == 115.2


def test_invalid_writes_are_refused_as_the_kernel_would(jetson: VirtualJetson) -> None:
    """GIVEN a running virtual Jetson
    WHEN garbage, an unknown governor, a minimum above the maximum and an out-of-range maximum are written
    THEN the garbage, governor and crossing minimum are refused (file restored, refusal recorded), the
    out-of-range maximum is clamped to cpuinfo_max_freq, and the clocks are unchanged."""
    root = jetson.sysfs_root
    policy4 = root / CPU_ROOT / "cpufreq/policy4"
    _steps(jetson, 3)
    _write(policy4, "scaling_max_freq", "fast please")
    _write(root, GPU_DIR / "governor", "ondemand")
    _steps(jetson, 1)
    assert _read(policy4, "scaling_max_freq") == "2265600"
    assert _read(root, GPU_DIR / "governor") == "nvhost_podgov"
    _write(policy4, "scaling_max_freq", 1190400)
    _steps(jetson, 1)
    _write(policy4, "scaling_min_freq", 1420800)
    _steps(jetson, 1)
    assert _read(policy4, "scaling_min_freq") == "115200"
    assert jetson.core_mhz[4] == 1190.4
    _write(policy4, "scaling_max_freq", 9999999)
    _steps(jetson, 1)
    assert _read(policy4, "scaling_max_freq") == "2265600"
    refused = "\n".join(jetson.sysfs.rejected)
    assert "policy4/scaling_max_freq: 'fast please'" in refused
    assert "governor: 'ondemand'" in refused
    assert "policy4/scaling_min_freq: '1420800' refused (above the maximum 1190400)" in refused
    assert len(jetson.sysfs.rejected) == 3


def test_a_write_caught_half_way_is_read_again_not_refused(jetson: VirtualJetson) -> None:
    """GIVEN another process that has truncated scaling_max_freq and the GPU governor but not yet written
    WHEN the virtual Jetson steps in between, and again after the writes complete
    THEN the empty files change nothing and are not refused, and the completed writes take effect."""
    root = jetson.sysfs_root
    policy6 = root / CPU_ROOT / "cpufreq/policy6"
    _steps(jetson, 3)
    _write(policy6, "scaling_max_freq", "")
    _write(root, GPU_DIR / "governor", "")
    _steps(jetson, 1)
    assert jetson.core_mhz[6] == 2265.6
    assert jetson.sysfs.rejected == []
    _write(policy6, "scaling_max_freq", 1881600)
    _write(root, GPU_DIR / "governor", "powersave")
    _steps(jetson, 1)
    assert jetson.core_mhz[6:] == (1881.6, 1881.6)
    assert jetson.gpu_mhz == 114.75


def test_set_frequencies_writes_sysfs_and_rejects_unknown_levels(jetson: VirtualJetson) -> None:
    """GIVEN the convenience API
    WHEN set_frequencies(1651.2, 828.75) and then a level the Xavier lacks are asked for
    THEN min = max is written in every policy and in devfreq, and the unknown level raises a clear error."""
    root = jetson.sysfs_root
    jetson.set_frequencies(1651.2, 828.75)
    for policy in (0, 2, 4, 6):
        assert _read(root, CPU_ROOT / f"cpufreq/policy{policy}/scaling_min_freq") == "1651200"
        assert _read(root, CPU_ROOT / f"cpufreq/policy{policy}/scaling_max_freq") == "1651200"
    assert _read(root, GPU_DIR / "min_freq") == _read(root, GPU_DIR / "max_freq") == "828750000"
    assert (jetson.cpu_mhz, jetson.gpu_mhz) == (1651.2, 828.75)
    jetson.set_frequencies(2265.6, 1377.0)  # upwards: max must be raised before min
    _steps(jetson, 2)
    assert (jetson.cpu_mhz, jetson.gpu_mhz) == (2265.6, 1377.0)
    assert jetson.sysfs.rejected == []
    with pytest.raises(ValueError, match="1700 MHz is not an AGX Xavier level; use one of"):
        jetson.set_frequencies(1700.0, 828.75)


def test_offline_cores_and_proc_stat(jetson: VirtualJetson) -> None:
    """GIVEN the idle-ish background load
    WHEN cpu6 and cpu7 are taken offline and time passes
    THEN /sys/.../cpu/online says 0-5, /proc/stat lists six cores whose user jiffies match the utilisation,
    and the tegrastats line shows the two cores as off."""
    root = jetson.sysfs_root
    _write(root, CPU_ROOT / "cpu6/online", 0)
    _write(root, CPU_ROOT / "cpu7/online", 0)
    _steps(jetson, 20, IDLE)
    assert _read(root, CPU_ROOT / "online") == "0-5"
    assert jetson.core_mhz[6:] == (None, None)
    lines = _read(root, "proc/stat").splitlines()
    assert [line.split()[0] for line in lines] == ["cpu", "cpu0", "cpu1", "cpu2", "cpu3", "cpu4", "cpu5"]
    user, idle = (int(value) for value in (lines[1].split()[1], lines[1].split()[4]))
    assert user + idle == pytest.approx(200, abs=2)  # 2 s at USER_HZ 100
    assert user / (user + idle) == pytest.approx(jetson.load.core_utilisation, abs=0.05)
    assert "off,off]" in jetson.tegrastats_line()
