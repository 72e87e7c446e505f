"""`ros1`: the agent's RobotInputs from a ROS 1 navigation stack (amcl, move_base, the detector).

Each role (names.INPUT_ROLES) is subscribed as raw bytes (rospy.AnyMsg), so the publisher's type is known
from its connection header before decoding: a topic of another type is an error naming the topic and both
types (raised by the next poll()), and its messages are never decoded as something they are not.

Stamps. A message's stamp is its header stamp moved onto the agent's clock (the age the header gives,
subtracted from the time it arrived), or its arrival time when it has no header (a bare Twist) or an unset
one. A header stamp ahead of ROS time by more than FUTURE_TOLERANCE_S (a publisher whose clock runs ahead)
is stamped when it arrived and reported (it does not move the topic's order on: the next message with a
true stamp is not out of order); a header stamp older than the last one of its topic is a message out of
order: it is dropped and reported. poll() returns everything new, sorted by stamp.

The stack's parameters (apply) go through dynamic_reconfigure clients that never block the agent
(reconfigure.py); yolo_wait goes out on /yolo_wait and /pnav/yolo_wait (outputs.py).
"""

from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pnav.agent.inputs import (
    CameraFrame,
    Detections,
    Goals,
    InputEvent,
    MapUpdate,
    NavigationSettings,
    RobotInputs,
)
from pnav.clock import Clock, MonotonicClock
from pnav.errors import PnavError
from pnav.geometry import Pose2D
from pnav.ros.ros1.convert import (
    BAG_ROLES,
    decode,
    header_stamp_s,
    occupancy_map_of,
    particle_cloud_of_raw,
    pose_array_of_raw,
    pose_of,
    to_typed,
)
from pnav.ros.ros1.names import HEADERLESS_TYPES, INPUT_ROLES, RECONFIGURE_KNOBS, Ros1Options
from pnav.ros.ros1.node import Ros1Node
from pnav.ros.ros1.outputs import Ros1Outputs, Ros1Sink
from pnav.ros.ros1.reconfigure import ReconfigureClient

FUTURE_TOLERANCE_S = 0.05
QUEUE_PER_ROLE = 200  # a stalled agent loses the oldest messages of a role, never the newest


@dataclass
class RoleCounters:
    """What happened on one role's topic (for the status line and the tests)."""

    received: int = 0
    out_of_order: int = 0
    future_stamps: int = 0
    wrong_type: int = 0
    undecodable: int = 0
    dropped: int = 0


class Ros1Inputs(RobotInputs):
    """The robot's navigation side over ROS 1 (open, poll, apply, close), and the agent's outputs."""

    name = "ros1"

    def __init__(self, options: Ros1Options | None = None, clock: Clock | None = None) -> None:
        self.options = options or Ros1Options()
        self.clock = clock or MonotonicClock()
        self.node: Ros1Node | None = None
        self.outputs: Ros1Outputs | None = None
        self.clients: dict[str, ReconfigureClient] = {}
        self.counters = {role: RoleCounters() for role in INPUT_ROLES}
        self._lock = threading.Lock()
        self._queues: dict[str, deque[tuple[float, int, InputEvent]]] = {}
        self._last_header_s: dict[str, float] = {}
        self._errors: list[PnavError] = []
        self._warned: set[tuple[str, str]] = set()
        self._sequence = 0
        self._subscribers: list[Any] = []

    @classmethod
    def from_spec(cls, options: str, clock: Clock | None = None) -> Ros1Inputs:
        """From the OPTIONS of `ros1:OPTIONS`."""
        return cls(Ros1Options.parse(options), clock)

    def converters(self) -> dict[str, Callable[[str, bytes, float], InputEvent]]:
        """The roles this source turns into events, each with its conversion (ROS type, raw bytes, stamp)."""

        def decoded(role: str) -> Callable[[str, bytes, float], InputEvent]:
            return lambda ros_type, raw, stamp_s: to_typed(role, ros_type, decode(ros_type, raw), stamp_s)

        def people(raw: bytes, stamp_s: float) -> Detections:
            x_m, y_m, _ = pose_array_of_raw(raw)
            radius_m = self.options.person_radius_m
            return Detections(
                stamp_s, tuple((float(x), float(y), radius_m) for x, y in zip(x_m, y_m, strict=True))
            )

        def waypoints(raw: bytes, stamp_s: float) -> Goals:
            x_m, y_m, yaw_rad = pose_array_of_raw(raw)
            poses = tuple(
                Pose2D(float(x), float(y), float(t)) for x, y, t in zip(x_m, y_m, yaw_rad, strict=True)
            )
            return Goals(stamp_s, poses, loop=self.options.loop_waypoints)

        table = {role: decoded(role) for role in BAG_ROLES}
        table["particles"] = lambda _ros_type, raw, stamp_s: particle_cloud_of_raw(raw, stamp_s)
        table["map"] = lambda ros_type, raw, stamp_s: MapUpdate(
            stamp_s, occupancy_map_of(decode(ros_type, raw))
        )
        table["goal"] = lambda ros_type, raw, stamp_s: Goals(stamp_s, (pose_of(decode(ros_type, raw).pose),))
        table["waypoints"] = lambda _ros_type, raw, stamp_s: waypoints(raw, stamp_s)
        table["camera"] = lambda _ros_type, _raw, stamp_s: CameraFrame(stamp_s)
        table["people"] = lambda _ros_type, raw, stamp_s: people(raw, stamp_s)
        return table

    def open(self) -> None:
        node = Ros1Node.get(self.options.node_name, master_wait_s=self.options.master_wait_s)
        self.node = node
        rospy = node.rospy
        for role, convert in self.converters().items():
            topic = self.options.topics.get(role, "")
            if not topic:
                continue
            self._queues[role] = deque(maxlen=QUEUE_PER_ROLE)
            callback = self._callback(role, topic, convert)
            self._subscribers.append(
                rospy.Subscriber(topic, rospy.AnyMsg, callback, queue_size=QUEUE_PER_ROLE)
            )
        self.outputs = Ros1Outputs(self.options, node)
        self.outputs.open()
        for server, name in self.options.servers.items():
            if name:
                self.clients[server] = ReconfigureClient(
                    name, timeout_s=self.options.param_timeout_s, retry_period_s=self.options.retry_period_s
                )
        node.on_master_return(self._master_returned)

    def _master_returned(self) -> None:
        for client in self.clients.values():
            client.resend()

    def _warn_once(self, role: str, kind: str, message: str) -> None:
        if (role, kind) not in self._warned:
            self._warned.add((role, kind))
            print(f"pnav: {message}", file=sys.stderr)

    def _callback(
        self, role: str, topic: str, convert: Callable[[str, bytes, float], InputEvent]
    ) -> Callable[[Any], None]:
        accepted = INPUT_ROLES[role][1]
        counters = self.counters[role]
        rospy = self.node.rospy if self.node else None

        def on_message(message: Any) -> None:
            connection = getattr(message, "_connection_header", None) or {}
            ros_type = connection.get("type", "")
            publisher = connection.get("callerid", "?")
            arrived_s = self.clock.now_s()
            ros_now_s = rospy.get_time() if rospy else 0.0
            with self._lock:
                counters.received += 1
                if ros_type not in accepted:
                    counters.wrong_type += 1
                    key = (role, f"type:{publisher}:{ros_type}")
                    if key not in self._warned:
                        self._warned.add(key)
                        self._errors.append(
                            PnavError(
                                f"topic {topic} carries {ros_type or 'an unknown type'} (from {publisher}), "
                                f"pnav reads {' or '.join(accepted)} there",
                                f"publish {accepted[0]} on {topic}, or name the right topic with "
                                f"--inputs ros1:{role}=TOPIC",
                            )
                        )
                    return
                stamp_s = arrived_s
                if ros_type not in HEADERLESS_TYPES:
                    try:
                        header_s = header_stamp_s(message._buff)
                    except PnavError:
                        header_s = None
                        counters.undecodable += 1
                        return
                    if header_s is not None and header_s - ros_now_s > FUTURE_TOLERANCE_S:
                        counters.future_stamps += 1
                        self._warn_once(
                            role,
                            "future",
                            f"{topic} from {publisher} is stamped {header_s - ros_now_s:.3f} s in the future "
                            "(its clock runs ahead); taking such messages as received now; sync the clocks",
                        )
                    elif header_s is not None:
                        last_s = self._last_header_s.get(role)
                        if last_s is not None and header_s < last_s:
                            counters.out_of_order += 1
                            self._warn_once(
                                role,
                                "order",
                                f"{topic} from {publisher}: a message stamped {last_s - header_s:.3f} s "
                                "before the one already taken; dropping messages out of order",
                            )
                            return
                        self._last_header_s[role] = header_s
                        stamp_s = arrived_s - max(0.0, ros_now_s - header_s)
            try:
                event = convert(ros_type, message._buff, stamp_s)
            except Exception as error:  # a malformed message loses itself, never the stream
                with self._lock:
                    counters.undecodable += 1
                self._warn_once(
                    role, "decode", f"{topic}: a {ros_type} that cannot be read ({error}); dropped"
                )
                return
            with self._lock:
                queue = self._queues[role]
                if len(queue) == queue.maxlen:
                    counters.dropped += 1
                self._sequence += 1
                queue.append((stamp_s, self._sequence, event))

        return on_message

    def poll(self, now_s: float) -> list[InputEvent]:
        """Everything new since the last poll, in stamp order; raises the first wrong-type error once."""
        with self._lock:
            if self._errors:
                raise self._errors.pop(0)
            items = [item for queue in self._queues.values() for item in queue]
            for queue in self._queues.values():
                queue.clear()
        items.sort(key=lambda item: (item[0], item[1]))
        return [event for _, _, event in items]

    @property
    def sink(self) -> Ros1Sink:
        """The agent's records to the graph (monitors, decisions, board power): one more recording sink,
        publishing once these inputs are open."""
        return Ros1Sink(self)

    @property
    def master_online(self) -> bool:
        return self.node is not None and self.node.online

    def apply(self, settings: NavigationSettings) -> bool:
        """Send the stack the settings' knobs (never blocks); True when every server holds them already."""
        settled = True
        for knob, (server, parameter, kind) in RECONFIGURE_KNOBS.items():
            client = self.clients.get(server)
            value = getattr(settings, knob, None)
            if client is None or value is None:
                continue
            client.request({parameter: kind(value)})
            settled = settled and client.state(parameter).settled
        yolo_wait_ms = getattr(settings, "yolo_wait_ms", None)
        if yolo_wait_ms is not None and self.outputs is not None:
            self.outputs.publish("yolo_wait", int(yolo_wait_ms), self.clock.now_s())
        return settled

    def close(self) -> None:
        for client in self.clients.values():
            client.close()
        self.clients.clear()
        for subscriber in self._subscribers:
            subscriber.unregister()
        self._subscribers.clear()
        if self.outputs is not None:
            outputs, self.outputs = self.outputs, None  # the sink drops what comes after the close
            outputs.close()
        if self.node is not None:
            self.node.flush_params(1.0)
            self.node.close()


def ros1_inputs_factory(argument: str, context: Any) -> Ros1Inputs:
    """`ros1[:OPTIONS]` in the agent's inputs registry (context: pnav.agent.inputs.InputContext)."""
    return Ros1Inputs.from_spec(argument, context.clock)
