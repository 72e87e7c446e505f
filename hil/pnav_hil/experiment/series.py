"""What one case's run gives the tables: the host's measurements (read from the agent's bag) and the rig's
ground truth (what the simulator knows and the agent never sees).

From the agent's bag (what the host measured, as the agent recorded it):
  /pdms/power      the board's telemetry (firmware in simavr): the motor rail
  /jetson/power    the Jetson's rails, tegrastats lines of the virtual Jetson parsed by the host's parser
  /jetson/clocks   the clocks those lines report
  /cmd_vel, /drives/feedback   the commands and the drives' feedback (the motor power model's inputs)
  the agent's monitors and decisions (TTC at each scan, mode, clocks asked for), and /pdms/link (the link's
  counters: gaps counted, not filled)
The power, clock and command series go into pnav.agent.training's Recording, so that the prediction
accuracy takes its control cycles as `pnav train` does (training.motor_samples).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pnav.agent.training import CLOCKS_TOLERANCE_S, Recording
from pnav.agent.types import FloatArray
from pnav.errors import PnavError
from pnav.recording.bag import LINK_FIELDS

EMPTY = np.zeros(0)


@dataclass(frozen=True)
class Series:
    """Values at times (s, the run's time line); NaN or inf where the value says so (an infinite TTC)."""

    t_s: FloatArray = field(default_factory=lambda: EMPTY)
    values: FloatArray = field(default_factory=lambda: EMPTY)

    def __post_init__(self) -> None:
        if self.t_s.shape != self.values.shape:
            raise ValueError(f"series of {self.t_s.shape} times and {self.values.shape} values")

    def __len__(self) -> int:
        return len(self.t_s)

    def within(self, start_s: float, end_s: float) -> Series:
        keep = (self.t_s >= start_s) & (self.t_s <= end_s)
        return Series(self.t_s[keep], self.values[keep])

    @classmethod
    def of(cls, pairs: list[tuple[float, float]]) -> Series:
        if not pairs:
            return cls()
        array = np.asarray(pairs, dtype=np.float64)
        return cls(array[:, 0].copy(), array[:, 1].copy())


@dataclass(frozen=True)
class Measured:
    """The host's measurements of one run, from the agent's bag."""

    bag: str
    recording: Recording
    ttc_s: Series  # the agent's TTC at each scan (inf: nothing within its horizon)
    power_saving: Series  # 1 while the coordinator is in power-saving mode, 0 in performance
    link_counters: Mapping[str, int]  # the last /pdms/link message (totals since the agent started)
    topic_counts: Mapping[str, int]
    events: tuple[tuple[float, str, str], ...] = ()  # (t_s, kind, text) of /pnav/events
    velocity_cap_mps: Series = field(default_factory=Series)  # the coordinator's cap (inf: none)
    scans: Series = field(default_factory=Series)  # per /scan: when it reached the agent -> its stamp

    def end_to_end_ms(self) -> Series:
        """Per scan, from the LiDAR's stamp to the first velocity command the agent sent after the scan
        reached it (the command its planner computed with that scan), in ms, at the scan's arrival."""
        commands = self.recording.command_s
        if not len(self.scans) or not len(commands):
            return Series()
        index = np.searchsorted(commands, self.scans.t_s, side="left")
        keep = index < len(commands)
        arrival, stamp = self.scans.t_s[keep], self.scans.values[keep]
        return Series(arrival, 1000.0 * (commands[index[keep]] - stamp))

    @property
    def motor_w(self) -> Series:
        return Series(self.recording.power_s, self.recording.motor_w)

    def jetson_rail_w(self, rail: str) -> Series:
        values = self.recording.jetson_rails_w.get(rail)
        if values is None:
            return Series()
        return Series(self.recording.jetson_s, values)

    @property
    def cpu_mhz(self) -> Series:
        return Series(self.recording.jetson_s, self.recording.cpu_mhz)

    @property
    def gpu_mhz(self) -> Series:
        return Series(self.recording.jetson_s, self.recording.gpu_mhz)


@dataclass(frozen=True)
class Loop:
    """One loop of the waypoints: started at start_s, finished at finish_s (None: not finished)."""

    start_s: float
    finish_s: float | None

    @property
    def duration_s(self) -> float | None:
        return None if self.finish_s is None else self.finish_s - self.start_s


@dataclass(frozen=True)
class GroundTruth:
    """What the rig knows of one run: per scan the true pose and the localization's estimate, the loops,
    the task latencies the virtual Jetson produced (ms, per task name of paper.TASKS), the true TTC and the
    faults it injected."""

    scan_s: FloatArray
    true_pose: FloatArray  # (n, 3) x, y, yaw
    estimate: FloatArray  # (n, 3)
    loops: tuple[Loop, ...]
    latency_ms: Mapping[str, FloatArray]
    true_ttc: Series = field(default_factory=Series)
    faults: tuple[str, ...] = ()
    end_s: float = math.nan


# The topics the tables read (pnav agent's recording, pnav.recording.bag).
POWER_TOPIC = "/pdms/power"
JETSON_TOPIC = "/jetson/power"
CLOCKS_TOPIC = "/jetson/clocks"
COMMAND_TOPIC = "/cmd_vel"
FEEDBACK_TOPIC = "/drives/feedback"
MONITORS_TOPIC = "/pnav/monitors"
DECISION_TOPIC = "/pnav/decision"
EVENTS_TOPIC = "/pnav/events"
LINK_TOPIC = "/pdms/link"
SCAN_TOPIC = "/scan"
READ_TOPICS = (
    POWER_TOPIC,
    JETSON_TOPIC,
    CLOCKS_TOPIC,
    COMMAND_TOPIC,
    FEEDBACK_TOPIC,
    MONITORS_TOPIC,
    DECISION_TOPIC,
    EVENTS_TOPIC,
    LINK_TOPIC,
    SCAN_TOPIC,
)


def read_measured(bag: str | Path, motor_rail: str) -> Measured:
    """The host's measurements of one run, in one pass over the bag; PnavError naming the bag when it
    cannot be read. A topic the run did not record (an agent that never drove, a fault that stopped the
    board) leaves its series empty: the tables say "n/a" for it, they do not fail."""
    from rosbags.highlevel import AnyReader

    path = Path(bag)
    if not path.exists():
        raise PnavError(f"bag {path} does not exist", "run the case again (the rig writes it)")
    series: dict[str, list[Any]] = {topic: [] for topic in READ_TOPICS}
    link: dict[str, int] = {}
    counts: dict[str, int] = {}
    reader = AnyReader([path])
    try:
        reader.open()
        counts = {connection.topic: int(connection.msgcount) for connection in reader.connections}
        wanted = [c for c in reader.connections if c.topic in READ_TOPICS]
        # An empty list of connections would read every topic.
        for connection, stamp_ns, raw in reader.messages(connections=wanted) if wanted else ():
            message: Any = reader.deserialize(raw, connection.msgtype)
            stamp_s, topic = stamp_ns / 1e9, connection.topic
            if topic == LINK_TOPIC:
                link = {name: int(getattr(message, name)) for name in LINK_FIELDS}
            else:
                value = _value(topic, message, motor_rail)
                if value is not None:
                    series[topic].append((stamp_s, value))
    except PnavError:
        raise
    except Exception as error:  # rosbags raises its own types for every kind of damage
        raise PnavError(
            f"bag {path} cannot be read ({type(error).__name__}: {error})", "run the case again"
        ) from error
    finally:
        reader.close()
    ttc = [(t, value) for t, value in series[MONITORS_TOPIC] if not math.isnan(value)]
    decisions = series[DECISION_TOPIC]
    return Measured(
        bag=str(path),
        recording=_recording(path.name, series),
        ttc_s=Series.of(ttc),
        power_saving=Series.of([(t, 1.0 if mode == "power_saving" else 0.0) for t, (mode, _) in decisions]),
        link_counters=link,
        topic_counts=counts,
        events=tuple((t, kind, text) for t, (kind, text) in series[EVENTS_TOPIC]),
        velocity_cap_mps=Series.of([(t, cap) for t, (_, cap) in decisions]),
        scans=Series.of(series[SCAN_TOPIC]),
    )


def _twist(twist: Any) -> tuple[float, float, float]:
    return (float(twist.linear.x), float(twist.linear.y), float(twist.angular.z))


def _value(topic: str, message: Any, motor_rail: str) -> Any:
    """What the tables keep of one message (None: nothing, e.g. a stale reading)."""
    if topic == POWER_TOPIC:
        for rail in message.rails:
            if rail.rail == motor_rail and math.isfinite(rail.power_w) and not rail.stale:
                return float(rail.power_w)
        return None
    if topic == JETSON_TOPIC:
        if message.stale:  # the source stopped: its last reading repeated, not a measurement
            return None
        return {
            str(name): float(mw) / 1000.0 for name, mw in zip(message.rails, message.power_mw, strict=True)
        }
    if topic == CLOCKS_TOPIC:
        cores = [float(mhz) for mhz in message.cpu_mhz if math.isfinite(mhz)]
        return (max(cores) if cores else math.nan, float(message.gpu_mhz))
    if topic in (COMMAND_TOPIC, FEEDBACK_TOPIC):
        return _twist(message.twist)
    if topic == MONITORS_TOPIC:
        return float(message.ttc_s)  # NaN: no TTC yet; inf: nothing within the horizon
    if topic == DECISION_TOPIC:
        return (str(message.mode), float(message.velocity_cap_mps))
    if topic == EVENTS_TOPIC:
        return (str(message.kind), str(message.text))
    header = message.header.stamp  # SCAN_TOPIC: when the LiDAR took it
    return int(header.sec) + int(header.nanosec) / 1e9


def _array(rows: list[Any], width: int) -> FloatArray:
    return np.asarray(rows, dtype=np.float64).reshape(-1, width)


def _recording(name: str, series: dict[str, list[Any]]) -> Recording:
    """The power, clock and command series as pnav.agent.training's Recording (so that its motor_samples
    gives the control cycles of the prediction accuracy), each possibly empty."""
    commands = _array([(t, *twist) for t, twist in series[COMMAND_TOPIC]], 4)
    feedback = _array([(t, *twist) for t, twist in series[FEEDBACK_TOPIC]], 4)
    power = _array(series[POWER_TOPIC], 2)
    clocks = _array([(t, *pair) for t, pair in series[CLOCKS_TOPIC]], 3)
    jetson = series[JETSON_TOPIC]
    rail_names = sorted({rail for _, rails in jetson for rail in rails})
    jetson_s = np.asarray([t for t, _ in jetson], dtype=np.float64)
    # The newest clocks at each Jetson reading (NaN before the first clocks).
    index = np.searchsorted(clocks[:, 0], jetson_s + CLOCKS_TOLERANCE_S, side="right") - 1
    safe = np.maximum(index, 0)
    cpu = np.where(index >= 0, clocks[safe, 1], math.nan) if len(clocks) else np.full(len(jetson_s), math.nan)
    gpu = np.where(index >= 0, clocks[safe, 2], math.nan) if len(clocks) else np.full(len(jetson_s), math.nan)
    times = [array[:, 0] for array in (commands, feedback, power, clocks) if len(array)] + [jetson_s]
    stamps = np.concatenate(times) if times else np.zeros(0)
    return Recording(
        name=name,
        command_s=commands[:, 0],
        commands=commands[:, 1:4],
        feedback_s=feedback[:, 0],
        feedback=feedback[:, 1:4],
        power_s=power[:, 0],
        motor_w=power[:, 1],
        jetson_s=jetson_s,
        jetson_rails_w={
            rail: np.asarray([rails.get(rail, math.nan) for _, rails in jetson], dtype=np.float64)
            for rail in rail_names
        },
        cpu_mhz=cpu,
        gpu_mhz=gpu,
        start_s=float(stamps.min()) if len(stamps) else math.nan,
        end_s=float(stamps.max()) if len(stamps) else math.nan,
    )
