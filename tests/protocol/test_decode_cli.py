"""`pnav decode`: a capture file and stdin through the real CLI entry point; garbage never crashes it."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

import pnav.protocol as proto
from pnav.cli import main

STREAM = (
    proto.encode_frame(proto.Telemetry(channel_mask=0b11, mean_milli=(120, -5, 0, 0, 0, 0, 0, 0)), 1)
    + b"\x13\x37garbage\x00"
    + proto.encode_frame(
        proto.Fault(kind=proto.FaultKind.OVERCURRENT, fault_flags=proto.FaultFlags.OVERCURRENT), 2
    )
    + proto.encode_frame(proto.Ack(request_id=9, command_id=proto.MsgId.SET_RELAYS), 4)
)


def run_cli(*args: str, stdin: bytes = b"") -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "pnav", "decode", *args], input=stdin, capture_output=True, timeout=60
    )


def test_json_lines_then_counters(tmp_path: Path) -> None:
    # GIVEN a capture with three frames, garbage and a sequence gap WHEN decoded with --json
    capture = tmp_path / "capture.bin"
    capture.write_bytes(STREAM)
    result = run_cli(str(capture), "--json")
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.decode().splitlines()]
    # THEN one object per frame, enums by name, then the counters
    assert [line.get("msg") for line in lines[:3]] == ["TELEMETRY", "FAULT", "ACK"]
    assert lines[0]["fields"]["mean_milli"][:2] == [120, -5]
    assert lines[1]["fields"]["kind"] == "OVERCURRENT" and lines[1]["fields"]["fault_flags"] == [
        "OVERCURRENT"
    ]
    counters = lines[3]["counters"]
    assert counters["frames_ok"] == 3 and counters["cobs_errors"] + counters["crc_errors"] == 1
    assert counters["bytes_skipped"] == 9 and counters["sequence_gaps"] == 1


def test_counters_line_reports_overruns_and_an_unterminated_tail(tmp_path: Path) -> None:
    # GIVEN an overlong run of 300 non-zero bytes, a valid frame, and a frame cut before its delimiter
    partial = proto.encode_frame(proto.Heartbeat(host_uptime_ms=5), 0)[:-1]
    capture = tmp_path / "capture.bin"
    capture.write_bytes(b"\x55" * 300 + b"\x00" + proto.encode_frame(proto.Ack(request_id=3), 1) + partial)
    # WHEN decoded THEN the frame is printed, and the counters line has the overrun and the pending bytes
    result = run_cli(str(capture), "--json")
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.decode().splitlines()]
    assert [line.get("msg") for line in lines[:-1]] == ["ACK"]
    counters = lines[-1]["counters"]
    assert counters["overruns"] == 1 and counters["bytes_skipped"] == 300
    assert counters["frames_ok"] == 1 and counters["pending_bytes"] == len(partial)


def test_stdin_text_output() -> None:
    # GIVEN the capture on stdin WHEN decoded without --json THEN one text line per frame and a counters line
    result = run_cli("-", stdin=STREAM)
    lines = result.stdout.decode().splitlines()
    assert result.returncode == 0
    assert "TELEMETRY" in lines[0] and "mean_milli=120,-5,0" in lines[0]
    assert lines[-1].startswith("counters: frames_ok=3")


def test_hex_input(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # GIVEN the capture as a hex dump split over lines WHEN decoded with --hex THEN the same frames come out
    dump = tmp_path / "capture.hex"
    text = STREAM.hex()
    dump.write_text("\n".join(text[i : i + 31] for i in range(0, len(text), 31)))
    assert main(["decode", str(dump), "--hex", "--json"]) == 0
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert out[-1]["counters"]["frames_ok"] == 3


def test_random_garbage_never_crashes(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    # GIVEN 200 seeded random captures (up to 4 KiB each) WHEN decoded THEN exit 0 and a counters line each
    rng = random.Random(99)
    capture = tmp_path / "garbage.bin"
    for _ in range(200):
        capture.write_bytes(rng.randbytes(rng.randrange(4096)))
        assert main(["decode", str(capture), "--json"]) == 0
        last = capsys.readouterr().out.splitlines()[-1]
        assert "counters" in json.loads(last)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["/no/such/capture.bin"], ["no such file", "give a capture file path"]),
        (["/"], ["is a directory"]),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: list[str], words: list[str]) -> None:
    result = run_cli(*args)
    assert result.returncode == 2
    err = result.stderr.decode().strip()
    assert err.startswith("pnav decode: error:") and len(err.splitlines()) == 1
    for word in words:
        assert word in err


def test_bad_hex_is_refused(tmp_path: Path) -> None:
    dump = tmp_path / "bad.hex"
    dump.write_text("0a0b zz")
    result = run_cli(str(dump), "--hex")
    assert result.returncode == 2 and b"non-hex character 'z'" in result.stderr
