"""A rerun recording (.rrd) of the board: power per rail and in total, relay states, faults, link counters.

Entities: power/rails/<rail> (W), current/<rail> (mA), voltage/<rail> (mV), power/total (W),
energy/total (Wh), relays/<name> (0/1), faults (text log), link/<counter>, jetson/<rail> (mW); the agent
adds odom/{x_m,y_m,yaw_rad}, scan/returns, particles/count, plan/<kind>_length_m, monitors/<name>,
decision/<name> (mode: 1 power saving, 0 performance), detections/count and events (text log).
Two timelines: `device_time` (the board's clock) and `host_time` (the agent's clock), both in seconds.
Telemetry rows are buffered and sent as columns (rerun's send_columns), so 1 kHz streams stay cheap.
No viewer and no network: the stream only saves to the file. Each checkpoint flushes the buffered rows and
the stream to the file, so a killed process keeps what was flushed; the file is not fsynced (rerun's
stream owns it): after a power loss the bag (pnav.recording.bag) is the record to trust.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.jetson.power import JetsonPower
from pnav.power.meter import BoardSample, PowerSnapshot
from pnav.recording.records import DecisionRecord, FaultRecord, MonitorRecord

if TYPE_CHECKING:
    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan

APPLICATION_ID = "pnav"


class RrdRecorder:
    def __init__(self, path: str | Path, relay_names: Mapping[int, str], flush_rows: int = 500) -> None:
        import rerun as rr

        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise PnavError(f"{self.path.parent} is not a folder", "create the parent folder first")
        self._rr = rr
        self.relay_names = dict(relay_names)
        self.flush_rows = flush_rows
        self.stream = rr.RecordingStream(APPLICATION_ID, make_default=False, send_properties=False)
        self.stream.save(self.path)
        self._device_s: list[float] = []
        self._host_s: list[float] = []
        self._columns: dict[str, list[float]] = {}
        self._last_relay_state: int | None = None
        self.closed = False

    def _set_time(self, stamp_ns: int, device_timestamp_us: int | None = None) -> None:
        # Time set on a stream persists: a record without a device time must not inherit the last one.
        self.stream.reset_time()
        self.stream.set_time("host_time", duration=stamp_ns / 1e9)
        if device_timestamp_us is not None:
            self.stream.set_time("device_time", duration=device_timestamp_us / 1e6)

    def power(self, stamp_ns: int, sample: BoardSample, snapshot: PowerSnapshot) -> None:
        self._device_s.append(sample.timestamp_us / 1e6)
        self._host_s.append(stamp_ns / 1e9)
        row = {"power/total": snapshot.total_power_w, "energy/total": snapshot.total_energy_wh}
        for name, reading in snapshot.rails.items():
            row[f"power/rails/{name}"] = reading.power_w
            row[f"current/{name}"] = reading.current_ma
            row[f"voltage/{name}"] = reading.voltage_mv
        for index, name in self.relay_names.items():
            row[f"relays/{name}"] = float(sample.relay_state >> index & 1)
        rows = len(self._device_s)
        for entity, value in row.items():
            column = self._columns.setdefault(entity, [math.nan] * (rows - 1))
            column.append(math.nan if value is None else float(value))
        if rows >= self.flush_rows:
            self.flush()

    def flush(self) -> None:
        """Send the buffered telemetry rows as columns."""
        rr = self._rr
        if not self._device_s:
            return
        indexes = [
            rr.TimeColumn("device_time", duration=self._device_s),
            rr.TimeColumn("host_time", duration=self._host_s),
        ]
        for entity, values in self._columns.items():
            values.extend([math.nan] * (len(self._device_s) - len(values)))
            self.stream.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
        self._device_s, self._host_s = [], []
        self._columns = {entity: [] for entity in self._columns}

    def relays(self, stamp_ns: int, relay_state: int) -> None:
        self._set_time(stamp_ns)
        for index, name in self.relay_names.items():
            self.stream.log(f"relays/{name}", self._rr.Scalars(float(relay_state >> index & 1)))

    def fault(self, stamp_ns: int, fault: FaultRecord) -> None:
        self._set_time(stamp_ns, fault.device_timestamp_us)
        text = (
            f"{fault.kind} channel={fault.channel} value_milli={fault.value_milli} "
            f"relay_state=0x{fault.relay_state:02x} fault_flags=0x{fault.fault_flags:04x}"
        )
        self.stream.log("faults", self._rr.TextLog(text, level="WARN"))

    def link_stats(self, stamp_ns: int, counters: Mapping[str, int]) -> None:
        self._set_time(stamp_ns)
        for name, value in counters.items():
            self.stream.log(f"link/{name}", self._rr.Scalars(float(value)))

    def jetson(self, stamp_ns: int, power: JetsonPower) -> None:
        self._set_time(stamp_ns)
        for name, value in power.rails_mw.items():
            self.stream.log(f"jetson/{name}", self._rr.Scalars(value))

    def jetson_clocks(
        self,
        stamp_ns: int,
        cpu_core_mhz: Sequence[float | None],
        cpu_load: Sequence[float | None],
        gpu_mhz: float,
        gpu_load: float,
    ) -> None:
        self._set_time(stamp_ns)
        for core, mhz in enumerate(cpu_core_mhz):
            self.stream.log(
                f"jetson/clocks/cpu{core}_mhz", self._rr.Scalars(math.nan if mhz is None else mhz)
            )
        self.stream.log("jetson/clocks/gpu_mhz", self._rr.Scalars(gpu_mhz))
        self.stream.log("jetson/load/gpu", self._rr.Scalars(gpu_load))

    def command(self, stamp_ns: int, twist: Twist) -> None:
        self._set_time(stamp_ns)
        self.stream.log("cmd_vel/linear_x_m_s", self._rr.Scalars(twist.linear_x_m_s))
        self.stream.log("cmd_vel/linear_y_m_s", self._rr.Scalars(twist.linear_y_m_s))
        self.stream.log("cmd_vel/angular_z_rad_s", self._rr.Scalars(twist.angular_z_rad_s))

    def drive_feedback(
        self,
        stamp_ns: int,
        wheels: Sequence[str],
        motor_rpm: Sequence[float],
        current_a: Sequence[float],
        twist: Twist,
    ) -> None:
        self._set_time(stamp_ns)
        for name, rpm in zip(wheels, motor_rpm, strict=True):
            self.stream.log(f"drives/{name}/motor_rpm", self._rr.Scalars(rpm))

    def _scalars(self, stamp_ns: int, values: Mapping[str, float | None]) -> None:
        self._set_time(stamp_ns)
        for entity, value in values.items():
            self.stream.log(entity, self._rr.Scalars(math.nan if value is None else float(value)))

    def scan(self, stamp_ns: int, header_ns: int, scan: LaserScan) -> None:
        self._scalars(stamp_ns, {"scan/returns": float(scan.valid().sum())})

    def odometry(self, stamp_ns: int, header_ns: int, odometry: Odometry) -> None:
        pose = odometry.pose
        self._scalars(stamp_ns, {"odom/x_m": pose.x_m, "odom/y_m": pose.y_m, "odom/yaw_rad": pose.yaw_rad})

    def particles(self, stamp_ns: int, header_ns: int, cloud: ParticleCloud) -> None:
        self._scalars(stamp_ns, {"particles/count": float(len(cloud.x_m))})

    def plan(self, stamp_ns: int, header_ns: int, plan: Plan) -> None:
        self._scalars(stamp_ns, {f"plan/{plan.kind}_length_m": plan.length_m})

    def occupancy_map(self, stamp_ns: int, header_ns: int, grid: OccupancyMap) -> None:
        self._set_time(stamp_ns)
        text = f"map {grid.width_cells} x {grid.height_cells} cells of {grid.resolution_m:g} m"
        self.stream.log("events", self._rr.TextLog(text, level="INFO"))

    def goals(self, stamp_ns: int, waypoints: Sequence[Pose2D], loop: bool) -> None:
        self._set_time(stamp_ns)
        text = f"{len(waypoints)} goals{' (loop)' if loop else ''}"
        self.stream.log("events", self._rr.TextLog(text, level="INFO"))

    def detections(self, stamp_ns: int, header_ns: int, people: Sequence[tuple[float, float, float]]) -> None:
        self._scalars(stamp_ns, {"detections/count": float(len(people))})

    def monitors(self, stamp_ns: int, header_ns: int, record: MonitorRecord) -> None:
        self._scalars(
            stamp_ns,
            {
                "monitors/ttc_s": record.ttc_s,
                "monitors/ttc_window_s": record.ttc_window_s,
                "monitors/speed_m_s": record.speed_m_s,
                "monitors/fov_overlap": record.fov_overlap,
                "monitors/confidence_ratio": record.confidence_ratio,
            },
        )

    def decision(self, stamp_ns: int, header_ns: int, record: DecisionRecord) -> None:
        self._scalars(
            stamp_ns,
            {
                "decision/mode": 1.0 if record.mode == "power_saving" else 0.0,
                "decision/cpu_mhz": record.cpu_mhz,
                "decision/gpu_mhz": record.gpu_mhz,
                "decision/velocity_cap_mps": record.velocity_cap_mps,
                "decision/predicted_power_w": record.predicted_power_w,
                "decision/safe_time_s": record.safe_time_s,
            },
        )

    def event(self, stamp_ns: int, kind: str, text: str) -> None:
        self._set_time(stamp_ns)
        self.stream.log("events", self._rr.TextLog(f"{kind}: {text}", level="INFO"))

    def checkpoint(self) -> None:
        self.flush()
        self.stream.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.flush()
        self.stream.flush()
        self.stream.disconnect()

    def __enter__(self) -> RrdRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
