"""Recordings of the board and the Jetson: a rosbag2 (MCAP) bag and a rerun .rrd, written side by side."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pnav.geometry import Pose2D, Twist
from pnav.jetson.power import JetsonPower
from pnav.power.meter import BoardSample, PowerSnapshot
from pnav.recording.records import DecisionRecord, FaultRecord, MonitorRecord, RecordingSink

if TYPE_CHECKING:
    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan

__all__ = ["DecisionRecord", "FaultRecord", "MonitorRecord", "Recorder", "RecordingSink", "open_recorder"]


class Recorder:
    """Fans every record out to the open sinks (a bag, an rrd, or both)."""

    def __init__(self, sinks: list[RecordingSink]) -> None:
        self.sinks = sinks

    def power(self, stamp_ns: int, sample: BoardSample, snapshot: PowerSnapshot) -> None:
        for sink in self.sinks:
            sink.power(stamp_ns, sample, snapshot)

    def relays(self, stamp_ns: int, relay_state: int) -> None:
        for sink in self.sinks:
            sink.relays(stamp_ns, relay_state)

    def fault(self, stamp_ns: int, fault: FaultRecord) -> None:
        for sink in self.sinks:
            sink.fault(stamp_ns, fault)

    def link_stats(self, stamp_ns: int, counters: Mapping[str, int]) -> None:
        for sink in self.sinks:
            sink.link_stats(stamp_ns, counters)

    def jetson(self, stamp_ns: int, power: JetsonPower) -> None:
        for sink in self.sinks:
            sink.jetson(stamp_ns, power)

    def jetson_clocks(
        self,
        stamp_ns: int,
        cpu_core_mhz: Sequence[float | None],
        cpu_load: Sequence[float | None],
        gpu_mhz: float,
        gpu_load: float,
    ) -> None:
        for sink in self.sinks:
            sink.jetson_clocks(stamp_ns, cpu_core_mhz, cpu_load, gpu_mhz, gpu_load)

    def command(self, stamp_ns: int, twist: Twist) -> None:
        for sink in self.sinks:
            sink.command(stamp_ns, twist)

    def drive_feedback(
        self,
        stamp_ns: int,
        wheels: Sequence[str],
        motor_rpm: Sequence[float],
        current_a: Sequence[float],
        twist: Twist,
    ) -> None:
        for sink in self.sinks:
            sink.drive_feedback(stamp_ns, wheels, motor_rpm, current_a, twist)

    def scan(self, stamp_ns: int, header_ns: int, scan: LaserScan) -> None:
        for sink in self.sinks:
            sink.scan(stamp_ns, header_ns, scan)

    def odometry(self, stamp_ns: int, header_ns: int, odometry: Odometry) -> None:
        for sink in self.sinks:
            sink.odometry(stamp_ns, header_ns, odometry)

    def particles(self, stamp_ns: int, header_ns: int, cloud: ParticleCloud) -> None:
        for sink in self.sinks:
            sink.particles(stamp_ns, header_ns, cloud)

    def plan(self, stamp_ns: int, header_ns: int, plan: Plan) -> None:
        for sink in self.sinks:
            sink.plan(stamp_ns, header_ns, plan)

    def occupancy_map(self, stamp_ns: int, header_ns: int, grid: OccupancyMap) -> None:
        for sink in self.sinks:
            sink.occupancy_map(stamp_ns, header_ns, grid)

    def goals(self, stamp_ns: int, waypoints: Sequence[Pose2D], loop: bool) -> None:
        for sink in self.sinks:
            sink.goals(stamp_ns, waypoints, loop)

    def detections(self, stamp_ns: int, header_ns: int, people: Sequence[tuple[float, float, float]]) -> None:
        for sink in self.sinks:
            sink.detections(stamp_ns, header_ns, people)

    def monitors(self, stamp_ns: int, header_ns: int, record: MonitorRecord) -> None:
        for sink in self.sinks:
            sink.monitors(stamp_ns, header_ns, record)

    def decision(self, stamp_ns: int, header_ns: int, record: DecisionRecord) -> None:
        for sink in self.sinks:
            sink.decision(stamp_ns, header_ns, record)

    def event(self, stamp_ns: int, kind: str, text: str) -> None:
        for sink in self.sinks:
            sink.event(stamp_ns, kind, text)

    def checkpoint(self) -> None:
        for sink in self.sinks:
            sink.checkpoint()

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_recorder(bag: str | Path | None, rrd: str | Path | None, relay_names: Mapping[int, str]) -> Recorder:
    from pnav.recording.bag import BagRecorder
    from pnav.recording.rrd import RrdRecorder

    sinks: list[Any] = []
    try:
        if bag is not None:
            sinks.append(BagRecorder(bag, relay_names))
        if rrd is not None:
            sinks.append(RrdRecorder(rrd, relay_names))
    except BaseException:
        for sink in sinks:
            sink.close()
        raise
    return Recorder(sinks)
