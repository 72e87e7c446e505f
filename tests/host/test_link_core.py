"""The sans-I/O link core alone: fed frames made by the real pnav.protocol encoder and explicit times
(no port, no thread), so each timing rule of the link is checked exactly."""

from __future__ import annotations

import itertools
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pnav import protocol as wire
from pnav.link.core import (
    BoardReset,
    CommandFinished,
    Connected,
    LinkCore,
    LinkLost,
    LinkSettings,
    LinkState,
)


class Peer:
    """Encodes board frames with consecutive sequence numbers and decodes what the core sent."""

    def __init__(self) -> None:
        self.seq = 0
        self.decoder = wire.FrameDecoder()

    def frame(self, message: Any) -> bytes:
        self.seq = (self.seq + 1) & 0xFF
        return wire.encode_frame(message, self.seq)

    def sent(self, core: LinkCore) -> list[Any]:
        return [frame.message for frame in self.decoder.feed(core.take_output())]


def device_info(request_id: int, channels: int = 2) -> Any:
    return wire.DeviceInfo(
        request_id=request_id,
        protocol_version=wire.PROTOCOL_VERSION,
        definition_hash=wire.DEFINITION_HASH,
        reset_cause=wire.ResetCause.POWER_ON,
        channel_count=channels,
        relay_count=0,
        board_name="core",
    )


def handshake_answer(peer: Peer, request_id: int, channels: int = 2, send_channels: int = 2) -> bytes:
    data = peer.frame(device_info(request_id, channels))
    for index in range(send_channels):
        data += peer.frame(wire.ChannelInfo(request_id=request_id, channel=index, rail_name=f"ch{index}"))
    return data + peer.frame(wire.Ack(request_id=request_id, command_id=wire.MsgId.HELLO))


def connect(core: LinkCore, peer: Peer, now_s: float = 0.0) -> None:
    core.open(now_s)
    (hello,) = peer.sent(core)
    core.receive(handshake_answer(peer, hello.request_id), now_s)
    (stream,) = peer.sent(core)
    assert isinstance(stream, wire.ConfigureStream)
    core.receive(
        peer.frame(wire.Ack(request_id=stream.request_id, command_id=wire.MsgId.CONFIGURE_STREAM)), now_s
    )
    assert core.connected


def test_incomplete_handshake_is_asked_again() -> None:
    """GIVEN a handshake answer that lost one CHANNEL_INFO WHEN the ACK arrives THEN the core does not
    connect, and after command_timeout_s it sends a new HELLO with a new request id."""
    core, peer = LinkCore(), Peer()
    core.open(0.0)
    (hello,) = peer.sent(core)
    core.receive(handshake_answer(peer, hello.request_id, channels=2, send_channels=1), 0.01)
    assert core.state is LinkState.HANDSHAKING and peer.sent(core) == []
    timeout_s = core.settings.command_timeout_s
    core.tick(timeout_s - 0.01)
    assert peer.sent(core) == []
    core.tick(timeout_s + 0.01)
    (again,) = peer.sent(core)
    assert isinstance(again, wire.Hello) and again.request_id != hello.request_id


def test_hello_is_resent_through_the_bootloader_wait_then_the_board_is_absent() -> None:
    """GIVEN a port just opened (the Mega's DTR reset runs its bootloader for ~1 s: no answer)
    WHEN nothing answers THEN HELLO goes out every command_timeout_ms (200 ms, ticked every 10 ms) for
    BOOT_WAIT_MS (2.5 s), the core keeps handshaking through the whole wait, and then reports the link
    lost, naming the wait."""
    core, peer = LinkCore(), Peer()
    assert core.settings.boot_wait_s == wire.BOOT_WAIT_MS / 1000.0 == 2.5
    core.open(0.0)
    sent_at_s = [0.0] if peer.sent(core) else []
    now_s = 0.0
    while core.state is LinkState.HANDSHAKING and now_s < 10.0:
        now_s = round(now_s + 0.01, 6)
        core.tick(now_s)
        sent_at_s += [now_s for message in peer.sent(core) if isinstance(message, wire.Hello)]
    assert core.state is LinkState.DISCONNECTED and now_s == 2.5
    gaps_s = [round(later - earlier, 6) for earlier, later in itertools.pairwise(sent_at_s)]
    assert all(0.2 <= gap_s <= 0.21 for gap_s in gaps_s), gaps_s
    assert len(sent_at_s) >= 12 and sent_at_s[-1] >= 2.5 - 0.21
    (lost,) = [event for event in core.take_events() if isinstance(event, LinkLost)]
    assert "2.5 s" in lost.reason and "bootloader" in lost.reason


def test_a_board_that_answers_after_its_bootloader_connects() -> None:
    """GIVEN a board that stays deaf for 1.2 s after the port opens (bootloader), then boots and
    announces itself (DEVICE_INFO, request_id 0) WHEN the host's next HELLO is answered THEN the core
    connects, never having reported the link lost."""
    core, peer = LinkCore(), Peer()
    core.open(0.0)
    peer.sent(core)
    now_s = 0.0
    while now_s < 1.2:
        now_s = round(now_s + 0.01, 6)
        core.tick(now_s)
        peer.sent(core)  # lost: the bootloader does not hear them
    core.receive(peer.frame(device_info(0)), now_s)
    (hello,) = peer.sent(core)
    core.receive(handshake_answer(peer, hello.request_id), now_s + 0.005)
    (stream,) = peer.sent(core)
    core.receive(
        peer.frame(wire.Ack(request_id=stream.request_id, command_id=wire.MsgId.CONFIGURE_STREAM)), now_s
    )
    assert core.connected
    assert not any(isinstance(event, LinkLost) for event in core.take_events())


def test_nak_out_of_range_fails_the_command_with_its_field() -> None:
    """GIVEN a connected core WHEN the board NAKs a command out_of_range on field 1
    THEN the command is done, not ok, and its description names the result and the field."""
    core, peer = LinkCore(), Peer()
    connect(core, peer)
    command = core.submit(lambda rid: wire.SetLimits(request_id=rid, channel=0, duration_ms=5), "SET_LIMITS")
    core.tick(0.01)
    (sent,) = [m for m in peer.sent(core) if isinstance(m, wire.SetLimits)]
    core.receive(
        peer.frame(
            wire.Nak(
                request_id=sent.request_id,
                command_id=wire.MsgId.SET_LIMITS,
                result=wire.ResultCode.OUT_OF_RANGE,
                field_index=1,
            )
        ),
        0.02,
    )
    assert command.done and not command.ok
    assert command.describe() == "SET_LIMITS refused by the board: out_of_range on channel = 0 (field 1)"
    assert any(isinstance(event, CommandFinished) for event in core.take_events())


def test_busy_is_resent_later_with_a_new_request_id() -> None:
    """GIVEN a board that answers busy WHEN busy_retry_s passes THEN the command goes out again with a
    new request id (the board asks for one), and its ACK completes it."""
    core, peer = LinkCore(LinkSettings(busy_retry_s=0.1)), Peer()
    connect(core, peer)
    command = core.submit(lambda rid: wire.SaveConfig(request_id=rid), "SAVE_CONFIG")
    core.tick(0.0)
    (first,) = [m for m in peer.sent(core) if isinstance(m, wire.SaveConfig)]
    nak = wire.Nak(
        request_id=first.request_id,
        command_id=wire.MsgId.SAVE_CONFIG,
        result=wire.ResultCode.BUSY,
        field_index=wire.NO_FIELD,
    )
    core.receive(peer.frame(nak), 0.01)
    core.tick(0.05)
    assert [m for m in peer.sent(core) if isinstance(m, wire.SaveConfig)] == []
    core.tick(0.12)
    (second,) = [m for m in peer.sent(core) if isinstance(m, wire.SaveConfig)]
    assert second.request_id != first.request_id
    core.receive(peer.frame(wire.Ack(request_id=second.request_id, command_id=wire.MsgId.SAVE_CONFIG)), 0.13)
    assert command.ok


def test_unanswered_command_is_retried_then_the_link_is_lost() -> None:
    """GIVEN a board that never answers a command WHEN it times out 1 + command_retries times
    THEN the same request id went out each time, the command fails and the link is reported lost."""
    settings = LinkSettings(command_timeout_s=0.2, command_retries=3, stall_timeout_s=100.0)
    core, peer = LinkCore(settings), Peer()
    connect(core, peer)
    command = core.submit(lambda rid: wire.GetConfig(request_id=rid), "GET_CONFIG")
    request_ids = []
    now_s = 0.0
    for _ in range(100):
        core.tick(now_s)
        request_ids += [m.request_id for m in peer.sent(core) if isinstance(m, wire.GetConfig)]
        if command.done:
            break
        now_s += 0.05
    assert len(request_ids) == 4 and len(set(request_ids)) == 1
    assert command.done and not command.ok and "no answer after 4 attempts" in command.error
    assert core.state is LinkState.DISCONNECTED
    assert any(isinstance(event, LinkLost) for event in core.take_events())


def test_heartbeats_follow_the_period() -> None:
    """GIVEN a connected core WHEN ticked every 10 ms for 1 s THEN it sent 10 HEARTBEATs."""
    core, peer = LinkCore(LinkSettings(heartbeat_period_s=0.1)), Peer()
    connect(core, peer)
    heartbeats = 0
    for step in range(1, 101):
        now_s = step * 0.01
        core.receive(peer.frame(wire.Status(link_state=wire.LinkState.CONNECTED)), now_s)
        core.tick(now_s)
        heartbeats += sum(isinstance(m, wire.Heartbeat) for m in peer.sent(core))
    assert heartbeats == 10


def test_board_that_forgot_the_host_is_handshaken_again() -> None:
    """GIVEN a connected core WHEN STATUS says the board is in failsafe THEN a new HELLO goes out (a
    re-handshake, not counted as a reset); WHEN sample_seq goes backwards THEN a reset is counted."""
    core, peer = LinkCore(), Peer()
    connect(core, peer)
    core.take_events()
    core.receive(peer.frame(wire.Status(link_state=wire.LinkState.FAILSAFE)), 0.1)
    assert core.state is LinkState.HANDSHAKING and core.counters.rehandshakes == 1
    (hello,) = peer.sent(core)
    core.receive(handshake_answer(peer, hello.request_id), 0.2)
    (stream,) = peer.sent(core)
    core.receive(
        peer.frame(wire.Ack(request_id=stream.request_id, command_id=wire.MsgId.CONFIGURE_STREAM)), 0.2
    )
    assert any(isinstance(event, Connected) for event in core.take_events())
    for seq in (100, 101, 5):
        core.receive(peer.frame(wire.Telemetry(timestamp_us=seq * 1000, sample_seq=seq, channel_mask=1)), 0.3)
    assert core.counters.board_resets == 1
    assert any(isinstance(event, BoardReset) for event in core.take_events())


@pytest.mark.parametrize(
    ("before_ms", "after_ms", "state", "reset"),
    [
        (60_000, 120, wire.LinkState.WAITING, True),
        (None, 120, wire.LinkState.WAITING, True),
        (60_000, 120, wire.LinkState.FAILSAFE, True),
        (60_000, 60_100, wire.LinkState.FAILSAFE, False),
        ((1 << 32) - 1_000, 500, wire.LinkState.FAILSAFE, False),
    ],
    ids=["waiting", "waiting-first-status", "uptime-back", "failsafe", "failsafe-uptime-wrapped"],
)
def test_a_restart_whose_boot_announcement_was_lost_is_still_counted(
    before_ms: int | None, after_ms: int, state: Any, reset: bool
) -> None:
    """GIVEN a connected core WHEN a STATUS says `waiting` (no HELLO since its boot), even as the first
    STATUS it sees, or its uptime went below the last one (the board restarted and the reset tore its boot
    announcement) THEN it counts a board reset and handshakes again; a `failsafe` board whose uptime goes
    on, or wraps past 2^32 ms, ended the session without restarting: a re-handshake, not a reset."""
    core, peer = LinkCore(), Peer()
    connect(core, peer)
    if before_ms is not None:
        status = wire.Status(uptime_ms=before_ms, link_state=wire.LinkState.CONNECTED)
        core.receive(peer.frame(status), 0.1)
    core.take_events()
    core.receive(peer.frame(wire.Status(uptime_ms=after_ms, link_state=state)), 0.2)
    assert core.state is LinkState.HANDSHAKING
    assert (core.counters.board_resets, core.counters.rehandshakes) == ((1, 0) if reset else (0, 1))
    assert any(isinstance(event, BoardReset) for event in core.take_events()) is reset


@settings(max_examples=200)
@given(chunks=st.lists(st.binary(min_size=0, max_size=80), min_size=1, max_size=20))
def test_garbage_never_crashes_the_core_or_sends_a_command(chunks: list[bytes]) -> None:
    """GIVEN a connected core WHEN random bytes arrive (between valid telemetry frames) THEN it never
    raises, keeps counting telemetry, and sends nothing but HEARTBEAT or HELLO (never a command)."""
    core, peer = LinkCore(LinkSettings(stall_timeout_s=1e9)), Peer()
    connect(core, peer)
    now_s = 0.0
    for index, chunk in enumerate(chunks):
        now_s += 0.01
        valid = peer.frame(wire.Telemetry(timestamp_us=index * 10_000, sample_seq=index, channel_mask=1))
        core.receive(chunk + b"\x00" + valid, now_s)
        core.tick(now_s)
        for message in peer.sent(core):
            assert isinstance(message, (wire.Heartbeat, wire.Hello))
    assert core.counters.telemetry_frames >= 1


def test_board_of_another_protocol_version_is_refused() -> None:
    """GIVEN a board whose frames carry another protocol version (the decoder cannot read them)
    WHEN it answers the HELLO and the handshake timeout passes THEN the core refuses it, naming the
    board's version from the rejected frames, and sends nothing more."""
    from pnav.protocol import generated

    core, peer = LinkCore(), Peer()
    core.open(0.0)
    (hello,) = peer.sent(core)
    board_version = wire.PROTOCOL_VERSION + 1
    original = generated.PROTOCOL_VERSION
    generated.PROTOCOL_VERSION = board_version
    try:
        answer = handshake_answer(peer, hello.request_id)
    finally:
        generated.PROTOCOL_VERSION = original
    core.receive(answer, 0.01)
    assert core.state is LinkState.HANDSHAKING and core.decoder.counters.bad_version >= 3
    core.tick(core.settings.command_timeout_s + 0.01)
    assert core.state is LinkState.REFUSED and peer.sent(core) == []
    assert core.refusal is not None and core.refusal.board_version == board_version
    assert core.refusal.reason == "protocol version mismatch"
    core.tick(10.0)
    assert peer.sent(core) == []


def test_hash_from_the_boot_announcement_survives_a_hello_retry() -> None:
    """GIVEN a board that announced its boot (DEVICE_INFO, request_id 0) with another hash and then
    stays silent past the handshake timeout WHEN it finally NAKs the resent HELLO hash_mismatch with no
    DEVICE_INFO (what the firmware does) THEN the refusal still names the board's hash."""
    core, peer = LinkCore(), Peer()
    core.open(0.0)
    peer.sent(core)
    boot = wire.DeviceInfo(
        request_id=0,
        protocol_version=wire.PROTOCOL_VERSION,
        definition_hash=wire.DEFINITION_HASH ^ 0x5A5A5A5A,
        reset_cause=wire.ResetCause.EXTERNAL,
        board_name="other",
    )
    core.receive(peer.frame(boot), 0.01)
    (after_boot,) = peer.sent(core)
    core.tick(0.01 + core.settings.command_timeout_s + 0.01)
    (retry,) = peer.sent(core)
    assert isinstance(retry, wire.Hello) and retry.request_id != after_boot.request_id
    nak = wire.Nak(
        request_id=retry.request_id,
        command_id=wire.MsgId.HELLO,
        result=wire.ResultCode.HASH_MISMATCH,
        field_index=2,
    )
    core.receive(peer.frame(nak), 0.6)
    assert core.state is LinkState.REFUSED and core.refusal is not None
    assert core.refusal.board_hash == wire.DEFINITION_HASH ^ 0x5A5A5A5A
    assert core.refusal.host_hash == wire.DEFINITION_HASH


def test_frame_sequence_gap_is_counted_and_reported() -> None:
    """GIVEN a connected core WHEN one board frame is lost on the wire (its seq skipped) and later
    telemetry skips two windows THEN link_counters reports one frame sequence gap and two lost windows."""
    core, peer = LinkCore(LinkSettings(stall_timeout_s=1e9)), Peer()
    connect(core, peer)
    for seq in range(3):
        core.receive(peer.frame(wire.Telemetry(timestamp_us=seq * 1000, sample_seq=seq, channel_mask=1)), 0.1)
    peer.frame(wire.Status(link_state=wire.LinkState.CONNECTED))  # encoded, never delivered
    core.receive(peer.frame(wire.Telemetry(timestamp_us=5000, sample_seq=5, channel_mask=1)), 0.2)
    counters = core.link_counters()
    assert counters["sequence_gaps"] == 1 and counters["telemetry_lost"] == 2
    assert counters["telemetry_frames"] == 4


def test_a_reset_during_a_handshake_is_counted_but_not_the_one_the_open_causes() -> None:
    """GIVEN a port just opened WHEN the board announces its boot (the DTR reset opening causes) THEN
    no reset is counted; GIVEN the core later handshaking again (the board went to failsafe) WHEN the
    board announces a boot in the middle of it THEN that reset is counted and reported."""
    core, peer = LinkCore(), Peer()
    core.open(0.0)
    peer.sent(core)
    core.receive(peer.frame(device_info(0)), 0.01)
    (hello,) = peer.sent(core)
    core.receive(handshake_answer(peer, hello.request_id), 0.02)
    (stream,) = peer.sent(core)
    core.receive(
        peer.frame(wire.Ack(request_id=stream.request_id, command_id=wire.MsgId.CONFIGURE_STREAM)), 0.03
    )
    assert core.connected and core.counters.board_resets == 0
    core.take_events()
    core.receive(peer.frame(wire.Status(link_state=wire.LinkState.FAILSAFE)), 0.1)
    assert core.state is LinkState.HANDSHAKING
    core.receive(peer.frame(device_info(0)), 0.11)
    assert core.counters.board_resets == 1
    assert any(isinstance(event, BoardReset) for event in core.take_events())
