"""dynamic_reconfigure: setting amcl's and move_base's parameters from pnav, and serving them (the virtual
robot), on dynamic_reconfigure's own wire (its Reconfigure service `<node>/set_parameters`, its Config
encoding).

`ReconfigureClient` never blocks its caller: `request()` queues the values (the newest of each name wins)
and a worker thread makes the call. A call has a deadline: a server that never answers is given up after
`timeout_s` (its connection is shut, which ends the blocked read) and tried again `retry_period_s` later.
What the server answered is the truth: the value it holds (a server clamps to its range) is `confirmed`,
and a value is never reported set before its server said so.

`config_type()` builds what dynamic_reconfigure's Server takes from a catkin-generated Config module (its
description, defaults, ranges), from a table of parameters: the virtual robot serves amcl's and
move_base's parameters with the names, types and ranges of their .cfg files (AMCL_PARAMETERS,
MOVE_BASE_PARAMETERS: the subset pnav sets, with the navigation stack's ranges).
"""

from __future__ import annotations

import math
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from pnav.errors import PnavError
from pnav.ros.ros1 import ros1_module
from pnav.ros.ros1.node import MASTER_FIX, master_proxy, master_uri

Value = int | float | bool | str


@dataclass(frozen=True)
class Parameter:
    """One dynamic_reconfigure parameter as a .cfg file declares it (gen.add)."""

    name: str
    kind: str  # "int", "double", "bool", "str"
    default: Value
    minimum: Value
    maximum: Value
    description: str
    level: int = 0


# amcl/cfg/AMCL.cfg and move_base/cfg/MoveBase.cfg (ros-planning/navigation, noetic): what pnav sets.
AMCL_PARAMETERS = (
    Parameter("min_particles", "int", 100, 0, 1000, "Minimum allowed number of particles."),
    Parameter("max_particles", "int", 5000, 0, 10000, "Maximum allowed number of particles."),
    Parameter("laser_max_beams", "int", 30, 0, 100, "Evenly spaced beams of each scan used in the update."),
)
MOVE_BASE_PARAMETERS = (
    Parameter("controller_frequency", "double", 20.0, 0.0, 100.0, "Control loop rate in Hz."),
    Parameter("planner_frequency", "double", 0.0, 0.0, 100.0, "Global planning loop rate in Hz."),
)


def config_type(parameters: Sequence[Parameter], name: str = "Default") -> Any:
    """What dynamic_reconfigure.server.Server needs of a generated `<Name>Config` module."""
    description = {
        "name": name,
        "type": "",
        "state": True,
        "cstate": "true",
        "id": 0,
        "parent": 0,
        "parameters": [
            {
                "name": p.name,
                "type": p.kind,
                "default": p.default,
                "level": p.level,
                "description": p.description,
                "min": p.minimum,
                "max": p.maximum,
                "edit_method": "",
                "ctype": {"int": "int", "double": "double", "bool": "bool", "str": "std::string"}[p.kind],
                "cconsttype": "const "
                + {"int": "int", "double": "double", "bool": "bool"}.get(p.kind, "char * const"),
            }
            for p in parameters
        ],
        "groups": [],
        "class": "DEFAULT",
        "parentclass": "",
        "parentname": name,
        "field": "default",
        "upper": "DEFAULT",
        "lower": "groups",
    }
    all_level = 0
    for p in parameters:
        all_level |= p.level
    return SimpleNamespace(
        config_description=description,
        defaults={p.name: p.default for p in parameters},
        min={p.name: p.minimum for p in parameters},
        max={p.name: p.maximum for p in parameters},
        level={p.name: p.level for p in parameters},
        type={p.name: p.kind for p in parameters},
        all_level=all_level,
    )


@dataclass(frozen=True)
class ParameterState:
    """Where one parameter stands: what pnav asked for, what the server last said it holds, the last error."""

    requested: Value | None
    confirmed: Value | None
    error: str
    attempts: int

    @property
    def settled(self) -> bool:
        return self.requested is None or _same(self.requested, self.confirmed)


def _same(a: Value | None, b: Value | None) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        return a is not None and b is not None and math.isclose(float(a), float(b), rel_tol=1e-9)
    return a == b


class ReconfigureClient:
    """Sets parameters of one dynamic_reconfigure server (`node`, e.g. /amcl) without blocking the caller."""

    def __init__(self, node: str, *, timeout_s: float = 2.0, retry_period_s: float = 1.0) -> None:
        self.node = node.rstrip("/")
        self.service = f"{self.node}/set_parameters"
        self.timeout_s = timeout_s
        self.retry_period_s = retry_period_s
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: dict[str, Value] = {}
        self._requested: dict[str, Value] = {}
        self._confirmed: dict[str, Value] = {}
        self._errors: dict[str, str] = {}
        self._attempts: dict[str, int] = {}
        self._calls = 0
        self._stop = False
        self._reported = ""
        self._thread = threading.Thread(target=self._run, name=f"pnav-reconfigure{self.node}", daemon=True)
        self._thread.start()

    def request(self, values: Mapping[str, Value]) -> None:
        """Ask the server to take `values` (sent soon; the newest value of each name wins)."""
        with self._lock:
            for name, value in values.items():
                if self._requested.get(name) == value and _same(value, self._confirmed.get(name)):
                    continue
                self._requested[name] = value
                self._pending[name] = value
            if self._pending:
                self._wake.notify_all()

    def resend(self) -> None:
        """Send every requested value again (the server may have restarted with its defaults)."""
        with self._lock:
            self._pending.update(self._requested)
            self._wake.notify_all()

    def state(self, name: str) -> ParameterState:
        with self._lock:
            return ParameterState(
                self._requested.get(name),
                self._confirmed.get(name),
                self._errors.get(name, ""),
                self._attempts.get(name, 0),
            )

    def states(self) -> dict[str, ParameterState]:
        with self._lock:
            names = list(self._requested)
        return {name: self.state(name) for name in names}

    @property
    def calls(self) -> int:
        with self._lock:
            return self._calls

    def wait_settled(self, timeout_s: float) -> bool:
        """Wait until the server confirmed every requested value (True) or timeout_s passes (False)."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._pending:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wake.wait(min(remaining, 0.05))
            return True

    def close(self) -> None:
        with self._lock:
            self._stop = True
            self._wake.notify_all()
        self._thread.join(timeout=self.timeout_s + 1.0)

    def _run(self) -> None:
        retry_at = 0.0
        while True:
            with self._lock:
                while not self._stop and (not self._pending or time.monotonic() < retry_at):
                    wait_s = None if not self._pending else max(0.0, retry_at - time.monotonic())
                    self._wake.wait(wait_s)
                if self._stop:
                    return
                batch = dict(self._pending)
                for name in batch:
                    self._attempts[name] = self._attempts.get(name, 0) + 1
                self._calls += 1
            try:
                held = self._call(batch)
            except PnavError as error:
                with self._lock:
                    for name in batch:
                        self._errors[name] = str(error)
                self._report(str(error))
                retry_at = time.monotonic() + self.retry_period_s
                continue
            with self._lock:
                for name, value in batch.items():
                    if name in held:
                        self._confirmed[name] = held[name]
                        self._errors[name] = (
                            "" if _same(value, held[name]) else f"{self.node} holds {name} = {held[name]}"
                        )
                    else:
                        self._errors[name] = f"{self.node} has no parameter {name}"
                    if self._pending.get(name) == value:
                        del self._pending[name]
                self._wake.notify_all()
            self._report("")

    def _report(self, problem: str) -> None:
        """One line on stderr when the state of this server's calls changes (not one per retry)."""
        if problem == self._reported:
            return
        self._reported = problem
        if problem:
            print(f"pnav: {problem}; retrying every {self.retry_period_s:g} s", file=sys.stderr)
        else:
            print(f"pnav: {self.node} takes pnav's parameters again", file=sys.stderr)

    def _call(self, values: Mapping[str, Value]) -> dict[str, Value]:
        """One set_parameters call with a deadline; the values the server holds after it."""
        rospy = ros1_module("rospy")
        encoding = ros1_module("dynamic_reconfigure.encoding")
        service_types = ros1_module("dynamic_reconfigure.srv")
        tcpros_service = ros1_module("rospy.impl.tcpros_service")
        tcpros_base = ros1_module("rospy.impl.tcpros_base")
        try:
            code, message, uri = master_proxy(master_uri(), self.timeout_s).lookupService(
                rospy.get_name(), self.service
            )
        except (OSError, xmlrpc.client.Error) as error:
            raise PnavError(
                f"{self.service}: the ROS master cannot be reached ({error})", MASTER_FIX
            ) from error
        if code != 1:
            raise PnavError(
                f"{self.service} is not offered ({message})",
                f"start {self.node}, or name it with ros1:OPTIONS",
            )
        host, port = rospy.core.parse_rosrpc_uri(uri)
        request = service_types.ReconfigureRequest(encoding.encode_config(dict(values)))
        protocol = tcpros_service.TCPROSServiceClient(self.service, service_types.Reconfigure)
        transport = tcpros_base.TCPROSTransport(protocol, self.service)
        deadline = threading.Timer(self.timeout_s, transport.close)
        deadline.daemon = True
        deadline.start()
        started = time.monotonic()
        try:
            transport.connect(host, port, uri, timeout=self.timeout_s)
            transport.send_message(request, 1)
            responses = transport.receive_once()
        except Exception as error:  # rospy raises its transport errors and socket errors alike
            waited = time.monotonic() - started
            if waited >= self.timeout_s * 0.99:
                raise PnavError(f"{self.service} did not answer within {self.timeout_s:g} s") from error
            raise PnavError(f"{self.service} failed: {error}") from error
        finally:
            deadline.cancel()
            transport.close()
        if len(responses) != 1:
            raise PnavError(f"{self.service} answered {len(responses)} responses, not one")
        config = encoding.decode_config(responses[0].config)
        return {name: config[name] for name in values if name in config}
