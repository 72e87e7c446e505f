"""ROS 2 test fixtures: a DDS domain of each test's own, on loopback only.

Every test gets a domain id no other test on this machine holds (an flock on a file per id, so parallel
test runs in other worktrees never see each other's participants), and a Cyclone DDS configuration that
uses 127.0.0.1 only, with multicast off and unicast discovery to 127.0.0.1.
"""

from __future__ import annotations

import fcntl
import os
import random
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

from pnav.ros.ros2.dds import MAX_DOMAIN_ID, DdsConfig

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:  # the tests' helpers (ros2_peers) import by name
    sys.path.insert(0, HERE)

LOCK_DIR = Path(tempfile.gettempdir()) / "pnav-dds-domains"
FIRST_TEST_DOMAIN = 100  # 0 (ROS 2's default) and the low ids stay free for anything else on the machine
TEST_LEASE_S = 3.0  # a killed peer's endpoints go away after this (Cyclone's default is 10 s)


@pytest.fixture
def dds_domain() -> Iterator[int]:
    """A DDS domain id held by this test alone."""
    LOCK_DIR.mkdir(exist_ok=True)
    candidates = list(range(FIRST_TEST_DOMAIN, MAX_DOMAIN_ID + 1))
    random.Random(os.getpid()).shuffle(candidates)
    for domain in candidates:
        handle = (LOCK_DIR / f"{domain}.lock").open("w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
        return
    pytest.fail(f"every DDS test domain {FIRST_TEST_DOMAIN}..{MAX_DOMAIN_ID} is held by another test")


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
