"""Test driver: pnav's `ros1` RobotInputs in a process of its own (rospy allows one node per process).

argv[1]: the OPTIONS of `ros1:OPTIONS`. Prints one JSON line per event polled, {"ready": true} once open,
{"error": ...} for an error raised by poll(). Takes JSON commands on stdin: {"op": "apply", knobs...},
{"op": "publish", "values": {...}, "stamp_s": s}, {"op": "stream", "values": {...}, "rate_hz": r, "count": n}
(published every 1/r s of the clock, n times), {"op": "state"}, {"op": "quit"}.
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from dataclasses import fields, is_dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from pnav.clock import MonotonicClock
from pnav.errors import PnavError
from pnav.ros.ros1.inputs import Ros1Inputs


def plain(value: Any) -> Any:
    """A JSON-able view: arrays as their first 8 values and length, dataclasses as dicts."""
    if isinstance(value, np.ndarray):
        return {
            "first": [float(v) for v in value.reshape(-1)[:8]],
            "len": int(value.size),
            "shape": list(value.shape),
        }
    if is_dataclass(value):
        return {field.name: plain(getattr(value, field.name)) for field in fields(value)}
    if isinstance(value, (tuple, list)):
        return [plain(item) for item in value]
    if isinstance(value, (np.bool_, np.integer, np.floating)):
        return value.item()
    return value if isinstance(value, (int, float, str, bool)) or value is None else str(value)


def summary(event: Any, now_s: float) -> dict[str, Any]:
    found: dict[str, Any] = {"event": type(event).__name__, "age_s": now_s - event.stamp_s}
    for name, value in plain(event).items():
        if isinstance(value, dict) and "first" in value:
            found[name], found[f"{name}_len"] = value["first"], value["len"]
        else:
            found[name] = value
    return found


def emit(record: dict[str, Any]) -> None:
    print(json.dumps(record), flush=True)


def main() -> int:
    clock = MonotonicClock()
    inputs = Ros1Inputs.from_spec(sys.argv[1] if len(sys.argv) > 1 else "", clock)
    try:
        inputs.open()
    except PnavError as error:
        emit({"open_error": str(error)})
        return 2
    commands: queue.Queue[dict[str, Any]] = queue.Queue()

    def read() -> None:
        for line in sys.stdin:
            commands.put(json.loads(line))
        commands.put({"op": "quit"})

    threading.Thread(target=read, daemon=True).start()
    emit({"ready": True})
    stream: dict[str, Any] = {}
    while True:
        now_s = clock.now_s()
        if stream and now_s >= stream["next_s"]:
            assert inputs.outputs is not None
            inputs.outputs.publish_many(stream["values"], now_s)
            stream["next_s"] += 1.0 / stream["rate_hz"]
            stream["count"] -= 1
            if stream["count"] <= 0:
                emit({"streamed": True})
                stream = {}
        try:
            for event in inputs.poll(now_s):
                emit(summary(event, now_s))
        except PnavError as error:
            emit({"error": str(error)})
        try:
            command = commands.get(timeout=0.002 if stream else 0.01)
        except queue.Empty:
            continue
        op = command.pop("op")
        if op == "quit":
            break
        if op == "apply":
            started = time.monotonic()
            settled = inputs.apply(SimpleNamespace(**command))
            emit({"applied": settled, "apply_s": time.monotonic() - started})
        elif op == "publish":
            assert inputs.outputs is not None
            inputs.outputs.publish_many(command["values"], command["stamp_s"])
            emit({"published": sorted(command["values"])})
        elif op == "stream":
            stream = dict(command, next_s=clock.now_s())
        elif op == "state":
            emit(
                {
                    "state": {
                        server: {
                            name: vars(state) | {"settled": state.settled}
                            for name, state in client.states().items()
                        }
                        for server, client in inputs.clients.items()
                    },
                    "calls": {server: client.calls for server, client in inputs.clients.items()},
                    "counters": {role: vars(counter) for role, counter in inputs.counters.items()},
                    "master_online": inputs.master_online,
                    "master_returns": inputs.node.master_returns if inputs.node else 0,
                }
            )
    inputs.close()
    emit({"closed": True})
    return 0


if __name__ == "__main__":
    sys.exit(main())
