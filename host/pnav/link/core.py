"""The board link as a sans-I/O state machine: fed received bytes and the time, it produces bytes to send
and events. It owns no clock, no port and no thread, so the same code runs on the robot and in lock-step.

States: disconnected -> handshaking (HELLO; DEVICE_INFO, CHANNEL_INFO*, RELAY_INFO*, ACK) -> configuring
-> connected (heartbeats, commands). Configuring makes the board hold the settings of LinkSettings.target
(the profile's calibration, limits and failsafe, pnav.link.setup) and the stream: GET_CONFIG, the commands
for what differs, GET_CONFIG again, until nothing differs; a refusal or a difference that remains is
setup_failed (no more traffic: the board falls back to its safe relay states). Without a target only the
stream is configured. A board whose definition hash or protocol version differs is refused (state
refused, no more traffic); a board of another protocol version cannot be decoded at all, so a HELLO
unanswered while frames of another version arrive (decoder bad_version) is that refusal too.

Opening the port resets a Mega, whose bootloader then runs for about a second: HELLO is resent every
command_timeout_s for up to boot_wait_s (BOOT_WAIT_MS) before the board is reported absent (link lost).
A board reset (DEVICE_INFO with request_id 0, sample_seq going backwards, or STATUS saying it is not
connected) starts a new handshake and configuration. Silence for stall_timeout_s, or a command unanswered
after its retries, reports the link as lost: the driver then reopens the port with backoff.

Commands are sent one at a time with a request id and resent with the same id on timeout (the board
answers a repeated id again without executing it twice).
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from dataclasses import fields as dataclass_fields
from typing import Any

from pnav import protocol as wire
from pnav.link import setup
from pnav.link.setup import BoardTarget, SetupError, Step, StreamConfig
from pnav.power.meter import BoardSample

CommandFactory = Callable[[int], Any]
# A CALIBRATE_ZERO is answered only when its conversions are done: ~104 us per conversion and channel.
CONVERSION_S = 104e-6
_BITS = tuple(tuple(i for i in range(8) if mask >> i & 1) for mask in range(256))


class LinkState(enum.Enum):
    DISCONNECTED = "disconnected"
    HANDSHAKING = "handshaking"
    CONFIGURING = "configuring"
    CONNECTED = "connected"
    REFUSED = "refused"
    SETUP_FAILED = "setup_failed"


# States in which the core sends nothing more: a human must fix the firmware or the profile.
TERMINAL_STATES = (LinkState.REFUSED, LinkState.SETUP_FAILED)


@dataclass
class LinkSettings:
    heartbeat_period_s: float = wire.HEARTBEAT_PERIOD_MS / 1000.0
    command_timeout_s: float = wire.COMMAND_TIMEOUT_MS / 1000.0
    command_retries: int = wire.COMMAND_RETRIES
    boot_wait_s: float = wire.BOOT_WAIT_MS / 1000.0
    stall_timeout_s: float = 2.5 * wire.STATUS_PERIOD_MS / 1000.0
    busy_retry_s: float = 0.1
    stream: StreamConfig = field(default_factory=StreamConfig)
    # What the board must hold after every handshake (the profile's safety settings); None: only the stream.
    target: BoardTarget | None = None


@dataclass
class LinkCounters:
    frames_ok: int = 0
    crc_errors: int = 0
    bad_frames: int = 0
    bytes_skipped: int = 0
    sequence_gaps: int = 0
    telemetry_frames: int = 0
    telemetry_lost: int = 0
    reconnects: int = 0
    board_resets: int = 0
    rehandshakes: int = 0
    handshakes: int = 0
    command_retries: int = 0
    command_failures: int = 0
    heartbeats_sent: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Command:
    """A command in flight or done. `replies` collects CONFIG/CHANNEL_CONFIG answers to GET_CONFIG."""

    factory: CommandFactory
    timeout_s: float
    name: str = ""
    setup: bool = False
    request_id: int = 0
    message: Any = None
    attempts: int = 0
    deadline_s: float = 0.0
    not_before_s: float = 0.0
    done: bool = False
    ok: bool = False
    result: wire.ResultCode | None = None
    field_index: int | None = None
    error: str = ""
    replies: list[Any] = field(default_factory=list)
    # A setup command: what to do with its answer, and the plan step it carries out (for a NAK's message).
    on_done: Callable[[Command, float], None] | None = None
    step: Step | None = None

    def describe(self) -> str:
        if self.ok:
            return f"{self.name} acknowledged"
        if self.result is not None:
            return f"{self.name} refused by the board: {self.result.name.lower()}{self._field()}"
        return f"{self.name} failed: {self.error}"

    def _field(self) -> str:
        """' on threshold_ma = 6000 (field 2)': the field a NAK names, with the value sent."""
        index = self.field_index
        if index is None or index == wire.NO_FIELD:
            return ""
        names = [f.name for f in dataclass_fields(self.message)] if self.message is not None else []
        if index >= len(names):
            return f" (field {index})"
        return f" on {names[index]} = {getattr(self.message, names[index])} (field {index})"


@dataclass(frozen=True)
class BoardInfo:
    device: Any
    channels: dict[int, Any]
    relays: dict[int, Any]
    # The configuration read back at the end of the setup (None without a target), and what it warns.
    configuration: setup.Reading | None = None
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class Connected:
    info: BoardInfo


@dataclass(frozen=True)
class TelemetryReceived:
    sample: BoardSample


@dataclass(frozen=True)
class StatusReceived:
    status: Any


@dataclass(frozen=True)
class FaultReceived:
    fault: Any
    device_timestamp_us: int


@dataclass(frozen=True)
class BoardReset:
    reset_cause: int
    reason: str


@dataclass(frozen=True)
class Refused:
    board_hash: int | None
    host_hash: int
    board_version: int | None
    host_version: int
    reason: str


@dataclass(frozen=True)
class LinkLost:
    reason: str


@dataclass(frozen=True)
class CommandFinished:
    command: Command


@dataclass(frozen=True)
class SetupFailed:
    """The board refused the profile's settings, or still differs from them: state setup_failed."""

    error: SetupError


class TimestampUnwrapper:
    """The board's u32 microsecond clock wraps every 71.6 minutes; this makes it monotonic."""

    def __init__(self, bits: int = 32) -> None:
        self.modulus = 1 << bits
        self.offset = 0
        self.last: int | None = None

    def reset(self) -> None:
        self.offset = 0
        self.last = None

    def unwrap(self, raw: int) -> int:
        last = self.last
        if last is not None and raw < last and last - raw > self.modulus // 2:
            self.offset += self.modulus
        self.last = raw
        return raw + self.offset


UPTIME_WRAP_MARGIN_MS = 1 << 28  # about 3 days either side of the u32 wrap at 49.7 days


def _uptime_went_back(previous_ms: int, uptime_ms: int) -> bool:
    """True when a STATUS's uptime_ms is below the previous one, other than by wrapping past 2^32 ms."""
    wrapped = previous_ms >= (1 << 32) - UPTIME_WRAP_MARGIN_MS and uptime_ms < UPTIME_WRAP_MARGIN_MS
    return uptime_ms < previous_ms and not wrapped


class LinkCore:
    def __init__(self, settings: LinkSettings | None = None) -> None:
        self.settings = settings or LinkSettings()
        self.state = LinkState.DISCONNECTED
        self.counters = LinkCounters()
        self.decoder = wire.FrameDecoder()
        self.info: BoardInfo | None = None
        self.refusal: Refused | None = None
        self.setup_error: SetupError | None = None
        self.last_status: Any = None
        self._out = bytearray()
        self._events: list[Any] = []
        self._tx_seq = 0
        self._next_request_id = 1
        self._queue: deque[Command] = deque()
        self._in_flight: Command | None = None
        self._hello_id = 0
        self._hello_deadline_s = 0.0
        self._boot_deadline_s = 0.0
        self._device: Any = None
        # The boot announcement (DEVICE_INFO, request_id 0): the board's hash for a refusal even when
        # it NAKs a HELLO without answering DEVICE_INFO first.
        self._boot_device: Any = None
        self._bad_version_at_hello = 0
        self._channels: dict[int, Any] = {}
        self._relays: dict[int, Any] = {}
        self._setup_rounds = 0
        self._setup_reads = 0
        # Commands the setup sent to make the board hold the target (not a LinkStats field: not recorded).
        self.setup_commands_sent = 0
        self._last_heartbeat_s = -1e9
        self._last_rx_s = 0.0
        self._last_sample_seq: int | None = None
        self._unwrap = TimestampUnwrapper()
        self._opened_once = False
        self._expect_boot = False

    # ------------------------------------------------------------------ inputs

    def open(self, now_s: float) -> None:
        """The transport is open: start a handshake."""
        if self._opened_once:
            self.counters.reconnects += 1
        self._opened_once = True
        self._expect_boot = True
        self._boot_device = None
        self.decoder.reset()
        self.decoder.reset_sequence()
        self._last_rx_s = now_s
        self._start_handshake(now_s)

    def close(self, now_s: float, reason: str) -> None:
        """The transport went away (or is being closed)."""
        if self.state in TERMINAL_STATES:
            return
        was_up = self.state is not LinkState.DISCONNECTED
        self.state = LinkState.DISCONNECTED
        self._out.clear()
        self._requeue_in_flight()
        if was_up:
            self._events.append(LinkLost(reason))

    def receive(self, data: bytes, now_s: float) -> None:
        if not data:
            return
        frames = self.decoder.feed(data)
        if frames:
            self._last_rx_s = now_s
        for frame in frames:
            self._handle(frame.msg_id, frame.message, now_s)
        if self.state in TERMINAL_STATES:
            return
        self._pump(now_s)

    def tick(self, now_s: float) -> None:
        state = self.state
        if state is LinkState.DISCONNECTED or state in TERMINAL_STATES:
            return
        if state is LinkState.HANDSHAKING:
            hello_due = now_s >= self._hello_deadline_s
            board_version = self.decoder.last_bad_version
            if (
                hello_due
                and self.decoder.counters.bad_version > self._bad_version_at_hello
                and board_version is not None
            ):
                self._refuse("protocol version mismatch", board_version=board_version)
            elif now_s >= self._boot_deadline_s:
                self._lost(
                    now_s,
                    f"no answer to HELLO for {self.settings.boot_wait_s:g} s after opening the port "
                    "(the bootloader wait)",
                )
            elif hello_due:
                self._send_hello(now_s)
            return
        if now_s - self._last_rx_s > self.settings.stall_timeout_s:
            self._lost(now_s, f"no frame from the board for {self.settings.stall_timeout_s:g} s")
            return
        if now_s - self._last_heartbeat_s >= self.settings.heartbeat_period_s:
            self._send(wire.Heartbeat(host_uptime_ms=int(now_s * 1000.0) & 0xFFFFFFFF))
            self._last_heartbeat_s = now_s
            self.counters.heartbeats_sent += 1
        command = self._in_flight
        if command is not None and now_s >= command.deadline_s:
            if command.attempts <= self.settings.command_retries:
                self.counters.command_retries += 1
                self._transmit(command, now_s)
            else:
                self._in_flight = None
                self._finish(command, ok=False, error=f"no answer after {command.attempts} attempts")
                self._lost(now_s, f"{command.name} unanswered after {command.attempts} attempts")
                return
        self._pump(now_s)

    def submit(self, factory: CommandFactory, name: str = "", timeout_s: float | None = None) -> Command:
        """Queue a command; factory(request_id) makes the message."""
        command = Command(factory, timeout_s or self.settings.command_timeout_s, name=name)
        if self.state in TERMINAL_STATES:
            self._finish(command, ok=False, error=self._terminal_reason())
            return command
        self._queue.append(command)
        return command

    # ------------------------------------------------------------------ outputs

    def take_output(self) -> bytes:
        data = bytes(self._out)
        self._out.clear()
        return data

    def take_events(self) -> list[Any]:
        events = self._events
        self._events = []
        return events

    @property
    def connected(self) -> bool:
        return self.state is LinkState.CONNECTED

    @property
    def terminal(self) -> bool:
        """Refused or setup failed: nothing more is sent until a human fixes the firmware or the profile."""
        return self.state in TERMINAL_STATES

    def link_counters(self) -> dict[str, int]:
        decoder = self.decoder.counters
        counters = self.counters
        counters.frames_ok = decoder.frames_ok
        counters.crc_errors = decoder.crc_errors
        counters.bad_frames = decoder.rejected - decoder.crc_errors
        counters.bytes_skipped = decoder.bytes_skipped
        counters.sequence_gaps = decoder.sequence_gaps_board_to_host
        return counters.as_dict()

    # ------------------------------------------------------------------ internals

    def _terminal_reason(self) -> str:
        if self.state is LinkState.SETUP_FAILED and self.setup_error is not None:
            return str(self.setup_error)
        return "the board refused this host (definition hash)"

    def _send(self, message: Any) -> None:
        self._out += wire.encode_frame(message, self._tx_seq)
        self._tx_seq = (self._tx_seq + 1) & 0xFF

    def _request_id(self) -> int:
        request_id = self._next_request_id
        self._next_request_id = request_id % 0xFFFF + 1
        return request_id

    def _start_handshake(self, now_s: float) -> None:
        self.state = LinkState.HANDSHAKING
        self._requeue_in_flight()
        self._queue = deque(command for command in self._queue if not command.setup)
        self._last_sample_seq = None
        self._unwrap.reset()
        self._boot_deadline_s = now_s + self.settings.boot_wait_s
        self._send_hello(now_s)

    def _send_hello(self, now_s: float) -> None:
        self._hello_id = self._request_id()
        self._bad_version_at_hello = self.decoder.counters.bad_version
        self._device = None
        self._channels = {}
        self._relays = {}
        self.counters.handshakes += 1
        self._send(
            wire.Hello(
                request_id=self._hello_id,
                protocol_version=wire.PROTOCOL_VERSION,
                definition_hash=wire.DEFINITION_HASH,
            )
        )
        self._hello_deadline_s = now_s + self.settings.command_timeout_s

    def _requeue_in_flight(self) -> None:
        command = self._in_flight
        if command is not None:
            self._in_flight = None
            self._queue.appendleft(command)

    def _lost(self, now_s: float, reason: str) -> None:
        self.close(now_s, reason)

    def _stop_traffic(self) -> None:
        """Entering a terminal state: nothing queued is ever sent."""
        self._out.clear()
        reason = self._terminal_reason()
        for command in [*([self._in_flight] if self._in_flight else []), *self._queue]:
            self._finish(command, ok=False, error=reason)
        self._in_flight = None
        self._queue.clear()

    def _refuse(self, reason: str, board_version: int | None = None) -> None:
        device = self._device if self._device is not None else self._boot_device
        if board_version is None and device is not None:
            board_version = device.protocol_version
        self.refusal = Refused(
            board_hash=None if device is None else device.definition_hash,
            host_hash=wire.DEFINITION_HASH,
            board_version=board_version,
            host_version=wire.PROTOCOL_VERSION,
            reason=reason,
        )
        self.state = LinkState.REFUSED
        self._events.append(self.refusal)
        self._stop_traffic()

    def _setup_failed(self, error: SetupError) -> None:
        self.setup_error = error
        self.state = LinkState.SETUP_FAILED
        self._events.append(SetupFailed(error))
        self._stop_traffic()

    def _finish(self, command: Command, ok: bool, error: str = "") -> None:
        command.done = True
        command.ok = ok
        command.error = error
        if not ok:
            self.counters.command_failures += 1
        self._events.append(CommandFinished(command))

    def _transmit(self, command: Command, now_s: float) -> None:
        command.attempts += 1
        command.deadline_s = now_s + command.timeout_s
        self._send(command.message)

    def _pump(self, now_s: float) -> None:
        """Start the next queued command when none is in flight and the link allows it."""
        if self._in_flight is not None or not self._queue:
            return
        state = self.state
        command = self._queue[0]
        if state is LinkState.CONNECTED or (state is LinkState.CONFIGURING and command.setup):
            if now_s < command.not_before_s:
                return
            self._queue.popleft()
            if command.message is None:
                command.request_id = self._request_id()
                command.message = command.factory(command.request_id)
                if not command.name:
                    command.name = type(command.message).__name__
            self._in_flight = command
            self._transmit(command, now_s)

    # ------------------------------------------------------------------ configuring

    def _configure(self, now_s: float) -> None:
        self.state = LinkState.CONFIGURING
        self._last_heartbeat_s = -1e9
        self._setup_rounds = 0
        self._setup_reads = 0
        if self.settings.target is None:
            step = setup.stream_plan(self.settings.stream, None)
            assert step is not None
            self._queue_setup([self._setup_command(step, self._stream_only_done)])
        else:
            self._queue_setup([self._read_command()])
        self._pump(now_s)

    def _setup_command(self, step: Step, on_done: Callable[[Command, float], None]) -> Command:
        return Command(
            step.factory,
            self.settings.command_timeout_s,
            name=step.name,
            setup=True,
            on_done=on_done,
            step=step,
        )

    def _read_command(self) -> Command:
        return Command(
            lambda rid: wire.GetConfig(request_id=rid),
            self.settings.command_timeout_s,
            name="GET_CONFIG (setup)",
            setup=True,
            on_done=self._read_done,
        )

    def _queue_setup(self, commands: list[Command]) -> None:
        """Setup commands go before anything the user queued meanwhile, in their order."""
        self._queue.extendleft(reversed(commands))

    def _stream_only_done(self, command: Command, now_s: float) -> None:
        if not command.ok:
            self._setup_command_done(command, now_s)
            return
        self._connected(None, ())

    def _setup_command_done(self, command: Command, now_s: float) -> None:
        if command.ok:
            return
        step = command.step
        assert step is not None and command.result is not None
        source = "(none)" if self.settings.target is None else self.settings.target.source
        field_index = None if command.field_index == wire.NO_FIELD else command.field_index
        self._setup_failed(setup.refusal_error(source, step, command.message, command.result, field_index))

    def _read_done(self, command: Command, now_s: float) -> None:
        target = self.settings.target
        assert target is not None and self._device is not None
        reading = setup.reading_from(command.replies, self._device.channel_count) if command.ok else None
        if reading is None:
            # A CONFIG or CHANNEL_CONFIG frame was lost (or the board NAKed): ask again, then give up.
            self._setup_reads += 1
            if self._setup_reads > self.settings.command_retries:
                self._lost(now_s, "the board's answer to GET_CONFIG stayed incomplete")
                return
            self._queue_setup([self._read_command()])
            return
        try:
            plan = setup.plan(target, self.settings.stream, reading)
        except SetupError as error:
            self._setup_failed(error)
            return
        if not plan.steps:
            self._connected(reading, plan.warnings)
            return
        if self._setup_rounds >= setup.MAX_ROUNDS:
            self._setup_failed(setup.remaining_error(target, plan.differences))
            return
        self._setup_rounds += 1
        self.setup_commands_sent += len(plan.steps)
        commands = [self._setup_command(step, self._setup_command_done) for step in plan.steps]
        self._queue_setup([*commands, self._read_command()])

    def _connected(self, reading: setup.Reading | None, warnings: tuple[str, ...]) -> None:
        assert self._device is not None
        self._expect_boot = False
        self.state = LinkState.CONNECTED
        self.info = BoardInfo(
            self._device, dict(self._channels), dict(self._relays), configuration=reading, warnings=warnings
        )
        self._events.append(Connected(self.info))

    def _board_reset(self, now_s: float, reset_cause: int, reason: str, *, restarted: bool = True) -> None:
        if restarted:
            self.counters.board_resets += 1
            self._events.append(BoardReset(reset_cause, reason))
        else:
            self.counters.rehandshakes += 1
        self.decoder.reset_sequence()
        self._start_handshake(now_s)

    # ------------------------------------------------------------------ received frames

    def _handle(self, msg_id: int, message: Any, now_s: float) -> None:
        state = self.state
        if state in TERMINAL_STATES or state is LinkState.DISCONNECTED:
            return
        if msg_id == wire.MsgId.TELEMETRY:
            if state is LinkState.CONNECTED or state is LinkState.CONFIGURING:
                self._telemetry(message, now_s)
            return
        if msg_id == wire.MsgId.DEVICE_INFO:
            self._device_info(message, now_s)
        elif msg_id == wire.MsgId.CHANNEL_INFO:
            if state is LinkState.HANDSHAKING and message.request_id == self._hello_id:
                self._channels[message.channel] = message
        elif msg_id == wire.MsgId.RELAY_INFO:
            if state is LinkState.HANDSHAKING and message.request_id == self._hello_id:
                self._relays[message.relay] = message
        elif msg_id == wire.MsgId.ACK or msg_id == wire.MsgId.NAK:
            self._answer(msg_id, message, now_s)
        elif msg_id == wire.MsgId.STATUS:
            previous = self.last_status
            self.last_status = message
            self._events.append(StatusReceived(message))
            if state is LinkState.CONNECTED and message.link_state != wire.LinkState.CONNECTED:
                # A board in `waiting` (no HELLO since its boot) or whose uptime went backwards restarted,
                # even when its boot announcement was lost (a reset in the middle of a frame tears the next
                # one); `failsafe` is a session the board ended, not a restart.
                restarted = message.link_state == wire.LinkState.WAITING or (
                    previous is not None and _uptime_went_back(previous.uptime_ms, message.uptime_ms)
                )
                self._board_reset(
                    now_s,
                    0,
                    "the board restarted (its STATUS says so, the boot announcement was lost)"
                    if restarted
                    else f"the board reports link state {message.link_state.name.lower()}",
                    restarted=restarted,
                )
        elif msg_id == wire.MsgId.FAULT:
            self._events.append(FaultReceived(message, self._unwrap.unwrap(message.timestamp_us)))
        elif msg_id == wire.MsgId.CONFIG or msg_id == wire.MsgId.CHANNEL_CONFIG:
            command = self._in_flight
            if command is not None and message.request_id == command.request_id:
                command.replies.append(message)

    def _device_info(self, message: Any, now_s: float) -> None:
        if self.state is LinkState.HANDSHAKING:
            if message.request_id == 0:
                # The board has just booted: it is there, ask again at once. The first boot after open()
                # is the DTR reset that opening the port causes; any other is a reset to count.
                if not self._expect_boot:
                    self.counters.board_resets += 1
                    self._events.append(BoardReset(int(message.reset_cause), "the board announced a restart"))
                self._expect_boot = False
                self._boot_device = message
                self._boot_deadline_s = now_s + self.settings.boot_wait_s
                self._send_hello(now_s)
                return
            if message.request_id != self._hello_id:
                return
            self._device = message
            if message.definition_hash != wire.DEFINITION_HASH:
                self._refuse("definition hash mismatch")
            elif message.protocol_version != wire.PROTOCOL_VERSION:
                self._refuse("protocol version mismatch")
        elif message.request_id == 0:
            self._boot_device = message
            self._board_reset(now_s, int(message.reset_cause), "the board announced a restart")

    def _answer(self, msg_id: int, message: Any, now_s: float) -> None:
        if self.state is LinkState.HANDSHAKING:
            if message.request_id != self._hello_id:
                return
            if msg_id == wire.MsgId.NAK:
                result = message.result
                if result in (wire.ResultCode.HASH_MISMATCH, wire.ResultCode.VERSION_MISMATCH):
                    self._refuse(result.name.lower())
                return
            device = self._device
            if (
                device is None
                or len(self._channels) < device.channel_count
                or len(self._relays) < device.relay_count
            ):
                return  # part of the answer was lost: the handshake timer sends HELLO again
            self._configure(now_s)
            return
        command = self._in_flight
        if command is None or message.request_id != command.request_id:
            return
        self._in_flight = None
        if msg_id == wire.MsgId.ACK:
            self._finish(command, ok=True)
            if command.on_done is not None:
                command.on_done(command, now_s)
            return
        result = message.result
        if result == wire.ResultCode.NOT_CONNECTED:
            self._queue.appendleft(command)
            self._board_reset(now_s, 0, "the board answered not_connected", restarted=False)
            return
        if result == wire.ResultCode.BUSY:
            command.message = None
            command.not_before_s = now_s + self.settings.busy_retry_s
            self._queue.appendleft(command)
            return
        command.result = result
        command.field_index = message.field_index
        self._finish(command, ok=False, error=result.name.lower())
        if command.on_done is not None:
            command.on_done(command, now_s)

    def _telemetry(self, message: Any, now_s: float) -> None:
        seq = message.sample_seq
        last = self._last_sample_seq
        counters = self.counters
        if last is not None:
            if seq <= last:
                self._board_reset(now_s, 0, "telemetry sample_seq went backwards")
                return
            if seq != last + 1:
                counters.telemetry_lost += seq - last - 1
        self._last_sample_seq = seq
        counters.telemetry_frames += 1
        channels = _BITS[message.channel_mask]
        means = message.mean_milli
        self._events.append(
            TelemetryReceived(
                BoardSample(
                    timestamp_us=self._unwrap.unwrap(message.timestamp_us),
                    sample_seq=seq,
                    mean_milli={channel: means[channel] for channel in channels},
                    received_s=now_s,
                    relay_state=message.relay_state,
                    fault_flags=int(message.fault_flags),
                    min_milli={channel: message.min_milli[channel] for channel in channels},
                    max_milli={channel: message.max_milli[channel] for channel in channels},
                    window_samples=message.window_samples,
                )
            )
        )
