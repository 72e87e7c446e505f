"""VirtualBoard: the real firmware in simavr behind a pty, driven from Python.

It starts the native harness (hil/harness), exposes the pty path (a stable symlink), turns rail amps and
volts into pin millivolts with the sensor models of the robot profile, reports relay pins with their
simulated time, cuts the current of a rail while the relay that powers it (the profile's load_rail) is off,
and injects faults: reset, a hung main loop, a stalled ADC, unplug/replug, dropped or corrupted bytes on the
wire, stuck or saturated sensors, overcurrent. The control channel is the harness's line protocol
(docs/hil.md).

In lock-step mode (the default) simulated time moves only in `advance_us`; a client talking to the pty
writes its bytes first, then advances, then reads: runs are deterministic and faster than real time.
"""

from __future__ import annotations

import contextlib
import queue
import subprocess
import tempfile
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol

import numpy as np

from pnav.board_profile import ChannelSpec, board_profile
from pnav.errors import PnavError
from pnav.profile import Profile, load_profile
from pnav_hil.paths import find_harness
from pnav_sim.sensors import SensorModel, sensor_from_channel

ADC_CHANNELS = 8
REPLY_TIMEOUT_S = 30.0
# Lock-step runs at ~2.5x real time on these machines; allow a loaded 2-core box 0.1x before giving up.
MIN_SPEED_FACTOR = 0.1


class WireClient(Protocol):
    """What advance_us needs of a pty client to keep a lock-step run deterministic (PtyClient, or the host
    link's SerialTransport): counts of bytes written and received since it opened the port."""

    @property
    def bytes_written(self) -> int: ...

    def wait_received(self, total: int, timeout_s: float = 10.0) -> bool: ...


class HarnessError(PnavError):
    """The harness refused a command, died, or did not answer."""


@dataclass(frozen=True)
class PinEvent:
    t_us: float
    porta: int
    ddra: int
    tx_bytes: int  # bytes the UART had sent since the harness started, when the pins changed


@dataclass(frozen=True)
class Event:
    name: str
    fields: dict[str, str]


@dataclass(frozen=True)
class Relay:
    index: int
    name: str
    active_low: bool

    def is_on(self, porta: int, ddra: int) -> bool:
        """On when the pin is driven to its active level; an input pin (after reset) leaves the relay off."""
        mask = 1 << self.index
        if not ddra & mask:
            return False
        return not porta & mask if self.active_low else bool(porta & mask)


@dataclass(frozen=True)
class HarnessStats:
    t_us: float
    cycle: int
    freq_hz: int
    rx_bytes: int
    tx_bytes: int
    rx_lost: int
    tx_lost: int
    rx_dropped: int
    rx_corrupted: int
    tx_dropped: int
    tx_corrupted: int
    conversions: tuple[int, ...]
    isr_cycles: int
    isr_entries: int
    worst_latency_cycles: int
    worst_latency_vector: int
    sleep_cycles: int
    resets: int
    run_wall_s: float
    run_cpu_s: float  # the harness's CPU time while running: speed figures independent of machine load
    uart_cycles_per_byte: int
    plugged: bool
    crashed: bool
    timers_stopped: int  # timers in a mode simavr 1.6 does not model, stopped by the harness

    @classmethod
    def parse(cls, fields: dict[str, str]) -> HarnessStats:
        return cls(
            t_us=float(fields["t_us"]),
            cycle=int(fields["cycle"]),
            freq_hz=int(fields["freq_hz"]),
            rx_bytes=int(fields["rx_bytes"]),
            tx_bytes=int(fields["tx_bytes"]),
            rx_lost=int(fields["rx_lost"]),
            tx_lost=int(fields["tx_lost"]),
            rx_dropped=int(fields["rx_dropped"]),
            rx_corrupted=int(fields["rx_corrupted"]),
            tx_dropped=int(fields["tx_dropped"]),
            tx_corrupted=int(fields["tx_corrupted"]),
            conversions=tuple(int(v) for v in fields["conversions"].split(",")),
            isr_cycles=int(fields["isr_cycles"]),
            isr_entries=int(fields["isr_entries"]),
            worst_latency_cycles=int(fields["worst_latency_cycles"]),
            worst_latency_vector=int(fields["worst_latency_vector"]),
            sleep_cycles=int(fields["sleep_cycles"]),
            resets=int(fields["resets"]),
            run_wall_s=float(fields["run_wall_s"]),
            run_cpu_s=float(fields["run_cpu_s"]),
            uart_cycles_per_byte=int(fields["uart_cycles_per_byte"]),
            plugged=fields["plugged"] == "1",
            crashed=fields["crashed"] == "1",
            timers_stopped=int(fields["timers_stopped"]),
        )


def _sensor_model(spec: ChannelSpec) -> SensorModel:
    """The rig's model of one validated channel's front end (sim's models, the profile's parts)."""
    parts = {
        "r_shunt_ohm": spec.r_shunt_ohm,
        "r_load_ohm": spec.r_load_ohm,
        "divider_ratio": spec.divider_ratio,
    }
    return sensor_from_channel({"sensor": spec.sensor, **{k: v for k, v in parts.items() if v is not None}})


def _fields(words: Sequence[str]) -> dict[str, str]:
    return dict(word.split("=", 1) for word in words if "=" in word)


@dataclass
class _Channel:
    index: int
    rail: str
    model: SensorModel
    quantity: str  # "current" or "voltage"
    value: float = 0.0  # amps or volts
    pin_mv: float = 0.0
    override: str = ""  # "", "stuck", "saturated", or "pin" (set_adc_* drives the pin itself)
    feeding_relay: Relay | None = None  # a current channel whose rail this relay switches
    # The last level, noise and gate commands sent: a rail updated every step sends only what changed.
    sent: dict[str, str] = field(default_factory=dict)


class VirtualBoard:
    """One simulated PDMS board. Use as a context manager; several may run at once (distinct links)."""

    def __init__(
        self,
        firmware: Path | str,
        link_path: Path | str | None = None,
        *,
        eeprom_path: Path | str | None = None,
        realtime: bool = False,
        seed: int = 0,
        profile: Profile | str = "donkey",
        sensor_errors: bool = False,
        sensor_models: Mapping[int, SensorModel] | None = None,
        harness: Path | str | None = None,
        on_event: Callable[[Event], None] | None = None,
    ) -> None:
        self.firmware = Path(firmware)
        if not self.firmware.is_file():
            raise PnavError(f"firmware {self.firmware} does not exist", "build it with `make firmware`")
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        if link_path is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="pnav-board-")
            link_path = Path(self._tmp.name) / "pdms0"
        self.link_path = Path(link_path)
        self.eeprom_path = Path(eeprom_path) if eeprom_path is not None else None
        self.realtime = realtime
        self.seed = seed
        self.harness = Path(harness) if harness is not None else find_harness()
        self.profile = profile if isinstance(profile, Profile) else load_profile(profile)
        self._on_event = on_event
        self._process: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._replies: queue.Queue[str | None] = queue.Queue()
        self._lock = threading.Lock()
        self._events: list[Event] = []
        self._pins: list[PinEvent] = []
        self._command_lock = threading.Lock()
        self._advancing: tuple[str, float, WireClient | None] | None = None  # advance_begin, not ended
        self.pty_path = ""
        self.now_us = 0.0
        self.pty_tx_bytes = 0  # written to the pty since the last plug
        self.plugged = True
        # The rig reads the profile exactly as the host agent does: one validated BoardProfile.
        self.board_profile = board_profile(self.profile)
        self.relays = [Relay(r.index, r.name, r.active_low) for r in self.board_profile.relays]
        rng = np.random.default_rng(seed)
        self._channels: dict[int, _Channel] = {}
        for spec in self.board_profile.channels:
            override = (sensor_models or {}).get(spec.index)
            if spec.sensor == "raw":
                if override is None:
                    continue  # no front end to model: set the pin with set_adc_mv
                model = override
            else:
                model = _sensor_model(spec)
                if sensor_errors:
                    model = model.with_errors(rng)
                if override is not None:
                    model = override
            quantity = "voltage" if spec.measures_voltage else "current"
            self._channels[spec.index] = _Channel(spec.index, spec.rail, model, quantity)
        nominal_v = {rail.name: rail.nominal_voltage_v or 0.0 for rail in self.board_profile.rails}
        for channel in self._channels.values():
            if channel.quantity == "voltage":
                channel.value = nominal_v.get(channel.rail, 0.0)
        # A relay cuts the current of the rail it powers, as a real one does: the harness holds the rail's
        # current sensor at its zero-current output while the relay's pin is not at its active level.
        for relay_spec in self.board_profile.relays:
            if relay_spec.load_rail is None:
                continue
            rail = next(r for r in self.board_profile.rails if r.name == relay_spec.load_rail)
            fed = self._channels.get(rail.current_channel)
            if fed is not None:
                fed.feeding_relay = next(r for r in self.relays if r.index == relay_spec.index)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> VirtualBoard:
        argv = [str(self.harness), "--firmware", str(self.firmware), "--link", str(self.link_path)]
        argv += ["--seed", str(self.seed)]
        if self.eeprom_path is not None:
            argv += ["--eeprom", str(self.eeprom_path)]
        if self.realtime:
            argv.append("--realtime")
        self._process = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        self._reader = threading.Thread(
            target=self._read_harness, name=f"harness {self.link_path}", daemon=True
        )
        self._reader.start()
        ready = self._wait_reply(REPLY_TIMEOUT_S, "starting")
        if not ready.startswith("ev ready"):
            raise HarnessError(f"the harness did not start: {ready}", "check the firmware and link path")
        self.pty_path = _fields(ready.split())["pty"]
        for channel in self._channels.values():
            self._apply_channel(channel)
        return self

    def close(self) -> None:
        process = self._process
        if process is None:
            return
        self._process = None
        if process.poll() is None:
            with contextlib.suppress(OSError, ValueError):
                assert process.stdin is not None
                process.stdin.write("quit\n")
                process.stdin.flush()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if self._reader is not None:
            self._reader.join(timeout=5)
        if process.stderr is not None:
            process.stderr.close()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> VirtualBoard:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.poll() is None

    # ------------------------------------------------------------------ control channel

    def _read_harness(self) -> None:
        process = self._process
        assert process is not None and process.stdout is not None
        for raw in process.stdout:
            line = raw.rstrip("\n")
            if line.startswith("ev ") and not line.startswith("ev ready"):
                words = line.split()
                event = Event(words[1], _fields(words[2:]))
                with self._lock:
                    self._events.append(event)
                    if event.name == "pins":
                        self._pins.append(
                            PinEvent(
                                float(event.fields["t_us"]),
                                int(event.fields["porta"], 16),
                                int(event.fields["ddra"], 16),
                                int(event.fields["tx_bytes"]),
                            )
                        )
                if self._on_event is not None:
                    self._on_event(event)
            else:
                self._replies.put(line)
        self._replies.put(None)

    def _wait_reply(self, timeout_s: float, what: str) -> str:
        try:
            reply = self._replies.get(timeout=timeout_s)
        except queue.Empty:
            raise HarnessError(
                f"the harness did not answer `{what}` within {timeout_s:.0f} s", None
            ) from None
        if reply is None:
            stderr = ""
            if self._process is not None and self._process.stderr is not None:
                with contextlib.suppress(OSError, ValueError):
                    lines = self._process.stderr.read().strip().splitlines()
                    own = [line for line in lines if line.startswith("pnav-hil-harness:")]
                    stderr = " ".join((own or lines)[-1:])
            # The harness's own messages are "pnav-hil-harness: problem; fix".
            problem, _, fix = stderr.removeprefix("pnav-hil-harness:").strip().partition("; ")
            raise HarnessError(
                f"the harness exited during `{what}`: {problem or 'no message'}",
                fix or f"run {self.harness} --help for its usage",
            )
        return reply

    def command(self, line: str, timeout_s: float = REPLY_TIMEOUT_S) -> dict[str, str]:
        """Sends one harness command and returns its reply's key=value fields; raises on `err`. An advance
        begun with advance_begin() is finished first (the harness answers in order)."""
        if self._advancing is not None:
            self.advance_end()
        with self._command_lock:
            self._send_line(line)
            reply = self._wait_reply(timeout_s, line[:40])
        return self._ok_fields(line, reply)

    def _send_line(self, line: str) -> None:
        process = self._process
        if process is None or process.stdin is None:
            raise HarnessError(
                "the virtual board is not running", "call start() or use it as a context manager"
            )
        try:
            process.stdin.write(line + "\n")
            process.stdin.flush()
        except (BrokenPipeError, OSError):
            raise HarnessError(f"the harness exited before `{line[:40]}`", None) from None

    @staticmethod
    def _ok_fields(line: str, reply: str) -> dict[str, str]:
        words = reply.split()
        if not words or words[0] != "ok":
            raise HarnessError(f"harness refused `{line[:60]}`: {reply.removeprefix('err ')}", None)
        return _fields(words[1:])

    # ------------------------------------------------------------------ time

    def advance_us(self, duration_us: float, client: WireClient | None = None) -> float:
        """Runs exactly duration_us of simulated time (lock-step mode); returns the new simulated time.

        With a client, the harness first waits for every byte the client wrote, and this call returns
        only when the client has received everything the board sent since the last plug: the run is
        deterministic. (A client opened later must discount what its open flushed: see pnav_hil.lockstep.)"""
        self.advance_begin(duration_us, client)
        return self.advance_end()

    def advance_begin(self, duration_us: float, client: WireClient | None = None) -> None:
        """advance_us in two halves: this one starts the harness on the step and returns at once, so the
        caller can do other work while the firmware runs (the rig steps its world meanwhile); advance_end()
        waits for the step and the client's bytes. The client must not write in between."""
        if self._advancing is not None:
            self.advance_end()
        live = client is not None and self.plugged
        expect = f" {client.bytes_written}" if live and client is not None else ""
        line = f"advance {duration_us:.4f}{expect}"
        self._command_lock.acquire()
        try:
            self._send_line(line)
        except BaseException:
            self._command_lock.release()
            raise
        timeout_s = REPLY_TIMEOUT_S + duration_us * 1e-6 / MIN_SPEED_FACTOR
        self._advancing = (line, timeout_s, client if live else None)

    def advance_end(self) -> float:
        """Waits for the advance advance_begin() started; returns the new simulated time."""
        pending = self._advancing
        if pending is None:
            return self.now_us
        line, timeout_s, client = pending
        self._advancing = None
        try:
            reply = self._wait_reply(timeout_s, line[:40])
        finally:
            self._command_lock.release()
        fields = self._ok_fields(line, reply)
        self.now_us = float(fields["t_us"])
        self.pty_tx_bytes = int(fields["pty_tx"])
        if client is not None:
            expected = self.pty_tx_bytes
            if not client.wait_received(expected, timeout_s=REPLY_TIMEOUT_S):
                raise HarnessError(
                    f"a client of {self.link_path} did not receive the {expected} bytes the board sent",
                    "keep the client open and reading while simulated time advances",
                )
        return self.now_us

    def advance_until(self, predicate: Callable[[], bool], limit_us: float, step_us: float = 1000.0) -> bool:
        """Advances in steps until predicate() holds or limit_us of simulated time passed."""
        end_us = self.now_us + limit_us
        while self.now_us < end_us:
            if predicate():
                return True
            self.advance_us(min(step_us, end_us - self.now_us))
        return predicate()

    # ------------------------------------------------------------------ analog inputs

    def set_adc_mv(self, channel: int, pin_mv: float, noise_rms_mv: float = 0.0) -> None:
        """A constant pin voltage (mV) on A<channel>, with optional gaussian noise per conversion. The pin
        setters (set_adc_*) drive the pin itself: no sensor model, and no relay cuts it."""
        self._check_channel(channel)
        self._drive_pin(channel)
        self.command(f"adc {channel} {pin_mv:.4f}")
        self.command(f"adc {channel} noise {noise_rms_mv:.4f}")

    def _drive_pin(self, channel: int) -> None:
        state = self._channels.get(channel)
        if state is not None:
            state.sent.clear()  # the pin setters command the pin themselves
            if state.feeding_relay is not None:
                state.override = "pin"
                self._gate(state)

    def set_adc_sine(
        self,
        channel: int,
        offset_mv: float,
        amplitude_mv: float,
        frequency_hz: float,
        phase_deg: float = 0.0,
        noise_rms_mv: float = 0.0,
    ) -> None:
        """A sine from now on: offset + amplitude * sin(2 pi f t + phase), sampled at each conversion."""
        self._check_channel(channel)
        self._drive_pin(channel)
        self.command(f"adc {channel} sine {offset_mv} {amplitude_mv} {frequency_hz} {phase_deg}")
        self.command(f"adc {channel} noise {noise_rms_mv:.4f}")

    def set_adc_samples(
        self,
        channel: int,
        period_us: float,
        samples_mv: Sequence[float],
        repeat: bool = False,
        noise_rms_mv: float = 0.0,
    ) -> None:
        """A sample stream from now on: sample i holds for [i*period, (i+1)*period); then the last one holds
        (or the stream repeats)."""
        self._check_channel(channel)
        self._drive_pin(channel)
        if not samples_mv:
            raise PnavError(
                "a sample stream needs at least one sample", "pass a non-empty list of millivolts"
            )
        values = " ".join(f"{v:.3f}" for v in samples_mv)
        self.command(f"adc {channel} samples {period_us} {int(repeat)} {values}")
        self.command(f"adc {channel} noise {noise_rms_mv:.4f}")

    @staticmethod
    def _check_channel(channel: int) -> None:
        if not 0 <= channel < ADC_CHANNELS:
            raise PnavError(
                f"analog channel {channel} is out of range", "use 0..7 (A0..A7; simavr models no others)"
            )

    def channel_model(self, channel: int) -> SensorModel:
        return self._channel(channel).model

    def _channel(self, channel: int) -> _Channel:
        if channel not in self._channels:
            raise PnavError(
                f"A{channel} has no sensor in profile {self.profile.name}", "use a configured channel"
            )
        return self._channels[channel]

    def _apply_channel(self, channel: _Channel) -> None:
        if channel.override == "pin":  # the rail's setters take the pin back from the pin setters
            channel.override = ""
        if channel.override == "stuck":
            self._gate(channel)
            return
        if channel.override != "saturated":
            channel.pin_mv = channel.model.output_mv(channel.value)
        noise = 0.0 if channel.override else channel.model.noise_rms_mv
        self._send(channel, "level", f"adc {channel.index} {channel.pin_mv:.4f}")
        self._send(channel, "noise", f"adc {channel.index} noise {noise:.4f}")
        self._gate(channel)

    def _send(self, channel: _Channel, what: str, line: str) -> None:
        if channel.sent.get(what) != line:
            self.command(line)
            channel.sent[what] = line

    def _gate(self, channel: _Channel) -> None:
        """A broken (stuck or saturated) sensor no longer sees its rail, and a pin driven directly has no
        rail: then the relay does not gate the channel."""
        relay = channel.feeding_relay
        if relay is None:
            return
        if channel.override:
            self._send(channel, "gate", f"adc {channel.index} gate off")
        else:
            off_mv = channel.model.output_mv(0.0)
            line = f"adc {channel.index} gate {relay.index} {int(relay.active_low)} {off_mv:.4f}"
            self._send(channel, "gate", line)

    def _rail_channel(self, rail: str, quantity: str) -> _Channel:
        for channel in self._channels.values():
            if channel.rail == rail and channel.quantity == quantity:
                return channel
        rails = sorted({c.rail for c in self._channels.values() if c.quantity == quantity})
        raise PnavError(f"no {quantity} sensor on rail {rail!r}", f"choose one of {', '.join(rails)}")

    def relay_of_rail(self, rail: str) -> str | None:
        """The relay that powers a rail (its profile's load_rail), or None."""
        channel = self._rail_channel(rail, "current")
        return channel.feeding_relay.name if channel.feeding_relay is not None else None

    def rails(self, quantity: str = "current") -> list[str]:
        return sorted({c.rail for c in self._channels.values() if c.quantity == quantity})

    def set_rail_current(self, rail: str, current_a: float) -> int:
        """Sets a rail's current (A); its sensor model sets the pin. Returns the analog channel."""
        channel = self._rail_channel(rail, "current")
        channel.value = current_a
        self._apply_channel(channel)
        return channel.index

    def set_rail_voltage(self, rail: str, voltage_v: float) -> int:
        channel = self._rail_channel(rail, "voltage")
        channel.value = voltage_v
        self._apply_channel(channel)
        return channel.index

    def inject_overcurrent(self, rail: str, current_a: float) -> int:
        """An overcurrent is a rail current above the board's limit: the same path as set_rail_current."""
        return self.set_rail_current(rail, current_a)

    def stick_sensor(self, channel: int) -> None:
        """The sensor output freezes at its present mean value (a dead sensor: no noise, ignores the rail)."""
        state = self._channel(channel)
        state.override = "stuck"
        self._send(state, "level", f"adc {channel} {state.pin_mv:.4f}")
        self._send(state, "noise", f"adc {channel} noise {0.0:.4f}")
        self._gate(state)

    def saturate_sensor(self, channel: int, high: bool = True) -> None:
        """The sensor output sits at a rail of its supply (VCC or 0 V)."""
        state = self._channel(channel)
        state.override = "saturated"
        state.pin_mv = state.model.vcc_mv if high else 0.0
        self._apply_channel(state)

    def release_sensor(self, channel: int) -> None:
        state = self._channel(channel)
        state.override = ""
        self._apply_channel(state)

    # ------------------------------------------------------------------ pins and events

    def pin_events(self) -> list[PinEvent]:
        with self._lock:
            return list(self._pins)

    def events(self, name: str | None = None) -> list[Event]:
        with self._lock:
            return [e for e in self._events if name is None or e.name == name]

    def pins(self) -> tuple[int, int]:
        """(PORTA, DDRA) as the harness sees them now."""
        fields = self.command("pins")
        return int(fields["porta"], 16), int(fields["ddra"], 16)

    def relay_states(self) -> dict[str, bool]:
        porta, ddra = self.pins()
        return {relay.name: relay.is_on(porta, ddra) for relay in self.relays}

    def relay_history(self, name: str) -> Iterator[tuple[float, bool]]:
        """(t_us, on) at every pin event where this relay's state changed."""
        relay = next((r for r in self.relays if r.name == name), None)
        if relay is None:
            raise PnavError(
                f"no relay named {name!r}", f"choose one of {', '.join(r.name for r in self.relays)}"
            )
        last: bool | None = None
        for event in self.pin_events():
            state = relay.is_on(event.porta, event.ddra)
            if state != last:
                yield event.t_us, state
                last = state

    # ------------------------------------------------------------------ faults and chip control

    def stall_adc(self) -> None:
        """The ADC's conversion interrupt stops (masked, as by a firmware bug or a hung converter) until
        resume_adc() or the next reset: the firmware gets no more samples."""
        self.command("adc stall")

    def resume_adc(self) -> None:
        self.command("adc resume")

    def hang_main_loop(self) -> int:
        """The firmware's main loop stops where it is (interrupts still run) until the next reset, like a
        bug that spins forever; only the watchdog can recover. Returns the flash address it hangs at."""
        return int(self.command("hang")["pc"], 16)

    def reset(self) -> None:
        """Resets the chip like the Mega's DTR auto-reset (MCUSR shows an external reset)."""
        self.now_us = float(self.command("reset")["t_us"])

    def unplug(self) -> None:
        """The USB cable is pulled: the pty and its symlink disappear; board output is lost meanwhile."""
        self.command("unplug")
        self.plugged = False

    def plug(self) -> str:
        """The cable is back: a new pty at the same link path. Returns the new pty's device path."""
        self.pty_path = self.command("plug")["pty"]
        self.pty_tx_bytes = 0
        self.plugged = True
        return self.pty_path

    def wire_fault(self, direction: str, kind: str, ppm: float) -> None:
        """Drops or corrupts (one bit flipped) bytes on the wire, host->board (rx) or board->host (tx)."""
        if direction not in ("rx", "tx") or kind not in ("drop", "corrupt") or not 0 <= ppm <= 1_000_000:
            raise PnavError(
                f"bad wire fault {direction} {kind} {ppm}",
                "use direction rx|tx, kind drop|corrupt, 0..1e6 ppm",
            )
        self.command(f"fault {direction} {kind} {ppm:.0f}")

    def clear_wire_faults(self) -> None:
        self.command("fault clear")

    def save_eeprom(self) -> None:
        self.command("eeprom save")

    def set_realtime(self, on: bool) -> None:
        self.command(f"realtime {'on' if on else 'off'}")
        self.realtime = on

    def stats(self) -> HarnessStats:
        return HarnessStats.parse(self.command("stats"))


def describe(board: VirtualBoard) -> dict[str, Any]:
    """What a person needs to connect to the board (printed by `pnav board`)."""
    return {
        "link": str(board.link_path),
        "pty": board.pty_path,
        "firmware": str(board.firmware),
        "eeprom": str(board.eeprom_path) if board.eeprom_path else None,
        "realtime": board.realtime,
        "relays": [r.name for r in board.relays],
        "current_rails": board.rails("current"),
        "voltage_rails": board.rails("voltage"),
    }
