"""Processes the ROS 2 tests talk to: the Nav2 stand-in (nav2_peer.py) and the cyclonedds tool, each on
the test's loopback domain, stopped by the test that started it."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

PEER_SCRIPT = Path(__file__).with_name("nav2_peer.py")
START_TIMEOUT_S = 30.0


class Nav2Peer:
    """nav2_peer.py in its own process (and process group); its JSON lines arrive on `lines`, and the
    parameters it took and the initial poses it got are also kept (`taken`, `initial_poses`)."""

    def __init__(self, env: dict[str, str], extra_env: dict[str, str] | None = None) -> None:
        self.lines: queue.Queue[dict[str, Any]] = queue.Queue()
        self.taken: list[list[Any]] = []
        self.initial_poses: list[list[Any]] = []
        self.process = subprocess.Popen(
            [sys.executable, str(PEER_SCRIPT)],
            env={**env, **(extra_env or {})},
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        ready = self.expect(lambda line: line.get("ready") is True, START_TIMEOUT_S)
        if ready is None:
            self.kill()
            raise AssertionError(f"the Nav2 peer did not start: {self.stderr()}")

    def _read(self) -> None:
        assert self.process.stdout is not None
        for text in self.process.stdout:
            try:
                line = json.loads(text)
            except json.JSONDecodeError:
                continue
            if "set" in line:
                self.taken.append(line["set"])
            if "initialpose" in line:
                self.initial_poses.append(line["initialpose"])
            self.lines.put(line)

    def expect(self, predicate: Any, timeout_s: float) -> dict[str, Any] | None:
        """The first line that satisfies predicate within timeout_s, else None."""
        import time

        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                return None
            if predicate(line):
                return line
        return None

    def send(self, command: str) -> None:
        assert self.process.stdin is not None
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()

    def stderr(self) -> str:
        if self.process.poll() is None or self.process.stderr is None:
            return ""
        return self.process.stderr.read()[-2000:]

    def kill(self) -> None:
        """SIGKILL: the process vanishes without a goodbye (its endpoints stay until their lease ends)."""
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=10)

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                self.send("quit")
                self.process.wait(timeout=10)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                self.kill()
        for stream in (self.process.stdin, self.process.stdout, self.process.stderr):
            if stream is not None:
                stream.close()
