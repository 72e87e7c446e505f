"""Runs the built firmware in simavr through simavr_run.c: boots the .elf as an ATmega2560 at 16 MHz,
holds or steps the analog inputs, injects host frames at simulated times, and decodes what the board
sent with the Python codec. Used by tests/firmware (through conftest.py) and tests/bench/bench_firmware.py.
"""

from __future__ import annotations

import bisect
import os
import shutil
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from pnav.protocol import Frame, FrameDecoder, Message, encode_frame

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent.parent
BUILD_DIR = Path(os.environ.get("PNAV_BUILD_DIR", REPO_ROOT / "build"))
FIRMWARE_ELF = BUILD_DIR / "firmware" / "pdms.elf"
FIRMWARE_HEX = BUILD_DIR / "firmware" / "pdms.hex"
RUN_TIMEOUT_S = 120


@dataclass
class TimedFrame:
    end_us: int  # simulated time of the frame's delimiter byte
    frame: Frame


@dataclass
class SimRun:
    frames: list[TimedFrame]
    porta: list[tuple[int, int]]  # (simulated us, PORTA value), changes only
    cycles: int
    adc_conversions: int
    decoder: FrameDecoder
    uart_bytes: int = 0
    watch_hits: int = 0
    profile_cycles: dict[int, int] = field(default_factory=dict)  # program address -> cycles spent
    uart_byte_us: list[int] = field(default_factory=list)  # simulated time of every byte sent

    def messages(self, kind: type[Message]) -> list[Message]:
        return [t.frame.message for t in self.frames if isinstance(t.frame.message, kind)]

    def timed(self, kind: type[Message]) -> list[TimedFrame]:
        return [t for t in self.frames if isinstance(t.frame.message, kind)]


@dataclass
class HostScript:
    """Frames the host sends, each at a simulated millisecond, with its own sequence numbers."""

    sends: list[tuple[int, bytes]] = field(default_factory=list)
    seq: int = 0

    def at(self, ms: int, message: Message) -> HostScript:
        self.sends.append((ms, encode_frame(message, self.seq)))
        self.seq = (self.seq + 1) & 0xFF
        return self


class Simavr:
    def __init__(self, runner: Path) -> None:
        self.runner = runner

    def run(
        self,
        run_ms: int,
        script: HostScript | None = None,
        adc_mv: dict[int, int] | None = None,
        eeprom: Path | None = None,
        elf: Path = FIRMWARE_ELF,
        adc_steps: list[tuple[int, int, int]] | None = None,
        watch_address: int | None = None,
        jump: tuple[int, int] | None = None,
        profile_from_ms: int | None = None,
    ) -> SimRun:
        args = [str(self.runner), str(elf), str(run_ms)]
        args += [f"adc:{channel}={mv}" for channel, mv in sorted((adc_mv or {}).items())]
        args += [f"in:{ms}:{data.hex()}" for ms, data in (script.sends if script else [])]
        args += [f"adcat:{ms}:{channel}={mv}" for ms, channel, mv in adc_steps or []]
        if eeprom is not None:
            args.append(f"eeprom:{eeprom}")
        if watch_address is not None:
            args.append(f"watch:{watch_address:x}")
        if jump is not None:
            args.append(f"jump:{jump[0]}:{jump[1]:x}")
        if profile_from_ms is not None:
            args.append(f"profile:{profile_from_ms}")
        result = subprocess.run(args, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=True)
        return parse_run(result.stdout.splitlines())


def parse_run(lines: Iterable[str]) -> SimRun:
    decoder = FrameDecoder()
    frames: list[TimedFrame] = []
    porta: list[tuple[int, int]] = []
    pending = bytearray()
    cycles = conversions = count = hits = 0
    profile: dict[int, int] = {}
    byte_us: list[int] = []
    for line in lines:
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "U":
            byte = int(parts[2], 16)
            pending.append(byte)
            count += 1
            byte_us.append(int(parts[1]))
            if byte == 0:
                frames += [TimedFrame(int(parts[1]), frame) for frame in decoder.feed(bytes(pending))]
                pending.clear()
        elif parts[0] == "P":
            porta.append((int(parts[1]), int(parts[2], 16)))
        elif parts[0] == "C":
            profile[int(parts[1], 16)] = int(parts[2])
        elif parts[0] == "W":
            hits = int(parts[1])
        elif parts[0] == "END":
            cycles, conversions = int(parts[1]), int(parts[2])
        elif parts[0] == "CRASH":
            raise AssertionError(f"the firmware crashed in simavr: {line}")
    return SimRun(frames, porta, cycles, conversions, decoder, count, hits, profile, byte_us)


def cycles_by_function(elf: Path, profile_cycles: dict[int, int]) -> dict[str, int]:
    """Sums a run's per-address cycles by the function (avr-nm symbol with its size) holding each address."""
    listing = subprocess.run(
        ["avr-nm", "-C", "-n", "-S", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    functions: list[tuple[int, int, str]] = []
    for line in listing.splitlines():
        parts = line.split(maxsplit=3)
        if len(parts) == 4 and parts[2] in ("t", "T", "w", "W"):
            functions.append((int(parts[0], 16), int(parts[1], 16), parts[3].split(" [clone")[0]))
    starts = [start for start, _, _ in functions]
    totals: dict[str, int] = {}
    for address, cycles in profile_cycles.items():
        i = bisect.bisect_right(starts, address) - 1
        inside = i >= 0 and address < functions[i][0] + functions[i][1]
        name = functions[i][2] if inside else "(outside any sized symbol)"
        totals[name] = totals.get(name, 0) + cycles
    return totals


def symbol_address(elf: Path, name: str) -> int:
    """The address of a symbol of the firmware (avr-nm), e.g. __stop_program."""
    listing = subprocess.run(["avr-nm", "-C", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in listing.splitlines():
        parts = line.split(maxsplit=2)
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16)
    raise KeyError(f"{name} not in {elf}")


def compile_runner(out_dir: Path) -> Simavr:
    """Builds simavr_run.c against Debian's libsimavr into out_dir."""
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        raise RuntimeError("no C compiler found; run make setup")
    flags = subprocess.run(
        ["pkg-config", "--cflags", "--libs", "simavr"], capture_output=True, text=True, check=True
    ).stdout.split()
    out_dir.mkdir(parents=True, exist_ok=True)
    runner = out_dir / "simavr_run"
    source = TESTS_DIR / "simavr_run.c"
    command = [
        compiler,
        "-O2",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-o",
        str(runner),
        str(source),
        *flags,
        "-lelf",
    ]
    subprocess.run(command, check=True, timeout=RUN_TIMEOUT_S)
    return Simavr(runner)
