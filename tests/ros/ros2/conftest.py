"""ROS 2 test fixtures: a DDS domain of each test's own, on loopback only.

Every test gets a domain id no other test on this machine holds (an flock on a file per id, so parallel
test runs in other worktrees never see each other's participants), and a Cyclone DDS configuration that
uses 127.0.0.1 only, with multicast off and unicast discovery to 127.0.0.1.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from pnav.errors import PnavError
from pnav.ros.ros2.dds import DdsConfig, DomainLock

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:  # the tests' helpers (ros2_peers) import by name
    sys.path.insert(0, HERE)

FIRST_TEST_DOMAIN = 100  # 0 (ROS 2's default) and the low ids stay free for anything else on the machine
TEST_LEASE_S = 3.0  # a killed peer's endpoints go away after this (Cyclone's default is 10 s)


@pytest.fixture
def dds_domain() -> Iterator[int]:
    """A DDS domain id held by this test alone."""
    try:
        lock = DomainLock.free(FIRST_TEST_DOMAIN, "wait for the other test runs to finish")
    except PnavError as error:
        pytest.fail(str(error))
    try:
        yield lock.domain
    finally:
        lock.close()


@pytest.fixture
def dds_config(dds_domain: int) -> DdsConfig:
    """Loopback only, multicast off, the peer 127.0.0.1, a short lease."""
    return DdsConfig.loopback(dds_domain, lease_s=TEST_LEASE_S)


@pytest.fixture
def dds_env(dds_config: DdsConfig, tmp_path: Path) -> dict[str, str]:
    """The environment that puts another process (a peer, the cyclonedds tool) on the test's domain."""
    env = dict(os.environ)
    env.update(dds_config.environment(tmp_path / "cyclonedds.xml"))
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env
