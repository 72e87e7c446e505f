"""A byte-level client of a board's pty: a reader thread drains the port so the board never blocks, and
counts what was written and received, so lock-step runs can wait for exactly the bytes in flight."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import TracebackType

import serial


class PtyClient:
    """Opens the board's link path (pty symlink) like any serial client would."""

    def __init__(self, path: Path | str, baudrate: int = 1_000_000) -> None:
        # The baud rate of a pty does nothing: timing comes from the firmware's UBRR in simulated time.
        self._serial = serial.Serial(str(path), baudrate=baudrate, timeout=0.05)
        self._buffer = bytearray()
        self._taken = 0
        self._cond = threading.Condition()
        self._closed = False
        self.bytes_written = 0
        self.error: Exception | None = None
        self._thread = threading.Thread(target=self._read, name=f"pty client {path}", daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._closed:
            try:
                # Whatever is there now, else wait (up to the timeout) for the first byte.
                chunk = self._serial.read(self._serial.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as error:
                with self._cond:
                    self.error = error
                    self._cond.notify_all()
                return
            if chunk:
                with self._cond:
                    self._buffer += chunk
                    self._cond.notify_all()

    def write(self, data: bytes) -> None:
        self._serial.write(data)
        self._serial.flush()
        self.bytes_written += len(data)

    @property
    def bytes_received(self) -> int:
        with self._cond:
            return len(self._buffer)

    def wait_received(self, total: int, timeout_s: float = 10.0) -> bool:
        """Waits until `total` bytes arrived since the port was opened; False on timeout or port error."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while len(self._buffer) < total and self.error is None:
                left_s = deadline - time.monotonic()
                if left_s <= 0:
                    return False
                self._cond.wait(left_s)
            return len(self._buffer) >= total

    def received(self) -> bytes:
        """Everything received since the port was opened."""
        with self._cond:
            return bytes(self._buffer)

    def take(self) -> bytes:
        """What arrived since the last take()."""
        with self._cond:
            data = bytes(self._buffer[self._taken :])
            self._taken = len(self._buffer)
            return data

    def close(self) -> None:
        self._closed = True
        self._thread.join(timeout=2)
        self._serial.close()

    def __enter__(self) -> PtyClient:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
