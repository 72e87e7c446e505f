"""Runs `tegrastats --interval N` and parses its lines as they come (a daemon thread reads the pipe).

A reading is stale when tegrastats has exited (it will never print again) or when no line arrived for
STALE_INTERVALS intervals (it hangs): the source then still returns its last reading, marked stale, so a
consumer never mistakes old rails for the present ones.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import threading
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from pnav.clock import Clock, MonotonicClock
from pnav.errors import PnavError
from pnav.jetson.power import JetsonPower
from pnav.jetson.tegrastats import ParseCounters, TegrastatsSample, iter_parsed

# JetPack installs tegrastats in /usr/bin; some older L4T releases left it in the home folder.
TEGRASTATS_CANDIDATES = ("tegrastats", "/usr/bin/tegrastats", "/home/nvidia/tegrastats")
DEFAULT_INTERVAL_MS = 500
# A reading older than this many sampling intervals (and at least STALE_MIN_S) is stale.
STALE_INTERVALS = 3
STALE_MIN_S = 1.0
# New samples a source keeps for take_samples() before dropping the oldest (a consumer that stopped).
PENDING_SAMPLES = 256


def stale_limit_s(interval_ms: int) -> float:
    """The age after which the newest tegrastats sample no longer describes the Jetson."""
    return max(STALE_MIN_S, STALE_INTERVALS * interval_ms / 1000.0)


def age_stale_reason(age_s: float | None, interval_ms: int) -> str | None:
    """Why a sample of this age is stale, or None while it is fresh (or there is none yet)."""
    limit_s = stale_limit_s(interval_ms)
    if age_s is not None and age_s > limit_s:
        return f"no tegrastats line for {age_s:.1f} s (limit {limit_s:.1f} s)"
    return None


@dataclass(frozen=True)
class TimedSample:
    """A parsed tegrastats line and when it arrived (seconds on the reader's clock)."""

    stamp_s: float
    sample: TegrastatsSample


@dataclass(frozen=True)
class JetsonClocks:
    """The clocks and loads one tegrastats line tells: per CPU core (None: offline) and the GPU's
    (NaN when the line has none). Loads are 0..1."""

    cpu_core_mhz: tuple[float | None, ...]
    cpu_load: tuple[float | None, ...]
    gpu_mhz: float
    gpu_load: float


def power_from_sample(
    sample: TegrastatsSample, source: str = "tegrastats", stale: bool = False
) -> JetsonPower:
    """The rails of one tegrastats line (current and average mW)."""
    return JetsonPower(
        source=source,
        rails_mw={name: rail.current_mw for name, rail in sample.rails.items()},
        average_mw={name: rail.average_mw for name, rail in sample.rails.items()},
        stale=stale,
    )


def clocks_from_sample(sample: TegrastatsSample) -> JetsonClocks:
    """The CPU cores' and the GPU's (GR3D) clocks and loads of one tegrastats line."""
    cores = tuple(core.freq_mhz if core.online else None for core in sample.cpu_cores)
    loads = tuple(
        None if core.load_pct is None or not core.online else core.load_pct / 100.0
        for core in sample.cpu_cores
    )
    gpu = sample.gpu
    gpu_mhz = (
        math.nan if gpu is None or not gpu.freqs_mhz or gpu.freqs_mhz[0] is None else float(gpu.freqs_mhz[0])
    )
    gpu_load = math.nan if gpu is None or gpu.load_pct is None else gpu.load_pct / 100.0
    return JetsonClocks(cores, loads, gpu_mhz, gpu_load)


def find_tegrastats() -> str | None:
    for candidate in TEGRASTATS_CANDIDATES:
        found = shutil.which(candidate)
        if found is not None:
            return found
    return None


def tegrastats_available() -> bool:
    return find_tegrastats() is not None


def start_tegrastats(
    interval_ms: int = DEFAULT_INTERVAL_MS, executable: str | Path | None = None
) -> subprocess.Popen[str]:
    """`tegrastats --interval N` with its output on a text pipe; PnavError if it cannot run."""
    if not 1 <= interval_ms <= 3_600_000:
        raise PnavError(f"tegrastats interval {interval_ms} ms is out of range", "use 1..3600000 ms")
    found = str(executable) if executable is not None else find_tegrastats()
    if found is None or not Path(found).exists():
        raise PnavError(
            "tegrastats was not found", "run on a Jetson with JetPack installed, or use the ina3221 source"
        )
    try:
        return subprocess.Popen(
            [found, "--interval", str(interval_ms)],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
    except OSError as error:
        raise PnavError(f"cannot start {found} ({error.strerror})", "check that it is executable") from error


def stop_tegrastats(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=2.0)
    if process.stdout is not None:
        process.stdout.close()


def iter_tegrastats_lines(
    interval_ms: int = DEFAULT_INTERVAL_MS, executable: str | Path | None = None
) -> Iterator[str]:
    """The live lines of tegrastats; the process is stopped when the iteration ends."""
    process = start_tegrastats(interval_ms, executable)
    try:
        assert process.stdout is not None
        yield from process.stdout
    finally:
        stop_tegrastats(process)


class TegrastatsReader:
    """Starts tegrastats and keeps the newest sample; malformed lines are counted and skipped."""

    def __init__(
        self,
        interval_ms: int = DEFAULT_INTERVAL_MS,
        executable: str | Path | None = None,
        on_sample: Callable[[TegrastatsSample], None] | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.counters = ParseCounters()
        self.interval_ms = interval_ms
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._on_sample = on_sample
        self._latest: TegrastatsSample | None = None
        self._latest_at_s = 0.0
        self._lock = threading.Lock()
        self._new_sample = threading.Condition(self._lock)
        self._process = start_tegrastats(interval_ms, executable)
        self._thread = threading.Thread(target=self._pump, name="tegrastats", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        assert self._process.stdout is not None
        for _, result in iter_parsed(self._process.stdout, self.counters):
            if not isinstance(result, TegrastatsSample):
                continue
            with self._lock:
                self._latest = result
                self._latest_at_s = self.clock.now_s()
                self._new_sample.notify_all()
            if self._on_sample is not None:
                self._on_sample(result)

    def latest(self) -> TegrastatsSample | None:
        with self._lock:
            return self._latest

    def latest_age_s(self) -> float | None:
        """Seconds since the newest sample arrived (on the reader's clock), None before the first."""
        with self._lock:
            return None if self._latest is None else self.clock.now_s() - self._latest_at_s

    def stale_reason(self) -> str | None:
        """Why the newest sample no longer describes the Jetson, or None while it does."""
        code = self._process.poll()
        if code is not None:
            return f"tegrastats exited with code {code}"
        return age_stale_reason(self.latest_age_s(), self.interval_ms)

    def wait_for_samples(self, count: int, timeout_s: float) -> bool:
        """Block until `count` samples were parsed in all (or the timeout passes)."""
        with self._lock:
            return self._new_sample.wait_for(lambda: self.counters.parsed >= count, timeout=timeout_s)

    @property
    def running(self) -> bool:
        return self._process.poll() is None

    def close(self) -> None:
        if self._process.poll() is None:
            self._process.terminate()
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
        self._thread.join(timeout=2.0)
        stop_tegrastats(self._process)

    def __enter__(self) -> TegrastatsReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class TegrastatsSource:
    """The tegrastats reader as a registry PowerSource; its last reading is marked stale once tegrastats
    died or fell silent (`stale_reason()` says which). take_samples() hands over every sample parsed since
    the last call, with its arrival time (the agent records each line)."""

    name = "tegrastats"

    def __init__(
        self,
        interval_ms: int = DEFAULT_INTERVAL_MS,
        executable: str | Path | None = None,
        clock: Clock | None = None,
    ) -> None:
        self._pending: deque[TimedSample] = deque(maxlen=PENDING_SAMPLES)
        self._pending_lock = threading.Lock()
        # The reader's thread may hand a sample over before its constructor returns: the clock comes first.
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self.reader = TegrastatsReader(
            interval_ms=interval_ms, executable=executable, on_sample=self._keep, clock=self._clock
        )

    def _keep(self, sample: TegrastatsSample) -> None:
        with self._pending_lock:
            self._pending.append(TimedSample(self._clock.now_s(), sample))

    def take_samples(self) -> list[TimedSample]:
        with self._pending_lock:
            taken = list(self._pending)
            self._pending.clear()
        return taken

    def stale_reason(self) -> str | None:
        return self.reader.stale_reason()

    def read(self) -> JetsonPower | None:
        sample = self.reader.latest()
        if sample is None:
            return None
        return power_from_sample(sample, self.name, self.reader.stale_reason() is not None)

    def close(self) -> None:
        self.reader.close()
