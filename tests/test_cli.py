"""The `pnav` command itself: help, version, and the exit code of bad usage."""

from __future__ import annotations

import subprocess
import sys

from pnav.cli import build_parser


def run_pnav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pnav", *args], capture_output=True, text=True, timeout=60, check=False
    )


def test_help_lists_commands_and_exits_zero() -> None:
    result = run_pnav("--help")
    assert result.returncode == 0
    assert "COMMAND" in result.stdout


def test_unknown_command_exits_two_with_one_line_error() -> None:
    result = run_pnav("no-such-command")
    assert result.returncode == 2
    assert "invalid choice" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_bad_option_value_is_one_line_naming_the_option() -> None:
    result = run_pnav("decode", "--no-such-option")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "--no-such-option" in lines[0] and "--help" in lines[0]


def test_every_subcommand_has_help() -> None:
    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices if parser._subparsers else {}  # type: ignore[union-attr]
    for name in choices:
        result = run_pnav(name, "--help")
        assert result.returncode == 0, f"pnav {name} --help failed: {result.stderr}"
