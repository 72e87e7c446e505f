"""A TEST DOUBLE for NVIDIA's tegrastats binary, which cannot run off a Jetson: a shell script that honours
--interval and prints the real captured lines of tests/data/tegrastats/xavier_nano.txt plus one
malformed line, in a loop, until it is stopped. It writes its arguments to args.txt beside itself, so a
test can check how it was started."""

from __future__ import annotations

import stat
from pathlib import Path

REAL = Path(__file__).resolve().parent.parent / "data" / "tegrastats" / "xavier_nano.txt"


def sample_lines(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines() if line.strip() and not line.startswith("#")]


def fake_tegrastats(tmp_path: Path) -> Path:
    """Writes the script as tmp_path/tegrastats and returns its path."""
    lines = tmp_path / "lines.txt"
    lines.write_text("\n".join([*sample_lines(REAL), "garbage line"]) + "\n")
    script = tmp_path / "tegrastats"
    script.write_text(
        "#!/bin/sh\n"
        f'echo "$@" > "{tmp_path / "args.txt"}"\n'
        'interval=1000\nwhile [ $# -gt 0 ]; do [ "$1" = --interval ] && interval=$2; shift; done\n'
        'delay=$(awk "BEGIN {print $interval/1000}")\n'
        f'while true; do cat "{lines}"; sleep "$delay"; done\n'
    )
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return script
