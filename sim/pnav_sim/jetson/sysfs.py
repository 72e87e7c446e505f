"""A simulated AGX Xavier sysfs tree: cpufreq, GPU devfreq, CPU hotplug and /proc/stat.

Laid out under a root folder exactly as on the robot, so a DVFS backend opened on `root` runs
unchanged:
  sys/devices/system/cpu/cpufreq/policy{0,2,4,6}/  (one policy per 2-core Carmel cluster; kHz)
  sys/devices/system/cpu/cpuN/cpufreq -> ../cpufreq/policyP, cpuN/online (N >= 1)
  sys/devices/17000000.gv11b/devfreq/17000000.gv11b/  (available_frequencies, min_freq, max_freq,
      cur_freq, target_freq, governor, available_governors, userspace/set_freq; Hz)
  sys/devices/17000000.gv11b/load  (GPU busy, 0..1000), sys/class/devfreq/17000000.gv11b -> devfreq dir
  proc/stat  (per-CPU user/idle jiffies at USER_HZ 100, for utilisation-aware governors)

Regular files accept any write, so the checks a kernel makes at write time are made when the
virtual Jetson reads the tree back: a value that is not a number, an unknown governor, or a limit
that crosses the other limit is refused as the kernel would (EINVAL), the file is restored to the
value in force and the refusal is recorded in `rejected`. An empty file is a write caught half-way
(another process between truncate and write): it is read again at the next step, not refused.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pnav_sim.jetson.model import CPU_AVAILABLE_KHZ, CPU_CLUSTERS, CPU_CORES, GPU_AVAILABLE_HZ

CPU_GOVERNORS: tuple[str, ...] = ("userspace", "powersave", "performance", "schedutil")
GPU_GOVERNORS: tuple[str, ...] = ("userspace", "performance", "powersave", "nvhost_podgov")
CPU_DEFAULT_GOVERNOR = "schedutil"
GPU_DEFAULT_GOVERNOR = "nvhost_podgov"
GPU_DEVICE = "17000000.gv11b"
USER_HZ = 100


@dataclass(frozen=True)
class PolicySettings:
    """What user space asked of one cpufreq policy (kHz)."""

    governor: str
    min_khz: int
    max_khz: int
    setspeed_khz: int | None


@dataclass(frozen=True)
class GpuSettings:
    """What user space asked of the GPU devfreq device (Hz)."""

    governor: str
    min_hz: int
    max_hz: int
    set_freq_hz: int | None


def _read(path: Path) -> str:
    """The file's text (os-level: a step reads some 20 files, pathlib would triple the cost)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        return os.read(fd, 65536).decode("ascii", errors="replace").strip()
    finally:
        os.close(fd)


def policy_of(cpu: int) -> int:
    for cluster in CPU_CLUSTERS:
        if cpu in cluster:
            return cluster[0]
    raise ValueError(f"cpu{cpu} does not exist on an AGX Xavier (cpu0..cpu{CPU_CORES - 1})")


def _cpu_list(cpus: Sequence[int]) -> str:
    return " ".join(str(cpu) for cpu in cpus)


def _ranges(cpus: Sequence[int]) -> str:
    """The kernel's cpu list format: 0-3,5."""
    parts: list[str] = []
    start = previous = None
    for cpu in sorted(cpus):
        if start is None:
            start = previous = cpu
        elif previous is not None and cpu == previous + 1:
            previous = cpu
        else:
            parts.append(f"{start}" if start == previous else f"{start}-{previous}")
            start = previous = cpu
    if start is not None:
        parts.append(f"{start}" if start == previous else f"{start}-{previous}")
    return ",".join(parts)


_POLICY_FILES = (
    "scaling_governor",
    "scaling_min_freq",
    "scaling_max_freq",
    "scaling_setspeed",
    "scaling_cur_freq",
    "cpuinfo_cur_freq",
)
_GPU_FILES = ("governor", "min_freq", "max_freq", "cur_freq", "target_freq", "userspace/set_freq")


class SysfsTree:
    """Creates the files at boot values and mediates every read-back and publication."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.cpu_root = self.root / "sys" / "devices" / "system" / "cpu"
        self.gpu_device_dir = self.root / "sys" / "devices" / GPU_DEVICE
        self.gpu_dir = self.gpu_device_dir / "devfreq" / GPU_DEVICE
        self.proc_stat = self.root / "proc" / "stat"
        self.rejected: list[str] = []
        self._policies = {
            cluster[0]: PolicySettings(
                CPU_DEFAULT_GOVERNOR, CPU_AVAILABLE_KHZ[0], CPU_AVAILABLE_KHZ[-1], None
            )
            for cluster in CPU_CLUSTERS
        }
        self._gpu = GpuSettings(GPU_DEFAULT_GOVERNOR, GPU_AVAILABLE_HZ[0], GPU_AVAILABLE_HZ[-1], None)
        self._online = [True] * CPU_CORES
        self._user_jiffies = [0.0] * CPU_CORES
        self._idle_jiffies = [0.0] * CPU_CORES
        self._published: dict[Path, tuple[int, bytes]] = {}  # held descriptor and last text written
        self._policy_files = {
            policy: {name: self.policy_dir(policy) / name for name in _POLICY_FILES}
            for policy in self._policies
        }
        self._online_files = [self.cpu_root / f"cpu{cpu}" / "online" for cpu in range(CPU_CORES)]
        self._gpu_files = {name: self.gpu_dir / name for name in _GPU_FILES}
        self._gpu_load_file = self.gpu_device_dir / "load"
        self._create()

    # -- paths -------------------------------------------------------------------------------------
    def policy_dir(self, policy: int) -> Path:
        return self.cpu_root / "cpufreq" / f"policy{policy}"

    def cpufreq_dir(self, cpu: int) -> Path:
        """cpuN/cpufreq, a symlink to the cluster's policy folder as on the robot."""
        return self.cpu_root / f"cpu{cpu}" / "cpufreq"

    # -- creation ----------------------------------------------------------------------------------
    def _write(self, path: Path, value: object) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(f"{value}\n", encoding="ascii")
        self._forget(path)

    def _forget(self, path: Path) -> None:
        held = self._published.pop(path, None)
        if held is not None:
            os.close(held[0])

    def _publish(self, path: Path, value: object) -> None:
        """Write a reported value: only when it changed, through a held descriptor (an O_TRUNC open costs
        about 0.1 ms on ext4, a pwrite a few microseconds)."""
        data = f"{value}\n".encode("ascii")
        held = self._published.get(path)
        if held is None:
            held = (os.open(path, os.O_WRONLY | os.O_CREAT, 0o644), b"")
        elif held[1] == data:
            return
        os.ftruncate(held[0], 0)
        os.pwrite(held[0], data, 0)
        self._published[path] = (held[0], data)

    def close(self) -> None:
        for path in list(self._published):
            self._forget(path)

    def _create(self) -> None:
        khz_list = " ".join(str(khz) for khz in CPU_AVAILABLE_KHZ)
        for cluster in CPU_CLUSTERS:
            policy = cluster[0]
            folder = self.policy_dir(policy)
            settings = self._policies[policy]
            files: dict[str, object] = {
                "affected_cpus": _cpu_list(cluster),
                "related_cpus": _cpu_list(cluster),
                "cpuinfo_min_freq": CPU_AVAILABLE_KHZ[0],
                "cpuinfo_max_freq": CPU_AVAILABLE_KHZ[-1],
                "cpuinfo_cur_freq": CPU_AVAILABLE_KHZ[-1],
                "cpuinfo_transition_latency": 500000,
                "scaling_available_frequencies": khz_list,
                "scaling_available_governors": " ".join(CPU_GOVERNORS),
                "scaling_cur_freq": CPU_AVAILABLE_KHZ[-1],
                "scaling_driver": "tegra194",
                "scaling_governor": settings.governor,
                "scaling_max_freq": settings.max_khz,
                "scaling_min_freq": settings.min_khz,
                "scaling_setspeed": "<unsupported>",
            }
            for name, value in files.items():
                self._write(folder / name, value)
            for cpu in cluster:
                link = self.cpufreq_dir(cpu)
                link.parent.mkdir(parents=True, exist_ok=True)
                if not link.is_symlink():
                    link.symlink_to(Path("..") / "cpufreq" / f"policy{policy}")
                if cpu > 0:
                    self._write(self.cpu_root / f"cpu{cpu}" / "online", 1)
        everything = _ranges(range(CPU_CORES))
        for name in ("online", "possible", "present"):
            self._write(self.cpu_root / name, everything)
        gpu_files: dict[str, object] = {
            "available_frequencies": " ".join(str(hz) for hz in GPU_AVAILABLE_HZ),
            "available_governors": " ".join(GPU_GOVERNORS),
            "governor": self._gpu.governor,
            "min_freq": self._gpu.min_hz,
            "max_freq": self._gpu.max_hz,
            "cur_freq": GPU_AVAILABLE_HZ[0],
            "target_freq": GPU_AVAILABLE_HZ[0],
            "polling_interval": 25,
            "userspace/set_freq": "0",
        }
        for name, value in gpu_files.items():
            self._write(self.gpu_dir / name, value)
        self._write(self.gpu_device_dir / "load", 0)
        device_link = self.gpu_dir / "device"
        if not device_link.is_symlink():
            device_link.symlink_to(Path("..") / "..")
        class_link = self.root / "sys" / "class" / "devfreq" / GPU_DEVICE
        class_link.parent.mkdir(parents=True, exist_ok=True)
        if not class_link.is_symlink():
            class_link.symlink_to(Path(os.path.relpath(self.gpu_dir, class_link.parent)))
        self._write_proc_stat()

    # -- read-back ---------------------------------------------------------------------------------
    def _reject(self, path: Path, text: str, why: str, restore: object) -> None:
        self.rejected.append(f"{path.relative_to(self.root)}: {text!r} refused ({why})")
        self._write(path, restore)

    def _read_int(self, path: Path, current: int, low: int, high: int) -> int:
        text = _read(path)
        if not text:  # a writer between its truncate and its write (a kernel file is never empty)
            return current
        try:
            value = int(text)
        except ValueError:
            self._reject(path, text, "not a whole number", current)
            return current
        clamped = min(max(value, low), high)
        if clamped != value:
            self._write(path, clamped)  # the kernel clamps a limit to cpuinfo_min/max (devfreq: OPP range)
        return clamped

    def _read_governor(self, path: Path, current: str, allowed: Sequence[str]) -> str:
        text = _read(path)
        if not text:
            return current
        if text not in allowed:
            self._reject(path, text, f"governor not one of {' '.join(allowed)}", current)
            return current
        return text

    def _read_limits(
        self, min_path: Path, max_path: Path, current: tuple[int, int], low: int, high: int
    ) -> tuple[int, int]:
        new_min = self._read_int(min_path, current[0], low, high)
        new_max = self._read_int(max_path, current[1], low, high)
        if new_min <= new_max:
            return new_min, new_max
        # The write that crossed the other limit is the one refused (both: both refused).
        if new_min != current[0]:
            self._reject(min_path, str(new_min), f"above the maximum {new_max}", current[0])
            new_min = current[0]
        if new_min > new_max and new_max != current[1]:
            self._reject(max_path, str(new_max), f"below the minimum {new_min}", current[1])
            new_max = current[1]
        return new_min, new_max

    def read_policy(self, policy: int) -> PolicySettings:
        files = self._policy_files[policy]
        old = self._policies[policy]
        governor = self._read_governor(files["scaling_governor"], old.governor, CPU_GOVERNORS)
        low, high = CPU_AVAILABLE_KHZ[0], CPU_AVAILABLE_KHZ[-1]
        min_khz, max_khz = self._read_limits(
            files["scaling_min_freq"], files["scaling_max_freq"], (old.min_khz, old.max_khz), low, high
        )
        setspeed: int | None = None
        setspeed_path = files["scaling_setspeed"]
        if governor == "userspace":
            if old.governor != "userspace":
                # Entering userspace: the kernel shows the current frequency as the set speed.
                self._write(setspeed_path, self.read_cur_khz(policy))
            setspeed = self._read_int(setspeed_path, old.setspeed_khz or self.read_cur_khz(policy), low, high)
        elif old.governor == "userspace":
            self._write(setspeed_path, "<unsupported>")
        settings = PolicySettings(governor, min_khz, max_khz, setspeed)
        self._policies[policy] = settings
        return settings

    def read_cur_khz(self, policy: int) -> int:
        return int(_read(self._policy_files[policy]["scaling_cur_freq"]))

    def read_gpu(self) -> GpuSettings:
        old = self._gpu
        files = self._gpu_files
        governor = self._read_governor(files["governor"], old.governor, GPU_GOVERNORS)
        low, high = GPU_AVAILABLE_HZ[0], GPU_AVAILABLE_HZ[-1]
        min_hz, max_hz = self._read_limits(
            files["min_freq"], files["max_freq"], (old.min_hz, old.max_hz), low, high
        )
        set_freq: int | None = None
        if governor == "userspace":
            path = files["userspace/set_freq"]
            current = old.set_freq_hz or int(_read(files["cur_freq"]))
            text = _read(path)
            set_freq = current if text == "0" else self._read_int(path, current, low, high)
        self._gpu = GpuSettings(governor, min_hz, max_hz, set_freq)
        return self._gpu

    def read_online(self) -> list[bool]:
        online = [True]
        for cpu in range(1, CPU_CORES):
            path = self._online_files[cpu]
            text = _read(path)
            if text not in ("0", "1"):
                self._reject(path, text, "write 0 or 1", int(self._online[cpu]))
                online.append(self._online[cpu])
            else:
                online.append(text == "1")
        if online != self._online:
            self._write(self.cpu_root / "online", _ranges([cpu for cpu in range(CPU_CORES) if online[cpu]]))
        self._online = online
        return online

    def policies(self) -> dict[int, PolicySettings]:
        return dict(self._policies)

    # -- publication -------------------------------------------------------------------------------
    def publish(
        self,
        policy_khz: dict[int, int],
        gpu_hz: int,
        gpu_busy: float,
        core_busy: Sequence[float],
        dt_s: float,
    ) -> None:
        """Write what the hardware would report after dt_s at these clocks and this load."""
        for policy, khz in policy_khz.items():
            files = self._policy_files[policy]
            self._publish(files["scaling_cur_freq"], khz)
            self._publish(files["cpuinfo_cur_freq"], khz)
        self._publish(self._gpu_files["cur_freq"], gpu_hz)
        self._publish(self._gpu_files["target_freq"], gpu_hz)
        self._publish(self._gpu_load_file, round(1000 * min(max(gpu_busy, 0.0), 1.0)))
        for cpu in range(CPU_CORES):
            if self._online[cpu]:
                busy = min(max(core_busy[cpu], 0.0), 1.0)
                self._user_jiffies[cpu] += busy * dt_s * USER_HZ
                self._idle_jiffies[cpu] += (1.0 - busy) * dt_s * USER_HZ
        self._write_proc_stat()

    def _write_proc_stat(self) -> None:
        def line(name: str, user: float, idle: float) -> str:
            return f"{name} {int(user)} 0 0 {int(idle)} 0 0 0 0 0 0"

        lines = [line("cpu", sum(self._user_jiffies), sum(self._idle_jiffies))]
        lines += [
            line(f"cpu{cpu}", self._user_jiffies[cpu], self._idle_jiffies[cpu])
            for cpu in range(CPU_CORES)
            if self._online[cpu]
        ]
        self.proc_stat.parent.mkdir(parents=True, exist_ok=True)
        self._publish(self.proc_stat, "\n".join(lines))

    def pin_frequencies(self, cpu_khz: int, gpu_hz: int) -> None:
        """What a DVFS backend does to hold a level: min = max = level, in the order the kernel accepts."""
        for files in self._policy_files.values():
            self._pin(files["scaling_min_freq"], files["scaling_max_freq"], cpu_khz)
        self._pin(self._gpu_files["min_freq"], self._gpu_files["max_freq"], gpu_hz)

    def _pin(self, min_path: Path, max_path: Path, value: int) -> None:
        current_max = int(_read(max_path))
        if value > current_max:
            self._write(max_path, value)
            self._write(min_path, value)
        else:
            self._write(min_path, value)
            self._write(max_path, value)
