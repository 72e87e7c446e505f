"""Jetson power sources behind one registry (as python-can does for its interfaces).

A source gives the Jetson's own rails in mW. `tegrastats` runs the NVIDIA binary; `ina3221` reads the
INA3221 monitors through hwmon sysfs. `create_source(name, **options)` builds one by name,
`detect_sources()` lists the ones this machine offers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pnav.errors import PnavError


@dataclass(frozen=True)
class JetsonPower:
    """One reading of the Jetson's rails."""

    source: str
    rails_mw: dict[str, float]
    average_mw: dict[str, float] = field(default_factory=dict)
    voltage_mv: dict[str, float] = field(default_factory=dict)
    current_ma: dict[str, float] = field(default_factory=dict)

    @property
    def total_mw(self) -> float:
        return sum(self.rails_mw.values())


class PowerSource(Protocol):
    name: str

    def read(self) -> JetsonPower | None:
        """The newest reading, or None if the source has none yet."""
        ...

    def close(self) -> None: ...


SourceFactory = Callable[..., PowerSource]
_REGISTRY: dict[str, tuple[SourceFactory, Callable[[], bool]]] = {}


def register_source(name: str, factory: SourceFactory, available: Callable[[], bool]) -> None:
    _REGISTRY[name] = (factory, available)


def registered_sources() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def detect_sources() -> list[str]:
    """The registered sources that can run on this machine."""
    _load_builtin()
    return [name for name, (_, available) in sorted(_REGISTRY.items()) if available()]


def create_source(name: str, **options: Any) -> PowerSource:
    _load_builtin()
    if name not in _REGISTRY:
        raise PnavError(f"unknown Jetson power source {name!r}", f"use one of {', '.join(sorted(_REGISTRY))}")
    factory, _ = _REGISTRY[name]
    return factory(**options)


def _load_builtin() -> None:
    if _REGISTRY:
        return
    from pnav.jetson import hwmon, reader

    register_source("tegrastats", reader.TegrastatsSource, reader.tegrastats_available)
    register_source("ina3221", hwmon.Ina3221Source, hwmon.ina3221_available)
