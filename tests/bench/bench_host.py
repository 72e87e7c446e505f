"""Host agent figures: CPU time the board link needs per second of telemetry at the board's maximum rate.

A 1 kHz stream of TELEMETRY frames with all 8 channels (the board's CONFIGURE_STREAM ceiling), encoded by
the real pnav.protocol encoder, is fed to the link core in 10 ms chunks (what a serial read returns at
that rate), through the Board's event handling into the PowerMeter: decode, sequence check, timestamp
unwrap, W and Wh per rail. Process CPU time is measured; the target is under 5 % of one core. A second
figure adds writing every window to a rosbag2 (MCAP) recording.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "host"))

from pnav import protocol as wire  # noqa: E402
from pnav.board_profile import load_board_profile  # noqa: E402
from pnav.link.core import LinkCore, TelemetryReceived  # noqa: E402
from pnav.power import PowerMeter  # noqa: E402

RATE_HZ = wire.MAX_STREAM_RATE_HZ
SECONDS = 20
CHUNK_FRAMES = 10


def _connect(core: LinkCore) -> None:
    """Answer the core's HELLO and CONFIGURE_STREAM with frames from the real encoder."""
    decoder = wire.FrameDecoder()
    core.open(0.0)
    hello = decoder.feed(core.take_output())[0].message
    seq = 0

    def frame(message: Any) -> bytes:
        nonlocal seq
        seq = (seq + 1) & 0xFF
        return wire.encode_frame(message, seq)

    reply = frame(
        wire.DeviceInfo(
            request_id=hello.request_id,
            protocol_version=wire.PROTOCOL_VERSION,
            definition_hash=wire.DEFINITION_HASH,
            reset_cause=wire.ResetCause.POWER_ON,
            channel_count=8,
            relay_count=0,
            board_name="bench",
        )
    )
    reply += b"".join(
        frame(wire.ChannelInfo(request_id=hello.request_id, channel=i, rail_name=f"ch{i}")) for i in range(8)
    )
    reply += frame(wire.Ack(request_id=hello.request_id, command_id=wire.MsgId.HELLO))
    core.receive(reply, 0.0)
    stream = next(f for f in decoder.feed(core.take_output()) if f.msg_id == wire.MsgId.CONFIGURE_STREAM)
    core.receive(frame(wire.Ack(request_id=stream.message.request_id, command_id=stream.msg_id)), 0.0)
    assert core.connected


def _stream(seconds: int) -> list[bytes]:
    values = (1500, 3000, 1200, 1400, 24000, 12000, 19500, 5000)
    frames = [
        wire.encode_frame(
            wire.Telemetry(
                timestamp_us=(n * 1_000_000 // RATE_HZ) & 0xFFFFFFFF,
                sample_seq=n,
                window_samples=1,
                relay_state=0b1110,
                fault_flags=wire.FaultFlags(0),
                channel_mask=0xFF,
                mean_milli=values,
                min_milli=values,
                max_milli=values,
            ),
            n & 0xFF,
        )
        for n in range(seconds * RATE_HZ)
    ]
    return [b"".join(frames[i : i + CHUNK_FRAMES]) for i in range(0, len(frames), CHUNK_FRAMES)]


def _run(chunks: list[bytes], recorder: Any = None) -> tuple[float, int, int]:
    profile = load_board_profile("donkey")
    core = LinkCore()
    _connect(core)
    meter = PowerMeter(profile)
    windows = 0
    started = time.process_time()
    now_s = 0.0
    for chunk in chunks:
        now_s += CHUNK_FRAMES / RATE_HZ
        core.receive(chunk, now_s)
        core.tick(now_s)
        core.take_output()
        for event in core.take_events():
            if isinstance(event, TelemetryReceived):
                meter.update(event.sample)
                windows += 1
                if recorder is not None:
                    snapshot = meter.snapshot(now_s, with_stats=False)
                    recorder.power(int(now_s * 1e9), event.sample, snapshot)
    cpu_s = time.process_time() - started
    return cpu_s, windows, core.counters.telemetry_lost


def run() -> list[dict[str, Any]]:
    chunks = _stream(SECONDS)
    frame_bytes = len(chunks[0]) // CHUNK_FRAMES
    cpu_s, windows, lost = _run(chunks)
    assert windows == SECONDS * RATE_HZ and lost == 0
    results = [
        {
            "name": "link+power CPU per telemetry second",
            "value": 100.0 * cpu_s / SECONDS,
            "unit": "% of a core",
            "target": "< 5",
            "note": f"{RATE_HZ} Hz x 8 channels, {frame_bytes} B/frame, {SECONDS} s stream",
        },
        {
            "name": "link+power capacity",
            "value": windows / cpu_s,
            "unit": "frames/s",
            "note": "telemetry windows one core can take through decode, link and meter",
        },
    ]
    from pnav.recording.bag import BagRecorder

    profile = load_board_profile("donkey")
    seconds = 5
    with tempfile.TemporaryDirectory() as folder:
        recorder = BagRecorder(Path(folder) / "bench", {r.index: r.name for r in profile.relays})
        cpu_s, windows, _ = _run(chunks[: seconds * RATE_HZ // CHUNK_FRAMES], recorder)
        recorder.close()
    results.append(
        {
            "name": "link+power+bag CPU per telemetry second",
            "value": 100.0 * cpu_s / seconds,
            "unit": "% of a core",
            "note": "every 1 kHz window written to the MCAP bag (record at a lower rate to save CPU)",
        }
    )
    results.extend(_against_virtual_board())
    return results


def _against_virtual_board(seconds: float = 5.0) -> list[dict[str, Any]]:
    """The whole Board (pyserial reads, poll loop, link, meter) against the real firmware in simavr,
    paced to real time, streaming at 1 kHz: this process's CPU time per second of telemetry."""
    from pnav.clock import MonotonicClock
    from pnav.errors import PnavError
    from pnav.link.board import Board

    try:
        from pnav_hil.board import VirtualBoard
        from pnav_hil.paths import default_firmware, find_harness

        find_harness()
    except (ImportError, PnavError) as error:
        print(f"bench_host: virtual board figure skipped ({error})", file=sys.stderr)
        return []
    profile = load_board_profile("donkey")
    with (
        tempfile.TemporaryDirectory() as folder,
        VirtualBoard(
            Path(os.environ.get("PNAV_FIRMWARE_ELF", default_firmware())),
            Path(folder) / "pdms0",
            realtime=True,
        ) as virtual,
    ):
        board = Board(str(virtual.link_path), profile, MonotonicClock())
        with board:
            board.connect(timeout_s=10.0)
            board.configure_stream(RATE_HZ, 1, profile.channel_mask)
            board.run_for(0.5)
            windows = board.meter.samples
            lost = board.core.counters.telemetry_lost
            cpu_started = time.process_time()
            wall_started = time.monotonic()
            board.run_for(seconds)
            cpu_s = time.process_time() - cpu_started
            wall_s = time.monotonic() - wall_started
            windows = board.meter.samples - windows
            lost = board.core.counters.telemetry_lost - lost
    return [
        {
            "name": "Board vs virtual board CPU per telemetry second",
            # CPU seconds per second of 1 kHz telemetry (the windows received, not the wall time).
            "value": 100.0 * cpu_s / (windows / RATE_HZ),
            "unit": "% of a core",
            "target": "< 5",
            "note": f"real firmware in simavr at {RATE_HZ} Hz x 8 ch, {windows / wall_s:.0f} windows/s "
            f"received, {lost} lost, {1000 * board.poll_s:g} ms poll loop",
        }
    ]


if __name__ == "__main__":
    for row in run():
        print(row)
