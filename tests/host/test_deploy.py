"""The deployment files: the systemd unit passes systemd-analyze verify, the udev rule is well formed and
gives the board a stable name and group access without root."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "host" / "deploy"
UDEV_KEY = re.compile(
    r'^(?P<key>[A-Z_]+)(?:\{(?P<attr>[^}]+)\})?(?P<op>==|!=|\+=|-=|:=|=)"(?P<value>[^"]*)"$'
)
UDEV_KEYS = {"SUBSYSTEM", "ATTRS", "KERNEL", "KERNELS", "SYMLINK", "GROUP", "MODE", "ENV", "TAG", "OWNER"}


def test_unit_verifies(tmp_path: Path) -> None:
    """GIVEN the unit with its ExecStart binary present WHEN `systemd-analyze verify` THEN no complaint."""
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze is not installed")
    text = (DEPLOY / "pnav-agent.service").read_text()
    assert "User=pnav" in text and "User=root" not in text and "SupplementaryGroups=pdms" in text
    binary = tmp_path / "pnav"
    binary.write_text("#!/bin/sh\n")
    binary.chmod(0o755)
    unit = tmp_path / "pnav-agent.service"
    unit.write_text(text.replace("/opt/pnav/venv/bin/pnav", str(binary)))
    result = subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True, timeout=60
    )
    problems = [line for line in (result.stdout + result.stderr).splitlines() if "pnav-agent" in line]
    assert result.returncode == 0 and problems == [], result.stdout + result.stderr


def unit_settings() -> tuple[dict[str, str], list[str]]:
    """The unit's Environment= values (then the default file's, as EnvironmentFile= overrides them) and
    its ExecStart words."""
    environment: dict[str, str] = {}
    exec_start: list[str] = []
    for line in (DEPLOY / "pnav-agent.service").read_text().splitlines():
        if line.startswith("Environment="):
            for word in shlex.split(line.removeprefix("Environment=")):
                name, _, value = word.partition("=")
                environment[name] = value
        elif line.startswith("ExecStart="):
            exec_start = shlex.split(line.removeprefix("ExecStart="))
    for line in (DEPLOY / "pnav-agent.default").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, value = line.partition("=")
            environment[name] = value
    return environment, exec_start


def test_unit_runs_the_agent() -> None:
    """GIVEN the unit's ExecStart and the shipped /etc/default file WHEN the variables are expanded as
    systemd does (${X} one word, $X split into words) THEN the pnav parser accepts the command line: it is
    `pnav agent` on the udev rule's /dev/pdms and the CAN bus, under the default policy until a power model
    is trained (a service that needs none to start), recording a new bag
    per start below the unit's StateDirectory; exit 2 (a part missing at the start) is not restarted."""
    from pnav.cli import build_parser

    environment, words = unit_settings()
    assert words[0] == "/opt/pnav/venv/bin/pnav" and words[1] == "agent"
    argv: list[str] = []
    for word in words[1:]:
        if word.startswith("${") and word.endswith("}"):
            argv.append(environment[word[2:-1]])
        elif word.startswith("$"):
            argv += environment[word[1:]].split()
        else:
            argv.append(word)
    args = build_parser().parse_args(argv)
    assert callable(args.handler) and args.command == "agent"
    assert args.board == "/dev/pdms" and args.can == "socketcan:can0" and args.policy == "default"
    assert args.record_dir.startswith("/var/lib/pnav") and args.record is None
    assert args.profile == "/etc/pnav/robot.toml"
    text = (DEPLOY / "pnav-agent.service").read_text()
    assert (
        "StateDirectory=pnav" in text
        and "RestartPreventExitStatus=2" in text
        and "KillSignal=SIGTERM" in text
    )


def test_record_dir_names_a_new_bag_per_start(tmp_path: Path) -> None:
    """GIVEN --record-dir of a folder WHEN two names are made in the same second THEN they differ
    (agent-YYYYmmdd-HHMMSS, then -1); a folder that does not exist is one line, exit 2."""
    from pnav.commands.record import new_bag_path
    from pnav.errors import PnavError

    first = new_bag_path(tmp_path, "agent", "--record-dir")
    first.mkdir()
    second = new_bag_path(tmp_path, "agent", "--record-dir")
    assert first.name.startswith("agent-") and second != first
    with pytest.raises(PnavError) as error:
        new_bag_path(tmp_path / "absent", "agent", "--record-dir")
    assert "--record-dir" in str(error.value) and "\n" not in str(error.value)


def test_udev_rule_is_well_formed() -> None:
    """GIVEN the udev rule WHEN each active line is parsed THEN every token is a known key with a valid
    operator, and each rule names /dev/pdms, group pdms, mode 0660 (no world access, no root needed)."""
    rules = [
        line
        for line in (DEPLOY / "99-pdms.rules").read_text().splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    assert len(rules) >= 2
    for line in rules:
        tokens = {}
        for token in (part.strip() for part in line.split(", ")):
            match = UDEV_KEY.match(token)
            assert match is not None, f"bad token {token!r}"
            assert match["key"] in UDEV_KEYS
            tokens[(match["key"], match["attr"])] = (match["op"], match["value"])
        assert tokens[("SUBSYSTEM", None)] == ("==", "tty")
        assert tokens[("SYMLINK", None)] == ("+=", "pdms")
        assert tokens[("GROUP", None)] == ("=", "pdms")
        assert tokens[("MODE", None)] == ("=", "0660")
        assert tokens[("ATTRS", "idVendor")][0] == "=="
