"""The loop's waypoints from a file, as `pnav rig --waypoints` and `pnav experiment --waypoints` read it."""

from __future__ import annotations

import math
from pathlib import Path

from pnav.errors import PnavError
from pnav_sim.world.layouts import Point

MAX_WAYPOINTS = 100


def read_waypoints(path: Path) -> tuple[Point, ...]:
    """Waypoints in the map frame, one `x y` (or `x, y`) in metres per line; `#` starts a comment."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise PnavError(
            f"--waypoints {path} cannot be read ({error.strerror or error})",
            "give a text file with one `x y` pair in metres per line",
        ) from None
    points: list[Point] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].replace(",", " ").split()
        if not line:
            continue
        try:
            values = [float(item) for item in line]
        except ValueError:
            values = []
        if len(values) != 2 or not all(math.isfinite(value) for value in values):
            raise PnavError(
                f"--waypoints {path}: line {number} ({raw.strip()!r}) is not `x y`",
                "write one pair of numbers in metres per line (map frame)",
            )
        points.append((values[0], values[1]))
    if not 2 <= len(points) <= MAX_WAYPOINTS:
        raise PnavError(
            f"--waypoints {path} holds {len(points)} waypoints", f"give 2..{MAX_WAYPOINTS} waypoints"
        )
    return tuple(points)
