"""The agent's monitors and decisions on a ROS 1 graph, where the paper's nodes had them.

The paper's parameters (amcl_confidence, fov_overlap, dwa_status, yolo_wait, time_to_collision) go out as
topics at the root (std_msgs: Float32, String "PLANNING"/"RUNNING", Int32 ms), each published as the agent
computes it, and onto the parameter server under the node's name (/pnav/fov_overlap, ...), at most once
per `param_period_s` of the agent's time for the numbers and at every change for yolo_wait and dwa_status
(what a detector and the planner monitor's readers poll). The agent's other decisions (mode, clocks,
particles, controller frequency, velocity cap, predicted power, reason) go on /pnav/<name>, latched, so
`rostopic echo` shows the current one at once.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

from pnav.errors import PnavError
from pnav.ros.ros1.convert import message_class
from pnav.ros.ros1.names import PAPER_TOPICS, PNAV_TOPICS, Ros1Options
from pnav.ros.ros1.node import Ros1Node

QUEUE_SIZE = 10
DISCRETE_PARAMETERS = frozenset({"yolo_wait", "dwa_status"})


class Ros1Outputs:
    """Publishers of the agent's monitors and decisions (created by open())."""

    def __init__(self, options: Ros1Options, node: Ros1Node) -> None:
        self.options = options
        self.node = node
        self._publishers: dict[str, tuple[Any, Any]] = {}  # name -> (publisher, message class)
        self._param_written_s: dict[str, float] = {}
        self._param_values: dict[str, Any] = {}
        self.published = 0

    def open(self) -> None:
        rospy = self.node.rospy
        for table, topic_of in (
            (PAPER_TOPICS, self.options.paper_topic),
            (PNAV_TOPICS, self.options.pnav_topic),
        ):
            for name, (ros_type, latched) in table.items():
                cls = message_class(ros_type)
                publisher = rospy.Publisher(topic_of(name), cls, queue_size=QUEUE_SIZE, latch=latched)
                self._publishers[name] = (publisher, cls)

    def topic(self, name: str) -> str:
        return self.options.paper_topic(name) if name in PAPER_TOPICS else self.options.pnav_topic(name)

    def publish(self, name: str, value: float | int | str, stamp_s: float) -> None:
        """One value on its topic (and, for the paper's parameters, on the parameter server)."""
        if name not in self._publishers:
            raise PnavError(
                f"pnav publishes no ROS 1 topic {name!r}", f"use one of {', '.join(self._publishers)}"
            )
        publisher, cls = self._publishers[name]
        if cls._type == "std_msgs/String":
            data: Any = str(value)
        elif cls._type == "std_msgs/Int32":
            data = int(value)
        else:
            data = float(value)
        publisher.publish(cls(data))
        self.published += 1
        if name in PAPER_TOPICS:
            self._parameter(name, data, stamp_s)

    def _parameter(self, name: str, value: Any, stamp_s: float) -> None:
        last_s = self._param_written_s.get(name)
        due = last_s is None or stamp_s - last_s >= self.options.param_period_s or stamp_s < last_s
        changed = self._param_values.get(name) != value
        if due or (changed and name in DISCRETE_PARAMETERS):
            self._param_written_s[name] = stamp_s
            self._param_values[name] = value
            self.node.set_param(self.options.parameter(name), value)

    def publish_many(self, values: Mapping[str, float | int | str | None], stamp_s: float) -> None:
        """Each value that is not None (a monitor without an answer yet publishes nothing)."""
        for name, value in values.items():
            if value is None or (isinstance(value, float) and math.isnan(value)):
                continue
            self.publish(name, value, stamp_s)

    def publish_decision(self, decision: Any, stamp_s: float | None = None) -> None:
        """A coordinator Decision (or the agent's DecisionRecord of it): its mode, clocks and parameters."""
        self.publish_many(
            {
                "mode": getattr(decision.mode, "value", str(decision.mode)),
                "cpu_mhz": decision.cpu_mhz,
                "gpu_mhz": decision.gpu_mhz,
                "yolo_wait": decision.yolo_wait_ms,
                "max_particles": decision.max_particles,
                "amcl_beams": decision.amcl_beams,
                "controller_frequency": decision.controller_frequency_hz,
                "velocity_cap": decision.velocity_cap_mps,
                "predicted_power": decision.predicted_power_w,
                "reason": decision.reason,
            },
            decision.stamp_s if stamp_s is None else stamp_s,
        )

    def publish_monitors(self, record: Any, stamp_s: float) -> None:
        """The agent's monitors at one scan (its MonitorRecord): the paper's parameters and the TTC window."""
        self.publish_many(
            {
                "amcl_confidence": record.confidence_ratio,
                "fov_overlap": record.fov_overlap,
                "dwa_status": record.plan_status,
                "time_to_collision": record.ttc_s,
                "ttc_window": record.ttc_window_s,
            },
            stamp_s,
        )

    def close(self) -> None:
        for publisher, _ in self._publishers.values():
            publisher.unregister()
        self._publishers.clear()


class HasOutputs(Protocol):
    outputs: Ros1Outputs | None


class Ros1Sink:
    """The ROS 1 graph as one more sink of the agent's records (beside the bag and the rrd): monitors,
    decisions and the board's total power go out as topics; every other record is not the graph's.

    It publishes through the outputs of `owner` (the ros1 inputs) once they are open: the agent opens its
    recording before its inputs, and records before that have no graph to go to."""

    def __init__(self, owner: HasOutputs) -> None:
        self.owner = owner

    def monitors(self, stamp_ns: int, header_ns: int, record: Any) -> None:
        if self.owner.outputs is not None:
            self.owner.outputs.publish_monitors(record, header_ns * 1e-9)

    def decision(self, stamp_ns: int, header_ns: int, record: Any) -> None:
        if self.owner.outputs is not None:
            self.owner.outputs.publish_decision(record, header_ns * 1e-9)

    def power(self, stamp_ns: int, sample: Any, snapshot: Any) -> None:
        total_w = getattr(snapshot, "total_power_w", None)
        if self.owner.outputs is not None and total_w is not None and not getattr(snapshot, "stale", False):
            self.owner.outputs.publish("board_power", float(total_w), stamp_ns * 1e-9)

    def _not_published(self, *args: Any, **kwargs: Any) -> None:
        """Records the graph has from their own publishers (inputs) or that are the recording's own."""

    relays = fault = link_stats = jetson = jetson_clocks = command = drive_feedback = _not_published
    scan = odometry = particles = plan = occupancy_map = goals = detections = _not_published
    event = checkpoint = _not_published

    def close(self) -> None:
        """The outputs close with the inputs that own them."""
