"""The board link against the REAL firmware (build/firmware/pdms.elf) in simavr behind a pty, through
pnav_hil.VirtualBoard, in lock-step: the Board's clock advances the simulated board, and each advance
waits until the host's port holds every byte the board sent, so runs are deterministic."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

from pnav import protocol as wire
from pnav.board_profile import BoardProfile, load_board_profile
from pnav.errors import PnavError
from pnav.link.board import Board, HashMismatchError
from pnav.link.core import LinkState
from pnav_hil.lockstep import BoardLockStepClock

pytestmark = pytest.mark.hil

# The board's error (issue 3): +-2 % of reading, and at least a few ADC LSBs at the low end
# (ACS712-05B: 26.4 mA per LSB, INA169 on 1 V/A: 4.9 mA per LSB), noise included.
READING_ERROR = 0.02
LOW_END_MA = {"acs712_05b": 3 * 26.4, "ina169": 3 * 4.9}


def warning_lines(stderr: str) -> list[str]:
    return stderr.strip().splitlines()


def wait_for(predicate: Callable[[], bool], timeout_s: float = 30.0) -> bool:
    """Waits (bounded) until predicate() holds: a real-time board boots and switches when it does."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return predicate()
        time.sleep(0.01)
    return True


def _unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(reason, pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def artefacts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The harness and a private copy of the firmware (a rebuild meanwhile does not pull it away)."""
    from pnav_hil.paths import default_firmware, find_harness

    try:
        harness = find_harness()
    except PnavError as error:
        _unavailable(f"HIL harness not built: {error} (make test-prereqs builds it)")
    source = Path(os.environ.get("PNAV_FIRMWARE_ELF", default_firmware()))
    copy = tmp_path_factory.mktemp("firmware") / "pdms.elf"
    deadline = time.monotonic() + 30.0
    while True:
        try:
            before = source.stat()
            if time.time() - before.st_mtime > 1.0:
                shutil.copyfile(source, copy)
                if source.stat().st_mtime == before.st_mtime and copy.read_bytes()[:4] == b"\x7fELF":
                    break
        except OSError:
            pass
        if time.monotonic() > deadline:
            _unavailable(f"no stable firmware at {source} (make firmware builds it)")
        time.sleep(0.2)
    return harness, copy


@pytest.fixture
def profile() -> BoardProfile:
    return load_board_profile("donkey")


@pytest.fixture
def virtual(tmp_path: Path, artefacts: tuple[Path, Path]) -> Iterator[Any]:
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    with VirtualBoard(
        firmware, tmp_path / "pdms0", harness=harness, eeprom_path=tmp_path / "eeprom.bin"
    ) as board:
        yield board


def connected_board(virtual: Any, profile: BoardProfile) -> Board:
    clock = BoardLockStepClock(virtual)
    board = Board(str(virtual.link_path), profile, clock, poll_s=0.002)
    clock.attach(board)
    try:
        board.connect(timeout_s=5.0)
    except BaseException:
        board.close()
        raise
    return board


INJECTED_A = {"motor_24v": 2.0, "input_12v": 3.0, "hub_5v": 1.2, "compute_19v5": 1.5}


def test_snapshot_matches_injected_currents(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN rail currents injected into the real firmware's ADC through the sensor models
    WHEN the host connects, switches the motors on (their relay powers motor_24v) and takes a monitor
    snapshot THEN each rail's current is within the board's error of the injected value, and W is current
    times the measured bus voltage."""
    for rail, amps in INJECTED_A.items():
        virtual.set_rail_current(rail, amps)
    with connected_board(virtual, profile) as board:
        assert board.profile_mismatches() == []
        board.set_relay("motors", True)
        board.run_for(0.5)
        snapshot = board.snapshot()
    rails = snapshot["power"]["rails"]
    for channel in profile.channels:
        if not channel.measures_current:
            continue
        expected_ma = INJECTED_A[channel.rail] * 1000
        tolerance_ma = max(READING_ERROR * expected_ma, LOW_END_MA[channel.sensor])
        assert rails[channel.rail]["current_ma"] == pytest.approx(expected_ma, abs=tolerance_ma), channel.rail
    motor = rails["motor_24v"]
    assert motor["voltage_source"] == "measured" and motor["voltage_mv"] == pytest.approx(24000, rel=0.02)
    assert motor["power_w"] == pytest.approx(motor["current_ma"] * motor["voltage_mv"] / 1e6)
    assert snapshot["link"]["telemetry_lost"] == 0


def test_energy_over_constant_load_within_one_percent(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN a constant 2 A on the 24 V motor rail, the motors switched on WHEN metered for 5 s of device
    time THEN the energy matches I*V*t of the injected load within 1 %."""
    virtual.set_rail_current("motor_24v", 2.0)
    with connected_board(virtual, profile) as board:
        board.set_relay("motors", True)
        board.run_for(0.3)
        first = board.meter.snapshot(board.clock.now_s())
        board.run_for(5.0)
        last = board.meter.snapshot(board.clock.now_s())
    assert first.last_timestamp_us is not None and last.last_timestamp_us is not None
    elapsed_h = (last.last_timestamp_us - first.last_timestamp_us) / 3.6e9
    measured_wh = last.rails["motor_24v"].energy_wh - first.rails["motor_24v"].energy_wh
    assert elapsed_h > 4.9 / 3600
    assert measured_wh == pytest.approx(2.0 * 24.0 * elapsed_h, rel=0.01)


def test_reconnect_after_unplug(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN a connected board WHEN the USB cable is pulled for 0.5 s and replugged
    THEN the host reconnects with backoff, handshakes again and the stream resumes."""
    with connected_board(virtual, profile) as board:
        board.run_for(0.2)
        virtual.unplug()
        board.run_for(0.5)
        assert board.core.state is LinkState.DISCONNECTED
        virtual.plug()
        assert board.wait_until(lambda: board.core.connected, 5.0)
        before = board.meter.samples
        board.run_for(0.5)
        assert board.meter.samples >= before + 40
        assert board.core.counters.reconnects == 1


def test_reconnect_after_board_reset(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN a board streaming at 50 Hz (the host's setting) WHEN the chip resets (DTR-like)
    THEN the host sees the reset, handshakes again and re-applies 50 Hz."""
    with connected_board(virtual, profile) as board:
        board.configure_stream(50, 4, profile.channel_mask)
        board.run_for(0.2)
        virtual.reset()
        assert board.wait_until(lambda: board.core.counters.board_resets >= 1 and board.core.connected, 5.0)
        before = board.meter.samples
        board.run_for(1.0)
        assert 45 <= board.meter.samples - before <= 55


def connect_with_hash(
    virtual: Any, profile: BoardProfile, monkeypatch: Any, host_hash: int
) -> tuple[Board, str]:
    """Connects a host whose definition hash is host_hash; returns the board and the refusal's message."""
    monkeypatch.setattr(wire, "DEFINITION_HASH", host_hash)
    clock = BoardLockStepClock(virtual)
    board = Board(str(virtual.link_path), profile, clock)
    clock.attach(board)
    with board, pytest.raises(HashMismatchError) as caught:
        board.connect(timeout_s=5.0)
    return board, str(caught.value)


def test_other_definition_hash_is_refused(virtual: Any, profile: BoardProfile, monkeypatch: Any) -> None:
    """GIVEN a host built from another protocol definition (its hash differs from the firmware's)
    WHEN it connects (the board boots meanwhile, so its boot DEVICE_INFO tells its hash)
    THEN the real firmware refuses it and the error prints both hashes and the fix."""
    board_hash = wire.DEFINITION_HASH
    host_hash = board_hash ^ 0x00FF00FF
    board, message = connect_with_hash(virtual, profile, monkeypatch, host_hash)
    assert f"0x{host_hash:08X}" in message and f"0x{board_hash:08X}" in message
    assert board.core.state is LinkState.REFUSED and "flash" in message


def test_retried_command_is_not_executed_twice(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN a CALIBRATE_ZERO at 0 A whose ACK is lost on the wire, and then 1 A on the rail
    WHEN the host resends it (same request id) THEN the board only answers again: the zero is still
    the 0 A one, so the rail reads about 1 A (a second execution would have zeroed it at 1 A)."""
    virtual.set_rail_current("input_12v", 0.0)
    with connected_board(virtual, profile) as board:
        board.run_for(0.2)
        command = board.core.submit(
            lambda rid: wire.CalibrateZero(request_id=rid, channel_mask=0b10, sample_count=64),
            "CALIBRATE_ZERO",
        )
        board.poll()
        virtual.wire_fault("tx", "drop", 1_000_000)
        board.run_for(0.1)  # 64 x 8 conversions of 104 us: the ACK is sent, and lost, in here
        virtual.clear_wire_faults()
        virtual.set_rail_current("input_12v", 1.0)
        assert board.wait_until(lambda: command.done, 3.0)
        assert command.ok and command.attempts >= 2
        assert board.core.counters.command_retries >= 1
        board.run_for(0.3)
        current_ma = board.meter.snapshot(board.clock.now_s()).rails["input_12v"].current_ma
    assert current_ma is not None and current_ma == pytest.approx(1000, abs=80)


def test_relay_command_moves_the_pin(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the motors relay off WHEN the host switches it on by name THEN the board's pin changes and
    the telemetry relay bits report it."""
    with connected_board(virtual, profile) as board:
        board.set_relay("motors", True)
        board.run_for(0.05)
        assert virtual.relay_states()["motors"] is True
        assert board.relay_states()["motors"] is True


def run_pnav(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "pnav", *args], capture_output=True, text=True, timeout=timeout_s, check=False
    )


@pytest.fixture
def realtime_virtual(tmp_path: Path, artefacts: tuple[Path, Path]) -> Iterator[Any]:
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    with VirtualBoard(firmware, tmp_path / "pdms0", harness=harness, realtime=True) as board:
        yield board


def test_cli_monitor_once_json_on_the_virtual_board(realtime_virtual: Any) -> None:
    """GIVEN the virtual board in real time (blank EEPROM) with 3 A on the 12 V input
    WHEN `pnav monitor --once --json`
    THEN the snapshot shows it within the board's error, with the relays, link counters and the board's
    config_source (defaults_eeprom_blank), and stderr holds one warning line (exit 0: not an error)."""
    realtime_virtual.set_rail_current("input_12v", 3.0)
    result = run_pnav("monitor", "--port", str(realtime_virtual.link_path), "--once", "--json")
    assert result.returncode == 0, result.stderr
    snapshot = json.loads(result.stdout)
    assert snapshot["power"]["rails"]["input_12v"]["current_ma"] == pytest.approx(3000, abs=0.02 * 3000)
    assert snapshot["relays"]["lidar"] is True and snapshot["link"]["frames_ok"] > 10
    assert snapshot["board"]["config_source"] == "defaults_eeprom_blank"
    lines = warning_lines(result.stderr)
    assert len(lines) == 1 and lines[0].startswith("pnav monitor: warning: "), result.stderr
    assert "datasheet defaults" in lines[0] and "pnav calibrate" in lines[0]


def test_cli_relay_on_a_board_on_defaults_switches_and_warns_in_one_line(realtime_virtual: Any) -> None:
    """GIVEN the virtual board in real time on a blank EEPROM (datasheet defaults), booted (its lidar
    relay switched on by the firmware's boot state: waited for, the pins start as inputs)
    WHEN `pnav relay --port PTY lidar off`
    THEN the lidar relay pin goes off, the command exits 0, and stderr holds exactly one warning line
    naming the defaults and the calibrate command."""
    assert wait_for(lambda: realtime_virtual.relay_states()["lidar"]), "the firmware never booted"
    result = run_pnav("relay", "--port", str(realtime_virtual.link_path), "lidar", "off")
    assert result.returncode == 0, result.stderr
    assert wait_for(lambda: not realtime_virtual.relay_states()["lidar"])
    lines = warning_lines(result.stderr)
    assert len(lines) == 1 and lines[0].startswith("pnav relay: warning: "), result.stderr
    assert "datasheet defaults" in lines[0] and "pnav calibrate" in lines[0]


def test_cli_live_monitor_warns_once_across_a_board_reset(realtime_virtual: Any) -> None:
    """GIVEN `pnav monitor --json` streaming snapshots from a board on a blank EEPROM
    WHEN the board resets and the monitor handshakes again (the board still on defaults)
    THEN the monitor keeps running and stderr holds the defaults warning once, not once per handshake."""
    process = subprocess.Popen(
        [sys.executable, "-m", "pnav", "monitor", "--port", str(realtime_virtual.link_path), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stdout is not None
        first = json.loads(process.stdout.readline())
        assert first["board"]["config_source"] == "defaults_eeprom_blank"
        realtime_virtual.reset()
        deadline = time.monotonic() + 30
        snapshot = first
        while time.monotonic() < deadline and not (
            snapshot["link"]["board_resets"] >= 1 and snapshot["link_state"] == "connected"
        ):
            snapshot = json.loads(process.stdout.readline())
        assert snapshot["link"]["board_resets"] >= 1 and snapshot["link_state"] == "connected", json.dumps(
            snapshot["link"]
        )
        assert snapshot["board"]["config_source"] == "defaults_eeprom_blank"
    finally:
        process.terminate()
        _, stderr = process.communicate(timeout=30)
    warnings = [line for line in warning_lines(stderr) if line.startswith("pnav monitor: warning: ")]
    assert len(warnings) == 1, stderr


def test_cli_calibrate_then_restart_runs_on_the_saved_eeprom(
    tmp_path: Path, artefacts: tuple[Path, Path]
) -> None:
    """GIVEN a real-time virtual board on a blank EEPROM file, whose monitor table says
    config defaults_eeprom_blank
    WHEN `pnav calibrate` zeroes and saves, and the board (harness) is restarted on the same file
    THEN the `pnav monitor --once` table says config eeprom and nothing is warned on stderr."""
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    eeprom = tmp_path / "eeprom.bin"
    with VirtualBoard(firmware, tmp_path / "a0", harness=harness, eeprom_path=eeprom, realtime=True) as board:
        port = str(board.link_path)
        before = run_pnav("monitor", "--port", port, "--once", "--duration", "0.2")
        assert before.returncode == 0, before.stderr
        assert "config defaults_eeprom_blank" in before.stdout and "warning" in before.stderr
        calibrated = run_pnav("calibrate", "--port", port, "--samples", "64")
        assert calibrated.returncode == 0, calibrated.stderr
        assert json.loads(calibrated.stdout)["saved"] is True
    with VirtualBoard(firmware, tmp_path / "a1", harness=harness, eeprom_path=eeprom, realtime=True) as board:
        after = run_pnav("monitor", "--port", str(board.link_path), "--once", "--duration", "0.2")
    assert after.returncode == 0, after.stderr
    assert "config eeprom" in after.stdout and warning_lines(after.stderr) == []


def test_cli_record_closes_cleanly_on_sigterm(realtime_virtual: Any, tmp_path: Path) -> None:
    """GIVEN `pnav record` on the virtual board WHEN it gets SIGTERM THEN it exits 0, the bag has its
    full MCAP summary and opens with AnyReader with every topic, and the rrd exists."""
    bag = tmp_path / "bag"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pnav",
            "record",
            "--port",
            str(realtime_virtual.link_path),
            "--out",
            str(bag),
            "--rrd",
            str(tmp_path / "run.rrd"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "XDG_CONFIG_HOME": str(tmp_path / "cfg"), "XDG_DATA_HOME": str(tmp_path / "data")},
    )
    deadline = time.monotonic() + 60
    checkpointed = 0
    while time.monotonic() < deadline and checkpointed < 100 and process.poll() is None:
        time.sleep(0.1)
        with contextlib.suppress(OSError, ValueError, KeyError):
            metadata = json.loads((bag / "metadata.yaml").read_text())
            checkpointed = metadata["rosbag2_bagfile_information"]["message_count"]
    assert checkpointed >= 100, "the recorder never checkpointed 100 messages"
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["telemetry_windows"] > 30
    mcap = (bag / "bag.mcap").read_bytes()
    assert mcap.endswith(b"\x89MCAP0\r\n") and mcap[-28:-20] != bytes(8)  # footer points at a summary
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert topics["/pdms/power"] == summary["telemetry_windows"] and topics["/pdms/link"] >= 1
    assert (tmp_path / "run.rrd").stat().st_size > 0


def test_cli_calibrate_zeroes_and_saves(realtime_virtual: Any, tmp_path: Path) -> None:
    """GIVEN the virtual board with no current on the rails WHEN `pnav calibrate --apply-profile` (the
    flag is kept for scripts: every connect applies the profile now)
    THEN it exits 0, the configuration is saved (no unsaved changes), the ACS712 zeros sit near VCC/2
    (511.5 counts) and the board holds the profile's failsafe, gains, the motors' overcurrent limit and,
    where the firmware has it (it reports a full scale), the open-wire minimum; else the host warned."""
    for rail in INJECTED_A:
        realtime_virtual.set_rail_current(rail, 0.0)
    result = run_pnav(
        "calibrate", "--port", str(realtime_virtual.link_path), "--samples", "64", "--apply-profile"
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["saved"] is True and report["unsaved_changes"] is False
    for channel in ("1", "2", "3"):
        assert report["zero_counts"][channel] == pytest.approx(511.5, abs=2.0)
    assert report["heartbeat_timeout_ms"] == 500
    assert report["safe_relay_state"] == 0b1110 and report["boot_relay_state"] == 0b1110
    motor = report["limits"]["0"]
    assert (motor["threshold_ma"], motor["duration_ms"], motor["trip_relay_mask"]) == (4500, 100, 0b0001)
    assert motor["min_load_ma"] == 50 and motor["full_scale_ma"] >= 4500
    assert report["limits"]["1"]["threshold_ma"] == 0
    assert report["gain_ppm"] == {str(c.index): c.gain_ppm for c in load_board_profile("donkey").channels}


def test_host_that_stops_polling_lets_the_board_fail_safe(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the host switched the motors on WHEN it stops polling (no more heartbeats) for
    heartbeat_timeout_ms plus a period THEN the motors relay is back in its safe state (off), and
    when the host polls again it handshakes anew and reports the relay off."""
    with connected_board(virtual, profile) as board:
        board.set_relay("motors", True)
        board.run_for(0.05)
        assert virtual.relay_states()["motors"] is True
        virtual.advance_us((profile.board.heartbeat_timeout_ms + profile.board.heartbeat_period_ms) * 1000)
        assert virtual.relay_states()["motors"] is False
        assert board.wait_until(lambda: board.core.connected and board.core.counters.rehandshakes >= 1, 3.0)
        board.run_for(0.05)
        assert board.relay_states()["motors"] is False


def test_other_hash_without_a_boot_announcement_names_both_hashes(
    virtual: Any, profile: BoardProfile, monkeypatch: Any
) -> None:
    """GIVEN the real firmware already booted and handshaken (so no boot DEVICE_INFO is coming) WHEN a
    host of another definition connects THEN the firmware answers DEVICE_INFO before its NAK
    hash_mismatch, and the one-line error prints the board's hash, the host's and the fix."""
    board_hash = wire.DEFINITION_HASH
    connected_board(virtual, profile).close()
    host_hash = board_hash ^ 0x00FF00FF
    _, message = connect_with_hash(virtual, profile, monkeypatch, host_hash)
    assert f"board hash 0x{board_hash:08X}" in message and f"host hash 0x{host_hash:08X}" in message
    assert "\n" not in message and "flash" in message


def test_overcurrent_trip_is_reported_and_cleared(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the motors on and a 1 A / 50 ms limit on the motor rail that trips the motors relay
    WHEN 2 A flows THEN the real firmware opens the relay, a FAULT overcurrent reaches the host with the
    channel, the telemetry's fault bit is set and the sample stream keeps its sequence;
    WHEN the load is gone and the host clears the faults THEN the bit clears and the motors switch on."""
    motors = profile.relay("motors")
    virtual.set_rail_current("motor_24v", 0.0)
    with connected_board(virtual, profile) as board:
        board.set_limits(0, 1000, 50, 1 << motors.index)
        board.set_relay("motors", True)
        board.run_for(0.05)
        assert virtual.relay_states()["motors"] is True
        virtual.set_rail_current("motor_24v", 2.0)
        period_s = 1.0 / profile.board.telemetry_rate_hz
        windows = list(board.samples(0.05 + 20 * period_s))
        assert virtual.relay_states()["motors"] is False
        trips = [event.fault for event in board.faults if event.fault.kind == wire.FaultKind.OVERCURRENT]
        assert len(trips) == 1 and trips[0].channel == 0
        assert windows[-1].fault_flags & wire.FaultFlags.OVERCURRENT
        assert not windows[-1].relay_state >> motors.index & 1
        seqs = [window.sample_seq for window in windows]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and len(seqs) >= 15
        virtual.set_rail_current("motor_24v", 0.0)
        board.run_for(0.1)
        board.clear_faults()
        board.set_relay("motors", True)
        board.run_for(0.05)
        assert virtual.relay_states()["motors"] is True
        assert board.last_sample is not None
        assert not board.last_sample.fault_flags & wire.FaultFlags.OVERCURRENT


def _flip_first_image_byte(eeprom: Path) -> None:
    image = bytearray(eeprom.read_bytes())
    offset = next(i for i, byte in enumerate(image) if byte != 0xFF)
    image[offset] ^= 0x01
    eeprom.write_bytes(bytes(image))


def test_config_source_follows_the_eeprom(
    tmp_path: Path, artefacts: tuple[Path, Path], profile: BoardProfile
) -> None:
    """GIVEN the real firmware with a blank EEPROM file
    WHEN the host connects THEN DEVICE_INFO says defaults_eeprom_blank, the Board API shows it and warns;
    WHEN the host zeroes and saves, and the chip resets THEN it says eeprom and there is no warning;
    WHEN the harness restarts on the same file THEN still eeprom;
    WHEN one byte of the saved image is flipped and the harness restarts THEN defaults_eeprom_invalid."""
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    eeprom = tmp_path / "eeprom.bin"

    def boot(name: str) -> tuple[Any, Board]:
        virtual = VirtualBoard(firmware, tmp_path / name, harness=harness, eeprom_path=eeprom).start()
        return virtual, connected_board(virtual, profile)

    virtual, board = boot("blank")
    try:
        assert board.info is not None
        assert board.info.device.config_source is wire.ConfigSource.DEFAULTS_EEPROM_BLANK
        device = board.snapshot()["board"]
        assert device is not None and device["config_source"] == "defaults_eeprom_blank"
        warning = board.config_warning()
        assert warning is not None and "defaults_eeprom_blank" in warning and "pnav calibrate" in warning
        assert "\n" not in warning
        board.calibrate_zero(sample_count=64)
        board.save_config()
        virtual.reset()
        assert board.wait_until(lambda: board.core.counters.board_resets >= 1 and board.core.connected, 5.0)
        assert board.device_info() == {**device, "config_source": "eeprom", "reset_cause": 0x02}
        assert board.config_warning() is None
    finally:
        board.close()
        virtual.close()

    virtual, board = boot("restarted")
    try:
        device = board.device_info()
        assert device is not None and device["config_source"] == "eeprom"
        assert board.config_warning() is None
    finally:
        board.close()
        virtual.close()

    _flip_first_image_byte(eeprom)
    virtual, board = boot("corrupted")
    try:
        device = board.device_info()
        assert device is not None and device["config_source"] == "defaults_eeprom_invalid"
        warning = board.config_warning()
        assert warning is not None and "defaults_eeprom_invalid" in warning and "CRC" in warning
    finally:
        board.close()
        virtual.close()


# ---------------------------------------------------------------------- issue 10: what connect applies


def profile_variant(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    from pnav.profile import PROFILES_DIR

    text = (PROFILES_DIR / "donkey.toml").read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def test_the_profiles_shunt_gain_reaches_the_firmware(tmp_path: Path, artefacts: tuple[Path, Path]) -> None:
    """GIVEN the motor rail's INA169 on a 0.05 Ohm shunt (500 mV/A: the rig's sensor model and the
    profile say so) and the real firmware on its 0.1 Ohm default gain, 2.0 A on the rail
    WHEN the host connects THEN the board's CHANNEL_CONFIG holds gain 500000 ppm and the rail reads
    2.0 A (on the default gain it read 1.0 A, and the 4.5 A trip would have opened near 9 A);
    WHEN 5 A flows THEN the motors relay opens (the trip works at the profile's 4.5 A)."""
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    path = profile_variant(tmp_path, ("r_shunt_ohm = 0.1", "r_shunt_ohm = 0.05"))
    profile = load_board_profile(path)
    with VirtualBoard(firmware, tmp_path / "pdms0", harness=harness, profile=str(path)) as virtual:
        virtual.set_rail_current("motor_24v", 2.0)
        with connected_board(virtual, profile) as board:
            _, channels = board.get_config()
            assert {c.channel: c.gain_ppm for c in channels}[0] == 500_000
            # The motors relay feeds the rail: with it open the rail carries no current.
            board.set_relay("motors", True)
            board.run_for(0.3)
            assert virtual.relay_states()["motors"] is True
            reading_ma = board.meter.snapshot(board.clock.now_s()).rails["motor_24v"].current_ma
            assert reading_ma == pytest.approx(2000, rel=READING_ERROR)
            virtual.set_rail_current("motor_24v", 5.0)
            board.run_for(0.3)
            assert virtual.relay_states()["motors"] is False
            trips = [e.fault for e in board.faults if e.fault.kind == wire.FaultKind.OVERCURRENT]
            assert len(trips) == 1 and trips[0].value_milli > 4500


def test_a_reset_board_gets_the_profiles_safety_again(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the real firmware whose EEPROM was saved with other safety settings (a 2 s heartbeat
    timeout, only the lidar on at boot and in failsafe, a 3 A / 200 ms motor trip)
    WHEN the chip resets (it boots on those) and the host reconnects THEN the board holds the profile's
    again (500 ms, lidar/camera/compute, 4.5 A / 100 ms), read back with GET_CONFIG."""
    with connected_board(virtual, profile) as board:
        board.set_failsafe(2000, 0b0010, 0b0010)
        board.set_limits(0, 3000, 200, 0b0001)
        board.save_config()
        config, channels = board.get_config()
        assert config.heartbeat_timeout_ms == 2000 and channels[0].threshold_ma == 3000
        virtual.reset()
        assert board.wait_until(lambda: board.core.counters.board_resets >= 1 and board.core.connected, 5.0)
        config, channels = board.get_config()
    assert (config.heartbeat_timeout_ms, config.safe_relay_state, config.boot_relay_state) == (500, 14, 14)
    motor = channels[0]
    assert (motor.threshold_ma, motor.duration_ms, motor.trip_relay_mask) == (4500, 100, 0b0001)


def test_a_threshold_above_the_sensors_range_is_refused_by_the_host(
    tmp_path: Path, artefacts: tuple[Path, Path]
) -> None:
    """GIVEN a profile that trips the motors at 6 A on an INA169 at 1 V/A (it reads at most 4994 mA on the
    5 V ADC) WHEN the host connects to the real firmware THEN connect fails in one line naming the key,
    the value and the range, and the board keeps its own 4.5 A limit (nothing was sent)."""
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    path = profile_variant(tmp_path, ("overcurrent_threshold_ma = 4500", "overcurrent_threshold_ma = 6000"))
    with VirtualBoard(firmware, tmp_path / "pdms0", harness=harness) as virtual:
        with pytest.raises(PnavError) as caught:
            connected_board(virtual, load_board_profile(path)).close()
        message = str(caught.value)
        assert "channels[0].overcurrent_threshold_ma = 6000 mA" in message and "0..4994 mA" in message
        assert "\n" not in message
        with connected_board(virtual, load_board_profile("donkey")) as board:
            _, channels = board.get_config()
    assert channels[0].threshold_ma == 4500


class BootloaderClock:
    """The lock-step clock, with the board deaf and mute (every byte dropped both ways) until until_s:
    the Mega's bootloader after the DTR reset that opening the port causes."""

    def __init__(self, virtual: Any, until_s: float) -> None:
        self.clock = BoardLockStepClock(virtual)
        self.virtual = virtual
        self.until_s = until_s
        self.deaf = True
        virtual.wire_fault("rx", "drop", 1_000_000)
        virtual.wire_fault("tx", "drop", 1_000_000)

    def attach(self, link: Any) -> None:
        self.clock.attach(link)

    def now_s(self) -> float:
        return self.clock.now_s()

    def sleep_s(self, duration_s: float) -> None:
        self.clock.sleep_s(duration_s)
        if self.deaf and self.now_s() >= self.until_s:
            self.deaf = False
            self.virtual.clear_wire_faults()


def test_the_host_waits_for_the_bootloader(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the real firmware reset as the port opens, then 1.2 s in which it neither hears nor answers
    (the bootloader) WHEN the host connects THEN it keeps sending HELLO every command_timeout_ms and is
    connected after the wait, with no link lost and no reopen."""
    clock = BootloaderClock(virtual, until_s=virtual.now_us / 1e6 + 1.2)
    board = Board(str(virtual.link_path), profile, clock, poll_s=0.002)
    clock.attach(board)
    with board:
        board.open()
        virtual.reset()
        board.connect(timeout_s=5.0)
        assert not clock.deaf and board.core.counters.handshakes >= 6
        assert board.core.counters.reconnects == 0 and board.last_error is None


def test_a_board_silent_past_the_boot_wait_is_reported(virtual: Any, profile: BoardProfile) -> None:
    """GIVEN the real firmware deaf and mute for 4 s after the port opens WHEN the host connects with a
    2.8 s timeout THEN after BOOT_WAIT_MS of HELLOs the board is reported absent in one line naming the
    wait."""
    clock = BootloaderClock(virtual, until_s=virtual.now_us / 1e6 + 4.0)
    board = Board(str(virtual.link_path), profile, clock, poll_s=0.002)
    clock.attach(board)
    with board, pytest.raises(PnavError) as caught:
        board.connect(timeout_s=2.8)
    assert "no answer to HELLO for 2.5 s" in str(caught.value) and "\n" not in str(caught.value)


class StallingRecorder:
    """The real recorder (rosbag2 + rrd), with a disk that stalls stall_s on every every-th power write."""

    def __init__(self, recorder: Any, stall_s: float, every: int) -> None:
        self.recorder = recorder
        self.stall_s = stall_s
        self.every = every
        self.writes = 0
        self.stalls = 0

    def power(self, *args: Any) -> None:
        self.writes += 1
        if self.writes % self.every == 0:
            self.stalls += 1
            time.sleep(self.stall_s)  # the disk stall under test
        self.recorder.power(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.recorder, name)


def test_a_stalling_disk_never_trips_the_failsafe(tmp_path: Path, artefacts: tuple[Path, Path]) -> None:
    """GIVEN the real firmware in simavr in real time (500 ms heartbeat timeout), the motors on with 1 A
    flowing, and `pnav record`'s recording loop on a disk that stalls 600 ms on every 25th write
    WHEN it records until the disk has stalled four times THEN the heartbeats kept flowing: no FAULT
    heartbeat_lost, the motors relay never dropped, no re-handshake; the stalled records arrived late
    but complete (every telemetry window in the bag, none dropped)."""
    from pnav.clock import MonotonicClock
    from pnav.commands.record import record
    from pnav.recording import open_recorder
    from pnav_hil.board import VirtualBoard

    harness, firmware = artefacts
    profile = load_board_profile("donkey")
    relay_names = {relay.index: relay.name for relay in profile.relays}
    with VirtualBoard(firmware, tmp_path / "pdms0", harness=harness, realtime=True) as virtual:
        virtual.set_rail_current("motor_24v", 1.0)
        with Board(str(virtual.link_path), profile, MonotonicClock()) as board:
            board.connect(timeout_s=10.0)
            board.set_relay("motors", True)
            assert wait_for(lambda: virtual.relay_states()["motors"])
            bag = tmp_path / "bag"
            sink = StallingRecorder(open_recorder(bag, None, relay_names), stall_s=0.6, every=25)
            try:
                counts = record(board, sink, duration_s=120.0, stopped=lambda: sink.stalls >= 4)
                # Before anything else: once record() returns nobody sends heartbeats any more.
                ended_us = virtual.stats().t_us
            finally:
                sink.close()
            history = [(t_us, on) for t_us, on in virtual.relay_history("motors") if t_us <= ended_us]
        kinds = [event.fault.kind for event in board.faults]
    assert sink.stalls >= 4, sink.stalls
    assert wire.FaultKind.HEARTBEAT_LOST not in kinds
    # Off at boot (the pins become outputs), on by SET_RELAYS, and never off again while recording.
    assert [on for _, on in history] == [False, True], history
    assert counts["rehandshakes"] == 0 and counts["records_dropped"] == 0
    assert counts["telemetry_windows"] == counts["telemetry_received"] == sink.writes
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    assert topics["/pdms/power"] == counts["telemetry_windows"] >= 100
