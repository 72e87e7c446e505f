"""Runs the built firmware on the HIL rig's harness (pnav_hil.VirtualBoard) as a scripted, lock-step run:
boots the .elf as an ATmega2560 at 16 MHz, holds or steps the analog inputs, writes host frames into the
pty at simulated milliseconds, hangs the main loop or profiles cycles on cue, and decodes what the board
sent with the Python codec (pnav_hil.wire.WireHost). Used by tests/firmware (through conftest.py) and
tests/bench/bench_firmware.py.

Timing: pins are timestamped by the harness at the instruction that wrote them; a frame is known to have
arrived within one advance step (after_us < end of frame <= by_us), so lower bounds use after_us and upper
bounds by_us.
"""

from __future__ import annotations

import bisect
import os
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pnav.protocol import FrameDecoder, Message, encode_frame
from pnav_hil.board import HarnessStats, PinEvent, VirtualBoard
from pnav_hil.wire import WireHost

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent.parent
BUILD_DIR = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build"))
FIRMWARE_ELF = BUILD_DIR / "firmware" / "pdms.elf"
FIRMWARE_HEX = BUILD_DIR / "firmware" / "pdms.hex"
ADC_CHANNELS = 8
STEP_US = 1000.0


@dataclass
class TimedFrame:
    after_us: float  # the frame's last byte left the board after this simulated time ...
    by_us: float  # ... and by this one
    start_offset: int  # position of its first byte in the board's output stream
    message: Message
    seq: int


@dataclass
class SimRun:
    frames: list[TimedFrame]
    porta: list[tuple[float, int]]  # (simulated us, PORTA value), changes only
    pins: list[PinEvent]  # every PORTA/DDRA change the harness reported
    resets: list[tuple[float, str]]  # (simulated us, "command" or "chip") of every reset after power-on
    stats: HarnessStats
    decoder: FrameDecoder
    uart_bytes: int
    profile_uart_bytes: int = 0  # bytes the board sent after the profiler was switched on
    profile: dict[int, tuple[int, int]] = field(default_factory=dict)  # address -> (executions, cycles)

    @property
    def cycles(self) -> int:
        return self.stats.cycle

    @property
    def adc_conversions(self) -> int:
        return sum(self.stats.conversions)

    def messages(self, kind: type[Message]) -> list[Message]:
        return [t.message for t in self.frames if isinstance(t.message, kind)]

    def timed(self, kind: type[Message]) -> list[TimedFrame]:
        return [t for t in self.frames if isinstance(t.message, kind)]


@dataclass
class HostScript:
    """Bytes the host writes, each at a simulated millisecond: frames with their own sequence numbers, or
    raw bytes (garbage)."""

    sends: list[tuple[int, bytes]] = field(default_factory=list)
    seq: int = 0

    def at(self, ms: int, message: Message) -> HostScript:
        self.sends.append((ms, encode_frame(message, self.seq)))
        self.seq = (self.seq + 1) & 0xFF
        return self

    def raw(self, ms: int, data: bytes) -> HostScript:
        self.sends.append((ms, data))
        return self


def run_board(
    run_ms: int,
    script: HostScript | None = None,
    adc_mv: dict[int, int] | None = None,
    eeprom: Path | None = None,
    elf: Path = FIRMWARE_ELF,
    adc_steps: list[tuple[int, int, int]] | None = None,
    hang_at_ms: int | None = None,
    profile_from_ms: int | None = None,
    step_us: float = STEP_US,
    fine: tuple[int, int, float] | None = None,
) -> SimRun:
    """Runs run_ms of simulated time in lock-step. Every analog input is held at adc_mv (0 mV when not
    given; no noise) until an adc_steps entry (ms, channel, mV) changes it. Time advances at most step_us
    at a time, or fine[2] between fine[0] and fine[1] ms, and stops at every scripted action."""
    actions: list[tuple[float, int, str, object]] = []
    for order, (ms, data) in enumerate(script.sends if script else []):
        actions.append((ms * 1000.0, order, "send", data))
    for ms, channel, millivolts in adc_steps or []:
        actions.append((ms * 1000.0, -1, "adc", (channel, millivolts)))
    if hang_at_ms is not None:
        actions.append((hang_at_ms * 1000.0, -1, "hang", None))
    if profile_from_ms is not None:
        actions.append((profile_from_ms * 1000.0, -2, "profile", None))
    actions.sort(key=lambda a: (a[0], a[1]))
    end_us = run_ms * 1000.0
    frames: list[TimedFrame] = []
    profile_tx = 0
    with (
        tempfile.TemporaryDirectory(prefix="pdms-run-") as tmp,
        VirtualBoard(elf, Path(tmp) / "pdms0", eeprom_path=eeprom) as board,
    ):
        for channel in range(ADC_CHANNELS):
            board.set_adc_mv(channel, (adc_mv or {}).get(channel, 0))
        host = WireHost(board)
        host.heartbeats = False  # the script sends every frame, heartbeats included
        try:
            next_action = 0
            while True:
                now_us = board.now_us
                while next_action < len(actions) and actions[next_action][0] <= now_us + 1e-6:
                    _, _, kind, arg = actions[next_action]
                    next_action += 1
                    if kind == "send":
                        assert isinstance(arg, bytes)
                        host.send_raw(arg)
                    elif kind == "adc":
                        assert isinstance(arg, tuple)
                        board.set_adc_mv(arg[0], arg[1])
                    elif kind == "hang":
                        board.hang_main_loop()
                    else:
                        board.command("profile on")
                        profile_tx = host.client.bytes_received
                if now_us >= end_us - 1e-6:
                    break
                step = step_us
                if fine is not None and fine[0] * 1000.0 <= now_us < fine[1] * 1000.0:
                    step = fine[2]
                stop_us = min(now_us + step, end_us)
                if next_action < len(actions):
                    stop_us = min(stop_us, actions[next_action][0])
                for received in host.run_us(stop_us - now_us, stop_us - now_us):
                    frames.append(
                        TimedFrame(
                            now_us, received.t_us, received.start_offset, received.message, received.seq
                        )
                    )
            profile: dict[int, tuple[int, int]] = {}
            if profile_from_ms is not None:
                dump = Path(tmp) / "profile.txt"
                board.command(f"profile dump {dump}")
                for line in dump.read_text().splitlines():
                    address, count, cycles = line.split()
                    profile[int(address, 16)] = (int(count), int(cycles))
            stats = board.stats()
            uart_bytes = host.client.bytes_received
            decoder = host.decoder
        finally:
            host.close()
        porta: list[tuple[float, int]] = []
        for event in board.pin_events():
            if not porta or porta[-1][1] != event.porta:
                porta.append((event.t_us, event.porta))
        resets = [(float(e.fields["t_us"]), e.fields["by"]) for e in board.events("reset")]
        if stats.crashed:
            raise AssertionError(f"the firmware crashed in simavr: {board.events('crashed')}")
        return SimRun(
            frames,
            porta,
            board.pin_events(),
            resets,
            stats,
            decoder,
            uart_bytes,
            uart_bytes - profile_tx if profile_from_ms is not None else 0,
            profile,
        )


def _function_symbols(elf: Path) -> list[tuple[int, int, str]]:
    listing = subprocess.run(
        ["avr-nm", "-C", "-n", "-S", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    functions: list[tuple[int, int, str]] = []
    for line in listing.splitlines():
        parts = line.split(maxsplit=3)
        if len(parts) == 4 and parts[2] in ("t", "T", "w", "W"):
            functions.append((int(parts[0], 16), int(parts[1], 16), parts[3].split(" [clone")[0]))
    return functions


def cycles_by_function(elf: Path, profile: dict[int, tuple[int, int]]) -> dict[str, int]:
    """Sums a run's per-address cycles by the function (avr-nm symbol with its size) holding each address."""
    functions = _function_symbols(elf)
    starts = [start for start, _, _ in functions]
    totals: dict[str, int] = {}
    for address, (_, cycles) in profile.items():
        i = bisect.bisect_right(starts, address) - 1
        inside = i >= 0 and address < functions[i][0] + functions[i][1]
        name = functions[i][2] if inside else "(outside any sized symbol)"
        totals[name] = totals.get(name, 0) + cycles
    return totals


def symbol_address(elf: Path, name: str) -> int:
    """The address of a symbol of the firmware (avr-nm, demangled; a compiler clone counts as the function),
    e.g. pdms::Board::poll()."""
    listing = subprocess.run(["avr-nm", "-C", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in listing.splitlines():
        parts = line.split(maxsplit=2)
        if len(parts) == 3 and parts[2].split(" [clone")[0] == name:
            return int(parts[0], 16)
    raise KeyError(f"{name} not in {elf}")
