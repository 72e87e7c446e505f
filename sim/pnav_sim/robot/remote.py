"""`sim:SOCKET`: the agent's RobotInputs on a virtual robot in another process (`pnav rig --realtime`).

    pnav agent ... --inputs sim:/tmp/rig/inputs.sock

open() connects to the rig's Unix socket and reads its hello; poll() returns what has arrived since, in
stamp order (stamps already on the agent's monotonic clock); apply() sends the settings and waits up to
APPLY_TIMEOUT_S for the robot's answer. The robot's side is pnav_sim.robot.server. This module loads no
part of the simulation (no world, no Box2D): the agent's process holds only what arrives on the socket.
"""

from __future__ import annotations

import contextlib
import select
import socket
import time
from pathlib import Path
from typing import Any

from pnav.agent.inputs import RobotInputs
from pnav.errors import PnavError
from pnav_sim.robot.events import InputEvent, NavigationSettings
from pnav_sim.robot.wire import VERSION, decode_event, encode_settings, take_message

CONNECT_TIMEOUT_S = 5.0
APPLY_TIMEOUT_S = 1.0
RECEIVE_BYTES = 1 << 20


class SimSocketInputs(RobotInputs):
    name = "sim"

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._socket: socket.socket | None = None
        self._buffer = bytearray()
        self._events: list[InputEvent] = []
        self._next_id = 0
        self.offset_s = 0.0
        self.received = 0
        self.refused: list[str] = []
        self.lost = False

    def open(self) -> None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(CONNECT_TIMEOUT_S)
        try:
            sock.connect(str(self.path))
        except OSError as error:
            sock.close()
            raise PnavError(
                f"cannot reach the virtual robot at {self.path} ({error.strerror or error})",
                "start `pnav rig --realtime` first and give its inputs socket",
            ) from error
        self._socket = sock
        hello = self._wait_for("hello", CONNECT_TIMEOUT_S)
        if hello.get("version") != VERSION:
            self.close()
            raise PnavError(
                f"the virtual robot at {self.path} speaks version {hello.get('version')}, not {VERSION}",
                "run the agent and the rig from the same pnav installation",
            )
        self.offset_s = float(hello.get("offset_s", 0.0))
        sock.setblocking(False)

    def _read(self, timeout_s: float) -> bool:
        """Reads what is there (waiting up to timeout_s for the first bytes); False when the robot is gone."""
        sock = self._socket
        if sock is None:
            return False
        readable, _, _ = select.select([sock], [], [], timeout_s)
        if not readable:
            return True
        try:
            chunk = sock.recv(RECEIVE_BYTES)
        except (BlockingIOError, InterruptedError):
            return True
        except OSError:
            chunk = b""
        if not chunk:
            return False
        self._buffer.extend(chunk)
        return True

    def _messages(self) -> list[dict[str, Any]]:
        """Decodes what is complete: events are queued, anything else is returned."""
        others = []
        while (message := take_message(self._buffer)) is not None:
            header, arrays = message
            if header.get("kind") == "event":
                self._events.append(decode_event(header, arrays))
                self.received += 1
            else:
                others.append(header)
        return others

    def _wait_for(self, kind: str, timeout_s: float, request_id: int | None = None) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            for header in self._messages():
                if header.get("kind") == kind and (request_id is None or header.get("id") == request_id):
                    return header
            left_s = deadline - time.monotonic()
            if left_s <= 0:
                raise PnavError(
                    f"the virtual robot at {self.path} sent no {kind} within {timeout_s:g} s",
                    "check that `pnav rig --realtime` is running",
                )
            if not self._read(min(left_s, 0.05)):
                raise PnavError(f"the virtual robot at {self.path} went away", "start the rig again")

    def poll(self, now_s: float) -> list[InputEvent]:
        """What has arrived, in stamp order. A robot that went away sends nothing more (`lost`): the
        agent's parts then see their inputs age, as on a robot whose stack stopped."""
        sock = self._socket
        if sock is None:
            raise PnavError("the sim inputs are not open", "call open() first")
        while not self.lost and select.select([sock], [], [], 0.0)[0]:
            self.lost = not self._read(0.0)
        self._messages()
        events, self._events = self._events, []
        events.sort(key=lambda event: event.stamp_s)
        return events

    def apply(self, settings: NavigationSettings) -> bool:
        sock = self._socket
        if sock is None:
            raise PnavError("the sim inputs are not open", "call open() first")
        self._next_id += 1
        request_id = self._next_id
        sock.setblocking(True)
        try:
            sock.sendall(encode_settings(request_id, settings))
        except OSError as error:
            raise PnavError(
                f"the virtual robot at {self.path} went away ({error})", "start the rig again"
            ) from error
        finally:
            sock.setblocking(False)
        reply = self._wait_for("applied", APPLY_TIMEOUT_S, request_id)
        if not reply.get("accepted"):
            self.refused.append(str(reply.get("refused", "")))
        return bool(reply.get("accepted"))

    def close(self) -> None:
        if self._socket is not None:
            with contextlib.suppress(OSError):
                self._socket.close()
            self._socket = None


def sim_inputs_factory(argument: str, context: Any) -> SimSocketInputs:
    """`sim:SOCKET` (the pnav.inputs entry point)."""
    if not argument:
        raise PnavError(
            "inputs spec sim: names no socket", "write sim:PATH, the socket `pnav rig --realtime` prints"
        )
    return SimSocketInputs(argument)
