"""The process's one rospy node, and a watch on the ROS master that keeps it on the graph.

rospy allows one node per process (init_node once), so every pnav part in a process shares this one.
A ROS 1 master keeps the graph's registrations and the parameter server in memory only: when it vanishes,
connections already made between nodes go on (topics are peer to peer) but nothing new can be looked up,
and when it returns it knows nothing. rospy does not notice; the watch here does. It probes the master
every `probe_period_s` (getPid, with a timeout: a hung master never blocks it), and when the master
comes back (or another one answers at the same address) it registers again every publisher, subscriber
and service of this process and writes back every parameter pnav owns. Nothing here blocks the caller:
parameter writes are queued (the newest value of each name wins) and written by the watch.

rospy's own code is used for all of it (its registration manager re-registers, exactly as at start-up);
it is reached through rospy.impl, which is stable in ros_comm 1.15, the last ROS 1 release.
"""

from __future__ import annotations

import os
import sys
import threading
import time
import xmlrpc.client
from collections.abc import Callable
from typing import Any

from pnav.errors import PnavError
from pnav.ros.ros1 import ros1_module

DEFAULT_MASTER_URI = "http://localhost:11311"
PROBE_TIMEOUT_S = 0.5
MIN_WATCH_PERIOD_S = 0.05
MASTER_FIX = "start roscore (or the robot's launch file), or set ROS_MASTER_URI to the robot's master"


def master_uri() -> str:
    return os.environ.get("ROS_MASTER_URI", DEFAULT_MASTER_URI)


class _TimeoutTransport(xmlrpc.client.Transport):
    def __init__(self, timeout_s: float) -> None:
        super().__init__()
        self.timeout_s = timeout_s

    def make_connection(self, host: Any) -> Any:
        connection = super().make_connection(host)
        connection.timeout = self.timeout_s
        return connection


def master_proxy(uri: str, timeout_s: float = PROBE_TIMEOUT_S) -> Any:
    """An XML-RPC proxy of the master whose calls give up after timeout_s."""
    return xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(timeout_s), allow_none=True)


def master_pid(uri: str, timeout_s: float = PROBE_TIMEOUT_S) -> int | None:
    """The master's process id, or None when nothing answers at `uri` within timeout_s."""
    try:
        code, _, pid = master_proxy(uri, timeout_s).getPid("/pnav_probe")
    except (OSError, xmlrpc.client.Error):
        return None
    return int(pid) if code == 1 else None


def wait_for_master(uri: str, timeout_s: float) -> int:
    """The master's pid once it answers; PnavError naming the address when it does not in timeout_s."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid = master_pid(uri)
        if pid is not None:
            return pid
        if time.monotonic() >= deadline:
            raise PnavError(
                f"no ROS master answers at {uri} (ROS_MASTER_URI) within {timeout_s:g} s", MASTER_FIX
            )
        time.sleep(0.1)


class Ros1Node:
    """The rospy node of this process (created by the first `Ros1Node.get`), with its master watch."""

    _instance: Ros1Node | None = None
    _instance_lock = threading.Lock()

    def __init__(self, name: str, probe_period_s: float) -> None:
        self.name = name
        self.uri = master_uri()
        self.probe_period_s = probe_period_s
        self.rospy: Any = None
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._owned_params: dict[str, Any] = {}  # written back after a master restart
        self._pending_params: dict[str, Any] = {}
        self._on_return: list[Callable[[], None]] = []
        self._master_pid: int | None = None
        self._online = False
        self.master_losses = 0
        self.master_returns = 0
        self._stop = False
        self._thread: threading.Thread | None = None

    @classmethod
    def get(cls, name: str, *, master_wait_s: float = 2.0, probe_period_s: float = 0.5) -> Ros1Node:
        """The process's node, started on the first call (which fails in one line if no master answers)."""
        with cls._instance_lock:
            node = cls._instance
            if node is not None:
                if node.name != name:
                    raise PnavError(
                        f"this process is already the ROS 1 node /{node.name}, not /{name}",
                        "run each node in its own process (rospy has one node per process)",
                    )
                return node
            node = cls(name, probe_period_s)
            node._start(master_wait_s)
            cls._instance = node
            return node

    def _start(self, master_wait_s: float) -> None:
        self.rospy = ros1_module("rospy")
        self._master_pid = wait_for_master(self.uri, master_wait_s)
        self._online = True
        # disable_signals: the agent's own SIGTERM/SIGINT handling brings the robot to its safe state.
        self.rospy.init_node(self.name, argv=[sys.argv[0]], anonymous=False, disable_signals=True)
        self._thread = threading.Thread(target=self._watch, name="pnav-ros1-master", daemon=True)
        self._thread.start()

    @property
    def online(self) -> bool:
        """Whether the master answered the last probe."""
        with self._lock:
            return self._online

    def on_master_return(self, callback: Callable[[], None]) -> None:
        """Call `callback` (on the watch's thread) each time the master comes back."""
        with self._lock:
            self._on_return.append(callback)

    def set_param(self, name: str, value: Any) -> None:
        """Write a parameter soon (never blocks); kept and written again after a master restart."""
        with self._lock:
            self._owned_params[name] = value
            self._pending_params[name] = value
            self._wake.notify_all()

    def flush_params(self, timeout_s: float) -> bool:
        """Wait until every queued parameter is written (True) or timeout_s passes (False)."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._pending_params:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self._wake.notify_all()
                self._wake.wait(min(remaining, 0.05))
            return True

    def _watch(self) -> None:
        while True:
            with self._lock:
                if self._stop:
                    return
                # A probe per period; queued parameters wake it sooner, but never more than every 50 ms.
                self._wake.wait(self.probe_period_s if not self._pending_params else MIN_WATCH_PERIOD_S)
                if self._stop:
                    return
            self._probe()
            self._write_params()

    def _probe(self) -> None:
        pid = master_pid(self.uri)
        with self._lock:
            was_online, old_pid = self._online, self._master_pid
            self._online = pid is not None
            if pid is not None:
                self._master_pid = pid
            returned = pid is not None and (not was_online or pid != old_pid)
            if was_online and pid is None:
                self.master_losses += 1
            callbacks = list(self._on_return) if returned else []
            if returned:
                self._pending_params.update(self._owned_params)
        if was_online and pid is None:
            print(
                f"pnav: the ROS master at {self.uri} is gone; keeping the robot safe until it returns",
                file=sys.stderr,
            )
        if returned:
            self._register_again()
            with self._lock:
                self.master_returns += 1
            print(
                f"pnav: the ROS master at {self.uri} is back (pid {pid}); registered again", file=sys.stderr
            )
            for callback in callbacks:
                callback()

    def _register_again(self) -> None:
        registration = ros1_module("rospy.impl.registration")
        managers = [
            listener
            for listener in registration.get_registration_listeners().listeners
            if isinstance(listener, registration.RegManager)
        ]
        topics = registration.get_topic_manager()
        services = registration.get_service_manager()
        kinds = registration.Registration
        for manager in managers:
            for name, data_type in topics.get_publications():
                manager.reg_added(name, data_type, kinds.PUB)
            for name, data_type in topics.get_subscriptions():
                manager.reg_added(name, data_type, kinds.SUB)
            for name, service_uri in services.get_services():
                manager.reg_added(name, service_uri, kinds.SRV)

    def _write_params(self) -> None:
        with self._lock:
            if not self._online or not self._pending_params:
                return
            batch = dict(self._pending_params)
        proxy = master_proxy(self.uri)
        caller = f"/{self.name}"
        written = []
        for name, value in batch.items():
            try:
                proxy.setParam(caller, name, value)
            except (OSError, xmlrpc.client.Error):
                break  # the master went away: the probe notices, the rest waits
            except TypeError as error:  # a value XML-RPC cannot carry: said once, never retried
                print(f"pnav: parameter {name} = {value!r} cannot be written ({error})", file=sys.stderr)
                with self._lock:
                    self._owned_params.pop(name, None)
            written.append(name)
        with self._lock:
            for name in written:
                if self._pending_params.get(name) is batch[name]:
                    del self._pending_params[name]
            self._wake.notify_all()

    def close(self) -> None:
        """Leave the graph (unregister everything); rospy cannot start again in this process."""
        with self._lock:
            self._stop = True
            self._wake.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.rospy is not None and not self.rospy.is_shutdown():
            self.rospy.signal_shutdown("pnav closed")
