"""Jetson power sources behind one registry (as python-can does for its interfaces).

A source gives the Jetson's own rails in mW. `tegrastats` runs the NVIDIA binary; `ina3221` reads the
INA3221 monitors through hwmon sysfs; `tegrastats-stream` parses lines someone else produces (a file or
FIFO: `path=`, or fed in-process). `create_source(name, **options)` builds one by name,
`detect_sources()` lists the ones this machine offers, `source_from_spec("tegrastats-stream:PATH")` builds
one from the agent's `--jetson` spec. The reading and the source interface live in pnav.jetson.power,
which the sources import: this registry imports the sources only when asked for one.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pnav.errors import PnavError
from pnav.jetson.power import JetsonPower, PowerSource

__all__ = [
    "JetsonPower",
    "PowerSource",
    "create_source",
    "detect_sources",
    "register_source",
    "registered_sources",
    "source_from_spec",
]


SourceFactory = Callable[..., PowerSource]
_REGISTRY: dict[str, tuple[SourceFactory, Callable[[], bool]]] = {}
_BUILTIN_LOADED = False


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


def source_from_spec(spec: str, **options: Any) -> PowerSource | None:
    """The source a spec names: `none` (None), `auto` (the first this machine offers), a registered name,
    or `tegrastats-stream:PATH` (a file or FIFO; `tegrastats-stream` alone: lines fed in-process).
    options go to the source (e.g. clock=)."""
    name, _, argument = spec.strip().partition(":")
    if name == "none":
        return None
    if name == "auto":
        found = detect_sources()
        if not found:
            raise PnavError(
                "no Jetson power source on this machine (no tegrastats, no INA3221 hwmon)",
                "name one (tegrastats-stream:PATH for lines produced elsewhere) or use none off a Jetson",
            )
        name = found[0]
    if argument:
        if name != "tegrastats-stream":
            raise PnavError(
                f"Jetson power source {name!r} takes no argument (got {spec!r})",
                "write tegrastats, ina3221, tegrastats-stream:PATH, auto or none",
            )
        options["path"] = argument
    _load_builtin()
    if "clock" in options and name == "ina3221":
        options.pop("clock")  # hwmon is read when asked: it has no clock of its own
    return create_source(name, **options)


def _load_builtin() -> None:
    global _BUILTIN_LOADED
    if _BUILTIN_LOADED:
        return
    _BUILTIN_LOADED = True
    from pnav.jetson import hwmon, reader, stream

    _REGISTRY.setdefault("tegrastats", (reader.TegrastatsSource, reader.tegrastats_available))
    _REGISTRY.setdefault("ina3221", (hwmon.Ina3221Source, hwmon.ina3221_available))
    _REGISTRY.setdefault("tegrastats-stream", (stream.TegrastatsStream, stream.stream_available))
