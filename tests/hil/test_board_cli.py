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
    THEN the first output line names the link and pty, the program talks on L, A0 (the INA169 at 1 V/A)
    reads 0 A while the program holds the motors relay off (the relay cuts its rail), and 1.5 A as 1500 mV
    once it switches the relay on."""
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

        def a0_code(request: bytes) -> int:
            port.write(request)
            process.stdin.write("advance 5000\n")
            process.stdin.flush()
            read_reply(process)
            return int(port.readline().split()[1])

        assert a0_code(b"adc\n") <= 1  # the program drives every relay pin high: active-low, all off
        port.write(b"port FE\n")  # pin 22 low: the motors relay on
        process.stdin.write("advance 5000\n")
        process.stdin.flush()
        read_reply(process)
        assert port.readline() == b"port fe\n"
        assert abs(a0_code(b"adc\n") - 1500 * 1024 / 5000) <= 1  # the INA169 model adds 0.5 mV rms noise
        port.close()
        out, err = process.communicate("stats\nquit\n", timeout=30)
        assert "ok t_us=" in out and "rx_bytes=" in out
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


@pytest.mark.timeout(60)
def test_sigterm_stops_a_lock_step_board_cleanly(
    harness_path: Path, selftest_elf: Path, tmp_path: Path
) -> None:
    """GIVEN `pnav board` in lock-step, waiting for commands on stdin
    WHEN it gets SIGTERM
    THEN it exits 0 and the link is gone (the harness was stopped, not orphaned)."""
    link = tmp_path / "ls0"
    process = pnav_board(["--firmware", str(selftest_elf), "--link", str(link)], harness_path)
    try:
        assert process.stdout is not None
        assert json.loads(process.stdout.readline())["link"] == str(link)
        assert link.is_symlink()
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
        (["--rail", "motor_24v=inf"], "NAME=NUMBER"),
        (["--rail", "warp_core=1"], "no current sensor on rail 'warp_core'"),
        (["--voltage", "motor_24v=abc"], "NAME=NUMBER"),
        (["--seed", "-1"], "0 .. 2^64-1"),
        (["--profile", "nope"], "profile nope not found"),
        (["--profile", "{tmp}/no_board.toml"], "[board] is missing; add a [board] table"),
        (["--firmware", "/nonexistent.elf"], "does not exist"),
        (["--eeprom", "{tmp}/short.bin"], "not a 4096-byte EEPROM image; delete it or pass another file"),
        (["--link", "{tmp}/no/such/dir/pdms0"], "; choose a path in an existing, writable folder"),
        (["--link", "{tmp}"], "exists and is not a symlink"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: list[str], message: str, harness_path: Path, selftest_elf: Path, tmp_path: Path
) -> None:
    """GIVEN a malformed or non-finite --rail/--voltage, an unknown rail, a negative seed, an unknown
    profile, a profile without board tables (validated by pnav.board_profile), a missing firmware, an
    EEPROM image of the wrong size, a link in a missing folder or on an existing directory
    WHEN `pnav board` starts
    THEN it exits with 2 and one error line naming the problem (and the fix), and leaves no link behind."""
    (tmp_path / "short.bin").write_bytes(b"\x00" * 10)
    (tmp_path / "no_board.toml").write_text('[robot]\nname = "no_board"\n')
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    firmware = [] if "--firmware" in args else ["--firmware", str(selftest_elf)]
    link = [] if "--link" in args else ["--link", str(tmp_path / "bad0")]
    process = pnav_board([*firmware, *link, *args], harness_path)
    _, err = process.communicate("", timeout=30)
    assert process.returncode == 2
    assert message in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pnav board: error: "), err
    assert not (tmp_path / "bad0").exists()


def test_help_names_every_option_of_the_issue(harness_path: Path) -> None:
    """GIVEN the installed CLI
    WHEN `pnav board --help` runs
    THEN it exits 0 and documents --firmware ELF, --link PATH, --realtime, --rail NAME=AMPS and --eeprom FILE,
    and says how lock-step time is driven."""
    process = pnav_board(["--help"], harness_path)
    out, _ = process.communicate("", timeout=30)
    assert process.returncode == 0
    for option in ("--firmware ELF", "--link PATH", "--realtime", "--rail NAME=AMPS", "--eeprom FILE"):
        assert option in out
    assert "advance" in out and "lock-step" in out
