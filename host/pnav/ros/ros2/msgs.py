"""Every ROS 2 message type the agent and the virtual robot read or write, defined once, in the IDL layout
that rosidl generates from the ROS 2 definition (common_interfaces, rcl_interfaces and nav2_msgs of Humble;
these types are the same in Jazzy), as Cyclone DDS Python types.

A class's `typename` is the DDS type name rmw_cyclonedds_cpp gives the ROS type (`<pkg>::msg::dds_::<Type>_`,
`<pkg>::srv::dds_::<Srv>_Request_` / `_Response_`), its fields are the ROS fields in order with the ROS
names, and a sequence is `T[]`, an array `T[N]`. The wire form is XCDR1 little-endian (the 4-byte
encapsulation header 00 01 00 00, then plain CDR), which is what rmw_cyclonedds and rosbag2 both use:
tests/ros/ros2/test_cdr.py proves, for every type here, that the bytes equal what rosbags' own ROS 2
serializer makes of the same message.

Services carry rmw_cyclonedds' request header in front of the payload of both the request and the reply
(rmw_cyclonedds_cpp serdata.hpp `cdds_request_header_t`: uint64 guid, int64 seq, written as native
little-endian integers at the start of the CDR body): `RequestHeader` here, the first field of each
service type.

Python's defaults are ROS's (zeros, empty strings and sequences, identity quaternion), so a message can be
built from the fields that matter.
"""

# No `from __future__ import annotations`: cyclonedds reads these annotations at run time.

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated

from pnav.ros.ros2 import require_cyclonedds

require_cyclonedds()

from cyclonedds.idl import IdlStruct  # noqa: E402
from cyclonedds.idl import types as idl  # noqa: E402

Float32Seq = Annotated[Sequence[float], idl.sequence(idl.float32)]
Float64Seq = Annotated[Sequence[float], idl.sequence(idl.float64)]
Int64Seq = Annotated[Sequence[int], idl.sequence(idl.int64)]
Int8Seq = Annotated[Sequence[int], idl.sequence(idl.int8)]
ByteSeq = Annotated[Sequence[int], idl.sequence(idl.byte)]
BoolSeq = Annotated[Sequence[bool], idl.sequence(bool)]
StringSeq = Annotated[Sequence[str], idl.sequence(str)]
Float64x9 = Annotated[Sequence[float], idl.array(idl.float64, 9)]
Float64x12 = Annotated[Sequence[float], idl.array(idl.float64, 12)]
Float64x36 = Annotated[Sequence[float], idl.array(idl.float64, 36)]


def _zeros_9() -> list[float]:
    return [0.0] * 9


def _zeros_12() -> list[float]:
    return [0.0] * 12


def _zeros_36() -> list[float]:
    return [0.0] * 36


# builtin_interfaces ------------------------------------------------------------------------------------


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: idl.int32 = 0
    nanosec: idl.uint32 = 0


# std_msgs ----------------------------------------------------------------------------------------------


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class Bool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
    data: bool = False


@dataclass
class Int32(IdlStruct, typename="std_msgs::msg::dds_::Int32_"):
    data: idl.int32 = 0


@dataclass
class Float32(IdlStruct, typename="std_msgs::msg::dds_::Float32_"):
    data: idl.float32 = 0.0


@dataclass
class Float64(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: idl.float64 = 0.0


# geometry_msgs -----------------------------------------------------------------------------------------


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: idl.float64 = 0.0
    y: idl.float64 = 0.0
    z: idl.float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: idl.float64 = 0.0
    y: idl.float64 = 0.0
    z: idl.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: idl.float64 = 0.0
    y: idl.float64 = 0.0
    z: idl.float64 = 0.0
    w: idl.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PoseArray(IdlStruct, typename="geometry_msgs::msg::dds_::PoseArray_"):
    header: Header = field(default_factory=Header)
    poses: Annotated[Sequence[Pose], idl.sequence(Pose)] = field(default_factory=list)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: Float64x36 = field(default_factory=_zeros_36)


@dataclass
class PoseWithCovarianceStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"):
    header: Header = field(default_factory=Header)
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: Float64x36 = field(default_factory=_zeros_36)


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


# sensor_msgs -------------------------------------------------------------------------------------------


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    header: Header = field(default_factory=Header)
    angle_min: idl.float32 = 0.0
    angle_max: idl.float32 = 0.0
    angle_increment: idl.float32 = 0.0
    time_increment: idl.float32 = 0.0
    scan_time: idl.float32 = 0.0
    range_min: idl.float32 = 0.0
    range_max: idl.float32 = 0.0
    ranges: Float32Seq = field(default_factory=list)
    intensities: Float32Seq = field(default_factory=list)


@dataclass
class BatteryState(IdlStruct, typename="sensor_msgs::msg::dds_::BatteryState_"):
    POWER_SUPPLY_STATUS_UNKNOWN = 0
    POWER_SUPPLY_STATUS_DISCHARGING = 2
    POWER_SUPPLY_HEALTH_UNKNOWN = 0
    POWER_SUPPLY_HEALTH_GOOD = 1
    POWER_SUPPLY_HEALTH_OVERVOLTAGE = 4
    POWER_SUPPLY_HEALTH_UNSPEC_FAILURE = 5
    POWER_SUPPLY_TECHNOLOGY_UNKNOWN = 0

    header: Header = field(default_factory=Header)
    voltage: idl.float32 = 0.0
    temperature: idl.float32 = 0.0
    current: idl.float32 = 0.0
    charge: idl.float32 = 0.0
    capacity: idl.float32 = 0.0
    design_capacity: idl.float32 = 0.0
    percentage: idl.float32 = 0.0
    power_supply_status: idl.uint8 = 0
    power_supply_health: idl.uint8 = 0
    power_supply_technology: idl.uint8 = 0
    present: bool = False
    cell_voltage: Float32Seq = field(default_factory=list)
    cell_temperature: Float32Seq = field(default_factory=list)
    location: str = ""
    serial_number: str = ""


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: idl.uint32 = 0
    y_offset: idl.uint32 = 0
    height: idl.uint32 = 0
    width: idl.uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header = field(default_factory=Header)
    height: idl.uint32 = 0
    width: idl.uint32 = 0
    distortion_model: str = ""
    d: Float64Seq = field(default_factory=list)
    k: Float64x9 = field(default_factory=_zeros_9)
    r: Float64x9 = field(default_factory=_zeros_9)
    p: Float64x12 = field(default_factory=_zeros_12)
    binning_x: idl.uint32 = 0
    binning_y: idl.uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


# nav_msgs ----------------------------------------------------------------------------------------------


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class Path(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    header: Header = field(default_factory=Header)
    poses: Annotated[Sequence[PoseStamped], idl.sequence(PoseStamped)] = field(default_factory=list)


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs::msg::dds_::MapMetaData_"):
    map_load_time: Time = field(default_factory=Time)
    resolution: idl.float32 = 0.0
    width: idl.uint32 = 0
    height: idl.uint32 = 0
    origin: Pose = field(default_factory=Pose)


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs::msg::dds_::OccupancyGrid_"):
    header: Header = field(default_factory=Header)
    info: MapMetaData = field(default_factory=MapMetaData)
    data: Int8Seq = field(default_factory=list)


# tf2_msgs ----------------------------------------------------------------------------------------------


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: Annotated[Sequence[TransformStamped], idl.sequence(TransformStamped)] = field(
        default_factory=list
    )


# nav2_msgs ---------------------------------------------------------------------------------------------


@dataclass
class Particle(IdlStruct, typename="nav2_msgs::msg::dds_::Particle_"):
    pose: Pose = field(default_factory=Pose)
    weight: idl.float64 = 0.0


@dataclass
class ParticleCloud(IdlStruct, typename="nav2_msgs::msg::dds_::ParticleCloud_"):
    header: Header = field(default_factory=Header)
    particles: Annotated[Sequence[Particle], idl.sequence(Particle)] = field(default_factory=list)


# diagnostic_msgs ---------------------------------------------------------------------------------------


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3

    level: idl.byte = 0
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: Annotated[Sequence[KeyValue], idl.sequence(KeyValue)] = field(default_factory=list)


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: Annotated[Sequence[DiagnosticStatus], idl.sequence(DiagnosticStatus)] = field(
        default_factory=list
    )


# rcl_interfaces ----------------------------------------------------------------------------------------


class ParameterType:
    """rcl_interfaces/msg/ParameterType's constants."""

    PARAMETER_NOT_SET = 0
    PARAMETER_BOOL = 1
    PARAMETER_INTEGER = 2
    PARAMETER_DOUBLE = 3
    PARAMETER_STRING = 4


@dataclass
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: idl.uint8 = 0
    bool_value: bool = False
    integer_value: idl.int64 = 0
    double_value: idl.float64 = 0.0
    string_value: str = ""
    byte_array_value: ByteSeq = field(default_factory=list)
    bool_array_value: BoolSeq = field(default_factory=list)
    integer_array_value: Int64Seq = field(default_factory=list)
    double_array_value: Float64Seq = field(default_factory=list)
    string_array_value: StringSeq = field(default_factory=list)


@dataclass
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str = ""
    value: ParameterValue = field(default_factory=ParameterValue)


@dataclass
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool = False
    reason: str = ""


@dataclass
class RequestHeader(IdlStruct, typename="rmw_cyclonedds_cpp::RequestHeader"):
    """rmw_cyclonedds' service invocation header: the client's id (its request writer's instance handle in
    rmw_cyclonedds) and the request's sequence number; a reply repeats the request's."""

    guid: idl.uint64 = 0
    seq: idl.int64 = 0


@dataclass
class SetParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Request_"):
    header: RequestHeader = field(default_factory=RequestHeader)
    parameters: Annotated[Sequence[Parameter], idl.sequence(Parameter)] = field(default_factory=list)


@dataclass
class SetParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Response_"):
    header: RequestHeader = field(default_factory=RequestHeader)
    results: Annotated[Sequence[SetParametersResult], idl.sequence(SetParametersResult)] = field(
        default_factory=list
    )


@dataclass
class GetParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Request_"):
    header: RequestHeader = field(default_factory=RequestHeader)
    names: StringSeq = field(default_factory=list)


@dataclass
class GetParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Response_"):
    header: RequestHeader = field(default_factory=RequestHeader)
    values: Annotated[Sequence[ParameterValue], idl.sequence(ParameterValue)] = field(default_factory=list)


# names -------------------------------------------------------------------------------------------------

MESSAGE_TYPES: tuple[type[IdlStruct], ...] = (
    Time,
    Header,
    String,
    Bool,
    Int32,
    Float32,
    Float64,
    Vector3,
    Point,
    Quaternion,
    Pose,
    PoseStamped,
    PoseArray,
    PoseWithCovariance,
    PoseWithCovarianceStamped,
    Twist,
    TwistStamped,
    TwistWithCovariance,
    Transform,
    TransformStamped,
    LaserScan,
    BatteryState,
    RegionOfInterest,
    CameraInfo,
    Odometry,
    Path,
    MapMetaData,
    OccupancyGrid,
    TFMessage,
    Particle,
    ParticleCloud,
    KeyValue,
    DiagnosticStatus,
    DiagnosticArray,
    ParameterValue,
    Parameter,
    SetParametersResult,
)
SERVICE_TYPES: tuple[type[IdlStruct], ...] = (
    SetParametersRequest,
    SetParametersResponse,
    GetParametersRequest,
    GetParametersResponse,
)


def dds_type_name(message_type: type[IdlStruct]) -> str:
    """The DDS type name, as rmw_cyclonedds registers it (`sensor_msgs::msg::dds_::LaserScan_`)."""
    name: str = message_type.__idl_typename__
    return name


def ros_type_name(dds_name: str) -> str:
    """`sensor_msgs::msg::dds_::LaserScan_` -> `sensor_msgs/msg/LaserScan` (services:
    `rcl_interfaces::srv::dds_::SetParameters_Request_` -> `rcl_interfaces/srv/SetParameters_Request`);
    a name outside ROS 2's convention comes back as it is."""
    parts = dds_name.split("::")
    if len(parts) == 4 and parts[2] == "dds_" and parts[3].endswith("_"):
        return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"
    return dds_name


BY_ROS_NAME: dict[str, type[IdlStruct]] = {
    ros_type_name(dds_type_name(cls)): cls for cls in MESSAGE_TYPES + SERVICE_TYPES
}
