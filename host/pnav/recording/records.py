"""The records of a recording and the interface every sink (bag, rrd) implements.

A leaf module: the sinks import it, and pnav.recording imports the sinks only when it opens one, so no
module of the package imports another that imports it back.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from pnav.geometry import Pose2D, Twist
from pnav.jetson.power import JetsonPower
from pnav.power.meter import BoardSample, PowerSnapshot

if TYPE_CHECKING:
    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan


@dataclass(frozen=True)
class FaultRecord:
    """A FAULT event of the board as recorded (kind: the FaultKind name in lower case)."""

    device_timestamp_us: int
    kind: str
    channel: int
    value_milli: int
    relay_state: int
    fault_flags: int


@dataclass(frozen=True)
class MonitorRecord:
    """The agent's monitors at one scan (pnav_msgs/Monitors). inf: no contact within the horizon; None:
    no value yet."""

    ttc_s: float
    ttc_window_s: float
    ttc_horizon_s: float
    speed_m_s: float
    fov_overlap: float | None
    confidence_ratio: float | None
    plan_status: str
    plan_trend: str


@dataclass(frozen=True)
class DecisionRecord:
    """One coordinator decision and what the agent did with it (pnav_msgs/Decision)."""

    policy: str
    mode: str
    cpu_mhz: float
    gpu_mhz: float
    yolo_wait_ms: int
    max_particles: int
    amcl_beams: int
    controller_frequency_hz: int
    planner_theta: float
    velocity_cap_mps: float
    safe_time_s: float
    constraint_met: bool
    predicted_power_w: float
    reason: str
    requested_cpu_mhz: float | None
    requested_gpu_mhz: float | None
    settings_accepted: bool


class RecordingSink(Protocol):
    def power(self, stamp_ns: int, sample: BoardSample, snapshot: PowerSnapshot) -> None: ...

    def relays(self, stamp_ns: int, relay_state: int) -> None: ...

    def fault(self, stamp_ns: int, fault: FaultRecord) -> None: ...

    def link_stats(self, stamp_ns: int, counters: Mapping[str, int]) -> None: ...

    def jetson(self, stamp_ns: int, power: JetsonPower) -> None: ...

    def jetson_clocks(
        self,
        stamp_ns: int,
        cpu_core_mhz: Sequence[float | None],
        cpu_load: Sequence[float | None],
        gpu_mhz: float,
        gpu_load: float,
    ) -> None: ...

    def command(self, stamp_ns: int, twist: Twist) -> None: ...

    def drive_feedback(
        self,
        stamp_ns: int,
        wheels: Sequence[str],
        motor_rpm: Sequence[float],
        current_a: Sequence[float],
        twist: Twist,
    ) -> None: ...

    # The agent's inputs: stamp_ns is when the agent got it (the bag's receive time), header_ns the time
    # the data refers to (its header stamp).
    def scan(self, stamp_ns: int, header_ns: int, scan: LaserScan) -> None: ...

    def odometry(self, stamp_ns: int, header_ns: int, odometry: Odometry) -> None: ...

    def particles(self, stamp_ns: int, header_ns: int, cloud: ParticleCloud) -> None: ...

    def plan(self, stamp_ns: int, header_ns: int, plan: Plan) -> None: ...

    def occupancy_map(self, stamp_ns: int, header_ns: int, grid: OccupancyMap) -> None: ...

    def goals(self, stamp_ns: int, waypoints: Sequence[Pose2D], loop: bool) -> None: ...

    def detections(
        self, stamp_ns: int, header_ns: int, people: Sequence[tuple[float, float, float]]
    ) -> None: ...

    # The agent's own outputs.
    def monitors(self, stamp_ns: int, header_ns: int, record: MonitorRecord) -> None: ...

    def decision(self, stamp_ns: int, header_ns: int, record: DecisionRecord) -> None: ...

    def event(self, stamp_ns: int, kind: str, text: str) -> None: ...

    def checkpoint(self) -> None: ...

    def close(self) -> None: ...
