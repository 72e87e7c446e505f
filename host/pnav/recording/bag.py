"""A rosbag2 recording (MCAP storage) that ROS 2 tools and Foxglove open, and that survives a crash.

Topics (message types in pnav/recording/msg, registered from their .msg text):
  /pdms/power        pnav_msgs/msg/PowerSample   every telemetry window: rails with units in the field names
  /pdms/bus/<rail>   sensor_msgs/msg/BatteryState the source rails (no fed_from): V and A, location = rail
  /pdms/relays       pnav_msgs/msg/RelayStates    on change
  /pdms/faults       pnav_msgs/msg/BoardFault     each FAULT event
  /pdms/link         pnav_msgs/msg/LinkStats      link counters, when given
  /jetson/power      pnav_msgs/msg/JetsonPower    the Jetson's rails and total, when given
  /jetson/clocks     pnav_msgs/msg/JetsonClocks   the Jetson's CPU/GPU clocks and loads, when given
  /cmd_vel           geometry_msgs/msg/TwistStamped the velocity commands sent to the drives, when given
  /drives/feedback   pnav_msgs/msg/DriveFeedback  the drives' velocity feedback, when given
The agent (`pnav agent`) adds its inputs, as the robot's stack publishes them, and its own outputs:
  /scan              sensor_msgs/msg/LaserScan
  /odom              nav_msgs/msg/Odometry
  /particlecloud     geometry_msgs/msg/PoseArray  the localization's particles (weights are not kept)
  /plan, /local_plan nav_msgs/msg/Path             the global plan (at each replan) and the local plan
  /map               nav_msgs/msg/OccupancyGrid   the static map, once per map
  /pnav/goals        pnav_msgs/msg/Goals          the waypoints, at each new set
  /pnav/detections   pnav_msgs/msg/Detections     the detector's people
  /pnav/monitors     pnav_msgs/msg/Monitors       per scan: TTC, its window, FOV overlap, confidence, plans
  /pnav/decision     pnav_msgs/msg/Decision       per coordinator decision: mode, clocks, parameters, cap
  /pnav/events       pnav_msgs/msg/AgentEvent     started, stopped, faults, reconnects, goals reached
Each message's log time is when the recorder was handed it (monotonic across topics); an input's header
stamp is the time its data refers to.

The file is written with the `mcap` library's public Writer, into a stream of this module that holds the
records in memory until a checkpoint.

What survives what:
- A killed process (SIGKILL, a crash, an exception that skips close): every message up to the last
  checkpoint. Every `checkpoint_s` (default CHECKPOINT_S = 1 s) of message time the writer's pending chunk
  and a provisional footer (summary offset 0: a reader scans the data section) reach the file in one
  write(2) at the end of the data, and metadata.yaml is replaced atomically, so the bag on disk always
  opens with rosbags' AnyReader.
- A power loss: what the disk holds is what was fsynced. The MCAP file and metadata.yaml are fsynced at
  the first checkpoint after every `fsync_s` (default FSYNC_S = 1 s, so at every checkpoint) of message
  time, so at most the last fsync period of messages is lost. A write cut short by the power loss can leave
  a torn tail after the last fsync: `repair_bag(path)` cuts the file back to its last whole record, puts
  the footer back and rewrites metadata.yaml, and AnyReader opens it again.
- A clean close writes the full MCAP summary (indexes and statistics) and rosbag2's metadata record.

Message time must not go backwards across topics: a bag read without its summary (after a crash) is
read in file order, which rosbags requires to be in time order.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, cast

from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.jetson.power import JetsonPower
from pnav.power.meter import BoardSample, PowerSnapshot
from pnav.recording.records import DecisionRecord, FaultRecord, MonitorRecord

if TYPE_CHECKING:
    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan

MSG_DIR = Path(__file__).resolve().parent / "msg"
MSG_PACKAGE = "pnav_msgs"
MSG_TYPES = (
    "RailPower",
    "PowerSample",
    "RelayStates",
    "BoardFault",
    "LinkStats",
    "JetsonPower",
    "JetsonClocks",
    "DriveFeedback",
    "Monitors",
    "Decision",
    "AgentEvent",
    "Detections",
    "Goals",
)
CHECKPOINT_S = 1.0
FSYNC_S = 1.0
MCAP_MAGIC = b"\x89MCAP0\r\n"
# An MCAP Footer record (opcode 0x02, length 20) with summary_start = summary_offset_start = crc = 0, then
# the closing magic: a reader finds no summary and scans the data section.
PROVISIONAL_FOOTER = b"\x02" + (20).to_bytes(8, "little") + b"\x00" * 20 + MCAP_MAGIC
_OPCODE_FOOTER = 0x02
_OPCODE_DATA_END = 0x0F
_RECORD_PREFIX_BYTES = 9  # opcode (1) + length (8)
LINK_FIELDS = (
    "frames_ok",
    "crc_errors",
    "bad_frames",
    "bytes_skipped",
    "sequence_gaps",
    "telemetry_frames",
    "telemetry_lost",
    "reconnects",
    "board_resets",
    "rehandshakes",
    "handshakes",
    "command_retries",
    "command_failures",
    "heartbeats_sent",
)


def message_definitions() -> dict[str, str]:
    """The .msg text of each pnav_msgs type, by full ROS 2 name."""
    return {
        f"{MSG_PACKAGE}/msg/{name}": (MSG_DIR / f"{name}.msg").read_text(encoding="utf-8")
        for name in MSG_TYPES
    }


def make_typestore() -> Any:
    """ROS 2 Humble's standard types plus pnav_msgs."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in message_definitions().items():
        types.update(get_types_from_msg(text, name))
    typestore.register(types)
    return typestore


class CheckpointFile:
    """The MCAP writer's output stream: records stay in memory until commit(), which writes them and a
    provisional footer at the end of the data in one write; the next commit writes over that footer."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._data_end = 0
        self._pending = bytearray()

    def write(self, data: bytes | bytearray | memoryview) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        return self._data_end + len(self._pending)

    def flush(self) -> None:
        """Nothing reaches the file between checkpoints: see commit()."""

    def commit(self, tail: bytes = PROVISIONAL_FOOTER) -> None:
        data = bytes(self._pending) + tail
        written = os.pwrite(self._fd, data, self._data_end)
        if written != len(data):
            raise OSError(f"short write to {self.path}: {written} of {len(data)} bytes")
        self._data_end += len(self._pending)
        self._pending.clear()

    def sync(self) -> None:
        os.fsync(self._fd)

    def close(self) -> None:
        """Writes what is pending as the end of the file (the writer's summary and footer)."""
        self.commit(b"")
        os.ftruncate(self._fd, self._data_end)
        os.fsync(self._fd)
        os.close(self._fd)


@dataclass(frozen=True)
class _Topic:
    channel_id: int
    topic: str
    msgtype: str
    digest: str


def _write_metadata(
    bag: Path, topics: Sequence[_Topic], counts: Mapping[int, int], start_ns: int, end_ns: int, sync: bool
) -> str:
    """Replaces bag/metadata.yaml (rosbag2 version 9, as JSON, a YAML subset) atomically; returns its text."""
    count = sum(counts.values())
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    name = f"{bag.name}.mcap"
    metadata = {
        "rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic.topic,
                        "type": topic.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": [],
                        "type_description_hash": topic.digest,
                    },
                    "message_count": counts.get(topic.channel_id, 0),
                }
                for topic in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": None,
            "ros_distro": "rosbags",
        }
    }
    text = json.dumps(metadata, indent=1) + "\n"
    temporary = bag / "metadata.yaml.tmp"
    with temporary.open("w", encoding="utf-8") as stream:
        stream.write(text)
        if sync:
            stream.flush()
            os.fsync(stream.fileno())
    os.replace(temporary, bag / "metadata.yaml")
    if sync:
        directory = os.open(bag, os.O_RDONLY)
        try:
            os.fsync(directory)
        finally:
            os.close(directory)
    return text


class BagRecorder:
    """Writes the board's power, relays, faults, link counters and the Jetson's rails to a rosbag2."""

    def __init__(
        self,
        path: str | Path,
        relay_names: Mapping[int, str],
        checkpoint_s: float = CHECKPOINT_S,
        fsync_s: float = FSYNC_S,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if self.path.exists():
            raise PnavError(f"{self.path} exists already", "give a new path for the bag (it is a folder)")
        if not self.path.parent.is_dir():
            raise PnavError(f"{self.path.parent} is not a folder", "create the parent folder first")
        if not (checkpoint_s > 0 and fsync_s >= 0):
            raise PnavError(
                f"checkpoint every {checkpoint_s} s, fsync every {fsync_s} s", "give a checkpoint > 0 s"
            )
        self.typestore = make_typestore()
        self.relay_names = dict(relay_names)
        self.checkpoint_ns = int(checkpoint_s * 1e9)
        self.fsync_ns = int(fsync_s * 1e9)
        self.path.mkdir()
        self.file = CheckpointFile(self.path / f"{self.path.name}.mcap")
        # Chunks close at checkpoints; the size bound only caps the memory of a long checkpoint period.
        # The writer takes any stream with write/tell/flush (a file-like object, not a typing.IO subclass).
        stream = cast("IO[bytes]", self.file)
        self._mcap = Writer(stream, chunk_size=4 * 1024 * 1024, compression=CompressionType.ZSTD)
        self._mcap.start(profile="ros2", library=f"pnav-{_pnav_version()}")
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._counts: dict[int, int] = {}
        self._start_ns = 2**63 - 1
        self._end_ns = 0
        self._last_checkpoint_ns: int | None = None
        self._last_fsync_ns: int | None = None
        self._last_relay_state: int | None = None
        self.closed = False
        self.messages = 0
        self.fsyncs = 0
        self.checkpoint()

    def _topic(self, topic: str, msgtype: str) -> _Topic:
        known = self._topics.get(topic)
        if known is not None:
            return known
        schema_id = self._schemas.get(msgtype)
        if schema_id is None:
            msgdef, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            schema_id = self._mcap.register_schema(msgtype, "ros2msg", msgdef.encode())
            self._schemas[msgtype] = schema_id
        channel_id = self._mcap.register_channel(topic, "cdr", schema_id, {"offered_qos_profiles": ""})
        known = _Topic(channel_id, topic, msgtype, self.typestore.hash_rihs01(msgtype))
        self._topics[topic] = known
        self._counts[channel_id] = 0
        return known

    def _write(self, topic: str, msgtype: str, stamp_ns: int, message: Any) -> None:
        if self.closed:
            raise PnavError(f"the bag {self.path} is closed", "open a new recording")
        self._write_cdr(topic, msgtype, stamp_ns, self.typestore.serialize_cdr(message, msgtype))

    def _write_cdr(self, topic: str, msgtype: str, stamp_ns: int, data: bytes | Any) -> None:
        if self.closed:
            raise PnavError(f"the bag {self.path} is closed", "open a new recording")
        channel_id = self._topic(topic, msgtype).channel_id
        self._mcap.add_message(channel_id, log_time=stamp_ns, data=bytes(data), publish_time=stamp_ns)
        self._counts[channel_id] += 1
        self._start_ns = min(self._start_ns, stamp_ns)
        self._end_ns = max(self._end_ns, stamp_ns)
        self.messages += 1
        if self._last_checkpoint_ns is None:
            self._last_checkpoint_ns = stamp_ns
            self._last_fsync_ns = stamp_ns
        elif stamp_ns - self._last_checkpoint_ns >= self.checkpoint_ns:
            self._last_checkpoint_ns = stamp_ns
            self.checkpoint(stamp_ns)

    def _header(self, stamp_ns: int, frame_id: str = "pdms") -> Any:
        types = self.typestore.types
        stamp = types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def power(self, stamp_ns: int, sample: BoardSample, snapshot: PowerSnapshot) -> None:
        types = self.typestore.types
        rail_type = types[f"{MSG_PACKAGE}/msg/RailPower"]
        nan = math.nan
        rails = [
            rail_type(
                rail=name,
                current_ma=nan if reading.current_ma is None else reading.current_ma,
                bus_voltage_mv=nan if reading.voltage_mv is None else reading.voltage_mv,
                power_w=nan if reading.power_w is None else reading.power_w,
                energy_wh=reading.energy_wh,
                voltage_source=reading.voltage_source,
                stale=reading.stale,
            )
            for name, reading in snapshot.rails.items()
        ]
        header = self._header(stamp_ns)
        message = types[f"{MSG_PACKAGE}/msg/PowerSample"](
            header=header,
            device_timestamp_us=sample.timestamp_us,
            sample_seq=sample.sample_seq,
            rails=rails,
            total_power_w=nan if snapshot.total_power_w is None else snapshot.total_power_w,
            total_energy_wh=snapshot.total_energy_wh,
            relay_state=sample.relay_state,
            fault_flags=sample.fault_flags,
        )
        self._write("/pdms/power", f"{MSG_PACKAGE}/msg/PowerSample", stamp_ns, message)
        battery = types["sensor_msgs/msg/BatteryState"]
        empty = self._empty_float_array()
        for name in snapshot.total_rails:
            reading = snapshot.rails[name]
            state = battery(
                header=header,
                voltage=nan if reading.voltage_mv is None else reading.voltage_mv / 1000.0,
                temperature=nan,
                current=nan if reading.current_ma is None else -reading.current_ma / 1000.0,
                charge=nan,
                capacity=nan,
                design_capacity=nan,
                percentage=nan,
                power_supply_status=battery.POWER_SUPPLY_STATUS_DISCHARGING,
                power_supply_health=battery.POWER_SUPPLY_HEALTH_UNKNOWN,
                power_supply_technology=battery.POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
                present=True,
                cell_voltage=empty,
                cell_temperature=empty,
                location=name,
                serial_number="",
            )
            self._write(f"/pdms/bus/{name}", "sensor_msgs/msg/BatteryState", stamp_ns, state)
        if sample.relay_state != self._last_relay_state:
            self.relays(stamp_ns, sample.relay_state)

    @staticmethod
    def _empty_float_array() -> Any:
        import numpy as np

        return np.zeros(0, dtype=np.float32)

    def relays(self, stamp_ns: int, relay_state: int) -> None:
        self._last_relay_state = relay_state
        names = [self.relay_names[index] for index in sorted(self.relay_names)]
        states = [bool(relay_state >> index & 1) for index in sorted(self.relay_names)]
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/RelayStates"](
            header=self._header(stamp_ns), names=names, on=self._bool_array(states)
        )
        self._write("/pdms/relays", f"{MSG_PACKAGE}/msg/RelayStates", stamp_ns, message)

    @staticmethod
    def _bool_array(values: list[bool]) -> Any:
        import numpy as np

        return np.array(values, dtype=np.bool_)

    def fault(self, stamp_ns: int, fault: FaultRecord) -> None:
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/BoardFault"](
            header=self._header(stamp_ns),
            device_timestamp_us=fault.device_timestamp_us,
            kind=fault.kind,
            channel=fault.channel,
            value_milli=fault.value_milli,
            relay_state=fault.relay_state,
            fault_flags=fault.fault_flags,
        )
        self._write("/pdms/faults", f"{MSG_PACKAGE}/msg/BoardFault", stamp_ns, message)

    def link_stats(self, stamp_ns: int, counters: Mapping[str, int]) -> None:
        values = {name: int(counters.get(name, 0)) for name in LINK_FIELDS}
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/LinkStats"](
            header=self._header(stamp_ns), **values
        )
        self._write("/pdms/link", f"{MSG_PACKAGE}/msg/LinkStats", stamp_ns, message)

    def jetson(self, stamp_ns: int, power: JetsonPower) -> None:
        import numpy as np

        names = sorted(power.rails_mw)
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/JetsonPower"](
            header=self._header(stamp_ns, "jetson"),
            source=power.source,
            rails=names,
            power_mw=np.array([power.rails_mw[name] for name in names], dtype=np.float32),
            average_mw=np.array([power.average_mw.get(name, math.nan) for name in names], dtype=np.float32),
            total_mw=power.total_mw,
            total_from=power.total_from,
            stale=power.stale,
        )
        self._write("/jetson/power", f"{MSG_PACKAGE}/msg/JetsonPower", stamp_ns, message)

    def jetson_clocks(
        self,
        stamp_ns: int,
        cpu_core_mhz: Sequence[float | None],
        cpu_load: Sequence[float | None],
        gpu_mhz: float,
        gpu_load: float,
    ) -> None:
        import numpy as np

        def floats(values: Sequence[float | None]) -> Any:
            return np.array([math.nan if v is None else v for v in values], dtype=np.float32)

        message = self.typestore.types[f"{MSG_PACKAGE}/msg/JetsonClocks"](
            header=self._header(stamp_ns, "jetson"),
            cpu_mhz=floats(cpu_core_mhz),
            cpu_load=floats(cpu_load),
            gpu_mhz=gpu_mhz,
            gpu_load=gpu_load,
        )
        self._write("/jetson/clocks", f"{MSG_PACKAGE}/msg/JetsonClocks", stamp_ns, message)

    def _twist(self, twist: Twist) -> Any:
        types = self.typestore.types
        vector = types["geometry_msgs/msg/Vector3"]
        return types["geometry_msgs/msg/Twist"](
            linear=vector(x=twist.linear_x_m_s, y=twist.linear_y_m_s, z=0.0),
            angular=vector(x=0.0, y=0.0, z=twist.angular_z_rad_s),
        )

    def command(self, stamp_ns: int, twist: Twist) -> None:
        message = self.typestore.types["geometry_msgs/msg/TwistStamped"](
            header=self._header(stamp_ns, "base_link"), twist=self._twist(twist)
        )
        self._write("/cmd_vel", "geometry_msgs/msg/TwistStamped", stamp_ns, message)

    def drive_feedback(
        self,
        stamp_ns: int,
        wheels: Sequence[str],
        motor_rpm: Sequence[float],
        current_a: Sequence[float],
        twist: Twist,
    ) -> None:
        import numpy as np

        message = self.typestore.types[f"{MSG_PACKAGE}/msg/DriveFeedback"](
            header=self._header(stamp_ns, "base_link"),
            wheels=list(wheels),
            motor_rpm=np.array(motor_rpm, dtype=np.float32),
            current_a=np.array(current_a, dtype=np.float32),
            twist=self._twist(twist),
        )
        self._write("/drives/feedback", f"{MSG_PACKAGE}/msg/DriveFeedback", stamp_ns, message)

    # -- the agent's inputs and outputs -----------------------------------------------------------------

    def _pose(self, pose: Pose2D) -> Any:
        types = self.typestore.types
        half = pose.yaw_rad / 2.0
        return types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=pose.x_m, y=pose.y_m, z=0.0),
            orientation=types["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)
            ),
        )

    def scan(self, stamp_ns: int, header_ns: int, scan: LaserScan) -> None:
        import numpy as np

        count = len(scan.ranges_m)
        message = self.typestore.types["sensor_msgs/msg/LaserScan"](
            header=self._header(header_ns, "laser"),
            angle_min=scan.angle_min_rad,
            angle_max=scan.angle_min_rad + scan.angle_increment_rad * max(count - 1, 0),
            angle_increment=scan.angle_increment_rad,
            time_increment=0.0,
            scan_time=0.0,
            range_min=scan.range_min_m,
            range_max=scan.range_max_m,
            ranges=np.asarray(scan.ranges_m, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )
        self._write("/scan", "sensor_msgs/msg/LaserScan", stamp_ns, message)

    def odometry(self, stamp_ns: int, header_ns: int, odometry: Odometry) -> None:
        import numpy as np

        types = self.typestore.types
        covariance = np.zeros(36, dtype=np.float64)
        message = types["nav_msgs/msg/Odometry"](
            header=self._header(header_ns, "odom"),
            child_frame_id="base_link",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=self._pose(odometry.pose), covariance=covariance
            ),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=self._twist(odometry.twist), covariance=covariance
            ),
        )
        self._write("/odom", "nav_msgs/msg/Odometry", stamp_ns, message)

    def _pose_array(self, header_ns: int, frame_id: str, poses: Sequence[Pose2D]) -> Any:
        return self.typestore.types["geometry_msgs/msg/PoseArray"](
            header=self._header(header_ns, frame_id), poses=[self._pose(pose) for pose in poses]
        )

    def particles(self, stamp_ns: int, header_ns: int, cloud: ParticleCloud) -> None:
        # A PoseArray of thousands of particles built as message objects costs ~50 ms (3000): its CDR is
        # written directly (tests/host/test_recording.py reads it back with rosbags).
        data = pose_array_cdr(header_ns, "map", cloud.x_m, cloud.y_m, cloud.yaw_rad)
        self._write_cdr("/particlecloud", "geometry_msgs/msg/PoseArray", stamp_ns, data)

    def plan(self, stamp_ns: int, header_ns: int, plan: Plan) -> None:
        types = self.typestore.types
        header = self._header(header_ns, "map")
        stamped = types["geometry_msgs/msg/PoseStamped"]
        poses = [
            stamped(header=header, pose=self._pose(Pose2D(float(x), float(y), 0.0)))
            for x, y in zip(plan.x_m, plan.y_m, strict=True)
        ]
        topic = "/plan" if plan.kind == "global" else "/local_plan"
        self._write(
            topic, "nav_msgs/msg/Path", stamp_ns, types["nav_msgs/msg/Path"](header=header, poses=poses)
        )

    def occupancy_map(self, stamp_ns: int, header_ns: int, grid: OccupancyMap) -> None:
        types = self.typestore.types
        header = self._header(header_ns, "map")
        info = types["nav_msgs/msg/MapMetaData"](
            map_load_time=header.stamp,
            resolution=grid.resolution_m,
            width=grid.width_cells,
            height=grid.height_cells,
            origin=self._pose(Pose2D(grid.origin_x_m, grid.origin_y_m, 0.0)),
        )
        message = types["nav_msgs/msg/OccupancyGrid"](header=header, info=info, data=grid.to_int8())
        self._write("/map", "nav_msgs/msg/OccupancyGrid", stamp_ns, message)

    def goals(self, stamp_ns: int, waypoints: Sequence[Pose2D], loop: bool) -> None:
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/Goals"](
            header=self._header(stamp_ns, "map"),
            waypoints=[self._pose(pose) for pose in waypoints],
            loop=loop,
        )
        self._write("/pnav/goals", f"{MSG_PACKAGE}/msg/Goals", stamp_ns, message)

    def detections(self, stamp_ns: int, header_ns: int, people: Sequence[tuple[float, float, float]]) -> None:
        import numpy as np

        columns = np.asarray(people, dtype=np.float32).reshape(-1, 3)
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/Detections"](
            header=self._header(header_ns, "map"),
            x_m=np.ascontiguousarray(columns[:, 0]),
            y_m=np.ascontiguousarray(columns[:, 1]),
            radius_m=np.ascontiguousarray(columns[:, 2]),
        )
        self._write("/pnav/detections", f"{MSG_PACKAGE}/msg/Detections", stamp_ns, message)

    def monitors(self, stamp_ns: int, header_ns: int, record: MonitorRecord) -> None:
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/Monitors"](
            header=self._header(header_ns, "base_link"),
            ttc_s=record.ttc_s,
            ttc_window_s=record.ttc_window_s,
            ttc_horizon_s=record.ttc_horizon_s,
            speed_m_s=record.speed_m_s,
            fov_overlap=math.nan if record.fov_overlap is None else record.fov_overlap,
            confidence_ratio=math.nan if record.confidence_ratio is None else record.confidence_ratio,
            plan_status=record.plan_status,
            plan_trend=record.plan_trend,
        )
        self._write("/pnav/monitors", f"{MSG_PACKAGE}/msg/Monitors", stamp_ns, message)

    def decision(self, stamp_ns: int, header_ns: int, record: DecisionRecord) -> None:
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/Decision"](
            header=self._header(header_ns, "base_link"),
            policy=record.policy,
            mode=record.mode,
            cpu_mhz=record.cpu_mhz,
            gpu_mhz=record.gpu_mhz,
            yolo_wait_ms=record.yolo_wait_ms,
            max_particles=record.max_particles,
            amcl_beams=record.amcl_beams,
            controller_frequency_hz=record.controller_frequency_hz,
            planner_theta=record.planner_theta,
            velocity_cap_mps=record.velocity_cap_mps,
            safe_time_s=record.safe_time_s,
            constraint_met=record.constraint_met,
            predicted_power_w=record.predicted_power_w,
            reason=record.reason,
            requested_cpu_mhz=math.nan if record.requested_cpu_mhz is None else record.requested_cpu_mhz,
            requested_gpu_mhz=math.nan if record.requested_gpu_mhz is None else record.requested_gpu_mhz,
            settings_accepted=record.settings_accepted,
        )
        self._write("/pnav/decision", f"{MSG_PACKAGE}/msg/Decision", stamp_ns, message)

    def event(self, stamp_ns: int, kind: str, text: str) -> None:
        message = self.typestore.types[f"{MSG_PACKAGE}/msg/AgentEvent"](
            header=self._header(stamp_ns, "pnav"), kind=kind, text=text
        )
        self._write("/pnav/events", f"{MSG_PACKAGE}/msg/AgentEvent", stamp_ns, message)

    def checkpoint(self, stamp_ns: int | None = None) -> None:
        """Put everything written so far in the file (one write) and metadata.yaml, so that a killed
        process leaves a readable bag; fsync them too when fsync_s of message time has passed."""
        if self.closed:
            return
        self._mcap.flush()  # type: ignore[no-untyped-call]
        self.file.commit()
        due = (
            stamp_ns is not None
            and self._last_fsync_ns is not None
            and stamp_ns - self._last_fsync_ns >= self.fsync_ns
        )
        if due:
            self.file.sync()
            self._last_fsync_ns = stamp_ns
            self.fsyncs += 1
        self._write_metadata(sync=due)

    def _write_metadata(self, sync: bool) -> str:
        return _write_metadata(
            self.path, list(self._topics.values()), self._counts, self._start_ns, self._end_ns, sync
        )

    def close(self) -> None:
        """Writes the MCAP summary (indexes, statistics) and rosbag2's metadata record; fsyncs everything."""
        if self.closed:
            return
        self.closed = True
        metadata = self._write_metadata(sync=False)
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()  # type: ignore[no-untyped-call]
        self.file.close()
        self._write_metadata(sync=True)

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def pose_array_cdr(stamp_ns: int, frame_id: str, x_m: Any, y_m: Any, yaw_rad: Any) -> bytes:
    """geometry_msgs/msg/PoseArray of planar poses as little-endian CDR: the encapsulation header, the
    std_msgs/Header (stamp, frame_id), the pose count, then per pose position (x, y, 0) and orientation
    (0, 0, sin(yaw / 2), cos(yaw / 2)) as float64, aligned to 8 bytes from the start of the data."""
    import struct

    import numpy as np

    name = frame_id.encode("utf-8") + b"\x00"
    body = struct.pack("<iII", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, len(name)) + name
    body += b"\x00" * (-len(body) % 4)
    count = len(x_m)
    body += struct.pack("<I", count)
    body += b"\x00" * (-len(body) % 8)
    half = np.asarray(yaw_rad, dtype=np.float64) / 2.0
    poses = np.zeros((count, 7), dtype="<f8")
    poses[:, 0] = x_m
    poses[:, 1] = y_m
    poses[:, 5] = np.sin(half)
    poses[:, 6] = np.cos(half)
    return b"\x00\x01\x00\x00" + body + poses.tobytes()


def _pnav_version() -> str:
    from pnav import __version__

    return __version__


def _records(data: bytes, start: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, start, end) of each whole top-level record from `start` on; stops at the first that is
    cut short or has the opcode 0 that zeroed (never written) blocks read as."""
    offset = start
    while offset + _RECORD_PREFIX_BYTES <= len(data):
        opcode = data[offset]
        length = int.from_bytes(data[offset + 1 : offset + _RECORD_PREFIX_BYTES], "little")
        end = offset + _RECORD_PREFIX_BYTES + length
        if opcode == 0 or end > len(data):
            return
        yield opcode, offset, end
        offset = end


def repair_bag(path: str | Path) -> int:
    """Makes a bag whose MCAP file lost its tail (a power loss mid-write) readable again: cuts the file after
    its last whole, valid record, writes a provisional footer and rewrites metadata.yaml from what the file
    holds. Returns the number of messages kept. A bag that is whole is left as it is."""
    from mcap.records import Channel, Message, Schema

    bag = Path(path)
    mcap_path = bag / f"{bag.name}.mcap"
    try:
        data = mcap_path.read_bytes()
    except OSError as error:
        raise PnavError(
            f"cannot read {mcap_path} ({error.strerror})", "give the folder of a pnav bag"
        ) from None
    if not data.startswith(MCAP_MAGIC):
        raise PnavError(f"{mcap_path} is not an MCAP file", "give the folder of a pnav bag")
    if data.endswith(MCAP_MAGIC) and len(data) >= len(MCAP_MAGIC) + len(PROVISIONAL_FOOTER):
        return _count_messages(bag)
    typestore = make_typestore()
    schemas: dict[int, str] = {}
    topics: dict[int, _Topic] = {}
    counts: dict[int, int] = {}
    start_ns, end_ns = 2**63 - 1, 0
    good_end = len(MCAP_MAGIC)
    for opcode, start, end in _records(data, len(MCAP_MAGIC)):
        if opcode in (_OPCODE_FOOTER, _OPCODE_DATA_END):
            break
        inner = _parse_record(data[start:end])
        if inner is None:
            break
        for record in inner:
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                msgtype = schemas.get(record.schema_id, "")
                digest = typestore.hash_rihs01(msgtype) if msgtype in typestore.types else ""
                topics[record.id] = _Topic(record.id, record.topic, msgtype, digest)
                counts.setdefault(record.id, 0)
            elif isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                start_ns, end_ns = min(start_ns, record.log_time), max(end_ns, record.log_time)
        good_end = end
    with mcap_path.open("r+b") as stream:
        stream.truncate(good_end)
        stream.seek(good_end)
        stream.write(PROVISIONAL_FOOTER)
        stream.flush()
        os.fsync(stream.fileno())
    _write_metadata(bag, list(topics.values()), counts, start_ns, end_ns, sync=True)
    return sum(counts.values())


def _parse_record(record: bytes) -> list[Any] | None:
    """The records one top-level record holds (a chunk's, CRC-checked), or None if it does not parse."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    parsed: list[Any] = []
    try:
        for inner in StreamReader(BytesIO(record), skip_magic=True, validate_crcs=True).records:
            parsed.append(inner)
    except EndOfFile:  # how the reader says the stream ended after its last whole record
        return parsed
    except Exception:  # whatever a torn or corrupt record makes the parser raise: it is not valid data
        return None
    return parsed


def _count_messages(bag: Path) -> int:
    text = (bag / "metadata.yaml").read_text(encoding="utf-8")
    return int(json.loads(text)["rosbag2_bagfile_information"]["message_count"])
