"""Fault knobs of the rig, and the plan that turns them on and off in simulated time.

Each fault is a FaultSpec (name, at_s, optional duration_s and parameters); the rig starts it at the first
step at or after at_s and ends it duration_s later (a fault without an end lasts to the end of the run).
What each does (FAULTS): only what a real robot would show at its interfaces.

`refuse_writes` makes sysfs files refuse writes the way a locked-down kernel interface does, with an error
on write(): read-only modes for a user, and for root (who ignores modes) the file's immutable attribute.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from pnav.errors import PnavError

FAULTS: dict[str, str] = {
    "board-reset": "the board resets mid-run (a brown-out or the USB auto-reset)",
    "serial-unplug": "the board's USB cable is pulled, and plugged back after duration_s (default 2 s)",
    "drive-heartbeat": "a drive (node_id, default the first) stops its heartbeat (for duration_s, or for "
    "good)",
    "can-vanish": "the CAN adapter vanishes: nothing passes either way (back after duration_s, or never)",
    "dvfs-refused": "the CPU and GPU clock files refuse every write (for duration_s, or for good)",
    "person-ahead": "a person steps in front of the robot (distance_m ahead, default 0.8 m) for duration_s "
    "(default 5 s)",
}
DEFAULT_DURATION_S = {"serial-unplug": 2.0, "person-ahead": 5.0}
DEFAULT_PERSON_DISTANCE_M = 0.8
# linux/fs.h: FS_IOC_GETFLAGS / FS_IOC_SETFLAGS (_IOR/_IOW('f', 1/2, long) on 64-bit) and FS_IMMUTABLE_FL.
FS_IOC_GETFLAGS = 0x80086601
FS_IOC_SETFLAGS = 0x40086602
FS_IMMUTABLE_FL = 0x00000010


@dataclass(frozen=True)
class FaultSpec:
    name: str
    at_s: float
    duration_s: float | None = None
    node_id: int | None = None
    distance_m: float | None = None

    def __post_init__(self) -> None:
        if self.name not in FAULTS:
            raise PnavError(f"unknown fault {self.name!r}", f"use one of {', '.join(FAULTS)}")
        if not self.at_s >= 0.0:
            raise PnavError(f"fault {self.name} at {self.at_s} s", "give a time >= 0 s of simulated time")
        if self.duration_s is not None and not self.duration_s > 0.0:
            raise PnavError(f"fault {self.name} lasting {self.duration_s} s", "give a duration > 0 s")

    @property
    def end_s(self) -> float | None:
        duration = self.duration_s if self.duration_s is not None else DEFAULT_DURATION_S.get(self.name)
        return None if duration is None else self.at_s + duration

    @classmethod
    def parse(cls, text: str) -> FaultSpec:
        """NAME@AT_S[+DURATION_S][,key=value...], e.g. serial-unplug@12, person-ahead@8+4,distance_m=1.0."""
        head, *options = text.split(",")
        name, at, at_text = head.partition("@")
        if not at:
            raise PnavError(f"fault {text!r} has no time", "write NAME@SECONDS, e.g. board-reset@10")
        start_text, plus, duration_text = at_text.partition("+")
        values: dict[str, Any] = {}
        try:
            values["at_s"] = float(start_text)
            if plus:
                values["duration_s"] = float(duration_text)
            for option in options:
                key, equals, value = option.partition("=")
                if key not in ("node_id", "distance_m") or not equals:
                    raise PnavError(f"fault option {option!r}", "use node_id=N or distance_m=M")
                values[key] = int(value) if key == "node_id" else float(value)
        except ValueError:
            raise PnavError(
                f"fault {text!r} has a number that is not one", "write e.g. can-vanish@5+3"
            ) from None
        return cls(name, **values)


@dataclass
class FaultRecord:
    """A fault as the rig injected it: when it began and ended (None: still on at the end) and details."""

    name: str
    at_s: float
    until_s: float | None = None
    detail: dict[str, Any] = field(default_factory=dict)


class FaultKnobs(Protocol):
    """What the rig offers the fault plan (hil/pnav_hil/rig/assembly.py implements it)."""

    def reset_board(self) -> None: ...
    def unplug_board(self) -> None: ...
    def plug_board(self) -> None: ...
    def stop_drive_heartbeat(self, node_id: int | None) -> int: ...
    def restart_drive_heartbeat(self, node_id: int) -> None: ...
    def cut_can(self) -> None: ...
    def restore_can(self) -> None: ...
    def refuse_dvfs(self) -> list[str]: ...
    def allow_dvfs(self) -> None: ...
    def person_ahead(self, distance_m: float) -> tuple[int, tuple[float, float]]: ...
    def person_leaves(self, index: int) -> None: ...


class FaultPlan:
    """Starts and ends the planned faults as simulated time passes; `records` is what was injected."""

    def __init__(self, faults: Iterable[FaultSpec], knobs: FaultKnobs) -> None:
        self._waiting = sorted(faults, key=lambda spec: spec.at_s)
        self._knobs = knobs
        self._active: list[tuple[FaultSpec, FaultRecord, Callable[[], None]]] = []
        self.records: list[FaultRecord] = []

    def step(self, now_s: float) -> None:
        for active in list(self._active):
            spec, record, end = active
            if spec.end_s is not None and now_s >= spec.end_s - 1e-9:
                end()
                record.until_s = now_s
                self._active.remove(active)
        while self._waiting and now_s >= self._waiting[0].at_s - 1e-9:
            spec = self._waiting.pop(0)
            record = FaultRecord(spec.name, now_s)
            self.records.append(record)
            self._active.append((spec, record, self._start(spec, record)))

    def _start(self, spec: FaultSpec, record: FaultRecord) -> Callable[[], None]:
        knobs = self._knobs
        if spec.name == "board-reset":
            knobs.reset_board()
            record.until_s = record.at_s
            return lambda: None
        if spec.name == "serial-unplug":
            knobs.unplug_board()
            return knobs.plug_board
        if spec.name == "drive-heartbeat":
            node_id = knobs.stop_drive_heartbeat(spec.node_id)
            record.detail["node_id"] = node_id
            return lambda: knobs.restart_drive_heartbeat(node_id)
        if spec.name == "can-vanish":
            knobs.cut_can()
            return knobs.restore_can
        if spec.name == "dvfs-refused":
            record.detail["files"] = knobs.refuse_dvfs()
            return knobs.allow_dvfs
        distance_m = spec.distance_m if spec.distance_m is not None else DEFAULT_PERSON_DISTANCE_M
        index, (x, y) = knobs.person_ahead(distance_m)
        record.detail.update(x_m=round(x, 4), y_m=round(y, 4), distance_m=distance_m)
        return lambda: knobs.person_leaves(index)

    def end_all(self) -> None:
        """Ends every fault still on (the run is over); their records keep until_s None."""
        for _spec, _record, end in self._active:
            with contextlib.suppress(Exception):
                end()
        self._active.clear()


def _set_immutable(path: Path, on: bool) -> bool:
    """Sets or clears the immutable attribute (ext4, xfs, btrfs); False where the filesystem has none."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError:
        return False
    try:
        flags = struct.unpack("l", fcntl.ioctl(fd, FS_IOC_GETFLAGS, struct.pack("l", 0)))[0]
        flags = flags | FS_IMMUTABLE_FL if on else flags & ~FS_IMMUTABLE_FL
        fcntl.ioctl(fd, FS_IOC_SETFLAGS, struct.pack("l", flags))
    except OSError:
        return False
    finally:
        os.close(fd)
    return True


def _write_refused(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError:
        return True
    os.close(fd)
    return False


class RefusedWrites:
    """Files that refuse writes until allow(); the modes and attributes they had come back then."""

    def __init__(self, paths: Iterable[Path]) -> None:
        self.paths = [Path(path) for path in paths]
        self._modes: Mapping[Path, int] = {}
        self._immutable: list[Path] = []

    def refuse(self) -> None:
        self._modes = {path: path.stat().st_mode for path in self.paths}
        for path in self.paths:
            path.chmod(0o444)
            # root: modes do not stop it, the immutable attribute does
            if not _write_refused(path) and _set_immutable(path, True):
                self._immutable.append(path)
            if not _write_refused(path):
                self.allow()
                raise PnavError(
                    f"{path} cannot be made to refuse writes here (root on a filesystem without the "
                    "immutable attribute)",
                    "run the rig as a user, or keep its work folder on ext4, xfs or btrfs",
                )

    def allow(self) -> None:
        for path in self._immutable:
            _set_immutable(path, False)
        self._immutable = []
        for path, mode in self._modes.items():
            with contextlib.suppress(OSError):
                path.chmod(mode)
        self._modes = {}
