"""The DDS side of ROS 2: Cyclone DDS configuration, the domain participant, ROS 2's names and QoS profiles,
and readers and writers that also give and take the raw CDR bytes.

Names (rmw_cyclonedds_cpp namespace_prefix.hpp): a topic `/scan` is the DDS topic `rt/scan`; a service
`/amcl/set_parameters` is the request topic `rq/amcl/set_parametersRequest` and the reply topic
`rr/amcl/set_parametersReply`. The ROS domain id is the DDS domain id (ROS_DOMAIN_ID).

QoS (rmw_cyclonedds_cpp create_readwrite_qos): reliable / best effort, keep-last depth, volatile or
transient local (with a durability service keeping the same history); liveliness automatic; writers do not
dispose on unregister. `PROFILES` holds the rmw profiles Nav2 uses; `NAV2_TOPICS` which topic has which.

Configuration: a `DdsConfig` says which interfaces and peers Cyclone uses and whether it may multicast. On
the robot the same Cyclone configuration Nav2 reads (the file CYCLONEDDS_URI names) is used as it is;
`DdsConfig.loopback()` is the configuration of this project's tests and of a robot whose ROS nodes all run
on the one computer (ROS_LOCALHOST_ONLY=1): 127.0.0.1 only, no multicast, the peers listed.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import re
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Any, Generic, TypeVar
from xml.sax.saxutils import escape

from pnav.errors import PnavError
from pnav.ros.ros2 import require_cyclonedds

require_cyclonedds()

from cyclonedds._clayer import ddspy_take, ddspy_write  # type: ignore[import-not-found]  # noqa: E402
from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, DcpsEndpoint  # noqa: E402
from cyclonedds.core import DDSException, InstanceState, Qos, SampleState, ViewState  # noqa: E402
from cyclonedds.domain import Domain, DomainParticipant  # noqa: E402
from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.internal import SampleInfo  # noqa: E402
from cyclonedds.pub import DataWriter  # noqa: E402
from cyclonedds.qos import Policy  # noqa: E402
from cyclonedds.sub import DataReader  # noqa: E402
from cyclonedds.topic import Topic  # noqa: E402
from cyclonedds.util import duration  # noqa: E402

from pnav.ros.ros2.msgs import dds_type_name, ros_type_name  # noqa: E402

TOPIC_PREFIX = "rt"
REQUEST_PREFIX = "rq"
REPLY_PREFIX = "rr"
MAX_DOMAIN_ID = 232  # the highest id whose RTPS ports fit in 16 bits with Cyclone's default port mapping
# A domain id is held with an flock on DOMAIN_LOCK_DIR/<id>.lock: the rig, the tests and the benchmarks on
# one machine (in any worktree) never share a domain, so none sees another's participants.
DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "pnav-dds-domains"
DEFAULT_MAX_PARTICIPANT_INDEX = 32  # unicast discovery probes these participant indices on each peer
LOOPBACK_ADDRESS = "127.0.0.1"
UINT64_MASK = (1 << 64) - 1
CDR_LE_HEADER = b"\x00\x01\x00\x00"  # XCDR1 (PLAIN_CDR), little-endian, no options
ROS_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")

M = TypeVar("M", bound=IdlStruct)


# names -------------------------------------------------------------------------------------------------


def check_ros_name(name: str, what: str = "topic") -> str:
    """A fully qualified ROS name (`/scan`, `/amcl/set_parameters`); anything else is a one-line error."""
    if not ROS_NAME.match(name):
        raise PnavError(
            f"{what} name {name!r} is not a fully qualified ROS name",
            "give one like /scan or /amcl/set_parameters (a leading /, then letters, digits and _)",
        )
    return name


def topic_name(ros_topic: str) -> str:
    """`/scan` -> `rt/scan`."""
    return TOPIC_PREFIX + check_ros_name(ros_topic)


def request_topic(service: str) -> str:
    """`/amcl/set_parameters` -> `rq/amcl/set_parametersRequest`."""
    return REQUEST_PREFIX + check_ros_name(service, "service") + "Request"


def reply_topic(service: str) -> str:
    """`/amcl/set_parameters` -> `rr/amcl/set_parametersReply`."""
    return REPLY_PREFIX + check_ros_name(service, "service") + "Reply"


def ros_topic_of(dds_topic: str) -> str:
    """`rt/scan` -> `/scan`; another name comes back as it is."""
    return dds_topic[len(TOPIC_PREFIX) :] if dds_topic.startswith(TOPIC_PREFIX + "/") else dds_topic


# QoS ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class QosProfile:
    """A ROS 2 QoS profile as rmw_cyclonedds maps it to DDS."""

    name: str
    reliable: bool
    depth: int
    transient_local: bool = False

    def with_depth(self, depth: int) -> QosProfile:
        return QosProfile(self.name, self.reliable, depth, self.transient_local)

    def to_dds(self, user_data: str | None = None) -> Qos:
        policies: list[Any] = [
            Policy.Reliability.Reliable(duration(infinite=True))
            if self.reliable
            else Policy.Reliability.BestEffort,
            Policy.History.KeepLast(self.depth),
            Policy.Liveliness.Automatic(duration(infinite=True)),
            Policy.WriterDataLifecycle(autodispose=False),
            # ROS 2 speaks XCDR1 only; Cyclone's Python types would otherwise offer XCDR2 as well.
            Policy.DataRepresentation(use_cdrv0_representation=True),
        ]
        if self.transient_local:
            policies.append(Policy.Durability.TransientLocal)
            policies.append(
                Policy.DurabilityService(
                    cleanup_delay=0,
                    history=Policy.History.KeepLast(self.depth),
                    max_samples=-1,
                    max_instances=-1,
                    max_samples_per_instance=-1,
                )
            )
        else:
            policies.append(Policy.Durability.Volatile)
        if user_data is not None:
            policies.append(Policy.Userdata(user_data.encode("ascii")))
        return Qos(*policies)


# rmw's profiles (rmw/qos_profiles.h) and the ones Nav2 builds itself.
SENSOR_DATA = QosProfile("sensor_data", reliable=False, depth=5)
DEFAULT = QosProfile("default", reliable=True, depth=10)
SERVICES = QosProfile("services_default", reliable=True, depth=10)
MAP = QosProfile("map (transient local)", reliable=True, depth=1, transient_local=True)
TF = QosProfile("tf (tf2_ros DynamicBroadcasterQoS)", reliable=True, depth=100)
LATEST = QosProfile("keep last 1", reliable=True, depth=1)

# The QoS each topic has in Nav2 (its publisher's); a best-effort reader matches a best-effort or reliable
# writer, a reliable reader only a reliable one, a transient-local reader only a transient-local writer.
NAV2_TOPICS: Mapping[str, QosProfile] = {
    "/scan": SENSOR_DATA,  # LiDAR drivers publish sensor data QoS
    "/odom": DEFAULT,
    "/cmd_vel": LATEST,  # controller_server: create_publisher<Twist>("cmd_vel", 1)
    "/particle_cloud": SENSOR_DATA,  # nav2_amcl: create_publisher<ParticleCloud>(..., SensorDataQoS())
    "/particlecloud": SENSOR_DATA,
    "/plan": LATEST,  # planner_server: create_publisher<Path>("plan", 1)
    "/local_plan": LATEST,  # dwb_core: create_publisher<Path>("local_plan", 1)
    "/tf": TF,
    "/map": MAP,  # map_server: transient local, reliable, keep last 1
}


# configuration -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DdsConfig:
    """Which network Cyclone DDS uses.

    interfaces: interface names or addresses (`eth0`, `127.0.0.1`); empty: Cyclone chooses.
    peers: addresses to send unicast discovery to; empty: multicast discovery only.
    multicast: whether Cyclone may use multicast at all (off: discovery goes to the peers only).
    lease_s: how long a participant that stopped without saying goodbye is kept (SPDP lease duration).
    uri: an existing Cyclone configuration (`file:///etc/cyclonedds.xml` or the XML itself), used as it
      is instead of the fields above: the robot's own file, shared with Nav2's rmw_cyclonedds.
    """

    domain_id: int = 0
    interfaces: tuple[str, ...] = ()
    peers: tuple[str, ...] = ()
    multicast: bool = True
    max_participant_index: int = DEFAULT_MAX_PARTICIPANT_INDEX
    lease_s: float | None = None
    uri: str | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= MAX_DOMAIN_ID:
            raise PnavError(
                f"ROS domain id {self.domain_id} is out of range", f"give 0..{MAX_DOMAIN_ID} (ROS_DOMAIN_ID)"
            )
        if not self.multicast and not self.peers and self.uri is None:
            raise PnavError(
                "multicast is off and no DDS peers are listed: nothing would be discovered",
                "list the peers' addresses (peers=ADDR+ADDR) or allow multicast",
            )

    @classmethod
    def loopback(cls, domain_id: int = 0, lease_s: float | None = None) -> DdsConfig:
        """This machine only: 127.0.0.1, no multicast, unicast discovery to 127.0.0.1."""
        return cls(
            domain_id=domain_id,
            interfaces=(LOOPBACK_ADDRESS,),
            peers=(LOOPBACK_ADDRESS,),
            multicast=False,
            lease_s=lease_s,
        )

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None) -> DdsConfig:
        """What a ROS 2 node started in this environment would use: ROS_DOMAIN_ID, CYCLONEDDS_URI, and
        ROS_LOCALHOST_ONLY=1 (loopback) when no Cyclone configuration is named."""
        env = os.environ if environ is None else environ
        raw_id = env.get("ROS_DOMAIN_ID", "").strip()
        try:
            domain_id = int(raw_id) if raw_id else 0
        except ValueError:
            raise PnavError(f"ROS_DOMAIN_ID={raw_id!r} is not a number", f"set 0..{MAX_DOMAIN_ID}") from None
        uri = env.get("CYCLONEDDS_URI", "").strip()
        if uri:
            return cls(domain_id=domain_id, uri=uri)
        if env.get("ROS_LOCALHOST_ONLY", "").strip() == "1":
            return cls.loopback(domain_id)
        return cls(domain_id=domain_id)

    @classmethod
    def choose(
        cls,
        domain: int | None = None,
        config: str = "",
        interface: str = "",
        peers: str = "",
        environ: Mapping[str, str] | None = None,
    ) -> DdsConfig:
        """The configuration asked for, else the environment's: `peers` ("a+b", with `interface`) builds a
        unicast one; `config` is "loopback", a file or the XML itself; domain None is ROS_DOMAIN_ID's."""
        base = cls.from_environment(environ)
        domain_id = base.domain_id if domain is None else domain
        if peers:
            interfaces = (interface,) if interface else ()
            return cls(domain_id, interfaces, split_peers(peers), multicast=False)
        if config == "loopback":
            return cls.loopback(domain_id)
        if config:
            uri = config if config.lstrip().startswith("<") else _file_uri(config)
            return cls(domain_id, uri=uri)
        return replace(base, domain_id=domain_id)

    def xml(self) -> str:
        """The Cyclone DDS configuration (the document a CYCLONEDDS_URI file would hold)."""
        general = []
        if self.interfaces:
            items = "".join(_interface_xml(interface) for interface in self.interfaces)
            general.append(f"<Interfaces>{items}</Interfaces>")
        general.append(f"<AllowMulticast>{'true' if self.multicast else 'false'}</AllowMulticast>")
        discovery = []
        if self.peers:
            peers = "".join(f'<Peer address="{escape(peer, {chr(34): "&quot;"})}"/>' for peer in self.peers)
            discovery.append(f"<Peers>{peers}</Peers>")
            discovery.append("<ParticipantIndex>auto</ParticipantIndex>")
            discovery.append(
                f"<MaxAutoParticipantIndex>{self.max_participant_index}</MaxAutoParticipantIndex>"
            )
        if self.lease_s is not None:
            discovery.append(f"<LeaseDuration>{self.lease_s:g}s</LeaseDuration>")
        return (
            '<CycloneDDS><Domain id="any">'
            f"<General>{''.join(general)}</General>"
            f"<Discovery>{''.join(discovery)}</Discovery>"
            "</Domain></CycloneDDS>"
        )

    def cyclone_config(self) -> str:
        """What Cyclone is handed: the named configuration, or this one's XML."""
        if self.uri is None:
            return self.xml()
        if self.uri.startswith("file://"):
            path = Path(self.uri[len("file://") :])
            if not path.is_file():
                raise PnavError(
                    f"CYCLONEDDS_URI names {self.uri}, which is not a file",
                    "point it at the robot's Cyclone DDS configuration (see docs/ros.md)",
                )
        return self.uri

    def environment(self, path: Path) -> dict[str, str]:
        """Writes the configuration to `path` and returns the variables that make another process (a ROS 2
        node, the cyclonedds tool) use it."""
        path.write_text(self.xml() if self.uri is None else self.cyclone_config(), encoding="utf-8")
        return {"CYCLONEDDS_URI": f"file://{path}", "ROS_DOMAIN_ID": str(self.domain_id)}


def _file_uri(path: str) -> str:
    return path if path.startswith("file://") else f"file://{Path(path).resolve()}"


def _interface_xml(interface: str) -> str:
    quoted = escape(interface, {'"': "&quot;"})
    if re.match(r"^[0-9.]+$", interface) or ":" in interface:
        return f'<NetworkInterface address="{quoted}"/>'
    return f'<NetworkInterface name="{quoted}"/>'


# participant -------------------------------------------------------------------------------------------


@dataclass
class RawSample:
    """One received sample: its CDR bytes (with the 4-byte encapsulation header) and its sample info."""

    data: bytes
    info: SampleInfo

    @property
    def source_timestamp_ns(self) -> int:
        return int(self.info.source_timestamp)

    @property
    def publication_handle(self) -> int:
        return int(self.info.publication_handle)


class Reader(Generic[M]):
    """A DDS reader of one ROS type that takes raw CDR bytes and decodes them when asked."""

    def __init__(
        self,
        participant: Participant,
        topic: str,
        message_type: type[M],
        qos: QosProfile,
        user_data: str | None = None,
    ) -> None:
        self.topic_name = topic
        self.message_type = message_type
        self.qos = qos
        self._topic = participant.topic(topic, message_type)
        self._reader: DataReader[Any] = DataReader(participant.dds, self._topic, qos.to_dds(user_data))
        self._mask = SampleState.Any | ViewState.Any | InstanceState.Any

    @property
    def type_name(self) -> str:
        return dds_type_name(self.message_type)

    def take_raw(self, limit: int = 256) -> list[RawSample]:
        """Every valid sample waiting (at most `limit`), oldest first."""
        found = ddspy_take(self._reader._ref, self._mask, limit)
        if isinstance(found, int):
            raise DDSException(found, f"taking from {self.topic_name}")
        return [RawSample(bytes(data), info) for data, info in found if info.valid_data]

    def take(self, limit: int = 256) -> list[tuple[M, RawSample]]:
        return [(self.decode(raw.data), raw) for raw in self.take_raw(limit)]

    def decode(self, data: bytes) -> M:
        message: M = self.message_type.deserialize(data)
        return message

    def matched_writers(self) -> list[DcpsEndpoint]:
        found = []
        for handle in self._reader.get_matched_publications():
            endpoint = self._reader.get_matched_publication_data(handle)
            if endpoint is not None:
                found.append(endpoint)
        return found

    def matched_writer(self, handle: int) -> DcpsEndpoint | None:
        """The matched writer of an instance handle (a sample's publication_handle); None once it is gone."""
        try:
            endpoint: DcpsEndpoint | None = self._reader.get_matched_publication_data(handle)
        except DDSException:
            return None
        return endpoint

    def matched_count(self) -> int:
        return len(self._reader.get_matched_publications())

    def instance_handle(self) -> int:
        return int(self._reader.get_instance_handle()) & UINT64_MASK

    def close(self) -> None:
        self._reader.__del__()


class Writer(Generic[M]):
    """A DDS writer of one ROS type; `write_raw` sends bytes another encoder made (the fast paths)."""

    def __init__(
        self,
        participant: Participant,
        topic: str,
        message_type: type[M],
        qos: QosProfile,
        user_data: str | None = None,
    ) -> None:
        self.topic_name = topic
        self.message_type = message_type
        self.qos = qos
        self._topic = participant.topic(topic, message_type)
        self._writer: DataWriter[Any] = DataWriter(participant.dds, self._topic, qos.to_dds(user_data))

    @property
    def type_name(self) -> str:
        return dds_type_name(self.message_type)

    def write(self, message: M) -> None:
        self.write_raw(message.serialize(use_version_2=False))

    def write_raw(self, data: bytes) -> None:
        if not data.startswith(CDR_LE_HEADER):
            raise ValueError(f"{self.topic_name}: not XCDR1 little-endian data ({data[:4].hex()})")
        padded = data.ljust((len(data) + 3) & ~3, b"\0")  # the library's own writer pads to 4 bytes too
        result = ddspy_write(self._writer._ref, padded)
        if result < 0:
            raise DDSException(result, f"writing {self.topic_name}")

    def matched_readers(self) -> list[DcpsEndpoint]:
        found = []
        for handle in self._writer.get_matched_subscriptions():
            endpoint = self._writer.get_matched_subscription_data(handle)
            if endpoint is not None:
                found.append(endpoint)
        return found

    def matched_count(self) -> int:
        return len(self._writer.get_matched_subscriptions())

    def instance_handle(self) -> int:
        """The writer's 64-bit instance handle, unsigned (rmw_cyclonedds' client id in a request header)."""
        return int(self._writer.get_instance_handle()) & UINT64_MASK

    def close(self) -> None:
        self._writer.__del__()


@dataclass
class Publication:
    """A writer some participant announced (DCPSPublication): its topic and type, with ROS names."""

    key: str
    participant_key: str
    topic: str
    type_name: str
    transient_local: bool = False

    @property
    def ros_topic(self) -> str:
        return ros_topic_of(self.topic)

    @property
    def ros_type(self) -> str:
        return ros_type_name(self.type_name)


class Participant:
    """One DDS domain participant (a ROS 2 context) on a configured domain; makes readers and writers and
    watches the writers the domain announces (for topics published with another type)."""

    def __init__(self, config: DdsConfig) -> None:
        self.config = config
        self._domain_id: int | None = None
        try:
            _open_domain(config)
            self._domain_id = config.domain_id
            self.dds = DomainParticipant(config.domain_id)
        except DDSException as error:
            self._release_domain()
            raise PnavError(
                f"cannot join DDS domain {config.domain_id}: {error}",
                "check the Cyclone DDS configuration (interfaces, peers; docs/ros.md)",
            ) from None
        self._topics: dict[str, Topic[Any]] = {}
        self._publications: BuiltinDataReader | None = None
        self.announced: dict[str, Publication] = {}

    def topic(self, name: str, message_type: type[IdlStruct]) -> Topic[Any]:
        existing = self._topics.get(name)
        if existing is not None:
            if existing.data_type is not message_type:
                raise PnavError(
                    f"DDS topic {name} is already used with {dds_type_name(existing.data_type)} in this "
                    f"process, not {dds_type_name(message_type)}",
                    "use one type per topic",
                )
            return existing
        created: Topic[Any] = Topic(self.dds, name, message_type)
        self._topics[name] = created
        return created

    def reader(
        self, topic: str, message_type: type[M], qos: QosProfile, user_data: str | None = None
    ) -> Reader[M]:
        return Reader(self, topic, message_type, qos, user_data)

    def writer(
        self, topic: str, message_type: type[M], qos: QosProfile, user_data: str | None = None
    ) -> Writer[M]:
        return Writer(self, topic, message_type, qos, user_data)

    def publications(self) -> dict[str, Publication]:
        """Every writer announced on the domain so far (key -> publication), ours included; writers that
        are gone are removed."""
        if self._publications is None:
            self._publications = BuiltinDataReader(self.dds, BuiltinTopicDcpsPublication)
        for sample in self._publications.take(256):
            key = str(sample.key)
            if sample.sample_info.instance_state != InstanceState.Alive:
                self.announced.pop(key, None)
                continue
            durability = sample.qos[Policy.Durability] if sample.qos is not None else None
            self.announced[key] = Publication(
                key,
                str(sample.participant_key),
                str(sample.topic_name),
                str(sample.type_name),
                durability == Policy.Durability.TransientLocal,
            )
        return self.announced

    def close(self) -> None:
        """Deletes the participant and everything it made (peers see its writers and readers go at once)."""
        dds = getattr(self, "dds", None)
        if dds is not None:
            dds.__del__()
            self.dds = None  # type: ignore[assignment]
        self._topics.clear()
        self._publications = None
        self._release_domain()

    def _release_domain(self) -> None:
        if self._domain_id is not None:
            _close_domain(self._domain_id)
            self._domain_id = None


# Cyclone holds one configuration per domain id and process: participants of one process share it.
_DOMAINS: dict[int, tuple[Domain, str, int]] = {}


def _open_domain(config: DdsConfig) -> None:
    text = config.cyclone_config()
    held = _DOMAINS.get(config.domain_id)
    if held is None:
        _DOMAINS[config.domain_id] = (Domain(config.domain_id, text), text, 1)
        return
    domain, held_text, users = held
    if held_text != text:
        raise PnavError(
            f"DDS domain {config.domain_id} is already open in this process with another configuration",
            "use one Cyclone DDS configuration per domain in a process",
        )
    _DOMAINS[config.domain_id] = (domain, held_text, users + 1)


def _close_domain(domain_id: int) -> None:
    domain, text, users = _DOMAINS[domain_id]
    if users > 1:
        _DOMAINS[domain_id] = (domain, text, users - 1)
        return
    del _DOMAINS[domain_id]
    domain.__del__()


def wait_until(condition: Callable[[], bool], timeout_s: float, step_s: float = 0.005) -> bool:
    """Checks `condition` until it holds or `timeout_s` passed (bounded; the step is not a delay to hope
    on: the caller states what it waits for). True when it held."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(step_s)


def user_data_value(endpoint: DcpsEndpoint, key: str) -> str | None:
    """The value of `key=value;` in an endpoint's USER_DATA (rmw_cyclonedds' clientid, serviceid)."""
    for policy in endpoint.qos:
        if isinstance(policy, Policy.Userdata):
            text = bytes(policy.data).decode("ascii", "replace")
            for pair in text.split(";"):
                name, sep, value = pair.partition("=")
                if sep and name.strip() == key:
                    return value
    return None


def split_peers(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in re.split(r"[+ ]", text) if part.strip())


class DomainLock:
    """A ROS domain id held by this process (an flock on DOMAIN_LOCK_DIR/<id>.lock) until close()."""

    def __init__(self, domain: int, handle: IO[str]) -> None:
        self.domain = domain
        self._handle = handle

    @classmethod
    def free(cls, first_domain: int, fix: str) -> DomainLock:
        """A domain id in first_domain..MAX_DOMAIN_ID that nobody on this machine holds; fix: what the
        one-line error says when every id is held."""
        DOMAIN_LOCK_DIR.mkdir(exist_ok=True)
        candidates = list(range(first_domain, MAX_DOMAIN_ID + 1))
        random.Random(os.getpid()).shuffle(candidates)
        for domain in candidates:
            handle = (DOMAIN_LOCK_DIR / f"{domain}.lock").open("w")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            return cls(domain, handle)
        raise PnavError(f"every ROS domain id {first_domain}..{MAX_DOMAIN_ID} is held on this machine", fix)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            fcntl.flock(self._handle, fcntl.LOCK_UN)
        self._handle.close()
