"""The board link and the Board API over a real pty, against the minimal protocol test double in
fake_board.py (see its docstring for why a double is used here; test_link_hil.py runs the real firmware).
Lock-step: the Board's clock advances the fake board, so every run is deterministic."""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import serial
from rosbags.highlevel import AnyReader

from pnav import protocol as wire
from pnav.board_profile import BoardProfile, load_board_profile
from pnav.link.board import Backoff, Board, HashMismatchError
from pnav.link.core import LinkCore, LinkState, TimestampUnwrapper
from pnav.link.transport import PortError, SerialTransport

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fake_board import FakeBoard, FakeBoardLockStepClock, RealtimeFake
from fake_tegrastats import fake_tegrastats


@pytest.fixture
def profile() -> BoardProfile:
    return load_board_profile("donkey")


@pytest.fixture
def fake(tmp_path: Path) -> Iterator[FakeBoard]:
    board = FakeBoard(tmp_path / "pdms0")
    yield board
    board.close()


def make_board(fake: FakeBoard, profile: BoardProfile) -> tuple[Board, FakeBoardLockStepClock]:
    clock = FakeBoardLockStepClock(fake)
    board = Board(str(fake.link), profile, clock, poll_s=0.002, backoff=Backoff(0.05, 2.0, 0.4))
    clock.board = board
    return board, clock


def test_handshake_and_power_snapshot(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN the board streaming 1.5 A at 24 V on the motor rail WHEN the host connects and runs 1 s
    THEN the handshake reports the board's tables, and W and Wh match I*V and I*V*t."""
    board, clock = make_board(fake, profile)
    with board:
        info = board.connect(timeout_s=2.0)
        assert info.device.board_name == "fake" and len(info.channels) == 8 and len(info.relays) == 4
        assert board.profile_mismatches() == []
        assert fake.executed["CONFIGURE_STREAM"] == 1 and fake.rate_hz == 100
        start = board.meter.snapshot(clock.now_s()).rails["motor_24v"].energy_wh
        board.run_for(1.0)
        snapshot = board.snapshot()
    motor = snapshot["power"]["rails"]["motor_24v"]
    assert motor["power_w"] == pytest.approx(1.5 * 24.0)
    assert motor["energy_wh"] - start == pytest.approx(1.5 * 24.0 * 1.0 / 3600, rel=0.02)
    assert snapshot["relays"] == {"motors": False, "lidar": True, "camera": True, "compute": True}
    assert snapshot["link"]["telemetry_lost"] == 0 and snapshot["link"]["sequence_gaps"] == 0
    assert snapshot["link"]["heartbeats_sent"] >= 9


def test_lost_ack_is_retried_and_not_executed_twice(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN the board's first ACK to SET_RELAYS is lost WHEN the host switches the motors on
    THEN it resends the same request id after the timeout, the board executes it once, and it succeeds."""
    board, _ = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        fake.drop_acks["SET_RELAYS"] = 1
        command = board.set_relay("motors", True)
        board.run_for(0.05)
        assert command.ok and command.attempts == 2
        assert fake.executed["SET_RELAYS"] == 1 and fake.duplicates["SET_RELAYS"] == 1
        assert board.core.counters.command_retries == 1
        assert board.relay_states()["motors"] is True


def test_hash_mismatch_is_refused_with_both_hashes(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a board built from another definition WHEN the host connects
    THEN it is refused with an error that prints both hashes and the fix, and no command is sent."""
    other = FakeBoard(tmp_path / "pdms0", definition_hash=0x12345678)
    try:
        board, _ = make_board(other, profile)
        with board, pytest.raises(HashMismatchError) as caught:
            board.connect(timeout_s=2.0)
        message = str(caught.value)
        assert "0x12345678" in message and f"0x{wire.DEFINITION_HASH:08X}" in message
        assert "flash" in message
        assert board.core.state is LinkState.REFUSED
        assert sum(other.executed.values()) == 0
    finally:
        other.close()


def test_nak_without_any_device_info_is_still_a_clear_refusal(profile: BoardProfile) -> None:
    """GIVEN a board that NAKs the HELLO hash_mismatch without ever telling its hash (no boot
    announcement, no DEVICE_INFO) WHEN the host reports it THEN the one line says the board's hash was not
    told, gives the host's hash, and says how to flash and how to see the board's hash."""
    from pnav.clock import ManualClock

    board = Board("/dev/pdms-unused", profile, ManualClock())  # the core alone: no port is opened
    core = board.core
    core.open(0.0)
    (hello,) = [frame.message for frame in wire.FrameDecoder().feed(core.take_output())]
    nak = wire.Nak(
        request_id=hello.request_id,
        command_id=wire.MsgId.HELLO,
        result=wire.ResultCode.HASH_MISMATCH,
        field_index=2,
    )
    core.receive(wire.encode_frame(nak, 1), 0.01)
    assert core.state is LinkState.REFUSED
    message = str(board.refusal_error())
    assert "board hash not told" in message and f"host hash 0x{wire.DEFINITION_HASH:08X}" in message
    assert "\n" not in message and "flash" in message and "reset the board" in message


def test_reconnect_after_unplug_with_backoff(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN a connected board WHEN the cable is pulled for 1 s and put back
    THEN the host notices, retries opening with delays that double up to the backoff's maximum,
    handshakes again, reads the configuration back (the board kept it: nothing is rewritten) and the
    stream resumes."""
    attempts_s: list[float] = []
    clock = FakeBoardLockStepClock(fake)

    def open_port(path: str, baud: int) -> SerialTransport:
        attempts_s.append(clock.now_s())
        return SerialTransport.open(path, baud)

    backoff = Backoff(0.05, 2.0, 0.4)
    board = Board(str(fake.link), profile, clock, poll_s=0.002, backoff=backoff, transport_factory=open_port)
    clock.board = board
    with board:
        board.connect(timeout_s=2.0)
        board.run_for(0.2)
        fake.unplug()
        board.run_for(1.0)
        assert board.core.state is LinkState.DISCONNECTED and board.last_error
        fake.plug()
        assert board.wait_until(lambda: board.core.connected, 3.0)
        windows = board.meter.samples
        board.run_for(0.5)
        assert board.meter.samples >= windows + 45
        assert board.core.counters.reconnects == 1
        # First connect: read, write what differs, read back; the reconnect: one read, all equal.
        assert fake.executed["GET_CONFIG"] == 3 and fake.executed["CONFIGURE_STREAM"] == 1
    delays_s = [later - earlier for earlier, later in itertools.pairwise(attempts_s[1:])]
    assert len(delays_s) >= 4, attempts_s
    # attempts_s[1] is the first retry after the drop: the delays that follow are the 2nd, 3rd, ...
    expected_s = [
        min(backoff.max_s, backoff.initial_s * backoff.factor ** (n + 1)) for n in range(len(delays_s))
    ]
    # Each retry waits its backoff delay, and at most one poll period longer.
    for delay_s, want_s in zip(delays_s, expected_s, strict=True):
        assert want_s <= delay_s + 1e-9 <= want_s + board.poll_s + 1e-6, (delays_s, expected_s)
    assert backoff.next_delay_s() == backoff.initial_s  # a good connection reset the backoff


def test_board_reset_reapplies_stream(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN a streaming board WHEN it resets (boot DEVICE_INFO, stream off, request ids forgotten)
    THEN the host counts the reset, handshakes again and re-applies the stream configuration."""
    board, _ = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        board.run_for(0.2)
        fake.reset()
        assert board.wait_until(lambda: board.core.counters.board_resets == 1 and board.core.connected, 2.0)
        assert fake.executed["CONFIGURE_STREAM"] == 2 and fake.rate_hz == 100
        before = board.meter.samples
        board.run_for(0.3)
        assert board.meter.samples > before + 20
        assert board.meter.snapshot(board.clock.now_s()).integration_gaps == 1


def test_stalled_stream_reports_link_lost_and_reconnects(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN a board that goes silent WHEN the stall timeout (2.5 status periods) passes THEN the link is
    reported lost, the power readings are flagged stale, and the host reopens the port and handshakes
    when the board answers again."""
    board, clock = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        fake.silent = True
        stall_s = board.core.settings.stall_timeout_s
        board.run_for(stall_s * 0.9)
        assert board.core.state is LinkState.CONNECTED and board.last_error is None
        board.run_for(stall_s * 0.1 + 2 * board.poll_s)
        assert board.core.state is not LinkState.CONNECTED
        assert board.last_error is not None and "no frame from the board" in board.last_error
        assert board.meter.snapshot(clock.now_s()).stale
        fake.silent = False
        assert board.wait_until(lambda: board.core.connected, 3.0)


def test_a_host_that_stops_reading_costs_whole_frames_and_the_board_streams_on(
    fake: FakeBoard, profile: BoardProfile
) -> None:
    """GIVEN a connected board streaming at 100 Hz
    WHEN the host reads nothing for 30 s of board time (about 210 kB: more than the pty and the board's
    transmit queue hold)
    THEN the board never blocks nor tears a frame: it drops whole frames and counts them, and once the
    host reads again it decodes what arrives without a CRC error, counts the lost windows and stays
    connected."""
    board, clock = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        board.run_for(0.1)
        lost_before = board.core.counters.telemetry_lost
        for _ in range(3000):  # the board's clock runs on; the host's loop does not
            clock.now += 0.01
            fake.step(clock.now)
        assert fake.frames_dropped > 0, "the pty and the queue held 30 s of telemetry: nothing was tested"
        board.run_for(0.5)
        counters = board.core.counters
        assert board.core.state is LinkState.CONNECTED
        assert counters.crc_errors == 0 and counters.bad_frames == 0
        assert counters.telemetry_lost - lost_before >= fake.frames_dropped


def test_telemetry_gap_is_counted(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN the board skips one sample_seq WHEN streamed THEN telemetry_lost is 1."""
    board, _ = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        board.run_for(0.1)
        fake.skip_seq_once = True
        board.run_for(0.1)
        assert board.core.counters.telemetry_lost == 1


def test_get_config_collects_the_answer(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN a connected board WHEN GET_CONFIG THEN the CONFIG reply is returned with the stream rate."""
    board, _ = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        config, _ = board.get_config()
        assert config.rate_hz == 100


def test_commands_before_connect_wait_for_the_handshake() -> None:
    """GIVEN a core that is not connected WHEN a command is submitted THEN nothing is sent until connected."""
    core = LinkCore()
    command = core.submit(lambda rid: wire.SaveConfig(request_id=rid), "SAVE_CONFIG")
    core.tick(0.0)
    assert core.take_output() == b"" and not command.done
    core.open(0.0)
    frames = wire.FrameDecoder().feed(core.take_output())
    assert [frame.msg_id for frame in frames] == [wire.MsgId.HELLO]


def test_timestamp_unwrap() -> None:
    """GIVEN a u32 device clock that wraps WHEN unwrapped THEN time keeps increasing."""
    unwrap = TimestampUnwrapper()
    assert [unwrap.unwrap(t) for t in (4_294_000_000, 4_294_967_000, 500, 10_000)] == [
        4_294_000_000,
        4_294_967_000,
        4_294_967_796,
        4_294_977_296,
    ]


# ---------------------------------------------------------------------- port errors


def test_missing_port(tmp_path: Path) -> None:
    """GIVEN no device at the path WHEN opened THEN one clear error naming the path and the udev fix."""
    with pytest.raises(PortError, match="does not exist"):
        SerialTransport.open(tmp_path / "ttyNONE")


def test_not_a_serial_device(tmp_path: Path) -> None:
    """GIVEN a regular file WHEN opened as a port THEN it is reported as not a serial device."""
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(PortError, match="not a serial device"):
        SerialTransport.open(path)


def test_port_held_by_another_process(fake: FakeBoard) -> None:
    """GIVEN another process holding the port with an exclusive lock WHEN `pnav monitor` opens it
    THEN it exits 2 with one line saying the port is held and how to find the holder."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import serial,sys,time; s=serial.Serial({str(fake.link)!r}, exclusive=True); "
            "print('held', flush=True); time.sleep(30)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        result = run_pnav("monitor", "--port", str(fake.link), "--once", "--json")
        assert result.returncode == 2
        assert result.stderr.count("\n") == 1 and "held by another process" in result.stderr
    finally:
        holder.kill()
        holder.wait(timeout=5)


def test_permission_denied(fake: FakeBoard, unprivileged: Callable[[list[str]], list[str]]) -> None:
    """GIVEN a port the user may not open (the pty's mode 0; pnav run without root's file permission
    override, wherever the clone lives) WHEN `pnav monitor` opens it THEN exit 2 with one line naming the
    group fix."""
    os.chmod(os.path.realpath(fake.link), 0)
    result = subprocess.run(
        unprivileged([sys.executable, "-m", "pnav", "monitor", "--port", str(fake.link), "--once"]),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert (
        result.stderr.count("\n") == 1 and "permission denied" in result.stderr and "usermod" in result.stderr
    ), result.stderr


def run_pnav(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pnav", *args], capture_output=True, text=True, timeout=60, check=False
    )


def test_cli_missing_port_exit_2(tmp_path: Path) -> None:
    """GIVEN a missing port WHEN `pnav relay` THEN exit 2 and one line."""
    result = run_pnav("relay", "--port", str(tmp_path / "nope"), "motors", "on")
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "does not exist" in result.stderr


def test_cli_unknown_relay_name_exit_2(tmp_path: Path) -> None:
    """GIVEN a relay name the profile does not have WHEN `pnav relay` THEN exit 2 listing the names."""
    result = run_pnav("relay", "--port", str(tmp_path / "nope"), "horn", "on")
    assert result.returncode == 2 and "motors, lidar, camera, compute" in result.stderr


def test_cli_monitor_once_json_against_a_board(fake: FakeBoard) -> None:
    """GIVEN a board streaming in real time WHEN `pnav monitor --once --json` THEN one JSON snapshot with
    the rails' W within the board's values, relays and link counters."""
    with RealtimeFake(fake):
        result = run_pnav("monitor", "--port", str(fake.link), "--once", "--json", "--duration", "0.5")
    assert result.returncode == 0, result.stderr
    snapshot = json.loads(result.stdout)
    assert snapshot["link_state"] == "connected"
    assert snapshot["power"]["rails"]["input_12v"]["power_w"] == pytest.approx(3.0 * 12.0)
    assert snapshot["power"]["total"]["power_w"] == pytest.approx(1.5 * 24.0 + 3.0 * 12.0)
    assert snapshot["relays"]["lidar"] is True and snapshot["link"]["frames_ok"] > 10


def test_cli_relay_switches_the_board(fake: FakeBoard) -> None:
    """GIVEN a board WHEN `pnav relay --port P motors on` THEN the board's motors relay is on, once."""
    with RealtimeFake(fake):
        result = run_pnav("relay", "--port", str(fake.link), "motors", "on")
    assert result.returncode == 0, result.stderr
    assert fake.relay_state & 1 and fake.executed["SET_RELAYS"] == 1
    assert json.loads(result.stdout)["relays"]["motors"] is True


def test_serial_port_is_locked_exclusively(fake: FakeBoard) -> None:
    """GIVEN the transport holds the port WHEN a second client opens it exclusively THEN it fails."""
    transport = SerialTransport.open(fake.link)
    try:
        with pytest.raises(serial.SerialException):
            serial.Serial(str(fake.link), exclusive=True)
    finally:
        transport.close()


def test_cli_monitor_once_table(fake: FakeBoard) -> None:
    """GIVEN a board WHEN `pnav monitor --once` (no --json) THEN a table with every rail and the total."""
    with RealtimeFake(fake):
        result = run_pnav("monitor", "--port", str(fake.link), "--once", "--duration", "0.3")
    assert result.returncode == 0, result.stderr
    for name in ("motor_24v", "input_12v", "hub_5v", "compute_19v5", "total", "relays: motors=off"):
        assert name in result.stdout
    assert "36.00" in result.stdout  # motor_24v: 1.5 A x 24 V


def test_cli_profile_without_board_tables(tmp_path: Path) -> None:
    """GIVEN a profile without power board tables WHEN `pnav monitor` THEN exit 2, one line."""
    profile = tmp_path / "no_board.toml"
    profile.write_text('[robot]\nname = "no_board"\n')
    result = run_pnav("monitor", "--port", str(tmp_path / "none"), "--profile", str(profile))
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "[board] is missing" in result.stderr


def test_cli_monitor_live_stops_on_sigint(fake: FakeBoard) -> None:
    """GIVEN `pnav monitor` in live mode (stdout a pipe: one table per refresh) WHEN it gets SIGINT after
    its first full table THEN it exits 130 and has let go of the port (it opens exclusively again)."""
    import queue
    import signal
    import threading

    with RealtimeFake(fake):
        process = subprocess.Popen(
            [sys.executable, "-m", "pnav", "monitor", "--port", str(fake.link), "--refresh-hz", "5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        assert process.stdout is not None
        lines: queue.Queue[str] = queue.Queue()
        reader = threading.Thread(target=lambda: [lines.put(line) for line in process.stdout or []])
        reader.start()
        seen = []
        try:
            while not any("relays: motors=" in line for line in seen):
                seen.append(lines.get(timeout=30))
        finally:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=60)
            finally:
                if process.poll() is None:  # it ignored the signal: fail with what it said, leave nothing
                    process.kill()
                    process.wait(timeout=30)
                reader.join(timeout=30)
        stderr = process.stderr.read() if process.stderr else ""
    assert process.returncode == 130, stderr
    table = "".join(seen)
    assert "motor_24v" in table and "compute_19v5" in table and "36.00" in table
    SerialTransport.open(fake.link).close()


def bag_topic_counts(bag: Path) -> dict[str, int]:
    """Messages per topic in a bag's last checkpoint (its metadata.yaml), {} before the first."""
    try:
        metadata = json.loads((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, ValueError, KeyError):
        return {}
    topics = metadata["topics_with_message_count"]
    return {entry["topic_metadata"]["name"]: entry["message_count"] for entry in topics}


def test_cli_record_with_jetson_rails(fake: FakeBoard, tmp_path: Path) -> None:
    """GIVEN a board and a tegrastats binary on PATH (the test double of fake_tegrastats.py)
    WHEN `pnav record --jetson tegrastats` runs until its bag holds 100 board windows and a Jetson reading
    (waited for in its checkpoints: a loaded machine starts tegrastats late) and is stopped with SIGINT
    THEN the bag holds the board's windows and the Jetson's rails, and the command prints its counts."""
    import signal

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    fake_tegrastats(bin_dir)
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}"}
    bag = tmp_path / "bag"
    command = [sys.executable, "-m", "pnav", "record", "--port", str(fake.link), "--out", str(bag)]
    with RealtimeFake(fake):
        process = subprocess.Popen(
            [*command, "--jetson", "tegrastats"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        try:
            deadline = time.monotonic() + 60
            counts: dict[str, int] = {}
            while time.monotonic() < deadline and process.poll() is None:
                counts = bag_topic_counts(bag)
                if counts.get("/pdms/power", 0) >= 100 and counts.get("/jetson/power", 0) >= 1:
                    break
                time.sleep(0.05)
        finally:
            process.send_signal(signal.SIGINT)
            stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    summary = json.loads(stdout.splitlines()[-1])
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
        jetson = [c for c in reader.connections if c.topic == "/jetson/power"]
        messages = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=jetson)]
    assert topics["/pdms/power"] == summary["telemetry_windows"] >= 100, counts
    assert topics["/jetson/power"] >= 1 and len(messages[0].rails) >= 3
    assert float(messages[0].power_mw.sum()) > 0


def test_cli_board_with_another_hash_exit_2_with_both_hashes(tmp_path: Path) -> None:
    """GIVEN a board built from another protocol definition WHEN `pnav monitor --once` connects
    THEN exit 2 with one line that names both hashes and how to fix it."""
    other = FakeBoard(tmp_path / "pdms0", definition_hash=0x0BADF00D)
    try:
        with RealtimeFake(other):
            result = run_pnav("monitor", "--port", str(other.link), "--once", "--json")
    finally:
        other.close()
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert "board hash 0x0BADF00D" in result.stderr
    assert f"host hash 0x{wire.DEFINITION_HASH:08X}" in result.stderr and "flash" in result.stderr
    assert result.stdout == ""


def test_cli_record_wait_for_a_board_plugged_in_later(fake: FakeBoard, tmp_path: Path) -> None:
    """GIVEN `pnav record --wait --out-dir` (what the systemd unit runs) started while the board is
    unplugged WHEN the board is plugged in after the first retry THEN it logs one line saying why it
    waits, connects, records, and on SIGINT (Ctrl-C; test_link_hil.py sends SIGTERM) closes a bag named
    after its start that AnyReader opens."""
    import queue
    import signal
    import threading

    fake.unplug()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pnav",
            "record",
            "--wait",
            "--port",
            str(fake.link),
            "--out-dir",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    log: queue.Queue[str] = queue.Queue()
    reader = threading.Thread(target=lambda: [log.put(line) for line in process.stderr or []])
    reader.start()
    lines: list[str] = []

    def wait_for_log(text: str) -> None:
        while not any(text in line for line in lines):
            lines.append(log.get(timeout=30))

    with RealtimeFake(fake):
        try:
            wait_for_log("waiting for the board")
            fake.plug()
            wait_for_log("connected to board 'fake'")
            bags = list(tmp_path.glob("pdms-*"))
            assert len(bags) == 1
            deadline = time.monotonic() + 30
            checkpointed = 0
            while checkpointed < 50 and time.monotonic() < deadline:
                time.sleep(0.1)
                with contextlib.suppress(OSError, ValueError, KeyError):
                    metadata = json.loads((bags[0] / "metadata.yaml").read_text())
                    checkpointed = metadata["rosbag2_bagfile_information"]["message_count"]
        finally:
            process.send_signal(signal.SIGINT)
            stdout, _ = process.communicate(timeout=30)
            reader.join(timeout=30)
    assert process.returncode == 0, "".join(lines)
    assert sum("waiting for the board" in line for line in lines) == 1 and "does not exist" in lines[1]
    summary = json.loads(stdout.splitlines()[-1])
    with AnyReader([bags[0]]) as reader_bag:
        topics = {c.topic: c.msgcount for c in reader_bag.connections}
    assert topics["/pdms/power"] == summary["telemetry_windows"] > 0
    assert summary["handshakes"] >= 1 and summary["reconnects"] == 0


def test_empty_windows_are_counted_not_metered(fake: FakeBoard, profile: BoardProfile) -> None:
    """GIVEN a streaming board WHEN three windows come with window_samples 0 (no conversion: the values
    repeat) THEN the host counts three empty windows, adds no power sample for them, and still reads the
    relay states they carry."""
    board, _ = make_board(fake, profile)
    with board:
        board.connect(timeout_s=2.0)
        board.run_for(0.1)
        samples, frames = board.meter.samples, board.core.counters.telemetry_frames
        fake.empty_windows = 3
        fake.relay_state = 0b0110
        board.run_for(0.1)
        snapshot = board.snapshot()
    assert snapshot["power"]["empty_windows"] == 3
    received = board.core.counters.telemetry_frames - frames
    assert board.meter.samples - samples == received - 3 and received >= 9
    assert snapshot["relays"] == {"motors": False, "lidar": True, "camera": True, "compute": False}
