"""`pnav rig` on the command line: bad arguments are one line naming the problem and the fix, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPLY_TIMEOUT_S = 120


def pnav_rig(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pnav", "rig", *args], capture_output=True, text=True, timeout=REPLY_TIMEOUT_S
    )


def test_help_names_every_fault_and_what_it_writes() -> None:
    """GIVEN `pnav rig --help` THEN it exits 0 and names the outputs, lock-step and real time, and each
    fault's name."""
    result = pnav_rig("--help")
    assert result.returncode == 0
    for word in ("rig.json", "agent-bag", "--realtime", "board-reset", "serial-unplug", "drive-heartbeat"):
        assert word in result.stdout
    for word in ("can-vanish", "dvfs-refused", "person-ahead"):
        assert word in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "turbo"], "invalid choice: 'turbo'"),
        (["--loops", "0"], "'0' is not a whole number >= 1"),
        (["--seed", "-3"], "'-3' is not a whole number >= 0"),
        (
            ["--world", "moon"],
            "unknown world 'moon'; use one of turtlebot3, office, warehouse or a ROS map .yaml",
        ),
        (["--waypoints", "{tmp}/none.txt"], "none.txt cannot be read"),
        (["--waypoints", "{tmp}/one.txt"], "holds 1 waypoints; give 2..100 waypoints"),
        (["--fault", "teleport@3"], "unknown fault 'teleport'; use one of board-reset"),
        (["--fault", "board-reset"], "has no time; write NAME@SECONDS"),
        (["--max-seconds", "-1"], "time limit -1.0 s; give a limit > 0 s"),
        (["--out", "{tmp}/used"], "exists from an earlier run; give a new or empty --out folder"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(args: list[str], message: str, tmp_path: Path) -> None:
    """GIVEN an unknown policy or world, loops < 1, a negative seed, a missing or too short waypoint file, a
    malformed fault, a negative time limit or an --out holding an earlier run WHEN `pnav rig` starts THEN it
    exits 2 with one line naming the problem and the fix, before anything runs."""
    (tmp_path / "one.txt").write_text("1.0 2.0\n")
    (tmp_path / "used" / "agent-bag").mkdir(parents=True)
    argv = [arg.replace("{tmp}", str(tmp_path)) for arg in args]
    if "--policy" not in argv:
        argv += ["--policy", "default"]  # no power model to train first
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    result = pnav_rig(*argv)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pnav rig: error: "), result.stderr
    assert message in lines[0]
    assert not (tmp_path / "out" / "rig.json").exists()
