"""`tegrastats-stream`: tegrastats lines from a FIFO or a growing file (a reader thread), or fed in-process
(the lock-step rig), through the host's parser and staleness rule."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from pnav.clock import ManualClock
from pnav.errors import PnavError
from pnav.jetson.reader import clocks_from_sample, power_from_sample
from pnav.jetson.sources import source_from_spec
from pnav.jetson.stream import TegrastatsStream

DATA = Path(__file__).resolve().parents[1] / "data" / "tegrastats"
REAL = [
    line
    for line in (DATA / "xavier_nano.txt").read_text(encoding="utf-8").splitlines()
    if line.strip() and not line.startswith("#")
]
WAIT_S = 20.0


def wait_for(predicate: object, timeout_s: float = WAIT_S) -> bool:
    """Polls predicate() every 10 ms until it holds or timeout_s passed (bounded in time and count)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return bool(predicate())


def test_lines_fed_in_process_are_parsed_and_stamped_by_the_clock() -> None:
    """GIVEN real tegrastats lines of several Jetsons, a comment and a malformed line WHEN fed in-process on a
    manual clock THEN each real line is one sample stamped with the clock's time, the comment is nothing
    and the malformed line is counted as skipped; take_samples hands each sample over once."""
    clock = ManualClock(10.0)
    stream = TegrastatsStream(interval_ms=100, clock=clock)
    for line in REAL:
        assert stream.feed(line) is not None
        clock.advance_s(0.1)
    assert stream.feed("# a saved log's comment") is None
    assert stream.feed("this is not tegrastats") is None
    taken = stream.take_samples()
    assert [round(timed.stamp_s, 6) for timed in taken] == [
        round(10.0 + 0.1 * i, 6) for i in range(len(REAL))
    ]
    assert stream.take_samples() == []
    assert stream.counters.parsed == len(REAL) and stream.counters.skipped == 1
    xavier = taken[-1].sample  # the AGX Xavier line with rails
    power = power_from_sample(xavier, stream.name)
    assert {"GPU", "CPU", "SOC"} <= set(power.rails_mw)
    clocks = clocks_from_sample(xavier)
    assert len(clocks.cpu_core_mhz) == 8 and clocks.gpu_mhz > 0


def test_the_last_reading_goes_stale_after_three_intervals_or_a_second() -> None:
    """GIVEN a stream of 100 ms lines WHEN no line comes for 0.9 s THEN the reading is fresh; after 1.1 s
    it is stale (the limit is max(1 s, 3 intervals)) and says why; the next line makes it fresh again."""
    clock = ManualClock()
    stream = TegrastatsStream(interval_ms=100, clock=clock)
    assert stream.read() is None and stream.stale_reason() is None
    stream.feed(REAL[-1])
    clock.advance_s(0.9)
    reading = stream.read()
    assert reading is not None and not reading.stale
    clock.advance_s(0.2)
    reason = stream.stale_reason()
    assert reason is not None and "no tegrastats line for 1.1 s" in reason
    reading = stream.read()
    assert reading is not None and reading.stale
    stream.feed(REAL[-1])
    assert stream.stale_reason() is None


def test_a_fifo_is_read_as_lines_come_and_waited_on_between_writers(tmp_path: Path) -> None:
    """GIVEN a FIFO nobody writes yet WHEN the stream opens it THEN the agent does not block; a writer's
    lines arrive as they are written (a line split over two writes is one line); after that writer closed,
    a second writer's lines arrive too; close() ends the reader at once."""
    fifo = tmp_path / "tegrastats.fifo"
    os.mkfifo(fifo)
    started = time.monotonic()
    stream = TegrastatsStream(fifo, interval_ms=100)
    assert time.monotonic() - started < 1.0
    try:
        with open(fifo, "w", encoding="utf-8") as writer:
            half = len(REAL[-1]) // 2
            writer.write(REAL[-1][:half])
            writer.flush()
            writer.write(REAL[-1][half:] + "\n")
            writer.write(REAL[0] + "\n")
            writer.flush()
            assert wait_for(lambda: stream.counters.parsed == 2)
        assert stream.counters.skipped == 0
        with open(fifo, "w", encoding="utf-8") as second:
            second.write(REAL[1] + "\n")
            second.flush()
            assert wait_for(lambda: stream.counters.parsed == 3)
        assert len(stream.take_samples()) == 3
        assert stream.running
    finally:
        started = time.monotonic()
        stream.close()
    assert time.monotonic() - started < 2.0
    assert not stream.running


def test_a_growing_file_is_followed(tmp_path: Path) -> None:
    """GIVEN a log file tegrastats appends to (tegrastats --logfile) WHEN lines are appended after the
    stream opened it THEN they arrive, after the ones already there."""
    log = tmp_path / "tegrastats.log"
    log.write_text(REAL[0] + "\n", encoding="utf-8")
    with TegrastatsStream(log, interval_ms=100) as stream:
        assert wait_for(lambda: stream.counters.parsed == 1)
        with open(log, "a", encoding="utf-8") as appender:
            for line in REAL[1:3]:
                appender.write(line + "\n")
                appender.flush()
        assert wait_for(lambda: stream.counters.parsed == 3)
        samples = [timed.sample for timed in stream.take_samples()]
    assert [sample.ram_used_mb for sample in samples] == [1923.0, 1903.0, 2889.0]


def test_the_spec_builds_the_stream_and_refuses_what_it_cannot(tmp_path: Path) -> None:
    """GIVEN --jetson specs WHEN built THEN tegrastats-stream:PATH reads that file, tegrastats-stream alone
    takes lines in-process, none is no source; a path that does not exist, or an argument to a source that
    takes none, is one line."""
    log = tmp_path / "t.log"
    log.write_text("", encoding="utf-8")
    stream = source_from_spec(f"tegrastats-stream:{log}")
    assert isinstance(stream, TegrastatsStream) and stream.path == log
    stream.close()
    in_process = source_from_spec("tegrastats-stream")
    assert isinstance(in_process, TegrastatsStream) and in_process.path is None
    assert source_from_spec("none") is None
    for spec, word in (
        (f"tegrastats-stream:{tmp_path / 'absent'}", "does not exist"),
        ("ina3221:x", "no argument"),
    ):
        with pytest.raises(PnavError) as error:
            source_from_spec(spec)
        assert word in str(error.value) and "\n" not in str(error.value)


def test_a_thread_feeding_while_another_takes_loses_nothing() -> None:
    """GIVEN one thread feeding 200 lines WHEN another takes samples meanwhile THEN every sample is taken
    exactly once."""
    stream = TegrastatsStream(interval_ms=100)
    taken: list[object] = []
    done = threading.Event()

    def feed() -> None:
        for _ in range(200):
            stream.feed(REAL[-1])
        done.set()

    thread = threading.Thread(target=feed)
    thread.start()
    deadline = time.monotonic() + WAIT_S
    while not (done.is_set() and len(taken) == 200) and time.monotonic() < deadline:
        taken += stream.take_samples()
    thread.join(timeout=WAIT_S)
    assert len(taken) == 200
