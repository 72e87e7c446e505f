"""Every ROS 2 type pnav reads or writes encodes to the bytes rosbags' own ROS 2 serializer makes.

rosbags' serializer and its type store (Humble's definitions, generated from the ROS 2 .msg files) are a
peer no one here wrote; pnav.ros.ros2.msgs is our one definition of each type, encoded by Cyclone DDS's
Python serializer. The service types carry rmw_cyclonedds' request header (uint64 guid, int64 seq) before
the payload, which rosbags has no notion of: the payload after it must equal rosbags' bytes of the service
half as a message, and the header must sit where rmw_cyclonedds_cpp's serializer puts it.
"""

from __future__ import annotations

import random
import struct
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from pnav.agent.bag_inputs import NAV2_PARTICLE_CLOUD_MSG, NAV2_PARTICLE_MSG
from pnav.ros.ros2 import msgs

DATA = Path(__file__).parent / "data" / "rcl_interfaces"
SAMPLES_PER_TYPE = 6
NUMPY_TYPES = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "uint8": np.uint8,
    "int8": np.int8,
    "uint16": np.uint16,
    "int16": np.int16,
    "uint32": np.uint32,
    "int32": np.int32,
    "uint64": np.uint64,
    "int64": np.int64,
    "float32": np.float32,
    "float64": np.float64,
}
INT_RANGES = {
    # ROS 2's byte is an octet (0..255); rosbags packs a lone byte field as a signed char: 0..127 is the
    # range on which both mean the same bits (DiagnosticStatus.level uses 0..3).
    "byte": (0, 127),
    "char": (0, 255),
    "uint8": (0, 255),
    "int8": (-128, 127),
    "uint16": (0, 65535),
    "int16": (-32768, 32767),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}


def reference_store() -> Any:
    """Humble's standard types, nav2_msgs' particles and both halves of the two rcl_interfaces services."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types = get_types_from_msg(NAV2_PARTICLE_MSG, "nav2_msgs/msg/Particle")
    types.update(get_types_from_msg(NAV2_PARTICLE_CLOUD_MSG, "nav2_msgs/msg/ParticleCloud"))
    for service in ("SetParameters", "GetParameters"):
        request, response = (DATA / f"{service}.srv").read_text(encoding="utf-8").split("\n---\n")
        for half, text in (("Request", request), ("Response", response)):
            types.update(get_types_from_msg(text, reference_name(f"rcl_interfaces/srv/{service}_{half}")))
    store.register(types)
    return store


def reference_name(typename: str) -> str:
    """rosbags' name of a type: a service half is registered as a message of its package (so that
    `Parameter` in SetParameters.srv resolves to rcl_interfaces/msg/Parameter, as rosidl resolves it)."""
    return typename.replace("/srv/", "/msg/")


STORE = reference_store()


def _primitive(kind: str, rng: random.Random) -> Any:
    if kind == "bool":
        return rng.random() < 0.5
    if kind == "float32":
        return struct.unpack("<f", struct.pack("<f", rng.uniform(-1e4, 1e4)))[0]
    if kind == "float64":
        return rng.choice([rng.uniform(-1e6, 1e6), 0.0, -0.0, float("inf")])
    if kind == "string":
        return "".join(rng.choice("abcxyz_/0189 ") for _ in range(rng.randint(0, 9)))
    low, high = INT_RANGES[kind]
    return rng.choice([low, high, rng.randint(low, high), 0])


def random_tree(typename: str, rng: random.Random) -> dict[str, Any]:
    """Field name -> value for one message of `typename`, following rosbags' definition of it."""
    _, fields = STORE.fielddefs[typename]
    return {name: _random_value(node, rng) for name, node in fields}


def _random_value(node: Any, rng: random.Random) -> Any:
    kind, spec = node
    if kind == Nodetype.BASE:
        return _primitive(spec[0], rng)
    if kind == Nodetype.NAME:
        return random_tree(spec, rng)
    element, size = spec
    count = size if kind == Nodetype.ARRAY else rng.choice([0, 1, 3, 5])
    return [_random_value(element, rng) for _ in range(count)]


def to_rosbags(typename: str, tree: dict[str, Any]) -> Any:
    _, fields = STORE.fielddefs[typename]
    return STORE.types[typename](**{name: _rosbags_value(node, tree[name]) for name, node in fields})


def _rosbags_value(node: Any, value: Any) -> Any:
    kind, spec = node
    if kind == Nodetype.BASE:
        return value
    if kind == Nodetype.NAME:
        return to_rosbags(spec, value)
    element_kind, element_spec = spec[0]
    if element_kind == Nodetype.BASE and element_spec[0] != "string":
        return np.array(value, dtype=NUMPY_TYPES[element_spec[0]])
    return [_rosbags_value(spec[0], item) for item in value]


def to_ours(message_type: type[Any], tree: dict[str, Any]) -> Any:
    hints = typing.get_type_hints(message_type, include_extras=True)
    values = {}
    for name, value in tree.items():
        hint = hints[name]
        element = _struct_element(hint)
        if isinstance(hint, type) and issubclass(hint, msgs.IdlStruct):
            values[name] = to_ours(hint, value)
        elif element is not None:
            values[name] = [to_ours(element, item) for item in value]
        else:
            values[name] = value
    return message_type(**values)


def _struct_element(hint: Any) -> type[Any] | None:
    for meta in getattr(hint, "__metadata__", ()):
        subtype = getattr(meta, "subtype", None)
        if isinstance(subtype, type) and issubclass(subtype, msgs.IdlStruct):
            return subtype
    return None


MESSAGE_NAMES = [msgs.ros_type_name(msgs.dds_type_name(cls)) for cls in msgs.MESSAGE_TYPES]
SERVICE_NAMES = [msgs.ros_type_name(msgs.dds_type_name(cls)) for cls in msgs.SERVICE_TYPES]


@pytest.mark.parametrize("typename", MESSAGE_NAMES)
def test_message_fields_are_the_ros_definition(typename: str) -> None:
    """GIVEN one of pnav's ROS 2 message types WHEN its fields are listed THEN they are rosbags' fields of
    that ROS type, in order and by name."""
    ours = msgs.BY_ROS_NAME[typename]
    _, fields = STORE.fielddefs[typename]
    assert list(ours.__dataclass_fields__) == [name for name, _ in fields]


@pytest.mark.parametrize("typename", MESSAGE_NAMES)
def test_message_bytes_equal_rosbags(typename: str) -> None:
    """GIVEN random messages of a type (seeded; edge values of every integer, strings, empty and
    filled sequences) WHEN pnav's type and rosbags serialize the same message THEN the CDR bytes are equal,
    and pnav's type decodes rosbags' bytes to the same message."""
    ours = msgs.BY_ROS_NAME[typename]
    rng = random.Random(typename)
    for _ in range(SAMPLES_PER_TYPE):
        tree = random_tree(typename, rng)
        reference = bytes(STORE.serialize_cdr(to_rosbags(typename, tree), typename))
        message = to_ours(ours, tree)
        assert message.serialize(use_version_2=False) == reference
        assert ours.deserialize(reference) == message


@pytest.mark.parametrize("typename", SERVICE_NAMES)
def test_service_bytes_are_rmw_header_then_rosbags_payload(typename: str) -> None:
    """GIVEN a service request or reply WHEN pnav serializes it THEN the encapsulation header is CDR LE, the
    next 16 bytes are the rmw_cyclonedds request header (guid uint64, seq int64, little-endian, as
    rmw_cyclonedds_cpp Serialization.cpp put_bytes them), and the rest is rosbags' payload bytes: with the
    header 16 bytes long, every later field keeps its 8-byte alignment."""
    ours = msgs.BY_ROS_NAME[typename]
    rng = random.Random(typename)
    payload = reference_name(typename)
    _, fields = STORE.fielddefs[payload]
    assert list(ours.__dataclass_fields__) == ["header"] + [name for name, _ in fields]
    for _ in range(SAMPLES_PER_TYPE):
        tree = random_tree(payload, rng)
        guid, seq = rng.randint(0, 2**64 - 1), rng.randint(1, 2**40)
        reference = bytes(STORE.serialize_cdr(to_rosbags(payload, tree), payload))
        message = to_ours(ours, tree)
        message.header = msgs.RequestHeader(guid=guid, seq=seq)
        data = message.serialize(use_version_2=False)
        assert data[:4] == reference[:4] == b"\x00\x01\x00\x00"
        assert data[4:20] == struct.pack("<Qq", guid, seq)
        assert data[20:] == reference[4:]
        assert ours.deserialize(data) == message


def test_every_type_is_checked() -> None:
    """GIVEN the types pnav defines WHEN the cross-check lists them THEN none is left out, and each DDS name
    follows rmw_cyclonedds' `<pkg>::msg::dds_::<Type>_` (services `::srv::dds_::<Srv>_Request_`)."""
    assert len(MESSAGE_NAMES) == len(msgs.MESSAGE_TYPES) and len(set(MESSAGE_NAMES)) == len(MESSAGE_NAMES)
    assert set(msgs.BY_ROS_NAME) == set(MESSAGE_NAMES) | set(SERVICE_NAMES)
    for cls in msgs.MESSAGE_TYPES:
        package, kind, dds, name = msgs.dds_type_name(cls).split("::")
        assert (
            (kind, dds) == ("msg", "dds_")
            and name.endswith("_")
            and package.endswith(("_msgs", "_interfaces"))
        )
    assert (
        msgs.dds_type_name(msgs.SetParametersRequest) == "rcl_interfaces::srv::dds_::SetParameters_Request_"
    )
    assert (
        msgs.dds_type_name(msgs.SetParametersResponse) == "rcl_interfaces::srv::dds_::SetParameters_Response_"
    )
