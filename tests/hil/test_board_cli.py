"""`pnav board` from the command line, on the harness's SELF-TEST firmware (not the product firmware)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

pytestmark = pytest.mark.hil


def pnav_board(args: list[str], harness_path: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PNAV_HIL_HARNESS=str(harness_path))
    return subprocess.Popen(
        [sys.executable, "-m", "pnav", "board", *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def read_reply(process: subprocess.Popen[str], limit: int = 20) -> list[str]:
    """Lines printed up to and including the next reply (events come first)."""
    assert process.stdout is not None
    lines: list[str] = []
    for _ in range(limit):
        lines.append(process.stdout.readline())
        if not lines[-1].startswith("ev ") or not lines[-1]:
            break
    return lines


@pytest.mark.timeout(60)
def test_lock_step_board_answers_on_its_pty(harness_path: Path, selftest_elf: Path, tmp_path: Path) -> None:
    """GIVEN `pnav board --link L --rail motor_24v=1.5` in lock-step
    WHEN a client opens L and simulated time is advanced through stdin
    THEN the first output line names the link and pty, the program talks on L, and A0 (the INA169 at 1 V/A)
    reads 1.5 A as 1500 mV."""
    link = tmp_path / "pdms0"
    process = pnav_board(
        ["--firmware", str(selftest_elf), "--link", str(link), "--rail", "motor_24v=1.5"], harness_path
    )
    try:
        assert process.stdout is not None and process.stdin is not None
        info = json.loads(process.stdout.readline())
        assert info["link"] == str(link) and Path(info["pty"]).exists()
        assert "motor_24v" in info["current_rails"]
        port = serial.Serial(str(link), timeout=5)
        process.stdin.write("advance 20000\n")
        process.stdin.flush()
        replies = read_reply(process)
        assert replies[-1].startswith("ok t_us=20000"), replies
        assert any(r.startswith("ev pins") for r in replies)  # the program set its port at boot
        assert port.readline() == b"selftest ready\n"
        port.write(b"adc\n")
        process.stdin.write("advance 5000\n")
        process.stdin.flush()
        read_reply(process)
        words = port.readline().split()
        assert abs(int(words[1]) - 1500 * 1024 / 5000) <= 1  # the INA169 model adds 0.5 mV rms noise
        port.close()
        out, err = process.communicate("stats\nquit\n", timeout=30)
        assert "ok t_us=" in out and "rx_bytes=4" in out
        assert process.returncode == 0, err
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.timeout(60)
def test_realtime_board_runs_without_being_driven(
    harness_path: Path, selftest_elf: Path, tmp_path: Path
) -> None:
    """GIVEN `pnav board --realtime`
    WHEN a client sends `ping` (nobody advances time)
    THEN `pong` comes back within seconds of wall time, and SIGTERM stops the board cleanly."""
    link = tmp_path / "rt0"
    process = pnav_board(["--firmware", str(selftest_elf), "--link", str(link), "--realtime"], harness_path)
    try:
        assert process.stdout is not None
        info = json.loads(process.stdout.readline())
        port = serial.Serial(info["link"], timeout=0.2)
        deadline = time.monotonic() + 10
        answer = b""
        while b"pong" not in answer and time.monotonic() < deadline:
            port.write(b"ping\n")
            answer += port.read(64)
        port.close()
        assert b"pong\n" in answer
        process.terminate()
        assert process.wait(timeout=20) == 0
        assert not link.exists()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rail", "motor_24v"], "NAME=NUMBER"),
        (["--rail", "warp_core=1"], "no current sensor on rail 'warp_core'"),
        (["--firmware", "/nonexistent.elf"], "does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: list[str], message: str, harness_path: Path, selftest_elf: Path, tmp_path: Path
) -> None:
    """GIVEN a malformed --rail, an unknown rail or a missing firmware
    WHEN `pnav board` starts
    THEN it exits with 2 and one error line naming the problem."""
    firmware = [] if "--firmware" in args else ["--firmware", str(selftest_elf)]
    process = pnav_board([*firmware, "--link", str(tmp_path / "bad0"), *args], harness_path)
    _, err = process.communicate("", timeout=30)
    assert process.returncode == 2
    assert message in err
    assert len([line for line in err.splitlines() if "error:" in line]) == 1
