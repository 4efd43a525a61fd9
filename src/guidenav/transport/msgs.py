"""ROS 2 message types as Cyclone DDS IDL structs, wire-compatible with rmw_cyclonedds.

rmw_cyclonedds maps ``pkg/msg/Type`` to the DDS type ``pkg::msg::dds_::Type_`` and serialises
it as plain (XCDR1) CDR of a *final* struct, field by field in declaration order. These
definitions mirror the ROS 2 Humble/Jazzy ``.msg`` files exactly; a field out of order or of
the wrong width would not fail loudly, it would decode as garbage, so the interop test talks
to a separately defined copy in another process.

``uint8[]`` payloads (image bytes) are declared as ``sequence<uint8>``, which is what ROS
announces, but decoded straight into ``bytes``: the binding's generic path builds a Python
list of ints, which costs ~50 ms for one VGA image and would eat the repeat loop's budget.

No ``from __future__ import annotations`` here: the binding resolves field annotations at
class creation and cannot resolve postponed (string) ones such as ``types.uint32``.
"""

from dataclasses import dataclass, field

import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
from cyclonedds.idl import IdlStruct
from cyclonedds.idl._machinery import BytesMachine, PlainCdrV2SequenceOfPrimitiveMachine, StructMachine


def ros2_type_name(package: str, name: str) -> str:
    """``("geometry_msgs", "Twist")`` -> ``"geometry_msgs::msg::dds_::Twist_"`` (rmw_cyclonedds' mangling)."""
    return f"{package}::msg::dds_::{name}_"


@dataclass
@annotate.final
class Time(IdlStruct, typename=ros2_type_name("builtin_interfaces", "Time")):
    sec: types.int32 = 0
    nanosec: types.uint32 = 0

    @staticmethod
    def from_seconds(seconds: float) -> "Time":
        sec, nanosec = divmod(int(round(seconds * 1e9)), 1_000_000_000)
        return Time(sec, nanosec)

    def seconds(self) -> float:
        return self.sec + self.nanosec * 1e-9


@dataclass
@annotate.final
class Header(IdlStruct, typename=ros2_type_name("std_msgs", "Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@annotate.final
class String(IdlStruct, typename=ros2_type_name("std_msgs", "String")):
    data: str = ""


@dataclass
@annotate.final
class Vector3(IdlStruct, typename=ros2_type_name("geometry_msgs", "Vector3")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
@annotate.final
class Twist(IdlStruct, typename=ros2_type_name("geometry_msgs", "Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
@annotate.final
class TwistStamped(IdlStruct, typename=ros2_type_name("geometry_msgs", "TwistStamped")):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass
@annotate.final
class Point(IdlStruct, typename=ros2_type_name("geometry_msgs", "Point")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename=ros2_type_name("geometry_msgs", "Quaternion")):
    x: types.float64 = 0.0
    y: types.float64 = 0.0
    z: types.float64 = 0.0
    w: types.float64 = 1.0


@dataclass
@annotate.final
class Pose(IdlStruct, typename=ros2_type_name("geometry_msgs", "Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
@annotate.final
class PoseWithCovariance(IdlStruct, typename=ros2_type_name("geometry_msgs", "PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: types.array[types.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
class TwistWithCovariance(IdlStruct, typename=ros2_type_name("geometry_msgs", "TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: types.array[types.float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
@annotate.final
class Odometry(IdlStruct, typename=ros2_type_name("nav_msgs", "Odometry")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
@annotate.final
class Image(IdlStruct, typename=ros2_type_name("sensor_msgs", "Image")):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    encoding: str = ""
    is_bigendian: types.uint8 = 0
    step: types.uint32 = 0
    data: types.sequence[types.uint8] = b""


@dataclass
@annotate.final
class CompressedImage(IdlStruct, typename=ros2_type_name("sensor_msgs", "CompressedImage")):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: types.sequence[types.uint8] = b""


@dataclass
@annotate.final
class RegionOfInterest(IdlStruct, typename=ros2_type_name("sensor_msgs", "RegionOfInterest")):
    x_offset: types.uint32 = 0
    y_offset: types.uint32 = 0
    height: types.uint32 = 0
    width: types.uint32 = 0
    do_rectify: bool = False


@dataclass
@annotate.final
class CameraInfo(IdlStruct, typename=ros2_type_name("sensor_msgs", "CameraInfo")):
    header: Header = field(default_factory=Header)
    height: types.uint32 = 0
    width: types.uint32 = 0
    distortion_model: str = ""
    d: types.sequence[types.float64] = field(default_factory=list)
    k: types.array[types.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: types.array[types.float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: types.array[types.float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: types.uint32 = 0
    binning_y: types.uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@dataclass
@annotate.final
class Log(IdlStruct, typename=ros2_type_name("rcl_interfaces", "Log")):
    """A node's log line on ``/rosout``; ``level`` is rcl's (10 debug ... 50 fatal, Python's too)."""

    stamp: Time = field(default_factory=Time)
    level: types.uint8 = 20
    name: str = ""
    msg: str = ""
    file: str = ""
    function: str = ""
    line: types.uint32 = 0


def _decode_octets_as_bytes(message_type: type[IdlStruct], member: str) -> None:
    """Serialise and decode ``message_type.member`` (a ``sequence<uint8>``) as ``bytes``.

    Both encodings are the same on the wire (a 4-byte-aligned uint32 length, then the raw
    octets); only the Python representation changes. The type information announced in
    discovery still says ``sequence<uint8>``, so ROS 2 peers see the type they expect.
    """
    idl = message_type.__idl__
    idl.populate()
    for machine in (idl.v0_machine, idl.v2_machine):
        current = machine.members_machines.get(member) if isinstance(machine, StructMachine) else None
        if not isinstance(current, PlainCdrV2SequenceOfPrimitiveMachine) or current.size != 1:
            raise RuntimeError(
                f"cyclonedds internals changed: cannot decode {message_type.__name__}.{member} as bytes"
            )
        machine.members_machines[member] = BytesMachine()


_decode_octets_as_bytes(Image, "data")
_decode_octets_as_bytes(CompressedImage, "data")
