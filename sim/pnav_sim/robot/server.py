"""The virtual robot's side of `sim:SOCKET`: its outputs to one agent on a Unix socket, as they become due.

The server sends each event when the robot's stack delivers it (pnav_sim.robot.channel), its stamps moved
onto the agent's clock (both processes share the machine's monotonic clock; the robot's time zero is at
`offset_s` on it). The map, the goals and the localization's latest particle cloud are latched (ROS latches
/map and the goals; AMCL's estimate lives on in its map -> odom transform): an agent that connects later,
or again, gets the last of each first. A new connection replaces the old one (an agent restarted).
The robot never waits on the agent: what it has not read yet (an agent busy starting up) is queued, up to
MAX_QUEUED_BYTES, beyond which the oldest messages are dropped and counted, as a ROS subscriber's queue
drops them.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path

from pnav.agent.types import ParticleCloud
from pnav.errors import PnavError
from pnav_sim.robot.channel import RobotChannel
from pnav_sim.robot.events import Goals, InputEvent, MapUpdate
from pnav_sim.robot.wire import VERSION, WireError, decode_settings, encode_event, frame, take_message

POLL_S = 0.002
RECEIVE_BYTES = 65536
MAX_QUEUED_BYTES = 64 * 1024 * 1024


class InputServer:
    def __init__(
        self, channel: RobotChannel, path: Path, now_s: Callable[[], float], *, offset_s: float = 0.0
    ) -> None:
        self.channel = channel
        self.path = Path(path)
        self.now_s = now_s
        self.offset_s = offset_s
        self.sent = 0
        self.dropped_clients = 0
        self.dropped_messages = 0
        self.connections = 0
        self.error: BaseException | None = None
        self._latched: dict[type, InputEvent] = {}
        self._client: socket.socket | None = None
        self._received = bytearray()
        self._queue: deque[memoryview] = deque()
        self._queued_bytes = 0
        self._stop = threading.Event()
        if len(os.fsencode(self.path)) >= 108:
            raise PnavError(
                f"socket path {self.path} is too long for a Unix socket (108 bytes)", "use a shorter folder"
            )
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(str(self.path))
        self._listener.listen(1)
        self._listener.setblocking(False)
        self._thread = threading.Thread(target=self._serve, name="sim-inputs-server", daemon=True)

    def start(self) -> InputServer:
        self._thread.start()
        return self

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                client = self._client
                watched = [self._listener] + ([client] if client is not None else [])
                writing = [client] if client is not None and self._queue else []
                readable, _, _ = select.select(watched, writing, [], POLL_S)
                if self._listener in readable:
                    self._accept()
                if self._client is not None and self._client in readable:
                    self._receive()
                self._send_due()
                if self._client is not None and self._queue:
                    self._flush()
        except BaseException as error:  # kept for the rig, which reports it
            self.error = error

    def _accept(self) -> None:
        client, _ = self._listener.accept()
        if self._client is not None:
            self._drop()
        client.setblocking(False)
        self._client = client
        self._received.clear()
        self.connections += 1
        self._send(frame({"kind": "hello", "version": VERSION, "offset_s": self.offset_s}))
        for event in self._latched.values():
            self._send(encode_event(event, self.offset_s))

    def _drop(self) -> None:
        if self._client is not None:
            with contextlib.suppress(OSError):
                self._client.close()
            self._client = None
            self._queue.clear()
            self._queued_bytes = 0
            self.dropped_clients += 1

    def _send(self, message: bytes) -> bool:
        """Queues a message for the client (False: there is none); the oldest queued ones go beyond
        MAX_QUEUED_BYTES (never the one being written)."""
        if self._client is None:
            return False
        self._queue.append(memoryview(message))
        self._queued_bytes += len(message)
        while self._queued_bytes > MAX_QUEUED_BYTES and len(self._queue) > 2:
            dropped = self._queue[1]
            del self._queue[1]
            self._queued_bytes -= len(dropped)
            self.dropped_messages += 1
        return True

    def _flush(self) -> None:
        """Writes what the socket takes now, without waiting."""
        client = self._client
        assert client is not None
        while self._queue:
            head = self._queue[0]
            try:
                written = client.send(head)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # the agent went away
                self._drop()
                return
            self._queued_bytes -= written
            if written == len(head):
                self._queue.popleft()
            else:
                self._queue[0] = head[written:]
                return

    def _receive(self) -> None:
        assert self._client is not None
        try:
            chunk = self._client.recv(RECEIVE_BYTES)
        except OSError:
            chunk = b""
        if not chunk:
            self._drop()
            return
        self._received.extend(chunk)
        while True:
            try:
                message = take_message(self._received)
            except WireError:
                self._drop()
                return
            if message is None:
                return
            header, _arrays = message
            if header.get("kind") != "apply":
                continue
            try:
                settings = decode_settings(header)
                record = self.channel.apply(self.now_s(), settings)
                reply = {"kind": "applied", "id": header.get("id"), "accepted": not record.refused}
                reply["refused"] = record.refused
            except WireError as error:
                reply = {"kind": "applied", "id": header.get("id"), "accepted": False, "refused": str(error)}
            self._send(frame(reply))

    def _send_due(self) -> None:
        for event in self.channel.due(self.now_s()):
            if isinstance(event, (MapUpdate, Goals, ParticleCloud)):
                self._latched[type(event)] = event
            if self._send(encode_event(event, self.offset_s)):
                self.sent += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._drop()
        self._listener.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
