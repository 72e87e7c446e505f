"""The rig's robot on a ROS bus (`pnav rig --ros1`, `pnav rig --ros2`): what the virtual robot's stack
produces goes out as a robot's would, and what the bus sets comes back to the robot's stack.

    bus = RosBus.parse("ros1", "")            # a private roscore; RosBus.parse("ros2", "") a free domain
    bridge = open_bridge(bus, rig.robot.channel, rig.clock.now_s, offset_s=start_s, work=work)
    bridge.start()
    argv += bridge.agent_inputs()             # --ros1 / --ros2 domain=N,config=loopback,...
    env = bridge.agent_environment()
    ...
    bridge.close()                            # bridge.report(): ros.json

The bridge takes the robot's events from its RobotChannel as they become due (the channel holds each until
its compute latency has passed, as the sim:SOCKET server does) and publishes each through the robot's side
of the wire: pnav.ros.ros1.robot.Ros1RobotSide (scan, odometry, tf, particles, plans, map, waypoints,
camera frames, people; amcl's and move_base's dynamic_reconfigure servers) or pnav.ros.ros2.robot.Ros2Robot
(the same with Nav2's QoS; the SetParameters servers of /amcl, /controller_server and /detector). Every
parameter those servers take goes to the channel's apply() as NavigationSettings (the robot's other
knobs as they stand), so the rig's MCL, planner load and detector take the new values, and a value the
robot cannot take is recorded with its reason (rig.json settings).

Stamps: ROS time is the machine's wall clock, the robot's time zero at `offset_s` on the monotonic clock
(both processes pace to it); a header is stamped with the robot's data time on that line.

/cmd_vel is taken and recorded (report()["cmd_vel"]), not turned into wheel speeds: the agent drives the
virtual CiA 402 drives over the slcan pty, as on the PDMS robot (docs/rig.md says why).
"""

from __future__ import annotations

import abc
import contextlib
import math
import os
import signal
import socket
import subprocess
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from pnav.agent.inputs import CameraFrame, Detections, Goals, InputEvent, MapUpdate, NavigationSettings
from pnav.agent.runtime import cloud_estimate, compose, inverse
from pnav.agent.types import LaserScan, Odometry, ParticleCloud, Plan
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav_sim.robot.channel import RobotChannel

GENERATIONS = ("ros1", "ros2")
POLL_S = 0.002
ODOMETRY_HISTORY = 256  # odometry poses kept to place a late particle cloud on the odometry of its scan
# ROS 1: Debian's ROS 1 tools are built for the system interpreter (their `#!/usr/bin/env python3` could
# find the venv's).
ROS1_PYTHON = Path("/usr/bin/python3")
ROSCORE = Path("/usr/bin/roscore")
MASTER_START_S = 30.0  # roscore takes 1-2 s on a quiet machine, far more on a loaded one
MASTER_STOP_S = 10.0
ROS1_NODE = "rig_robot"
# ROS 2: a domain id held as the ROS 2 tests hold theirs (pnav.ros.ros2.dds.DomainLock), so a rig and
# those tests (and two rigs) never share a domain; 0, ROS 2's default, is left to anything else.
FIRST_RIG_DOMAIN = 1
CAMERA_TOPIC = "/camera/color/camera_info"  # ROS 2 (the ROS 1 side uses the stack's default topic)
ROS2_AGENT_OPTIONS = f"config=loopback,camera={CAMERA_TOPIC}"
# A NavigationSettings knob -> how it is written in the report.
KNOBS = ("max_particles", "amcl_beams", "yolo_wait_ms", "controller_frequency_hz")


@dataclass(frozen=True)
class RosBus:
    """Which bus the rig's robot goes on: ROS 1 (a master; "" starts a private roscore) or ROS 2 (a DDS
    domain on loopback; None takes a free one)."""

    generation: str
    master_uri: str = ""
    domain: int | None = None

    @classmethod
    def parse(cls, generation: str, argument: str) -> RosBus:
        """From `--ros1 [MASTER_URI]` or `--ros2 [DOMAIN]`."""
        from pnav.ros.ros2.dds import MAX_DOMAIN_ID

        text = argument.strip()
        if generation == "ros1":
            if text and not (text.startswith("http://") and text.count(":") == 2):
                raise PnavError(
                    f"--ros1 {text!r} is not a ROS master URI",
                    "give http://HOST:PORT, or nothing for a private roscore",
                )
            return cls("ros1", master_uri=text)
        if generation == "ros2":
            if not text:
                return cls("ros2")
            if not text.isdigit() or not 0 <= int(text) <= MAX_DOMAIN_ID:
                raise PnavError(
                    f"--ros2 {text!r} is not a ROS domain id",
                    f"give 0..{MAX_DOMAIN_ID}, or nothing for a free one",
                )
            return cls("ros2", domain=int(text))
        raise PnavError(f"unknown ROS generation {generation!r}", f"use one of {', '.join(GENERATIONS)}")


@dataclass(frozen=True)
class TakenParameter:
    """One parameter (or dynamic_reconfigure configuration) the bus handed the robot, and what came of it."""

    stamp_s: float
    source: str  # /amcl, /move_base, /controller_server, /detector, /yolo_wait
    values: dict[str, float]  # NavigationSettings knobs
    refused: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "stamp_s": self.stamp_s,
            "source": self.source,
            "values": self.values,
            "refused": self.refused,
        }


class RobotOnBus(abc.ABC):
    """One generation's robot side, fed from the channel on a thread of its own (module docstring)."""

    generation = ""

    def __init__(
        self, channel: RobotChannel, now_s: Callable[[], float], *, offset_s: float, work: Path
    ) -> None:
        self.channel = channel
        self.now_s = now_s
        self.work = Path(work)
        # ROS time at the robot's time zero (offset_s on the monotonic clock).
        self.epoch_s = time.time() - (time.monotonic() - offset_s)
        self.published: Counter[str] = Counter()
        self.taken: list[TakenParameter] = []
        self.commands = 0
        self.last_command: tuple[float, Twist] | None = None
        self.subscribers: dict[str, int] = {}
        self.error: BaseException | None = None
        self._apply_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"rig-{self.generation}-bus", daemon=True)
        self._odometry: deque[tuple[float, Pose2D]] = deque(maxlen=ODOMETRY_HISTORY)
        self._cloud: ParticleCloud | None = None
        self._estimate: Pose2D | None = None
        self.map_to_odom = Pose2D()  # AMCL's correction of the odometry (identity before its first cloud)
        self._cloud_readers = 0

    # -- what the rig and the agent need -------------------------------------------------------------
    @abc.abstractmethod
    def open(self) -> None:
        """Joins the bus (and starts what it needs): the robot's publishers and servers are up after it."""

    @abc.abstractmethod
    def agent_inputs(self) -> list[str]:
        """`pnav agent`'s arguments that read this robot."""

    @abc.abstractmethod
    def agent_environment(self) -> dict[str, str]:
        """The agent process's environment on this bus."""

    @abc.abstractmethod
    def where(self) -> str:
        """The bus in a few words (for the rig's start line)."""

    def start(self) -> RobotOnBus:
        self.open()
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._close()

    def report(self) -> dict[str, Any]:
        """ros.json: the bus and the agent's arguments on it, the messages published per role, the robot's
        subscribers (the most seen), the parameters taken and the /cmd_vel commands received."""
        last = self.last_command
        return {
            "format": "pnav-rig-ros",
            "version": 1,
            "generation": self.generation,
            "bus": self.where(),
            "agent_inputs": self.agent_inputs(),
            "published": dict(sorted(self.published.items())),
            "subscribers": dict(sorted(self.subscribers.items())),
            "parameters": [taken.as_dict() for taken in self.taken],
            "cmd_vel": {
                "received": self.commands,
                "last_stamp_s": None if last is None else last[0],
                "last": None
                if last is None
                else [last[1].linear_x_m_s, last[1].linear_y_m_s, last[1].angular_z_rad_s],
            },
            "error": "" if self.error is None else f"{type(self.error).__name__}: {self.error}",
        }

    def ros_time(self, stamp_s: float) -> float:
        return self.epoch_s + stamp_s

    # -- the thread ------------------------------------------------------------------------------------
    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                for event in self.channel.due(self.now_s()):
                    self._publish(event)
                self._service()
                self._latch_cloud()
                self._stop.wait(POLL_S)
        except BaseException as error:  # kept for the rig, which reports it
            self.error = error

    def _publish(self, event: InputEvent) -> None:
        if isinstance(event, LaserScan):
            self._scan(event)
            self.published["scan"] += 1
        elif isinstance(event, Odometry):
            self._odometry.append((event.stamp_s, event.pose))
            self._odom(event)
            self.published["odom"] += 1
            self.published["tf"] += 1  # odom -> base with each odometry message
        elif isinstance(event, ParticleCloud):
            self._cloud = event
            self._estimate = cloud_estimate(event)
            if self._estimate is not None:
                self.map_to_odom = compose(self._estimate, inverse(self._odometry_at(event.stamp_s)))
            self._particles(event, self._estimate)
            self.published["particles"] += 1
        elif isinstance(event, Plan):
            self._plan(event)
            self.published[f"{event.kind}_plan"] += 1
        elif isinstance(event, MapUpdate):
            self._map(event)
            self.published["map"] += 1
        elif isinstance(event, Goals):
            self._waypoints(event)
            self.published["waypoints"] += 1
        elif isinstance(event, CameraFrame):
            self._camera(event)
            self.published["camera"] += 1
        elif isinstance(event, Detections):
            self._people(event)
            self.published["people"] += 1
        # The robot puts nothing else in its channel (commands and drive feedback are the agent's).

    def _odometry_at(self, stamp_s: float) -> Pose2D:
        """The odometry pose at a (late) particle cloud's stamp: AMCL's map -> odom sets its estimate
        against the odometry of the scan it came from."""
        for stamp, pose in reversed(self._odometry):
            if stamp <= stamp_s + 1e-9:
                return pose
        return self._odometry[0][1] if self._odometry else Pose2D()

    def _latch_cloud(self) -> None:
        """The latest particle cloud again for each new reader of it: AMCL's estimate lives on in its
        map -> odom, and an agent that subscribes late (it opens its parts first) starts from it."""
        readers = self._cloud_subscribers()
        if readers > self._cloud_readers and self._cloud is not None:
            self._particles(self._cloud, self._estimate)
            self.published["particles"] += 1
        self._cloud_readers = readers
        self.subscribers["particles"] = max(self.subscribers.get("particles", 0), readers)

    def record_command(self, twist: Twist) -> None:
        self.commands += 1
        self.last_command = (self.now_s(), twist)

    def apply(self, source: str, changes: Mapping[str, float]) -> str | None:
        """Hands the robot the knobs in `changes` (NavigationSettings names), the others as they stand.
        None: taken (or nothing changed); else why the robot refused them (recorded by the channel)."""
        with self._apply_lock:
            current = self.channel.settings
            held = {knob: float(getattr(current, knob)) for knob in KNOBS}
            wanted = {**held, **{knob: float(value) for knob, value in changes.items()}}
            if all(round(wanted[knob]) == round(held[knob]) for knob in changes):
                return None  # a server's echo of what the robot runs with already
            now_s = self.now_s()
            try:
                settings = NavigationSettings(
                    max_particles=round(wanted["max_particles"]),
                    amcl_beams=round(wanted["amcl_beams"]),
                    yolo_wait_ms=round(wanted["yolo_wait_ms"]),
                    controller_frequency_hz=round(wanted["controller_frequency_hz"]),
                )
            except PnavError as error:
                refused = str(error)
            else:
                refused = self.channel.apply(now_s, settings).refused
            self.taken.append(TakenParameter(now_s, source, dict(changes), refused))
            return refused or None

    # -- each generation's side ------------------------------------------------------------------------
    @abc.abstractmethod
    def _scan(self, scan: LaserScan) -> None: ...

    @abc.abstractmethod
    def _odom(self, odometry: Odometry) -> None: ...

    @abc.abstractmethod
    def _particles(self, cloud: ParticleCloud, estimate: Pose2D | None) -> None: ...

    @abc.abstractmethod
    def _plan(self, plan: Plan) -> None: ...

    @abc.abstractmethod
    def _map(self, update: MapUpdate) -> None: ...

    @abc.abstractmethod
    def _waypoints(self, goals: Goals) -> None: ...

    @abc.abstractmethod
    def _camera(self, frame: CameraFrame) -> None: ...

    @abc.abstractmethod
    def _people(self, detections: Detections) -> None: ...

    @abc.abstractmethod
    def _cloud_subscribers(self) -> int: ...

    @abc.abstractmethod
    def _service(self) -> None: ...

    @abc.abstractmethod
    def _close(self) -> None: ...


# ------------------------------------------------------------------------------------------------ ROS 1


def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class PrivateRoscore:
    """A roscore of the rig's own on a free loopback port, in its own session, its logs in `home`."""

    def __init__(self, home: Path) -> None:
        if not ROSCORE.exists():
            raise PnavError(
                f"ROS 1's roscore is not installed ({ROSCORE})",
                "run make setup (Debian's ROS 1 packages), or give --ros1 MASTER_URI of a running master",
            )
        self.port = free_loopback_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        home.mkdir(parents=True, exist_ok=True)
        self.environment = {
            "ROS_MASTER_URI": self.uri,
            "ROS_IP": "127.0.0.1",
            "ROS_HOME": str(home),
            "ROS_LOG_DIR": str(home / "log"),
        }
        env = {key: value for key, value in os.environ.items() if not key.startswith("ROS")}
        env.update(self.environment)
        self.log_path = home / "roscore.log"
        self._log: IO[bytes] = self.log_path.open("wb")
        self.process = subprocess.Popen(
            [str(ROS1_PYTHON), str(ROSCORE), "-p", str(self.port)],
            env=env,
            cwd=home,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def wait(self, timeout_s: float = MASTER_START_S) -> None:
        from pnav.ros.ros1.node import master_pid

        deadline = time.monotonic() + timeout_s
        while master_pid(self.uri) is None:
            if self.process.poll() is not None or time.monotonic() > deadline:
                lines = self.log_path.read_text(errors="replace").strip().splitlines()
                why = lines[-1] if lines else "no output"
                raise PnavError(
                    f"the rig's roscore on {self.uri} did not start within {timeout_s:g} s ({why})",
                    "check that roscore runs here (make setup), or give --ros1 MASTER_URI",
                )
            time.sleep(0.1)

    def close(self) -> None:
        """SIGINT to its session (roslaunch's own shutdown), then SIGKILL."""
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(MASTER_STOP_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(MASTER_STOP_S)
        self._log.close()


class Ros1Bridge(RobotOnBus):
    """The robot as a ROS 1 graph has it: one rospy node (`/rig_robot`) with the stack's topics and amcl's
    and move_base's dynamic_reconfigure servers (/amcl, /move_base). rospy allows one node per process and
    none after it shut down: one ROS 1 rig per process (`pnav rig --ros1` is one)."""

    generation = "ros1"

    def __init__(
        self,
        channel: RobotChannel,
        now_s: Callable[[], float],
        *,
        offset_s: float,
        work: Path,
        master_uri: str = "",
    ) -> None:
        super().__init__(channel, now_s, offset_s=offset_s, work=work)
        self.master_uri = master_uri
        self.roscore: PrivateRoscore | None = None
        self.environment: dict[str, str] = {}
        self.robot: Any = None
        self.node: Any = None
        self._opening = False

    def open(self) -> None:
        from pnav.ros.ros1 import ros1_module
        from pnav.ros.ros1.names import Ros1Options
        from pnav.ros.ros1.node import Ros1Node
        from pnav.ros.ros1.robot import Ros1RobotSide

        ros1_module("rospy")  # a missing ROS 1 is one line before a roscore starts
        if self.master_uri:
            self.environment = {"ROS_MASTER_URI": self.master_uri}
        else:
            self.roscore = PrivateRoscore(self.work / "ros1")
            self.roscore.wait()
            self.master_uri = self.roscore.uri
            self.environment = dict(self.roscore.environment)
        os.environ.update(self.environment)  # rospy reads them at init_node: this process is the rig
        self.node = Ros1Node.get(ROS1_NODE, master_wait_s=MASTER_START_S)
        rospy = self.node.rospy
        if rospy.is_shutdown():
            raise PnavError(
                "this process ran a ROS 1 rig already (rospy does not start again)",
                "run each ROS 1 rig in its own process (pnav rig --ros1)",
            )
        # The servers start from what the robot runs with (they read the parameter server first).
        settings = self.channel.settings
        rospy.set_param("/amcl/max_particles", settings.max_particles)
        rospy.set_param("/amcl/laser_max_beams", settings.amcl_beams)
        rospy.set_param("/move_base/controller_frequency", settings.controller_frequency_hz)
        self.robot = Ros1RobotSide(
            Ros1Options(),
            self.node,
            on_settings=self._on_settings,
            on_cmd_vel=self.record_command,
            on_yolo_wait=lambda wait_ms: self._on_parameter("/yolo_wait", {"yolo_wait_ms": wait_ms}),
        )
        self._opening = True  # each server calls back once with its starting configuration: not a request
        try:
            self.robot.open()
        finally:
            self._opening = False

    def _on_settings(self, role: str, config: Mapping[str, Any]) -> None:
        if self._opening:
            return
        if role == "amcl":
            changes = {"max_particles": config["max_particles"], "amcl_beams": config["laser_max_beams"]}
        else:
            changes = {"controller_frequency_hz": config["controller_frequency"]}
        self._on_parameter(f"/{role}", changes)

    def _on_parameter(self, source: str, changes: Mapping[str, float]) -> None:
        # dynamic_reconfigure's servers take what is in their range whatever the robot makes of it (amcl
        # has no way to refuse): a refusal is the rig's record.
        self.apply(source, changes)

    def agent_inputs(self) -> list[str]:
        return ["--ros1"]

    def agent_environment(self) -> dict[str, str]:
        env = dict(os.environ)
        if self.roscore is not None:
            env = {key: value for key, value in env.items() if not key.startswith("ROS")}
        env.update(self.environment)
        return env

    def where(self) -> str:
        kind = "a private roscore" if self.roscore is not None else "its master"
        return f"the ROS 1 graph at {self.master_uri} ({kind})"

    def _stamp(self, stamp_s: float) -> float:
        return self.ros_time(stamp_s)

    def _scan(self, scan: LaserScan) -> None:
        self.robot.scan(scan, self._stamp(scan.stamp_s))
        self.subscribers["scan"] = max(self.subscribers.get("scan", 0), self._readers("scan"))

    def _odom(self, odometry: Odometry) -> None:
        stamp = self._stamp(odometry.stamp_s)
        self.robot.odometry(odometry, stamp)
        self.robot.transforms(self.map_to_odom, odometry.pose, stamp)

    def _particles(self, cloud: ParticleCloud, estimate: Pose2D | None) -> None:
        self.robot.particles(cloud, self._stamp(cloud.stamp_s))

    def _plan(self, plan: Plan) -> None:
        self.robot.plan(plan, self._stamp(plan.stamp_s))

    def _map(self, update: MapUpdate) -> None:
        self.robot.occupancy_map(update.map, self._stamp(update.stamp_s))

    def _waypoints(self, goals: Goals) -> None:
        self.robot.waypoints(list(goals.waypoints), self._stamp(goals.stamp_s))

    def _camera(self, frame: CameraFrame) -> None:
        self.robot.camera_frame(self._stamp(frame.stamp_s))

    def _people(self, detections: Detections) -> None:
        self.robot.people(list(detections.people), self._stamp(detections.stamp_s))

    def _readers(self, role: str) -> int:
        publisher = self.robot.publishers.get(role) if self.robot is not None else None
        return 0 if publisher is None else int(publisher.get_num_connections())

    def _cloud_subscribers(self) -> int:
        return self._readers("particles")

    def _service(self) -> None:
        pass  # rospy's own threads answer the servers and deliver /cmd_vel

    def _close(self) -> None:
        try:
            if self.robot is not None:
                self.robot.close()
            if self.node is not None:
                self.node.close()
        finally:
            if self.roscore is not None:
                self.roscore.close()


# ------------------------------------------------------------------------------------------------ ROS 2


class Ros2Bridge(RobotOnBus):
    """The robot as a Nav2 robot is on a ROS 2 domain: loopback only (127.0.0.1, multicast off), its own
    domain id unless given."""

    generation = "ros2"

    def __init__(
        self,
        channel: RobotChannel,
        now_s: Callable[[], float],
        *,
        offset_s: float,
        work: Path,
        domain: int | None = None,
    ) -> None:
        super().__init__(channel, now_s, offset_s=offset_s, work=work)
        self.domain = domain
        self._lock: Any = None  # pnav.ros.ros2.dds.DomainLock (imported with cyclonedds)
        self.participant: Any = None
        self.robot: Any = None

    def open(self) -> None:
        from pnav.ros.ros2 import require_cyclonedds

        require_cyclonedds()
        from pnav.ros.ros2.dds import DdsConfig, Participant
        from pnav.ros.ros2.robot import RobotTopics, Ros2Robot

        if self.domain is None:
            from pnav.ros.ros2.dds import DomainLock

            self._lock = DomainLock.free(FIRST_RIG_DOMAIN, "give one with --ros2 DOMAIN")
            self.domain = self._lock.domain
        settings = self.channel.settings
        self.participant = Participant(DdsConfig.loopback(self.domain))
        self.robot = Ros2Robot(
            self.participant,
            topics=RobotTopics(camera=CAMERA_TOPIC),
            parameters={
                "/amcl": {
                    "max_particles": settings.max_particles,
                    "min_particles": _mcl_min_particles(),
                    "max_beams": settings.amcl_beams,
                },
                "/controller_server": {"controller_frequency": float(settings.controller_frequency_hz)},
                "/detector": {"yolo_wait_ms": round(settings.yolo_wait_ms)},
            },
            on_set=self._on_set,
            to_ros_time=self.ros_time,
        )

    def _on_set(self, node: str, name: str, value: Any) -> str | None:
        knob = {
            ("/amcl", "max_particles"): "max_particles",
            ("/amcl", "max_beams"): "amcl_beams",
            ("/controller_server", "controller_frequency"): "controller_frequency_hz",
            ("/detector", "yolo_wait_ms"): "yolo_wait_ms",
        }.get((node, name))
        if knob is None:
            return None  # min_particles: held by the server; the rig's MCL keeps its own floor
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return f"{node} {name} = {value!r} is not a number"
        return self.apply(node, {knob: value})

    def agent_inputs(self) -> list[str]:
        return ["--ros2", f"domain={self.domain},{ROS2_AGENT_OPTIONS}"]

    def agent_environment(self) -> dict[str, str]:
        return dict(os.environ)  # the domain and the loopback configuration are in the agent's options

    def where(self) -> str:
        return f"ROS 2 domain {self.domain} (DDS on loopback, multicast off)"

    def _scan(self, scan: LaserScan) -> None:
        self.robot.publish_scan(scan)
        self.subscribers["scan"] = max(self.subscribers.get("scan", 0), self.robot.subscribers("scan"))

    def _odom(self, odometry: Odometry) -> None:
        self.robot.publish_odometry(odometry)

    def _particles(self, cloud: ParticleCloud, estimate: Pose2D | None) -> None:
        # Ros2Robot composes map -> odom itself, from the estimate and the odometry it published last.
        self.robot.publish_particles(cloud, estimate)
        if estimate is not None and self._odometry:
            self.published["tf"] += 1

    def _plan(self, plan: Plan) -> None:
        self.robot.publish_plan(plan)

    def _map(self, update: MapUpdate) -> None:
        self.robot.publish_map(update.map, update.stamp_s)

    def _waypoints(self, goals: Goals) -> None:
        self.robot.publish_waypoints(list(goals.waypoints), goals.stamp_s)

    def _camera(self, frame: CameraFrame) -> None:
        self.robot.publish_camera_frame(frame.stamp_s)

    def _people(self, detections: Detections) -> None:
        self.robot.publish_people([(x_m, y_m) for x_m, y_m, _ in detections.people], detections.stamp_s)

    def _cloud_subscribers(self) -> int:
        return int(self.robot.subscribers("particle_cloud"))

    def _service(self) -> None:
        self.robot.service()  # on_set applies each value as it is taken
        for command in self.robot.take_commands(self.now_s()):
            self.record_command(command.twist)

    def _close(self) -> None:
        try:
            if self.robot is not None:
                self.robot.close()
            if self.participant is not None:
                self.participant.close()
        finally:
            if self._lock is not None:
                self._lock.close()


def _mcl_min_particles() -> int:
    from pnav_sim.localization.mcl import MIN_PARTICLES

    return MIN_PARTICLES


def open_bridge(
    bus: RosBus, channel: RobotChannel, now_s: Callable[[], float], *, offset_s: float, work: Path
) -> RobotOnBus:
    """The bridge of `bus`'s generation (not yet started: start() joins the bus)."""
    if bus.generation == "ros1":
        return Ros1Bridge(channel, now_s, offset_s=offset_s, work=work, master_uri=bus.master_uri)
    return Ros2Bridge(channel, now_s, offset_s=offset_s, work=work, domain=bus.domain)
