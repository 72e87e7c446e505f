"""The host distribution installs and works alone: a robot gets `pnav` without the simulator or the rig.

The host wheel is built from host/ (offline, no build isolation) and installed with --no-deps into a fresh
venv; its real dependencies are the very distributions this venv has installed, linked in by the files
their RECORD lists, following the wheel's own Requires-Dist (so a host module that needed an undeclared
package, e.g. Box2D or scipy, would fail to import there).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from email.parser import Parser
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO_ROOT = Path(__file__).resolve().parent.parent
HOST = REPO_ROOT / "host"
NANO_LOG = REPO_ROOT / "tests" / "data" / "tegrastats" / "xavier_nano.txt"
PLUGIN_COMMANDS = {"board", "drives", "sim"}
OFFLINE = {**os.environ, "PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}


def _run(*args: str | Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(arg) for arg in args], capture_output=True, text=True, timeout=300, check=False, env=env
    )


def _wheel_requirements(wheel: Path) -> list[Requirement]:
    with zipfile.ZipFile(wheel) as archive:
        name = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        metadata = Parser().parsestr(archive.read(name).decode())
    return [Requirement(text) for text in metadata.get_all("Requires-Dist") or []]


def _applies(requirement: Requirement, extras: set[str]) -> bool:
    if requirement.marker is None:
        return True
    return any(requirement.marker.evaluate({"extra": extra}) for extra in extras | {""})


def _dependency_closure(requirements: list[Requirement]) -> dict[str, Path]:
    """Every installed distribution the requirements need (no extras), transitively: name -> its root."""
    closure: dict[str, Path] = {}
    pending = [(r, set[str]()) for r in requirements if _applies(r, set())]
    while pending:
        requirement, _ = pending.pop()
        key = canonicalize_name(requirement.name)
        if key in closure:
            continue
        try:
            dist = distribution(requirement.name)
        except PackageNotFoundError:
            pytest.fail(f"the host needs {requirement}, which this venv does not have: run `make setup`")
        closure[key] = Path(str(dist.locate_file("")))
        for text in dist.requires or []:
            nested = Requirement(text)
            if _applies(nested, set(requirement.extras)):
                pending.append((nested, set(nested.extras)))
    return closure


def _link_installed(names: dict[str, Path], site_packages: Path) -> int:
    """Links each distribution's top-level files and folders (from its RECORD) into site_packages."""
    linked = 0
    for name in names:
        dist = distribution(name)
        files = dist.files
        assert files is not None, f"{name} has no RECORD: cannot tell its files"
        for top in sorted({f.parts[0] for f in files if f.parts and f.parts[0] != ".."}):
            source = Path(str(dist.locate_file(top)))
            target = site_packages / top
            if source.exists() and not target.exists():
                target.symlink_to(source, target_is_directory=source.is_dir())
                linked += 1
    return linked


@pytest.fixture(scope="module")
def host_alone(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the host wheel (--no-deps) and its real dependencies, nothing else. Returns it."""
    work = tmp_path_factory.mktemp("host-alone")
    source = work / "host"
    shutil.copytree(HOST, source, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "build"))
    built = _run(
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "--no-deps",
        "--no-build-isolation",
        "-w",
        work / "dist",
        source,
        env=OFFLINE,
    )
    assert built.returncode == 0, built.stdout + built.stderr
    (wheel,) = (work / "dist").glob("pnav-*.whl")
    venv = work / "venv"
    made = _run(sys.executable, "-m", "venv", "--without-pip", venv)
    assert made.returncode == 0, made.stderr
    python = venv / "bin" / "python"
    installed = _run(
        sys.executable,
        "-m",
        "pip",
        "--python",
        python,
        "install",
        "--no-deps",
        "--no-index",
        wheel,
        env=OFFLINE,
    )
    assert installed.returncode == 0, installed.stdout + installed.stderr
    site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))").stdout.strip())
    requirements = _wheel_requirements(wheel)
    names = {canonicalize_name(r.name) for r in requirements if _applies(r, set())}
    assert "mcap" in names
    assert not names & {"pnav-sim", "pnav-hil", "box2d", "shapely", "scipy", "pillow", "scikit-learn"}
    assert _link_installed(_dependency_closure(requirements), site) > 0
    return venv


def _in_venv(venv: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run(
        [str(venv / "bin" / args[0]), *args[1:]],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=env,
        cwd=venv,  # not the repository: nothing of the checkout may leak onto sys.path
    )


def test_host_alone_gives_a_working_pnav_without_sim_and_rig_commands(host_alone: Path) -> None:
    """GIVEN the host distribution installed alone WHEN `pnav --help` runs THEN it succeeds with no warning,
    lists every host command and none of the simulator's or the rig's."""
    result = _in_venv(host_alone, "pnav", "--help")
    assert result.returncode == 0 and result.stderr == "", result.stderr
    listed = {line.split()[0] for line in result.stdout.splitlines() if line.startswith("    ")}
    host_commands = {p.stem for p in (HOST / "pnav" / "commands").glob("*.py") if p.stem != "__init__"}
    assert host_commands <= listed and not PLUGIN_COMMANDS & listed, listed
    unknown = _in_venv(host_alone, "pnav", "sim", "run")
    assert unknown.returncode == 2 and "invalid choice: 'sim'" in unknown.stderr


def test_host_alone_runs_a_host_command(host_alone: Path) -> None:
    """GIVEN the host installed alone WHEN `pnav tegrastats FILE --json` parses the real Nano line
    THEN it prints the samples and the summary (4 parsed, 0 skipped), from the installed package."""
    result = _in_venv(host_alone, "pnav", "tegrastats", str(NANO_LOG), "--json")
    assert result.returncode == 0, result.stderr
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert lines[-1]["summary"]["lines_parsed"] == 4 and lines[-1]["summary"]["lines_skipped"] == 0
    assert lines[0]["total_from"] == "POM_5V_IN"
    where = _in_venv(host_alone, "python", "-c", "import pnav; print(pnav.__file__)")
    assert where.stdout.startswith(str(host_alone)), where.stdout


def test_host_alone_cannot_import_sim_or_rig_and_every_host_module_imports(host_alone: Path) -> None:
    """GIVEN the host installed alone WHEN pnav_sim and pnav_hil are imported THEN neither exists; and WHEN
    every module of the installed pnav package is imported THEN each imports (the host needs nothing that
    its distribution does not declare), except the modules of the ros2 extra, which each refuse in one line
    naming pnav[ros2]."""
    for package in ("pnav_sim", "pnav_hil"):
        result = _in_venv(host_alone, "python", "-c", f"import {package}")
        assert result.returncode == 1 and f"No module named '{package}'" in result.stderr
    # pnav.ros.ros2 belongs to the extra pnav[ros2] (cyclonedds): without it, its modules refuse with the
    # one-line error that names the extra.
    walk = (
        "import importlib, pkgutil, pnav\n"
        "from pnav.errors import PnavError\n"
        "names = [m.name for m in pkgutil.walk_packages(pnav.__path__, 'pnav.')]\n"
        "refused = 0\n"
        "for name in names:\n"
        "    if name == 'pnav.__main__': continue\n"
        "    try: importlib.import_module(name)\n"
        "    except PnavError as error:\n"
        "        assert name.startswith('pnav.ros.ros2.') and \"pnav[ros2]\" in str(error), (name, error)\n"
        "        refused += 1\n"
        "print(len(names), refused)\n"
    )
    result = _in_venv(host_alone, "python", "-c", walk)
    assert result.returncode == 0, result.stderr
    imported, refused = (int(word) for word in result.stdout.split())
    assert imported >= 30 and refused >= 1
