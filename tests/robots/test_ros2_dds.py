"""The ros2 robot and the ros2 frame source against a real DDS participant in another process.

The peer process defines its own copies of the ROS 2 types (plain ``sequence<uint8>`` image
data, as a ROS node announces it), so these tests check wire compatibility, not only a
round trip through our own definitions. All traffic stays on the loopback interface, on a
domain id of its own per test, and every wait is bounded.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from guidenav.control.robot_gate import HOLD_EVENT, READY_EVENT  # noqa: E402
from guidenav.control.safe_driver import SafeDriver
from guidenav.control.safety import SafetyConfig, SafetyInputs, SafetyLayer  # noqa: E402
from guidenav.control.speed_profile import SpeedProfileConfig  # noqa: E402
from guidenav.errors import GuideNavError, SourceError  # noqa: E402
from guidenav.robots import create_robot  # noqa: E402
from guidenav.sources import open_source  # noqa: E402
from guidenav.sources.ros2 import (  # noqa: E402
    camera_info_topic,
    decode_image,
    intrinsics_from_camera_info,
)
from guidenav.transport import msgs  # noqa: E402
from guidenav.transport.participant import ros2_topic_name, wait_until  # noqa: E402
from guidenav.traveller.commands import TravellerCommand, TravellerControl  # noqa: E402
from guidenav.traveller.topic import DdsEventPublisher, DdsTravellerCommands, TravellerTopicConfig  # noqa: E402
from guidenav.types import CameraIntrinsics, Command, LocalizerState  # noqa: E402

PEER_TYPES = """
from dataclasses import dataclass
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as t
from cyclonedds.idl import IdlStruct

@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: t.int32
    nanosec: t.uint32

@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str

@dataclass
@annotate.final
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str

@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: t.float64
    y: t.float64
    z: t.float64

@dataclass
@annotate.final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3

@dataclass
@annotate.final
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist

@dataclass
@annotate.final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: t.float64
    y: t.float64
    z: t.float64

@dataclass
@annotate.final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: t.float64
    y: t.float64
    z: t.float64
    w: t.float64

@dataclass
@annotate.final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion

@dataclass
@annotate.final
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose
    covariance: t.array[t.float64, 36]

@dataclass
@annotate.final
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist
    covariance: t.array[t.float64, 36]

@dataclass
@annotate.final
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header
    child_frame_id: str
    pose: PoseWithCovariance
    twist: TwistWithCovariance

@dataclass
@annotate.final
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: t.uint32
    y_offset: t.uint32
    height: t.uint32
    width: t.uint32
    do_rectify: bool

@dataclass
@annotate.final
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header
    height: t.uint32
    width: t.uint32
    distortion_model: str
    d: t.sequence[t.float64]
    k: t.array[t.float64, 9]
    r: t.array[t.float64, 9]
    p: t.array[t.float64, 12]
    binning_x: t.uint32
    binning_y: t.uint32
    roi: RegionOfInterest

@dataclass
@annotate.final
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header
    height: t.uint32
    width: t.uint32
    encoding: str
    is_bigendian: t.uint8
    step: t.uint32
    data: t.sequence[t.uint8]

@dataclass
@annotate.final
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: t.sequence[t.uint8]
"""

# Receives Twists on rt/guidenav_test/cmd_vel (rmw default QoS) until the stream has been quiet for 1 s.
TWIST_LISTENER = (
    PEER_TYPES
    + """
import json, sys, time
from cyclonedds.domain import DomainParticipant
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
participant = DomainParticipant(int(sys.argv[1]))
# Reliable and volatile like rmw's default; a deeper history than 10 so a descheduled peer loses nothing.
qos = Qos(Policy.Reliability.Reliable(0), Policy.Durability.Volatile, Policy.History.KeepLast(100))
stamped = sys.argv[3] == "stamped"
message_type = TwistStamped if stamped else Twist
reader = DataReader(participant, Topic(participant, "rt/guidenav_test/cmd_vel", message_type), qos)
received, last, deadline = [], None, time.monotonic() + float(sys.argv[2])
while time.monotonic() < deadline and (last is None or time.monotonic() - last < 1.0):
    for s in reader.take(10):
        if not hasattr(s, "header" if stamped else "linear"):
            continue
        if stamped:
            assert s.header.frame_id == "base_link" and s.header.stamp.sec > 1_600_000_000, s.header
            s = s.twist
        received.append([s.linear.x, s.linear.y, s.linear.z, s.angular.x, s.angular.y, s.angular.z])
        last = time.monotonic()
    time.sleep(0.005)
print(json.dumps(received), flush=True)
"""
)

# Publishes a 32x24 bgr8 Image with padded rows, the same picture as PNG on .../compressed, and odometry.
IMAGE_PUBLISHER = (
    PEER_TYPES
    + """
import math, sys, time
import cv2, numpy as np
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.topic import Topic
participant = DomainParticipant(int(sys.argv[1]))
qos = Qos(Policy.Reliability.BestEffort, Policy.Durability.Volatile, Policy.History.KeepLast(5))
raw = DataWriter(participant, Topic(participant, "rt/guidenav_test/image", Image), qos)
png = DataWriter(participant, Topic(participant, "rt/guidenav_test/image/compressed", CompressedImage), qos)
odom = DataWriter(participant, Topic(participant, "rt/guidenav_test/odom", Odometry), qos)
info = DataWriter(participant, Topic(participant, "rt/guidenav_test/camera_info", CameraInfo), qos)
k = [30.0, 0.0, 16.5, 0.0, 31.0, 12.5, 0.0, 0.0, 1.0]
p = [30.0, 0.0, 16.5, 0.0, 0.0, 31.0, 12.5, 0.0, 0.0, 0.0, 1.0, 0.0]
roi = RegionOfInterest(0, 0, 0, 0, False)
calibration = CameraInfo(Header(Time(0, 0), "camera"), 24, 32, "plumb_bob", [0.1, 0.0, 0.0, 0.0, 0.0], k,
                         [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], p, 0, 0, roi)
zero = Vector3(0.0, 0.0, 0.0)
quarter = Quaternion(0.0, 0.0, math.sin(0.25), math.cos(0.25))  # yaw 0.5 rad
pose = PoseWithCovariance(Pose(Point(2.0, -1.0, 0.0), quarter), [0.0] * 36)
still = TwistWithCovariance(Twist(zero, zero), [0.0] * 36)
odometry = Odometry(Header(Time(0, 0), "odom"), "base_link", pose, still)
rgb = np.zeros((24, 32, 3), np.uint8)
rgb[:, :, 0] = np.arange(32, dtype=np.uint8)[None, :] * 8   # red ramps left to right
rgb[:, :, 1] = np.arange(24, dtype=np.uint8)[:, None] * 10  # green ramps top to bottom
rgb[:, :, 2] = 200
bgr = np.ascontiguousarray(rgb[:, :, ::-1])
padded = np.zeros((24, 32 * 3 + 4), np.uint8)
padded[:, : 32 * 3] = bgr.reshape(24, -1)
encoded = bytes(cv2.imencode(".png", bgr)[1])
deadline, n = time.monotonic() + float(sys.argv[2]), 0
while time.monotonic() < deadline:
    header = Header(Time(1000 + n, 500_000_000), "camera")
    raw.write(Image(header, 24, 32, "bgr8", 0, 32 * 3 + 4, list(padded.tobytes())))
    png.write(CompressedImage(header, "png", list(encoded)))
    odom.write(odometry)
    info.write(calibration)
    n += 1
    time.sleep(0.05)
"""
)

# Sends traveller commands once our reader is there, then prints the events we announce.
TRAVELLER_PEER = (
    PEER_TYPES
    + """
import json, sys, time
from cyclonedds.core import Listener
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
participant = DomainParticipant(int(sys.argv[1]))
qos = Qos(Policy.Reliability.Reliable(100_000_000), Policy.Durability.Volatile, Policy.History.KeepLast(10))
matched = []
writer = DataWriter(participant, Topic(participant, "rt/guidenav/traveller_command", String), qos,
                    listener=Listener(on_publication_matched=lambda w, s: matched.append(s.current_count)))
events = DataReader(participant, Topic(participant, "rt/guidenav/events", String), qos)
deadline = time.monotonic() + float(sys.argv[2])
while not (matched and matched[-1] > 0) and time.monotonic() < deadline:
    time.sleep(0.01)
for text in ("start", "pause", "fly away", "RESUME", "stop"):
    writer.write(String(text))
received = []
while len(received) < 2 and time.monotonic() < deadline:
    received += [json.loads(s.data) for s in events.take(10) if hasattr(s, "data")]
    time.sleep(0.01)
print(json.dumps(received), flush=True)
"""
)

# A ROS 2 base: odometry on rt/guidenav_test/odom (50 Hz, its twist the "measured" speed), and a
# cmd_vel subscription made only when told; state set and Twists read back through stdin/stdout.
ROS_BASE = (
    PEER_TYPES
    + """
import json, sys, threading, time
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
participant = DomainParticipant(int(sys.argv[1]))
reliable = Qos(Policy.Reliability.Reliable(0), Policy.Durability.Volatile, Policy.History.KeepLast(100))
odom_writer = DataWriter(participant, Topic(participant, "rt/guidenav_test/odom", Odometry), reliable)
cmd_vel = Topic(participant, "rt/guidenav_test/cmd_vel", Twist)
base = {"odom": True, "speed": 0.0, "reader": None}
received, lock, done = [], threading.Lock(), threading.Event()
def commands():
    for line in sys.stdin:
        order = json.loads(line)
        with lock:
            base.update(order.get("set", {}))
            if order.get("subscribe") and base["reader"] is None:
                base["reader"] = DataReader(participant, cmd_vel, reliable)
            if order.get("received"):
                print("RECEIVED " + json.dumps(received), flush=True)
    done.set()
threading.Thread(target=commands, daemon=True).start()
zero = Vector3(0.0, 0.0, 0.0)
pose = PoseWithCovariance(Pose(Point(0.0, 0.0, 0.0), Quaternion(0.0, 0.0, 0.0, 1.0)), [0.0] * 36)
deadline = time.monotonic() + float(sys.argv[2])
while not done.is_set() and time.monotonic() < deadline:
    with lock:
        if base["reader"] is not None:
            received.extend(s.linear.x for s in base["reader"].take(100) if hasattr(s, "linear"))
        publish, speed = base["odom"], base["speed"]
    if publish:
        twist = TwistWithCovariance(Twist(Vector3(speed, 0.0, 0.0), zero), [0.0] * 36)
        odom_writer.write(Odometry(Header(Time(0, 0), "odom"), "base_link", pose, twist))
    time.sleep(0.02)
"""
)

CALIBRATION = CameraIntrinsics(fx=30.0, fy=31.0, cx=16.5, cy=12.5, width=32, height=24)
EXPECTED_RGB = np.zeros((24, 32, 3), np.uint8)
EXPECTED_RGB[:, :, 0] = np.arange(32, dtype=np.uint8)[None, :] * 8
EXPECTED_RGB[:, :, 1] = np.arange(24, dtype=np.uint8)[:, None] * 10
EXPECTED_RGB[:, :, 2] = 200


def start_peer(script: str, *args: object) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )


def finish_peer(peer: subprocess.Popen, timeout_s: float) -> str:
    try:
        out, err = peer.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        peer.kill()
        out, err = peer.communicate()
        pytest.fail(f"DDS peer did not finish within {timeout_s} s; stderr: {err[-500:]}")
    assert peer.returncode == 0, f"DDS peer failed: {err[-1000:]}"
    return out


@pytest.mark.timeout(30)
@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_ros2_robot_twist_stream_reaches_a_separate_participant(dds_domain, stamped):
    peer = start_peer(TWIST_LISTENER, dds_domain, 12.0, "stamped" if stamped else "plain")
    try:
        settings = {"domain_id": dds_domain, "topic": "/guidenav_test/cmd_vel", "wait_for_subscriber_s": 10.0}
        robot = create_robot("ros2", {**settings, "stamped": stamped})
        assert robot.subscribers == 1
        assert robot.command_timeout_s == 0.5 and "cmd_vel" in robot.timeout_note
        sent = [(0.05 * i, -0.1 * i) for i in range(1, 9)]
        for v, w in sent:
            robot.send(Command(v, w, "test"))
            time.sleep(0.02)
        robot.send(Command(float("nan"), 0.3))  # refused at the hardware boundary: becomes a zero
        robot.send(Command(0.2, 0.1))
        robot.close()  # publishes the final zero and waits for its acknowledgement
        robot.close()  # idempotent
        with pytest.raises(GuideNavError):
            robot.send(Command(0.1, 0.0))
        received = json.loads(finish_peer(peer, 15.0))
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.communicate()
    expected = [[v, 0.0, 0.0, 0.0, 0.0, w] for v, w in sent] + [[0.0] * 6, [0.2, 0, 0, 0, 0, 0.1], [0.0] * 6]
    np.testing.assert_array_equal(received, expected)  # float64 end to end: bit-exact


@pytest.mark.timeout(30)
def test_ros2_source_receives_images_and_odometry_from_a_separate_publisher(dds_domain):
    peer = start_peer(IMAGE_PUBLISHER, dds_domain, 20.0)
    try:
        for topic in ("/guidenav_test/image", "/guidenav_test/image/compressed"):
            opened = open_source(
                f"ros2:{topic}", domain_id=dds_domain, first_frame_timeout_s=10.0, camera_info_timeout_s=10.0
            )
            with opened as source:
                assert source.intrinsics == CALIBRATION  # from the sibling /guidenav_test/camera_info
                frames = []
                for frame in source:
                    frames.append(frame)
                    if len(frames) == 3:
                        break
            assert [f.index for f in frames] == [0, 1, 2]
            for frame in frames:
                assert frame.image.dtype == np.uint8 and frame.image.shape == (24, 32, 3)
                np.testing.assert_array_equal(frame.image, EXPECTED_RGB)
                assert frame.timestamp >= 1000.5 and frame.timestamp % 1.0 == pytest.approx(0.5)
                assert frame.odometry is None and frame.intrinsics == CALIBRATION
            assert frames[0].timestamp < frames[1].timestamp < frames[2].timestamp
        source = open_source(
            "ros2:/guidenav_test/image",
            domain_id=dds_domain,
            odom_topic="/guidenav_test/odom",
            first_frame_timeout_s=10.0,
            stall_timeout_s=0.5,
        )
        with source, pytest.raises(SourceError, match="no new image for 0.5 s") as info:
            for frame in source:
                if frame.odometry is not None:
                    odometry = frame.odometry
                    peer.kill()  # the camera goes away mid-stream
        assert (odometry.x, odometry.y, odometry.yaw) == pytest.approx((2.0, -1.0, 0.5))
        assert "\n" not in str(info.value)
    finally:
        peer.kill()
        peer.communicate()


@pytest.mark.timeout(30)
def test_traveller_commands_and_events_over_dds(dds_domain):
    config = TravellerTopicConfig(domain_id=dds_domain)
    peer = start_peer(TRAVELLER_PEER, dds_domain, 15.0)
    try:
        control = TravellerControl([DdsTravellerCommands(config)], wait_for_start=True)
        announcer = DdsEventPublisher(config)
        applied, deadline = [], time.monotonic() + 15.0
        while not control.stop_requested and time.monotonic() < deadline:
            applied += control.poll()
            time.sleep(0.01)
        assert wait_until(lambda: announcer.subscribers > 0, 10.0)
        announcer.write({"tick": 1, "wall_time_s": 1.8e9, "events": "started;no_deadman"})
        announcer.write({"tick": 2, "wall_time_s": 1.8e9 + 0.1, "events": ""})
        announcer.write({"tick": 3, "wall_time_s": 1.8e9 + 0.2, "events": "arrived"})
        announcer.close()  # waits (bounded) for the peer to acknowledge both events
        control.close()
        received = json.loads(finish_peer(peer, 15.0))
    finally:
        if peer.poll() is None:
            peer.kill()
            peer.communicate()
    assert applied == [
        TravellerCommand.START,
        TravellerCommand.PAUSE,
        TravellerCommand.RESUME,
        TravellerCommand.STOP,
    ]  # "fly away" is dropped, not fatal
    assert [(e["tick"], e["event"]) for e in received] == [(1, "started"), (1, "no_deadman"), (3, "arrived")]
    assert received[2]["text"] == "You have arrived." and received[2]["stamp"] == pytest.approx(1.8e9 + 0.2)


@pytest.mark.timeout(30)
def test_ros2_source_without_publisher_is_a_clear_error_not_a_hang(dds_domain):
    # A hang would trip the 30 s pytest-timeout; the source must give up after its own 0.3 s.
    source = open_source(
        "ros2:/guidenav_test/nobody",
        domain_id=dds_domain,
        first_frame_timeout_s=0.3,
        camera_info_timeout_s=0.2,
    )
    assert source.intrinsics is None
    with source, pytest.raises(SourceError, match="no publisher on DDS domain") as info:
        next(iter(source))
    assert "\n" not in str(info.value)


def test_unsupported_encoding_and_malformed_images_are_one_line_errors():
    header = msgs.Header(msgs.Time(1, 0), "cam")
    depth = msgs.Image(header, 2, 2, "16UC1", 0, 4, bytes(8))
    with pytest.raises(SourceError, match="encoding '16UC1' is not supported") as info:
        decode_image(depth, "ros2:/depth")
    assert "\n" not in str(info.value)
    short = msgs.Image(header, 2, 2, "rgb8", 0, 6, bytes(11))
    with pytest.raises(SourceError, match="malformed image"):
        decode_image(short, "ros2:/cam")
    mono = msgs.Image(header, 1, 2, "mono8", 0, 2, bytes([10, 250]))
    np.testing.assert_array_equal(decode_image(mono, "ros2:/cam"), [[[10] * 3, [250] * 3]])


def test_camera_info_topic_and_intrinsics_follow_ros_conventions():
    assert (
        camera_info_topic("/cam/image_raw")
        == camera_info_topic("/cam/image_raw/compressed")
        == "/cam/camera_info"
    )
    assert camera_info_topic("/image") == "/camera_info" and camera_info_topic("image") == "camera_info"
    info = msgs.CameraInfo(width=32, height=24, k=[30.0, 0, 16.5, 0, 31.0, 12.5, 0, 0, 1], p=[0.0] * 12)
    assert intrinsics_from_camera_info(info, rectified=False) == CALIBRATION
    assert intrinsics_from_camera_info(info, rectified=True) is None  # P all zeros: uncalibrated
    assert intrinsics_from_camera_info(msgs.CameraInfo(), rectified=False) is None


def test_ros2_names_and_configs_are_checked():
    assert ros2_topic_name("cmd_vel") == ros2_topic_name("/cmd_vel") == "rt/cmd_vel"
    assert ros2_topic_name("/camera/image_raw") == "rt/camera/image_raw"
    for bad in ("", "/", "a//b", "1cam", "cam vel", "cam-era"):
        with pytest.raises(GuideNavError):
            ros2_topic_name(bad)
    with pytest.raises(GuideNavError, match="unknown setting"):
        create_robot("ros2", {"topik": "cmd_vel"})
    with pytest.raises(GuideNavError, match="domain_id must be between 0 and 232"):
        create_robot("ros2", {"domain_id": 400})
    with pytest.raises(SourceError, match="ros2 source.message must be one of auto, image, compressed"):
        open_source("ros2:/cam", message="h264")
    with pytest.raises(SourceError, match="ros2 source.stall_timeout_s must be > 0"):
        open_source("ros2:/cam", stall_timeout_s=0)


def test_ros2_message_layout_matches_the_ros2_definitions():
    # Field order and widths as in the ROS 2 .msg files: a Twist is 6 float64 after the 4-byte CDR header.
    twist = msgs.Twist(msgs.Vector3(1.0, 2.0, 3.0), msgs.Vector3(4.0, 5.0, 6.0))
    blob = twist.serialize()
    assert len(blob) == 4 + 6 * 8
    np.testing.assert_array_equal(np.frombuffer(blob[4:], "<f8"), [1, 2, 3, 4, 5, 6])
    image = msgs.Image(msgs.Header(msgs.Time(7, 8), "f"), 1, 1, "rgb8", 0, 3, bytes([1, 2, 3]))
    back = msgs.Image.deserialize(image.serialize())
    assert back == image and isinstance(back.data, bytes)
    assert msgs.Twist.__idl_typename__ == "geometry_msgs::msg::dds_::Twist_"
    assert msgs.Time.from_seconds(12.9999999999) == msgs.Time(13, 0)


ROS2_SAMPLES = {
    "std_msgs/msg/String": msgs.String("start"),
    "rcl_interfaces/msg/Log": msgs.Log(
        msgs.Time(11, 12), 30, "guidenav.robots.ros2", "no subscriber", "ros2.py", "send", 7
    ),
    "geometry_msgs/msg/Twist": msgs.Twist(msgs.Vector3(1.0, 2.0, 3.0), msgs.Vector3(4.0, 5.0, 6.0)),
    "geometry_msgs/msg/TwistStamped": msgs.TwistStamped(
        msgs.Header(msgs.Time(5, 6), "base_link"), msgs.Twist(msgs.Vector3(0.5), msgs.Vector3(z=-0.25))
    ),
    "nav_msgs/msg/Odometry": msgs.Odometry(
        msgs.Header(msgs.Time(7, 8), "odom"),
        "base_link",
        msgs.PoseWithCovariance(
            msgs.Pose(msgs.Point(1.0, -2.0, 0.5), msgs.Quaternion(0.0, 0.0, 0.6, 0.8)),
            [float(i) for i in range(36)],
        ),
        msgs.TwistWithCovariance(msgs.Twist(msgs.Vector3(0.3), msgs.Vector3(z=0.1)), [0.5] * 36),
    ),
    "sensor_msgs/msg/Image": msgs.Image(
        msgs.Header(msgs.Time(1, 2), "cam"), 2, 3, "rgb8", 0, 9, bytes(range(18))
    ),
    "sensor_msgs/msg/CompressedImage": msgs.CompressedImage(
        msgs.Header(msgs.Time(3, 4), "cam"), "jpeg", b"\xff\xd8"
    ),
    "sensor_msgs/msg/CameraInfo": msgs.CameraInfo(
        msgs.Header(msgs.Time(9, 10), "cam"),
        24,
        32,
        "plumb_bob",
        [0.1, -0.2, 0.0, 0.0, 0.01],
        [30.0, 0, 16.5, 0, 31.0, 12.5, 0, 0, 1],
        [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
        [30.0, 0, 16.5, 0, 0, 31.0, 12.5, 0, 0, 0, 1, 0],
        1,
        2,
        msgs.RegionOfInterest(1, 2, 3, 4, True),
    ),
}


def _field_names(value) -> list[str]:
    """The message's fields: not its constants (``Log.DEBUG``), which rosbags keeps as fields."""
    return [f.name for f in dataclasses.fields(value) if not f.name.startswith("__") and not f.name.isupper()]


def _assert_same(ours, theirs) -> None:
    assert _field_names(ours) == _field_names(theirs)
    for name in _field_names(ours):
        mine, other = getattr(ours, name), getattr(theirs, name)
        if dataclasses.is_dataclass(mine):
            _assert_same(mine, other)
        elif isinstance(mine, (bytes, list)):
            np.testing.assert_array_equal(
                np.frombuffer(mine, np.uint8) if isinstance(mine, bytes) else mine, other
            )
        else:
            assert mine == other, name


@pytest.mark.parametrize("distro", ["ROS2_HUMBLE", "ROS2_JAZZY"])
@pytest.mark.parametrize("msgtype", sorted(ROS2_SAMPLES))
def test_message_types_match_the_official_ros2_definitions(distro, msgtype):
    # rosbags carries the .msg definitions of each distribution and its own CDR codec.
    typesys = pytest.importorskip("rosbags.typesys")
    store = typesys.get_typestore(getattr(typesys.Stores, distro))
    ours = ROS2_SAMPLES[msgtype]
    package, _, name = msgtype.split("/")
    assert type(ours).__idl_typename__ == f"{package}::msg::dds_::{name}_"
    theirs = store.deserialize_cdr(ours.serialize(), msgtype)
    _assert_same(ours, theirs)
    assert type(ours).deserialize(store.serialize_cdr(theirs, msgtype)) == ours


TRACKING = SafetyInputs(fresh_frame=True, localizer_state=LocalizerState.TRACKING)
LIMITS = SafetyConfig()


def drive_until(driver: SafeDriver, until, timeout_s: float = 5.0) -> list:
    """(now, decision) of each 20 Hz tick towards 0.5 m/s, until ``until(decision)`` or ``timeout_s``."""
    ticks, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        now = time.monotonic()
        ticks.append((now, driver.drive(Command(0.5, 0.0, "test"), TRACKING, now)))
        if until(ticks[-1][1]):
            break
        time.sleep(0.05)
    return ticks


def _measured_v(robot) -> float | None:
    state = robot.state()
    return None if state is None else state.v_mps


def held(decision) -> bool:
    return decision.command.reason.startswith("robot:")


def assert_ramps_from(ticks: list, measured: float) -> None:
    (t_held, last_held), (t_ready, ready) = ticks[-2:]
    assert held(last_held) and not held(ready) and READY_EVENT in ready.events
    step = LIMITS.accel_v * min(t_ready - t_held, LIMITS.max_dt_s)
    # on from the measured speed, the acceleration building up by the speed profile's jerk
    assert measured < ready.command.v <= measured + step + 1e-9


@pytest.mark.timeout(60)
def test_ros2_robot_moves_only_with_a_subscriber_and_fresh_odometry(dds_domain):
    peer = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(ROS_BASE), str(dds_domain), "40"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ),
    )

    def order(**fields) -> None:
        peer.stdin.write(json.dumps(fields) + "\n")
        peer.stdin.flush()

    try:
        robot = create_robot(
            "ros2",
            {
                "domain_id": dds_domain,
                "topic": "/guidenav_test/cmd_vel",
                "odom_topic": "/guidenav_test/odom",
                "wait_for_subscriber_s": 0.0,
            },
        )
        driver = SafeDriver(robot, SafetyLayer(LIMITS))
        # The base's controller is late: odometry comes, nobody subscribes to cmd_vel yet.
        waiting = drive_until(driver, lambda d: False, timeout_s=1.0)
        assert all(held(d) and d.command.v == 0.0 for _, d in waiting)
        said = [e for _, d in waiting for e in d.events if e.startswith(HOLD_EVENT)]
        assert said[-1] == f"{HOLD_EVENT}:no cmd_vel subscriber" and said.count(said[-1]) == 1
        # Its base creeps at 0.2 m/s (pushed, or its own controller), and then it subscribes: the
        # speed is measured first, so that the ramp's start is known whatever discovery's pace.
        order(set={"speed": 0.2})
        waiting += drive_until(driver, lambda d: _measured_v(robot) == pytest.approx(0.2), timeout_s=5.0)
        assert _measured_v(robot) == pytest.approx(0.2)
        order(subscribe=True)
        late = drive_until(driver, lambda d: not held(d), timeout_s=10.0)
        assert_ramps_from(waiting + late, 0.2)
        ticks = late[-1:] + drive_until(driver, lambda d: d.command.v >= 0.4)
        order(set={"odom": False})  # the odometry stops
        ticks += drive_until(driver, lambda d: held(d) and d.command.v == 0.0)
        ticks += drive_until(driver, lambda d: False, timeout_s=0.3)
        for (t0, before), (t1, after) in zip(ticks, ticks[1:], strict=False):
            assert before.command.v - after.command.v <= SpeedProfileConfig().decel_max * (t1 - t0) + 1e-9
        assert any(f"{HOLD_EVENT}:odometry stale" in d.events for _, d in ticks)
        order(set={"odom": True, "speed": 0.35})
        back = drive_until(driver, lambda d: not held(d))
        assert_ramps_from(ticks + back, 0.35)
        sent = [d.command.v for _, d in ticks + back]
        deadline = time.monotonic() + 5.0
        while True:  # the zeros of the hold reached the base as well
            order(received=True)
            line = peer.stdout.readline()
            while line and not line.startswith("RECEIVED "):
                line = peer.stdout.readline()
            received = json.loads(line[len("RECEIVED "):])
            found = any(received[i : i + len(sent)] == sent for i in range(len(received)))
            if found or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert found
        driver.close()
    finally:
        peer.kill()
        peer.communicate()
