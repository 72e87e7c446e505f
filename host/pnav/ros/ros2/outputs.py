"""The agent's monitors, decisions and rails as ROS 2 messages of standard types (any ROS 2 tool echoes
them without building a package): a recording sink (pnav.recording.RecordingSink) the agent hands what it
records, publishing what a ROS 2 user watches. The names are the ROS 1 node's (pnav.ros.ros1): the paper's
parameters (its Table "ROS Parameters in pNav") at the root, the decisions under /pnav; NS (the `ns`
option, "" by default) goes in front of all of them.

  NS/fov_overlap             std_msgs/Float32  overlap of the last two camera views, [0, 1) (NaN: none yet)
  NS/amcl_confidence         std_msgs/Float32  the particles' confidence ratio 1/(Var x + Var y), 1/m^2
  NS/time_to_collision       std_msgs/Float32  s, keeping the current twist (inf: nothing within the horizon)
  NS/dwa_status              std_msgs/String   PLANNING | RUNNING (latched: transient local, depth 1)
  NS/yolo_wait               std_msgs/Int32    the detector's wait the coordinator chose, ms (latched)
  NS/pnav/mode               std_msgs/String   power_saving | performance (latched, as every /pnav topic)
  NS/pnav/reason             std_msgs/String   why the coordinator chose it
  NS/pnav/cpu_mhz, gpu_mhz   std_msgs/Float32  the clocks the coordinator chose
  NS/pnav/velocity_cap       std_msgs/Float32  m/s (inf: no cap)
  NS/pnav/predicted_power    std_msgs/Float32  W, P_ES at the chosen clocks
  NS/pnav/ttc_window         std_msgs/Float32  s, the worst TTC over the dynamic window (the coordinator's
                             t_c), with each scan's monitors (not latched)
  NS/pnav/max_particles, amcl_beams, controller_frequency  std_msgs/Int32  the navigation settings chosen
  /pdms/bus/<rail>           sensor_msgs/BatteryState  each input rail of the board (V, A negative when
                             drawing, location = the rail), as in the agent's bags
  /diagnostics               diagnostic_msgs/DiagnosticArray  one status per rail ("pnav: rail <name>":
                             current_ma, voltage_mv, power_w, energy_wh; STALE when the board's data is
                             stale), "pnav: coordinator" (every field of the decision), "pnav: parameters"
                             (each Nav2 parameter: wanted, the node's last answer)
The monitors are reliable, volatile, keep last 10 (rmw's default profile), one sample per scan.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from pnav.geometry import Pose2D, Twist
from pnav.ros.ros2 import convert, msgs
from pnav.ros.ros2.dds import DEFAULT, Participant, QosProfile, Writer, topic_name

if TYPE_CHECKING:
    from pnav.agent.planner.grid import OccupancyMap
    from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
    from pnav.jetson.power import JetsonPower
    from pnav.power.meter import BoardSample, PowerSnapshot
    from pnav.recording.records import DecisionRecord, FaultRecord, MonitorRecord

DIAGNOSTICS_TOPIC = "/diagnostics"
BUS_TOPIC_PREFIX = "/pdms/bus"
HARDWARE_ID = "pdms"
# name -> (type, latched): the paper's parameters at the root, the decisions under pnav/.
TOPICS: dict[str, tuple[type[Any], bool]] = {
    "fov_overlap": (msgs.Float32, False),
    "amcl_confidence": (msgs.Float32, False),
    "time_to_collision": (msgs.Float32, False),
    "dwa_status": (msgs.String, True),
    "yolo_wait": (msgs.Int32, True),
    "pnav/mode": (msgs.String, True),
    "pnav/reason": (msgs.String, True),
    "pnav/cpu_mhz": (msgs.Float32, True),
    "pnav/gpu_mhz": (msgs.Float32, True),
    "pnav/velocity_cap": (msgs.Float32, True),
    "pnav/predicted_power": (msgs.Float32, True),
    "pnav/ttc_window": (msgs.Float32, False),
    "pnav/max_particles": (msgs.Int32, True),
    "pnav/amcl_beams": (msgs.Int32, True),
    "pnav/controller_frequency": (msgs.Int32, True),
}
# A latched topic of ROS 1 is a transient-local writer in ROS 2: a late subscriber gets the last value.
LATCHED = QosProfile("latched (transient local)", reliable=True, depth=1, transient_local=True)


def _float(value: float | None) -> float:
    return math.nan if value is None else float(value)


class Ros2Outputs:
    """Publishes what the agent records (module docstring). Methods of the recording sink the bus has no
    topic for do nothing."""

    def __init__(
        self, participant: Participant, namespace: str = "", ros_time: Callable[[], float] = time.time
    ) -> None:
        self.participant = participant
        self.namespace = namespace.rstrip("/")
        self.ros_time = ros_time
        self._writers: dict[str, Writer[Any]] = {}
        self.published = 0
        self.closed = False
        self._last: dict[str, Any] = {}
        # Made now, so that subscribers have found them by the first sample.
        for name, (message_type, latched) in TOPICS.items():
            self._writer(self.topic(name), message_type, latched)
        self._writer(DIAGNOSTICS_TOPIC, msgs.DiagnosticArray)

    def _writer(self, topic: str, message_type: type[Any], latched: bool = False) -> Writer[Any]:
        writer = self._writers.get(topic)
        if writer is None:
            writer = self.participant.writer(topic_name(topic), message_type, LATCHED if latched else DEFAULT)
            self._writers[topic] = writer
        return writer

    def _publish(self, topic: str, message: Any) -> None:
        if self.closed:  # the recording closed its sinks before the inputs closed the bus
            return
        self._writer(topic, type(message)).write(message)
        self.published += 1

    def _stamp(self, stamp_ns: int) -> float:
        return stamp_ns / 1e9 if stamp_ns > 0 else self.ros_time()

    def topic(self, name: str) -> str:
        return f"{self.namespace}/{name}"  # "" + "/fov_overlap": at the root

    # ------------------------------------------------------------------------- the agent's outputs

    def monitors(self, stamp_ns: int, header_ns: int, record: MonitorRecord) -> None:
        self._publish(self.topic("fov_overlap"), msgs.Float32(_float(record.fov_overlap)))
        self._publish(self.topic("amcl_confidence"), msgs.Float32(_float(record.confidence_ratio)))
        self._publish(self.topic("time_to_collision"), msgs.Float32(record.ttc_s))
        self._publish(self.topic("pnav/ttc_window"), msgs.Float32(record.ttc_window_s))
        if record.plan_status != self._last.get("dwa_status"):
            self._last["dwa_status"] = record.plan_status
            self._publish(self.topic("dwa_status"), msgs.String(record.plan_status))

    def decision(self, stamp_ns: int, header_ns: int, record: DecisionRecord) -> None:
        values: dict[str, Any] = {
            "yolo_wait": msgs.Int32(record.yolo_wait_ms),
            "pnav/mode": msgs.String(record.mode),
            "pnav/reason": msgs.String(record.reason),
            "pnav/cpu_mhz": msgs.Float32(record.cpu_mhz),
            "pnav/gpu_mhz": msgs.Float32(record.gpu_mhz),
            "pnav/velocity_cap": msgs.Float32(record.velocity_cap_mps),
            "pnav/predicted_power": msgs.Float32(record.predicted_power_w),
            "pnav/max_particles": msgs.Int32(record.max_particles),
            "pnav/amcl_beams": msgs.Int32(record.amcl_beams),
            "pnav/controller_frequency": msgs.Int32(record.controller_frequency_hz),
        }
        for name, message in values.items():  # latched: sent when it changes
            if self._last.get(name) != message:
                self._last[name] = message
                self._publish(self.topic(name), message)
        status = msgs.DiagnosticStatus(
            level=msgs.DiagnosticStatus.OK if record.constraint_met else msgs.DiagnosticStatus.WARN,
            name="pnav: coordinator",
            message=f"{record.mode}: {record.reason}",
            hardware_id="jetson",
            values=[msgs.KeyValue(key, _text(value)) for key, value in asdict(record).items()],
        )
        self._diagnostics(self._stamp(header_ns), [status])

    def parameters(self, stamp_s: float, statuses: Sequence[Any]) -> None:
        """The Nav2 parameters the agent sets: wanted, confirmed and the last outcome of each."""
        values = []
        pending = 0
        for status in statuses:
            report = status.last_report
            node = report.node if report is not None else ""
            outcome = report.line() if report is not None else "not sent yet"
            values.append(
                msgs.KeyValue(f"{node} {status.name}".strip(), f"wanted {status.wanted!r}; {outcome}")
            )
            pending += not status.done
        level = msgs.DiagnosticStatus.OK if pending == 0 else msgs.DiagnosticStatus.WARN
        message = "all confirmed" if pending == 0 else f"{pending} not confirmed"
        status_message = msgs.DiagnosticStatus(level, "pnav: parameters", message, "jetson", values)
        self._diagnostics(stamp_s, [status_message])

    # ------------------------------------------------------------------------------ the board

    def power(self, stamp_ns: int, sample: BoardSample, snapshot: PowerSnapshot) -> None:
        stamp = self._stamp(stamp_ns)
        head = convert.header(stamp, HARDWARE_ID)
        statuses = []
        for name, reading in snapshot.rails.items():
            if name in snapshot.total_rails:
                self._publish(
                    f"{BUS_TOPIC_PREFIX}/{name}",
                    msgs.BatteryState(
                        header=head,
                        voltage=_float(None if reading.voltage_mv is None else reading.voltage_mv / 1000.0),
                        temperature=math.nan,
                        current=_float(None if reading.current_ma is None else -reading.current_ma / 1000.0),
                        charge=math.nan,
                        capacity=math.nan,
                        design_capacity=math.nan,
                        percentage=math.nan,
                        power_supply_status=msgs.BatteryState.POWER_SUPPLY_STATUS_DISCHARGING,
                        power_supply_health=msgs.BatteryState.POWER_SUPPLY_HEALTH_UNKNOWN,
                        power_supply_technology=msgs.BatteryState.POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
                        present=True,
                        location=name,
                    ),
                )
            flags = reading.flags
            statuses.append(
                msgs.DiagnosticStatus(
                    level=msgs.DiagnosticStatus.STALE if reading.stale else msgs.DiagnosticStatus.OK,
                    name=f"pnav: rail {name}",
                    message=", ".join(flags) if flags else "ok",
                    hardware_id=HARDWARE_ID,
                    values=[
                        msgs.KeyValue("current_ma", _text(reading.current_ma)),
                        msgs.KeyValue("voltage_mv", _text(reading.voltage_mv)),
                        msgs.KeyValue("voltage_source", reading.voltage_source),
                        msgs.KeyValue("power_w", _text(reading.power_w)),
                        msgs.KeyValue("energy_wh", _text(reading.energy_wh)),
                    ],
                )
            )
        self._diagnostics(stamp, statuses)

    def _diagnostics(self, stamp_s: float, statuses: list[msgs.DiagnosticStatus]) -> None:
        if statuses:
            head = convert.header(stamp_s, "")
            self._publish(DIAGNOSTICS_TOPIC, msgs.DiagnosticArray(header=head, status=statuses))

    # ----------------------------------------------------------- what the bus has no topic for

    def relays(self, stamp_ns: int, relay_state: int) -> None:
        pass

    def fault(self, stamp_ns: int, fault: FaultRecord) -> None:
        pass

    def link_stats(self, stamp_ns: int, counters: Mapping[str, int]) -> None:
        pass

    def jetson(self, stamp_ns: int, power: JetsonPower) -> None:
        pass

    def jetson_clocks(
        self,
        stamp_ns: int,
        cpu_core_mhz: Sequence[float | None],
        cpu_load: Sequence[float | None],
        gpu_mhz: float,
        gpu_load: float,
    ) -> None:
        pass

    def command(self, stamp_ns: int, twist: Twist) -> None:
        pass

    def drive_feedback(
        self, stamp_ns: int, wheels: Sequence[str], motor_rpm: Sequence[float], current_a: Sequence[float],
        twist: Twist,
    ) -> None:  # fmt: skip
        pass

    def scan(self, stamp_ns: int, header_ns: int, scan: LaserScan) -> None:
        pass

    def odometry(self, stamp_ns: int, header_ns: int, odometry: Odometry) -> None:
        pass

    def particles(self, stamp_ns: int, header_ns: int, cloud: ParticleCloud) -> None:
        pass

    def plan(self, stamp_ns: int, header_ns: int, plan: Plan) -> None:
        pass

    def occupancy_map(self, stamp_ns: int, header_ns: int, grid: OccupancyMap) -> None:
        pass

    def goals(self, stamp_ns: int, waypoints: Sequence[Pose2D], loop: bool) -> None:
        pass

    def detections(self, stamp_ns: int, header_ns: int, people: Sequence[tuple[float, float, float]]) -> None:
        pass

    def event(self, stamp_ns: int, kind: str, text: str) -> None:
        pass

    def checkpoint(self) -> None:
        pass

    def close(self) -> None:
        """Safe to call twice (the agent's recording and the inputs both close it)."""
        self.closed = True
        for writer in self._writers.values():
            writer.close()
        self._writers.clear()


def _text(value: object) -> str:
    if value is None:
        return "nan"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
