"""Shared pytest set-up: deterministic hypothesis, and the paths of built artefacts."""

from __future__ import annotations

import os
from pathlib import Path

from hypothesis import settings

REPO_ROOT = Path(__file__).resolve().parent.parent
BUILD_DIR = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build"))
SHARED_DATA = REPO_ROOT / "tests" / "data"

settings.register_profile("pnav", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("pnav")
