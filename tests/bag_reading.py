"""Reading back what the agent recorded, for the tests of the agent and of the rig."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader


def read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Every message of the bag by topic: (log time ns, message)."""
    found: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        for connection, stamp_ns, raw in reader.messages():
            found.setdefault(connection.topic, []).append(
                (stamp_ns, reader.deserialize(raw, connection.msgtype))
            )
    return found
