"""Bags as ROS 2 tools read them: decoded by mcap-ros2-support, with the twist, CameraInfo and TF."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from guidenav.geometry import CAM_TO_ROBOT, quaternion_xyzw, rotation_z
from guidenav.recording.bag_writer import RECORD_IMAGE_TOPIC, RECORD_INFO_TOPIC, RECORD_ODOM_TOPIC, BagWriter
from guidenav.types import CameraIntrinsics, Frame, Pose2D

reader = pytest.importorskip("mcap_ros2.reader")


def test_quaternions_of_known_rotations():
    assert quaternion_xyzw(np.eye(3)) == pytest.approx((0.0, 0.0, 0.0, 1.0))
    half = math.sqrt(0.5)
    assert quaternion_xyzw(rotation_z(math.pi / 2)) == pytest.approx((0.0, 0.0, half, half))
    x, y, z, w = quaternion_xyzw(rotation_z(math.pi))  # the trace-negative branch
    assert (abs(z), w) == pytest.approx((1.0, 0.0), abs=1e-9) and x == pytest.approx(0.0)
    q = quaternion_xyzw(CAM_TO_ROBOT)
    assert sum(c * c for c in q) == pytest.approx(1.0)


def test_a_recorded_bag_decodes_with_twist_camera_info_and_tf(tmp_path):
    intrinsics = CameraIntrinsics.from_fov(64, 48)
    bag_dir = tmp_path / "walk"
    with BagWriter(bag_dir, "mcap") as bag:
        bag.write_static_transform(0.0, "base_link", "camera", (0.0, 0.0, 0.4), CAM_TO_ROBOT)
        for k in range(5):
            t = 0.1 * k
            odometry = Pose2D(0.05 * k, 0.0, 0.02 * k)  # 0.5 m/s forward, 0.2 rad/s
            bag.write_camera_info(RECORD_INFO_TOPIC, t, intrinsics)
            bag.write_image(RECORD_IMAGE_TOPIC, Frame(np.full((48, 64, 3), 40 * k, np.uint8), t, k, odometry))
            bag.write_odometry(RECORD_ODOM_TOPIC, t, odometry)
    counts: dict[str, int] = {}
    twists, frames = [], set()
    for item in reader.read_ros2_messages(str(next(bag_dir.glob("*.mcap")))):
        counts[item.channel.topic] = counts.get(item.channel.topic, 0) + 1
        if item.channel.topic == RECORD_ODOM_TOPIC:
            twists.append(item.ros_msg.twist.twist)
        if item.channel.topic in ("/tf", "/tf_static"):
            frames |= {(tf.header.frame_id, tf.child_frame_id) for tf in item.ros_msg.transforms}
    per_image = {RECORD_INFO_TOPIC: 5, RECORD_IMAGE_TOPIC: 5, RECORD_ODOM_TOPIC: 5, "/tf": 5}
    assert counts == {"/tf_static": 1, **per_image}
    assert twists[0].linear.x == 0.0  # nothing to differentiate against yet
    assert twists[-1].linear.x == pytest.approx(0.5, rel=0.05) and twists[-1].angular.z == pytest.approx(0.2)
    assert frames == {("base_link", "camera"), ("odom", "base_link")}
    # /tf_static is latched (transient local, durability 1) in the bag's metadata, as tf2 offers it
    topics = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    static = next(t["topic_metadata"] for t in topics["topics_with_message_count"]
                  if t["topic_metadata"]["name"] == "/tf_static")
    assert yaml.safe_load(static["offered_qos_profiles"])[0]["durability"] == 1


def test_every_topic_records_its_offered_qos_and_the_mount_names_the_optical_frame(tmp_path):
    from guidenav.geometry import pitch_rotation

    bag_dir = tmp_path / "walk"
    tilt = pitch_rotation(math.radians(15.0))
    with BagWriter(bag_dir, "mcap") as bag:
        bag.write_camera_mount(0.0, (0.2, 0.0, 0.4), CAM_TO_ROBOT @ tilt.T)  # as the simulator's camera
        bag.write_camera_info(RECORD_INFO_TOPIC, 0.0, CameraIntrinsics.from_fov(64, 48))
        bag.write_image(RECORD_IMAGE_TOPIC, Frame(np.zeros((48, 64, 3), np.uint8), 0.0, 0, Pose2D(0, 0, 0)))
        bag.write_odometry(RECORD_ODOM_TOPIC, 0.0, Pose2D(0.0, 0.0, 0.0))
    topics = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    offered = {
        t["topic_metadata"]["name"]: yaml.safe_load(t["topic_metadata"]["offered_qos_profiles"])[0]
        for t in topics["topics_with_message_count"]
    }
    assert set(offered) == {"/tf_static", "/tf", RECORD_INFO_TOPIC, RECORD_IMAGE_TOPIC, RECORD_ODOM_TOPIC}
    # rosbag2's numbers: reliability 1 reliable; durability 1 transient local, 2 volatile; history 1 keep last
    assert all(q["reliability"] == 1 and q["history"] == 1 for q in offered.values())
    assert offered["/tf_static"]["durability"] == 1 and offered["/tf_static"]["depth"] == 1
    assert offered["/tf"]["depth"] == 100 and offered[RECORD_IMAGE_TOPIC]["durability"] == 2
    messages = list(reader.read_ros2_messages(str(next(bag_dir.glob("*.mcap")))))
    (static,) = [m.ros_msg for m in messages if m.channel.topic == "/tf_static"]  # one message: latched
    mount = {(tf.header.frame_id, tf.child_frame_id): tf.transform for tf in static.transforms}
    assert set(mount) == {("base_link", "camera"), ("camera", "camera_optical")}
    images = [m.ros_msg for m in messages if m.channel.topic in (RECORD_IMAGE_TOPIC, RECORD_INFO_TOPIC)]
    assert {m.header.frame_id for m in images} == {"camera_optical"}

    def matrix(q) -> np.ndarray:
        x, y, z, w = q.x, q.y, q.z, q.w
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ])  # fmt: skip

    body = matrix(mount[("base_link", "camera")].rotation)
    optical = matrix(mount[("camera", "camera_optical")].rotation)
    np.testing.assert_allclose(optical, CAM_TO_ROBOT, atol=1e-9)  # REP-103's fixed optical rotation
    np.testing.assert_allclose(body @ optical, CAM_TO_ROBOT @ tilt.T, atol=1e-9)  # the mount as given
    down = math.radians(15.0)
    np.testing.assert_allclose(body @ [1.0, 0.0, 0.0], [math.cos(down), 0.0, -math.sin(down)], atol=1e-9)
