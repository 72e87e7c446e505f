"""Recordings: the rosbag2 (MCAP) bag opens with rosbags' AnyReader, also after a crash, and the rerun
recording passes `rerun rrd verify`."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader, AnyReaderError

from pnav.board_profile import BoardProfile, load_board_profile
from pnav.clock import ManualClock
from pnav.geometry import Twist
from pnav.jetson.sources import JetsonPower
from pnav.power import BoardSample, PowerMeter
from pnav.recording import FaultRecord, open_recorder
from pnav.recording.bag import PROVISIONAL_FOOTER, BagRecorder, repair_bag

VALUES = {0: 1500, 1: 3000, 2: 1200, 3: 1400, 4: 24100, 5: 12050, 6: 19480, 7: 5020}
REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def profile() -> BoardProfile:
    return load_board_profile("donkey")


def relay_names(profile: BoardProfile) -> dict[int, str]:
    return {relay.index: relay.name for relay in profile.relays}


def record(profile: BoardProfile, bag: Path | None, rrd: Path | None, count: int) -> None:
    clock = ManualClock(1_700_000_000.0)
    meter = PowerMeter(profile)
    with open_recorder(bag, rrd, relay_names(profile)) as recorder:
        for seq in range(count):
            clock.advance_s(0.01)
            relay_state = 0b1111 if seq < count // 2 else 0b1110
            sample = BoardSample(seq * 10_000, seq, VALUES, clock.now_s(), relay_state=relay_state)
            meter.update(sample)
            stamp_ns = int(clock.now_s() * 1e9)
            recorder.power(stamp_ns, sample, meter.snapshot(clock.now_s(), with_stats=False))
            if seq == count // 2:
                recorder.fault(stamp_ns, FaultRecord(sample.timestamp_us, "overcurrent", 0, 5200, 0b1110, 1))
                recorder.jetson(stamp_ns, JetsonPower("tegrastats", {"GPU": 930.0, "CPU": 2943.0}))
                recorder.link_stats(stamp_ns, {"frames_ok": seq, "sequence_gaps": 0})


def test_bag_opens_with_anyreader_and_holds_every_topic(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN 200 telemetry windows, a relay change, a fault, Jetson rails and link counters
    WHEN recorded and closed THEN AnyReader lists every topic with its count and the values read back."""
    bag = tmp_path / "run"
    record(profile, bag, None, 200)
    with AnyReader([bag]) as reader:
        topics = {connection.topic: connection.msgcount for connection in reader.connections}
        assert topics == {
            "/pdms/power": 200,
            "/pdms/bus/motor_24v": 200,
            "/pdms/bus/input_12v": 200,
            "/pdms/relays": 2,
            "/pdms/faults": 1,
            "/jetson/power": 1,
            "/pdms/link": 1,
        }
        power = [c for c in reader.connections if c.topic == "/pdms/power"]
        last = None
        for connection, _, raw in reader.messages(connections=power):
            last = reader.deserialize(raw, connection.msgtype)
        assert last is not None and last.sample_seq == 199
        motor = last.rails[0]
        assert motor.rail == "motor_24v" and motor.current_ma == pytest.approx(1500.0)
        assert motor.energy_wh == pytest.approx(1.5 * 24.1 * 1.99 / 3600, rel=1e-6)
        bus = [c for c in reader.connections if c.topic == "/pdms/bus/input_12v"]
        for connection, _, raw in reader.messages(connections=bus):
            state = reader.deserialize(raw, connection.msgtype)
            assert state.voltage == pytest.approx(12.05) and state.location == "input_12v"
            break
        faults = [c for c in reader.connections if c.topic == "/pdms/faults"]
        (fault,) = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=faults)]
        assert fault.kind == "overcurrent" and fault.value_milli == 5200


def test_existing_bag_path_is_refused(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a path that exists WHEN a bag is opened there THEN a clear error, nothing overwritten."""
    from pnav.errors import PnavError

    (tmp_path / "old").mkdir()
    with pytest.raises(PnavError, match="exists already"):
        BagRecorder(tmp_path / "old", relay_names(profile))


WRITER_SCRIPT = """
import sys, time
from pnav.board_profile import load_board_profile
from pnav.power import BoardSample, PowerMeter
from pnav.recording.bag import PROVISIONAL_FOOTER, BagRecorder, repair_bag
profile = load_board_profile("donkey")
meter = PowerMeter(profile)
values = {0: 1500, 1: 3000, 2: 1200, 3: 1400, 4: 24100, 5: 12050, 6: 19480, 7: 5020}
recorder = BagRecorder(sys.argv[1], {r.index: r.name for r in profile.relays}, checkpoint_s=0.05)
seq = 0
deadline = time.monotonic() + 60
while time.monotonic() < deadline:
    sample = BoardSample(seq * 1000, seq, values, seq / 1000.0)
    meter.update(sample)
    recorder.power(1_000_000_000 + seq * 1_000_000, sample, meter.snapshot(seq / 1000.0, with_stats=False))
    seq += 1
"""


def test_bag_cut_short_by_a_crash_still_opens(tmp_path: Path) -> None:
    """GIVEN a process writing a bag (checkpoint every 50 ms of message time) WHEN it is killed with SIGKILL
    mid-stream (no close) THEN the bag was left without its summary, yet opens with rosbags' AnyReader and
    the `mcap` library's reader, and every message up to the last checkpoint reads back, in order."""
    from mcap.reader import make_reader

    bag = tmp_path / "crashed"
    process = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(bag)], env=dict(os.environ))
    try:
        deadline = time.monotonic() + 30
        count = 0
        while time.monotonic() < deadline and count < 300:
            time.sleep(0.05)
            metadata = bag / "metadata.yaml"
            if metadata.exists():
                count = json.loads(metadata.read_text())["rosbag2_bagfile_information"]["message_count"]
        assert count >= 300, "the writer never checkpointed"
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL
    checkpointed = json.loads((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    data = (bag / "crashed.mcap").read_bytes()
    assert data.endswith(PROVISIONAL_FOOTER), "the bag was closed: the test killed nothing"
    with AnyReader([bag]) as reader:
        stamps = [stamp for _, stamp, _ in reader.messages()]
        seqs = [
            reader.deserialize(raw, c.msgtype).sample_seq
            for c, _, raw in reader.messages()
            if c.topic == "/pdms/power"
        ]
    # metadata.yaml is replaced after the data of each checkpoint: the file holds at least what it counts.
    assert len(stamps) >= checkpointed["message_count"] >= 300
    assert seqs == list(range(len(seqs))) and stamps == sorted(stamps)
    with (bag / "crashed.mcap").open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == len(stamps)


def _power_loss_images(final: bytes, durable_bytes: int, rng: random.Random) -> list[bytes]:
    """What a disk may hold after a power loss: everything fsynced (durable_bytes), then a tail of later
    writes cut anywhere, or cut and followed by zeroed blocks (allocated, never written)."""
    images = []
    for _ in range(12):
        cut = rng.randrange(durable_bytes - len(PROVISIONAL_FOOTER), len(final))
        images.append(final[:cut])
        images.append(final[:cut] + bytes(rng.randrange(1, 9000)))
    return images


def test_bag_survives_a_power_loss_after_repair(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a bag fsynced at a checkpoint (every message up to it on disk) and then written further
    WHEN a power loss leaves the later writes torn (the file cut anywhere after the fsync, or zero-filled)
    THEN repair_bag() makes it open with AnyReader again with every fsynced message, in order."""
    meter = PowerMeter(profile)
    bag = tmp_path / "live"
    recorder = BagRecorder(bag, relay_names(profile), checkpoint_s=0.05, fsync_s=0.5)
    durable: tuple[bytes, str, int] | None = None
    for seq in range(1500):
        sample = BoardSample(seq * 1000, seq, VALUES, seq / 1000.0)
        meter.update(sample)
        fsyncs = recorder.fsyncs
        recorder.power(
            1_000_000_000 + seq * 1_000_000, sample, meter.snapshot(seq / 1000.0, with_stats=False)
        )
        if recorder.fsyncs > fsyncs and seq < 1000:
            info = json.loads((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            durable = (
                (bag / "live.mcap").read_bytes(),
                (bag / "metadata.yaml").read_text(),
                info["message_count"],
            )
    final = (bag / "live.mcap").read_bytes()
    os.close(recorder.file._fd)  # the power is gone: no close, no summary
    assert durable is not None and recorder.fsyncs >= 2
    durable_data, durable_metadata, durable_count = durable
    assert final.startswith(durable_data[: -len(PROVISIONAL_FOOTER)])
    rng = random.Random(11)
    unreadable = 0
    for number, image in enumerate(_power_loss_images(final, len(durable_data), rng)):
        copy = tmp_path / f"image{number}"
        copy.mkdir()
        (copy / f"image{number}.mcap").write_bytes(image)
        (copy / "metadata.yaml").write_text(durable_metadata.replace("live.mcap", f"image{number}.mcap"))
        try:
            with AnyReader([copy]) as reader:
                list(reader.messages())
        except AnyReaderError:
            unreadable += 1
        kept = repair_bag(copy)
        with AnyReader([copy]) as reader:
            seqs = [
                reader.deserialize(raw, c.msgtype).sample_seq
                for c, _, raw in reader.messages()
                if c.topic == "/pdms/power"
            ]
            assert reader.message_count == kept
        assert kept >= durable_count, (number, len(image))
        assert seqs == list(range(len(seqs)))
    assert unreadable > 12, "the torn images were readable without repair: the test tore nothing"


def test_a_whole_bag_is_left_alone_by_repair(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a bag closed cleanly WHEN repaired THEN nothing changes and the count is its message count."""
    bag = tmp_path / "whole"
    record(profile, bag, None, 50)
    before = (bag / "whole.mcap").read_bytes()
    assert repair_bag(bag) == 50 * 3 + 2 + 1 + 1 + 1
    assert (bag / "whole.mcap").read_bytes() == before


def test_fsync_period_is_kept_in_message_time(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN checkpoints every 0.1 s and fsync every 1 s of message time WHEN 5.5 s are recorded at 100 Hz
    THEN the file was fsynced 5 times (at the first checkpoint after each second) and 54 checkpoints wrote
    metadata.yaml between them; a clean close fsyncs the rest."""
    meter = PowerMeter(profile)
    with BagRecorder(tmp_path / "sync", relay_names(profile), checkpoint_s=0.1, fsync_s=1.0) as recorder:
        for seq in range(551):
            sample = BoardSample(seq * 10_000, seq, VALUES, seq / 100.0)
            meter.update(sample)
            recorder.power(seq * 10_000_000, sample, meter.snapshot(seq / 100.0, with_stats=False))
        assert recorder.fsyncs == 5
    with AnyReader([tmp_path / "sync"]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections}["/pdms/power"] == 551


def test_rrd_passes_rerun_verify(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a recording with telemetry, a fault, Jetson rails and link counters WHEN saved as .rrd
    THEN `rerun rrd verify` accepts the file and `rerun rrd stats` lists every entity: power, current and
    voltage per rail, the totals, each relay, the faults, the Jetson's rails and the link counters."""
    rrd = tmp_path / "run.rrd"
    record(profile, None, rrd, 1200)
    assert rrd.stat().st_size > 1000
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"), XDG_DATA_HOME=str(tmp_path / "data"))
    rerun = Path(sys.executable).parent / "rerun"

    def run_rrd(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [str(rerun), "rrd", *args, str(rrd)],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
            check=False,
        )

    verify = run_rrd("verify")
    assert verify.returncode == 0, verify.stdout + verify.stderr
    stats = run_rrd("stats")
    assert stats.returncode == 0, stats.stderr
    section = stats.stdout.split("Num chunks per entity", 1)[1].split("\n\n", 1)[0]
    entities = {line.split(":")[0] for line in section.splitlines() if line.startswith("/")}
    rails = [rail.name for rail in profile.rails]
    expected = {f"/{kind}/{rail}" for kind in ("current", "voltage") for rail in rails}
    expected |= {f"/power/rails/{rail}" for rail in rails} | {"/power/total", "/energy/total", "/faults"}
    expected |= {f"/relays/{relay.name}" for relay in profile.relays}
    expected |= {"/jetson/GPU", "/jetson/CPU", "/link/frames_ok", "/link/sequence_gaps"}
    assert entities == expected


def test_rrd_and_bag_together(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN both outputs WHEN recorded at once THEN both files exist and the bag has every window."""
    record(profile, tmp_path / "both", tmp_path / "both.rrd", 50)
    with AnyReader([tmp_path / "both"]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections}["/pdms/power"] == 50
    assert (tmp_path / "both.rrd").stat().st_size > 0


def test_link_stats_message_carries_every_link_counter(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN the link core's counters WHEN recorded THEN every counter is a LinkStats field and reads back."""
    from pnav.link.core import LinkCore

    counters = LinkCore().link_counters()
    counters = {name: index + 1 for index, name in enumerate(counters)}
    bag = tmp_path / "link"
    with BagRecorder(bag, relay_names(profile)) as recorder:
        recorder.link_stats(1_000, counters)
    with AnyReader([bag]) as reader:
        ((connection, _, raw),) = list(reader.messages())
        message = reader.deserialize(raw, connection.msgtype)
    assert {name: getattr(message, name) for name in counters} == counters


def test_commands_drive_feedback_and_jetson_clocks_read_back(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN the topics `pnav train` reads (commands, drive feedback, Jetson clocks) WHEN recorded
    THEN AnyReader reads each back with its values and types."""
    bag = tmp_path / "train"
    twist = Twist(0.3, 0.0, -0.4)
    with open_recorder(bag, tmp_path / "train.rrd", relay_names(profile)) as recorder:
        recorder.command(1_000_000_000, twist)
        recorder.drive_feedback(1_010_000_000, ("left", "right"), (1000.0, -950.0), (1.5, 1.4), twist)
        recorder.jetson_clocks(1_020_000_000, (2265.6, None), (0.5, None), 1377.0, 0.7)
    with AnyReader([bag]) as reader:
        messages = {
            connection.topic: reader.deserialize(raw, connection.msgtype)
            for connection, _, raw in reader.messages()
        }
    assert messages["/cmd_vel"].twist.linear.x == pytest.approx(0.3)
    assert messages["/cmd_vel"].twist.angular.z == pytest.approx(-0.4)
    feedback = messages["/drives/feedback"]
    assert list(feedback.wheels) == ["left", "right"]
    assert list(feedback.motor_rpm) == pytest.approx([1000.0, -950.0])
    clocks = messages["/jetson/clocks"]
    assert clocks.cpu_mhz[0] == pytest.approx(2265.6, rel=1e-6)
    assert clocks.cpu_mhz[1] != clocks.cpu_mhz[1]  # NaN: the offline core
    assert clocks.gpu_mhz == pytest.approx(1377.0)


def test_jetson_power_total_and_staleness_read_back(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN a Nano reading (POM_5V_IN the input rail) from a source that died WHEN recorded
    THEN /jetson/power carries the rails, the total (the input rail, named) and the stale flag."""
    bag = tmp_path / "jetson"
    power = JetsonPower(
        "tegrastats", {"POM_5V_IN": 1750.0, "POM_5V_GPU": 0.0, "POM_5V_CPU": 366.0}, stale=True
    )
    with BagRecorder(bag, relay_names(profile)) as recorder:
        recorder.jetson(1_000, power)
    with AnyReader([bag]) as reader:
        ((connection, _, raw),) = list(reader.messages())
        message = reader.deserialize(raw, connection.msgtype)
    assert list(message.rails) == ["POM_5V_CPU", "POM_5V_GPU", "POM_5V_IN"]
    assert (message.total_mw, message.total_from, message.stale) == (1750.0, "POM_5V_IN", True)


def _agent_records(recorder: object) -> None:
    """One of each record the agent adds (inputs and outputs), stamped 2 s on."""
    import numpy as np

    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
    from pnav.geometry import Pose2D
    from pnav.recording import DecisionRecord, MonitorRecord

    base = 2_000_000_000
    ranges = np.array([1.0, np.inf, 2.5, 3.0], dtype=np.float64)
    grid = np.zeros((3, 4), dtype=np.int8)
    grid[0, 1] = 100
    grid[2, 3] = -1
    records = recorder  # a Recorder: every sink it holds gets each record
    records.scan(base, base - 5_000_000, LaserScan(1.995, -1.0, 0.5, ranges, 0.1, 10.0))
    records.odometry(base + 1, base, Odometry(2.0, Pose2D(1.0, 2.0, 0.5), Twist(0.2, 0.0, 0.1)))
    cloud = ParticleCloud(2.0, np.array([1.0, 1.1]), np.array([2.0, 2.1]), np.array([0.4, 0.6]))
    records.particles(base + 2, base, cloud)
    records.plan(base + 3, base, Plan(2.0, "global", np.array([0.0, 1.0, 2.0]), np.array([0.0, 0.0, 1.0])))
    records.plan(base + 4, base, Plan(2.0, "local", np.array([0.0, 0.2]), np.array([0.0, 0.0])))
    records.occupancy_map(base + 5, base, OccupancyMap.from_int8(grid.reshape(-1), 4, 3, 0.05, -1.0, -2.0))
    records.goals(base + 6, [Pose2D(3.0, 4.0, 0.0), Pose2D(5.0, 6.0, 1.0)], True)
    records.detections(base + 7, base, [(1.0, 2.0, 0.3)])
    monitor = MonitorRecord(float("inf"), 1.7, 10.0, 0.4, None, 55.0, "RUNNING", "progress")
    records.monitors(base + 8, base, monitor)
    decision = DecisionRecord(
        "pnav",
        "power_saving",
        1190.4,
        420.75,
        200,
        500,
        30,
        10,
        0.05,
        float("inf"),
        5.1,
        True,
        14.2,
        "power saving: locality held 1.00 s",
        1190.4,
        None,
        True,
    )
    records.decision(base + 9, base, decision)
    records.event(base + 10, "goal_reached", "goal 1 of 2")


def test_the_agents_topics_read_back(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN one record of each kind the agent adds (scan, odometry, particles, plans, map, goals,
    detections, monitors, a decision, an event) WHEN recorded and read with AnyReader THEN each topic has
    its standard or pnav_msgs type and its values: header stamps the data's time, log time the record's,
    inf and NaN kept, the map's cells and the quaternions' yaw as given."""
    import math as _math

    import numpy as np

    bag = tmp_path / "agent"
    with open_recorder(bag, None, relay_names(profile)) as recorder:
        _agent_records(recorder)
    with AnyReader([bag]) as reader:
        types = {connection.topic: connection.msgtype for connection in reader.connections}
        messages: dict[str, list[tuple[int, object]]] = {}
        for connection, stamp_ns, raw in reader.messages():
            messages.setdefault(connection.topic, []).append(
                (stamp_ns, reader.deserialize(raw, connection.msgtype))
            )
    assert types == {
        "/scan": "sensor_msgs/msg/LaserScan",
        "/odom": "nav_msgs/msg/Odometry",
        "/particlecloud": "geometry_msgs/msg/PoseArray",
        "/plan": "nav_msgs/msg/Path",
        "/local_plan": "nav_msgs/msg/Path",
        "/map": "nav_msgs/msg/OccupancyGrid",
        "/pnav/goals": "pnav_msgs/msg/Goals",
        "/pnav/detections": "pnav_msgs/msg/Detections",
        "/pnav/monitors": "pnav_msgs/msg/Monitors",
        "/pnav/decision": "pnav_msgs/msg/Decision",
        "/pnav/events": "pnav_msgs/msg/AgentEvent",
    }
    stamp, scan = messages["/scan"][0]
    assert stamp == 2_000_000_000 and scan.header.stamp.nanosec == 995_000_000
    assert list(scan.ranges[:1]) == [1.0] and _math.isinf(scan.ranges[1])
    odometry = messages["/odom"][0][1]
    orientation = odometry.pose.pose.orientation
    assert 2 * _math.atan2(orientation.z, orientation.w) == pytest.approx(0.5)
    assert [pose.position.x for pose in messages["/particlecloud"][0][1].poses] == [1.0, 1.1]
    assert len(messages["/plan"][0][1].poses) == 3 and len(messages["/local_plan"][0][1].poses) == 2
    grid = messages["/map"][0][1]
    assert (grid.info.width, grid.info.height, grid.info.origin.position.y) == (4, 3, -2.0)
    assert np.array_equal(np.asarray(grid.data).reshape(3, 4)[:, 1:], [[100, 0, 0], [0, 0, 0], [0, 0, -1]])
    goals = messages["/pnav/goals"][0][1]
    assert goals.loop and [pose.position.x for pose in goals.waypoints] == [3.0, 5.0]
    assert list(messages["/pnav/detections"][0][1].radius_m) == pytest.approx([0.3])
    monitor = messages["/pnav/monitors"][0][1]
    assert (
        _math.isinf(monitor.ttc_s) and _math.isnan(monitor.fov_overlap) and monitor.plan_trend == "progress"
    )
    decision = messages["/pnav/decision"][0][1]
    assert decision.mode == "power_saving" and decision.max_particles == 500
    assert _math.isinf(decision.velocity_cap_mps) and _math.isnan(decision.requested_gpu_mhz)
    assert decision.requested_cpu_mhz == pytest.approx(1190.4)
    assert messages["/pnav/events"][0][1].kind == "goal_reached"


def test_the_agents_records_pass_rerun_verify(tmp_path: Path, profile: BoardProfile) -> None:
    """GIVEN the agent's records WHEN saved as .rrd THEN `rerun rrd verify` accepts the file."""
    rrd = tmp_path / "agent.rrd"
    with open_recorder(None, rrd, relay_names(profile)) as recorder:
        _agent_records(recorder)
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp_path / "config"), XDG_DATA_HOME=str(tmp_path / "data"))
    rerun = Path(sys.executable).parent / "rerun"
    verify = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    assert verify.returncode == 0, verify.stdout + verify.stderr


@pytest.mark.parametrize("frame_id", ["", "m", "map", "odom", "base_link", "a_frame_of_nine"])
def test_particles_are_written_as_rosbags_writes_a_pose_array(frame_id: str) -> None:
    """GIVEN particles (and frame names of every length modulo the CDR alignment) WHEN written as the
    recorder writes /particlecloud (its CDR built directly, for speed) THEN the bytes are those rosbags'
    own serializer makes for the same geometry_msgs/PoseArray."""
    import math

    import numpy as np

    from pnav.recording.bag import make_typestore, pose_array_cdr

    store = make_typestore()
    types = store.types
    rng = np.random.default_rng(4)
    x, y, yaw = rng.normal(size=7), rng.normal(size=7), rng.uniform(-math.pi, math.pi, 7)
    message = types["geometry_msgs/msg/PoseArray"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=1_700_000_001, nanosec=250_000_000),
            frame_id=frame_id,
        ),
        poses=[
            types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=float(a), y=float(b), z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(c / 2), w=math.cos(c / 2)
                ),
            )
            for a, b, c in zip(x, y, yaw, strict=True)
        ],
    )
    expected = bytes(store.serialize_cdr(message, "geometry_msgs/msg/PoseArray"))
    assert pose_array_cdr(1_700_000_001_250_000_000, frame_id, x, y, yaw) == expected
