"""ROS 1 tests: each test gets a private roscore on a free loopback port (ros1_graph.RosGraph), its
ROS_HOME and logs in the test's temporary folder. They skip, saying why, only where Debian's ROS 1 is not
installed (make setup installs it, CI runs make setup)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)

from ros1_graph import RosGraph, ros1_installable, ros1_missing  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def ros_graph(tmp_path: Path) -> Iterator[RosGraph]:
    """A running roscore of this test alone; every process started on it is stopped at the end."""
    missing = ros1_missing()
    if missing:
        if ros1_installable():  # Debian offers it: not installing it is a set-up fault, not a reason to skip
            pytest.fail(f"{missing}; run make setup")
        pytest.skip(f"{missing}, and this machine's package manager offers no ROS 1")
    graph = RosGraph(tmp_path, REPO_ROOT)
    graph.start_master()
    try:
        yield graph
    finally:
        graph.close()
