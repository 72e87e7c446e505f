"""`tegrastats-stream`: tegrastats lines that someone else produces, from a file or FIFO, or fed in-process.

On a robot where tegrastats already runs (jtop, a ROS node, `tegrastats --logfile`), or in the rig, whose
virtual Jetson prints the lines: the same parser (pnav.jetson.tegrastats) and the same staleness rule as the
tegrastats reader (no line for STALE_INTERVALS intervals, at least STALE_MIN_S: the last reading is marked
stale). Two ways in:

- `TegrastatsStream(path)`: a thread reads the file or FIFO as lines come (a FIFO whose writer goes away is
  waited on until one comes back; a file is followed as it grows, like `tail -f`).
- `TegrastatsStream()` and `feed(line)`: the caller hands each line over in-process (the lock-step rig:
  no thread, so a run stays deterministic; arrival times come from the injected clock).

take_samples() returns every sample parsed since the last call, with its arrival time; malformed lines are
counted (`counters`) and skipped.
"""

from __future__ import annotations

import os
import select
import threading
from collections import deque
from pathlib import Path

from pnav.clock import Clock, MonotonicClock
from pnav.errors import PnavError
from pnav.jetson.power import JetsonPower
from pnav.jetson.reader import (
    DEFAULT_INTERVAL_MS,
    PENDING_SAMPLES,
    TimedSample,
    age_stale_reason,
    power_from_sample,
)
from pnav.jetson.tegrastats import MalformedLineError, ParseCounters, TegrastatsSample, is_comment, parse_line

# The reader thread waits this long for data before it looks at its stop flag again, and pauses this long
# after an end of file (no writer on the FIFO, or the end of a growing file).
READ_WAIT_S = 0.1
EOF_PAUSE_S = 0.05
READ_BYTES = 65536
# A line longer than this is not tegrastats: it is dropped (counted as skipped) instead of growing memory.
MAX_LINE_BYTES = 16384


class TegrastatsStream:
    """A PowerSource of tegrastats lines from a file, a FIFO or in-process feed() calls."""

    name = "tegrastats-stream"

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        interval_ms: int = DEFAULT_INTERVAL_MS,
        clock: Clock | None = None,
    ) -> None:
        if not 1 <= interval_ms <= 3_600_000:
            raise PnavError(f"tegrastats interval {interval_ms} ms is out of range", "use 1..3600000 ms")
        self.path = None if path is None else Path(path)
        self.interval_ms = interval_ms
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.counters = ParseCounters()
        self.read_error: str | None = None
        self._lock = threading.Lock()
        self._latest: TimedSample | None = None
        self._pending: deque[TimedSample] = deque(maxlen=PENDING_SAMPLES)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if self.path is not None:
            if not (self.path.exists() or self.path.is_fifo()):
                raise PnavError(
                    f"tegrastats stream {self.path} does not exist",
                    "create the FIFO (mkfifo) or file the lines are written to, or use the tegrastats source",
                )
            if self.path.is_dir():
                raise PnavError(f"tegrastats stream {self.path} is a folder", "give a file or a FIFO")
            self._fd = self._open()
            self._thread = threading.Thread(target=self._pump, name="tegrastats-stream", daemon=True)
            self._thread.start()

    def _open(self) -> int:
        assert self.path is not None
        try:
            # Non-blocking: opening a FIFO without a writer must not hang the agent's start.
            return os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as error:
            raise PnavError(
                f"cannot open tegrastats stream {self.path} ({error.strerror})", "check its permissions"
            ) from error

    # -- lines in ------------------------------------------------------------------------------------

    def feed(self, line: str) -> TegrastatsSample | None:
        """Parse one line (arrival time: the clock's now); None for a comment or a malformed line."""
        if is_comment(line):
            return None
        try:
            sample = parse_line(line)
        except MalformedLineError as error:
            with self._lock:
                self.counters.skipped += 1
                self.counters.last_error = str(error)
            return None
        timed = TimedSample(self.clock.now_s(), sample)
        with self._lock:
            self.counters.parsed += 1
            self._latest = timed
            self._pending.append(timed)
        return sample

    def _pump(self) -> None:
        buffer = b""
        fd = self._fd
        try:
            while not self._stop.is_set():
                ready, _, _ = select.select([fd], [], [], READ_WAIT_S)
                if not ready:
                    continue
                try:
                    data = os.read(fd, READ_BYTES)
                except BlockingIOError:
                    continue
                if not data:  # no writer on the FIFO (yet, or any more), or the end of the file so far
                    self._stop.wait(EOF_PAUSE_S)
                    continue
                buffer += data
                *lines, buffer = buffer.split(b"\n")
                if len(buffer) > MAX_LINE_BYTES:
                    lines.append(buffer)
                    buffer = b""
                for raw in lines:
                    if len(raw) > MAX_LINE_BYTES:
                        with self._lock:
                            self.counters.skipped += 1
                            self.counters.last_error = f"a line of {len(raw)} bytes is not tegrastats"
                        continue
                    self.feed(raw.decode("utf-8", errors="replace"))
        except OSError as error:  # the file went away: the readings go stale, the reason is kept
            self.read_error = f"reading {self.path} failed ({error.strerror})"
        finally:
            os.close(fd)

    # -- readings out --------------------------------------------------------------------------------

    def take_samples(self) -> list[TimedSample]:
        """Every sample parsed since the last call, oldest first, with its arrival time."""
        with self._lock:
            taken = list(self._pending)
            self._pending.clear()
        return taken

    def latest(self) -> TegrastatsSample | None:
        with self._lock:
            return None if self._latest is None else self._latest.sample

    def latest_age_s(self) -> float | None:
        with self._lock:
            latest = self._latest
        return None if latest is None else self.clock.now_s() - latest.stamp_s

    def stale_reason(self) -> str | None:
        """Why the newest sample no longer describes the Jetson, or None while it does."""
        reason = age_stale_reason(self.latest_age_s(), self.interval_ms)
        if reason is not None and self.read_error is not None:
            return f"{reason}; {self.read_error}"
        return reason

    def read(self) -> JetsonPower | None:
        sample = self.latest()
        if sample is None:
            return None
        return power_from_sample(sample, self.name, self.stale_reason() is not None)

    @property
    def running(self) -> bool:
        """True while lines can still come: in-process always, from a path while the reader runs."""
        return self._thread is None or self._thread.is_alive()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def __enter__(self) -> TegrastatsStream:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def stream_available() -> bool:
    """Never detected: a stream is named (tegrastats-stream:PATH), not found."""
    return False
