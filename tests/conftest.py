"""Shared pytest set-up: deterministic hypothesis, the paths of built artefacts, signal dispositions
independent of how pytest was started, and a way to run a command without root's file permissions."""

from __future__ import annotations

import os
import shutil
import signal
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import settings

REPO_ROOT = Path(__file__).resolve().parent.parent
# The helpers every area's tests share (bag_reading) import by name.
if str(REPO_ROOT / "tests") not in sys.path:
    sys.path.insert(0, str(REPO_ROOT / "tests"))
BUILD_DIR = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build"))
SHARED_DATA = REPO_ROOT / "tests" / "data"

settings.register_profile("pnav", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("pnav")

# Capabilities that let root open any file whatever its mode.
FILE_PERMISSION_OVERRIDES = "-dac_override,-dac_read_search"


def pytest_configure(config: pytest.Config) -> None:
    # A shell without job control starts a background job (`make test &`, two suites at once) with
    # SIGINT ignored, and an ignored signal stays ignored across exec: every `pnav` a test starts would
    # ignore the Ctrl-C the test sends it. Tests run as in a terminal, wherever they were started from.
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def unprivileged() -> Callable[[list[str]], list[str]]:
    """Wraps a command so that it runs without root's power to open files whatever their mode: as root,
    through setpriv without CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH (the process keeps its user, so it
    still reads the clone wherever it lives, a folder only root may enter included); as another user, as
    it is. A file of mode 0 (or 0444 for writing) is then as closed to it as to a user without rights."""
    if os.geteuid() != 0:
        return lambda command: command
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("root needs setpriv (util-linux) to run a command without its file permission override")
    prefix = [setpriv, "--inh-caps", "-all", "--bounding-set", FILE_PERMISSION_OVERRIDES, "--"]
    return lambda command: [*prefix, *command]
