"""`pnav record --port PATH --out BAG [--rrd FILE]`: record the board to a rosbag2 (MCAP) and/or .rrd.

With --wait and --out-dir it is the service the systemd unit runs on the robot: it waits for the board,
keeps the link (heartbeats) through unplugs and resets, and logs each change of the link to stderr. The
link runs in a thread of its own and hands records over through a bounded queue, so a slow disk never
delays a heartbeat (record())."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any


def register(subparsers: Any) -> None:
    from pnav.link.cli_support import add_board_arguments

    parser = subparsers.add_parser(
        "record",
        help="record the power board to a ROS 2 bag (MCAP) and optionally a rerun .rrd",
        description="Record telemetry (rails in W and Wh), relay states, faults and link counters until "
        "SIGINT/SIGTERM or --duration. Files are closed cleanly on either signal; a bag cut short by a "
        "crash still opens (MCAP chunks are checkpointed every second).",
    )
    add_board_arguments(parser)
    out = parser.add_mutually_exclusive_group(required=True)
    out.add_argument("--out", help="bag folder to create (must not exist)")
    out.add_argument(
        "--out-dir", help="create the bag in this folder, named pdms-YYYYmmdd-HHMMSS (UTC) after its start"
    )
    parser.add_argument(
        "--wait",
        action="store_true",
        help="a missing or silent board is not an error: wait for it (and log link changes to stderr)",
    )
    parser.add_argument("--rrd", default=None, help="also write a rerun recording to this file")
    parser.add_argument(
        "--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: never)"
    )
    parser.add_argument(
        "--jetson",
        choices=["none", "auto", "tegrastats", "ina3221"],
        default="none",
        help="also record the Jetson's rails from this power source",
    )
    parser.set_defaults(handler=run)


def bag_path(args: argparse.Namespace) -> Any:
    from pathlib import Path

    from pnav.errors import PnavError

    if args.out is not None:
        out = Path(args.out)
        if out.exists():
            raise PnavError(f"{out} exists already", "give a new folder name for the bag")
        return out
    return new_bag_path(Path(args.out_dir), "pdms", "--out-dir")


def new_bag_path(folder: Any, prefix: str, option: str) -> Any:
    """A new bag folder in `folder`, named PREFIX-YYYYmmdd-HHMMSS (UTC) after now (-1, -2 ... if taken)."""
    from datetime import datetime, timezone

    from pnav.errors import PnavError

    if not folder.is_dir():
        raise PnavError(f"{option} {folder} is not a folder", "create it first (the unit's StateDirectory)")
    stem = f"{prefix}-" + datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    out = folder / stem
    suffix = 1
    while out.exists():
        out = folder / f"{stem}-{suffix}"
        suffix += 1
    return out


def run(args: argparse.Namespace) -> int:
    from pnav.board_profile import load_board_profile
    from pnav.errors import PnavError

    if args.duration < 0:
        raise PnavError(f"--duration {args.duration} is negative", "give seconds, or 0 for no limit")
    profile = load_board_profile(args.profile)
    out = bag_path(args)
    # The loop finishes the record it is writing, then closes the files.
    with stop_on_signals() as stopped:
        return _record(args, profile, out, stopped)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """SIGINT and SIGTERM only raise a flag, which the loop looks at (then it ends cleanly); the previous
    handlers come back at the end of the block. Yields `stopped()`."""
    requested = False

    def stop(signum: int, frame: Any) -> None:
        nonlocal requested
        requested = True

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: requested
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _log(text: str) -> None:
    print(f"pnav record: {text}", file=sys.stderr, flush=True)


def _record(args: argparse.Namespace, profile: Any, out: Any, stopped: Callable[[], bool]) -> int:
    from pnav.link.cli_support import open_board
    from pnav.recording import open_recorder

    jetson = _jetson_source(args.jetson)
    recorder = open_recorder(out, args.rrd, {relay.index: relay.name for relay in profile.relays})
    try:
        board = open_board(args, wait=args.wait)
    except BaseException:
        recorder.close()
        if jetson is not None:
            jetson.close()
        raise
    if args.wait:
        _log(f"recording to {out}")
    try:
        counts = record(
            board,
            recorder,
            duration_s=args.duration,
            stopped=stopped,
            jetson=jetson,
            log=_log if args.wait else None,
        )
    finally:
        recorder.close()
        board.close()
        if jetson is not None:
            jetson.close()
    summary = {"bag": str(out), "rrd": args.rrd, **counts}
    print(json.dumps(summary))
    sys.stdout.flush()
    return 0


def record(
    board: Any,
    recorder: Any,
    *,
    duration_s: float = 0.0,
    stopped: Callable[[], bool] = lambda: False,
    jetson: Any = None,
    log: Callable[[str], None] | None = None,
    queue_items: int = 0,
    stats_period_s: float = 1.0,
) -> dict[str, Any]:
    """Records the board until stopped() or duration_s (0: no limit); returns the counts.

    The link runs in its own thread (pnav.link.runner.LinkThread): its listener only builds each record
    and puts it into a bounded queue (a full queue drops and counts: records_dropped), and this thread
    writes them, so a disk that stalls never delays a heartbeat. Windows in which the board completed no
    conversion (window_samples 0) are not power samples: they are counted (empty_windows) and only a
    relay change they carry is recorded."""
    from pnav.link.runner import DEFAULT_QUEUE_ITEMS, DropQueue, LinkThread
    from pnav.recording.board_records import BoardRecords

    records: DropQueue[tuple[Any, ...]] = DropQueue(queue_items or DEFAULT_QUEUE_ITEMS)
    feed = BoardRecords(board, time.time_ns, link_log=log is not None)

    def on_event(event: Any) -> None:  # in the link thread: never blocks
        item = feed.on_event(event)
        if item is not None:
            records.put(item)

    def write(item: tuple[Any, ...]) -> None:
        text = feed.write(recorder, item)
        if text is not None and log is not None:
            log(text)

    board.listeners.append(on_event)
    link = LinkThread(board).start()
    clock = board.clock
    started_s = clock.now_s()
    next_stats_s = started_s + stats_period_s
    logged_error: str | None = None
    try:
        while not stopped():
            link.check()
            now_s = clock.now_s()
            if duration_s and now_s - started_s >= duration_s:
                break
            if log is not None:
                with link.lock:
                    error, unplugged = board.last_error, board.transport is None
                if error != logged_error:
                    logged_error = error
                    if error is not None and unplugged:
                        log(f"waiting for the board: {error}")
            item = records.get(min(0.05, max(0.0, next_stats_s - now_s)))
            # A drain bounded in time: the statistics and the stop flag are looked at even under a flood.
            drain_until_s = clock.now_s() + 0.1
            while item is not None:
                write(item)
                if clock.now_s() >= drain_until_s:
                    break
                item = records.get_nowait()
            if clock.now_s() >= next_stats_s:
                next_stats_s += stats_period_s
                with link.lock:
                    counters = board.core.link_counters()
                recorder.link_stats(time.time_ns(), counters)
                if jetson is not None and (power := jetson.read()) is not None:
                    recorder.jetson(time.time_ns(), power)
                recorder.checkpoint()
        # What is still queued is written while the link keeps the board's heartbeat going.
        with link.lock:
            board.listeners.remove(on_event)
        while (item := records.get_nowait()) is not None:
            write(item)
    finally:
        link.stop()
        with link.lock:
            if on_event in board.listeners:
                board.listeners.remove(on_event)
    link.check()
    return {
        "telemetry_windows": feed.windows,
        "telemetry_received": feed.received,
        "empty_windows": board.meter.empty_windows,
        "records_dropped": records.dropped,
        **board.core.link_counters(),
    }


def _jetson_source(name: str) -> Any:
    from pnav.jetson.sources import source_from_spec

    return source_from_spec(name)
