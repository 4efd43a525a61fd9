"""Record frames, odometry and camera info as a ROS 2 bag (MCAP or sqlite3) with ``rosbags``.

Used by ``teach --record`` to keep the raw stream of a live teach for later re-teaching and
evaluation, by the simulator to record its teach runs, and by tests. A bag is a directory
(``metadata.yaml`` + one storage file named after it, ``DIR/DIR.mcap``), exactly what
``ros2 bag play`` and ``bag:`` read, and what Foxglove plots: odometry carries its twist
(differentiated from the previous pose on its topic, in the child frame) and dead reckoning's
covariance (``odometry_noise``: the writer's error model, propagated), every odometry message
is also an ``odom -> base_link`` transform on ``/tf``, and ``write_camera_mount`` puts the
camera's mount on ``/tf_static`` as REP-103 and REP-105 name it: ``base_link -> camera`` (the
camera's body frame: x forward, z up) and ``camera -> camera_optical`` (x right, y down, z along
the view), the frame of the images and camera info. Every topic records the QoS a ROS 2
publisher of it offers (``OFFERED_QOS``), which ``ros2 bag play`` offers again.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import WriterError
from rosbags.typesys import Stores, get_typestore

from guidenav.errors import SourceError
from guidenav.geometry import CAM_TO_ROBOT, quaternion_xyzw, relative_odometry
from guidenav.recording.odometry_noise import DeadReckoningCovariance, DeadReckoningNoise
from guidenav.recording.topics import (  # noqa: F401  (re-exported: the simulator records with them)
    RECORD_IMAGE_TOPIC,
    RECORD_INFO_TOPIC,
    RECORD_ODOM_TOPIC,
)
from guidenav.types import CameraIntrinsics, Frame, Pose2D

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
IMAGE, COMPRESSED, ODOMETRY, CAMERA_INFO, TF = (
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/CameraInfo",
    "tf2_msgs/msg/TFMessage",
)
TF_TOPIC, TF_STATIC_TOPIC = "/tf", "/tf_static"
_FOREVER = QosTime(sec=0, nsec=0)


def _qos(depth: int, durability: QosDurability) -> Qos:
    """A reliable keep-last profile, as rmw's default and tf2's are (no deadline, no lifespan)."""
    return Qos(
        QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE, durability,
        _FOREVER, _FOREVER, QosLiveliness.AUTOMATIC, _FOREVER, False,
    )  # fmt: skip


LATCHED = _qos(1, QosDurability.TRANSIENT_LOCAL)  # tf2's static broadcaster
DEFAULT_QOS = _qos(10, QosDurability.VOLATILE)  # rmw's default: odometry, images, camera info
# /tf_static is latched, as tf2 publishes it: `ros2 bag play` then offers it to a listener that
# starts after the first instant, as RViz does; /tf as tf2's broadcaster offers it (keep-last 100)
OFFERED_QOS = {"/tf_static": LATCHED, "/tf": _qos(100, QosDurability.VOLATILE)}
# the camera's body frame and its optical frame (REP-103), the frame of images and camera info
BASE_FRAME, CAMERA_FRAME, CAMERA_OPTICAL_FRAME = "base_link", "camera", "camera_optical"

_STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def to_ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _header(stamp_s: float, frame_id: str):
    ns = to_ns(stamp_s)
    t = TYPESTORE.types
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
        frame_id=frame_id,
    )


def _transform(stamp_s: float, parent: str, child: str, translation, rotation):
    """One ``geometry_msgs/TransformStamped`` (``rotation``: a Quaternion message)."""
    t = TYPESTORE.types
    return t["geometry_msgs/msg/TransformStamped"](
        header=_header(stamp_s, parent),
        child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=translation[0], y=translation[1], z=translation[2]),
            rotation=rotation,
        ),
    )


class BagWriter:
    """``BagWriter(path, storage="mcap")``; call ``write_*`` in time order, then close.

    ``odometry_noise`` is the error model of the odometry written (the simulator passes its own;
    the default is a legged base's few per cent), from which each message's covariance comes.
    """

    def __init__(
        self, path: str | Path, storage: str = "mcap", odometry_noise: DeadReckoningNoise | None = None
    ) -> None:
        if storage not in _STORAGE:
            raise SourceError(f"bag storage must be one of {', '.join(_STORAGE)}, got {storage!r}")
        self.path = Path(path)
        try:
            self._writer = Writer(self.path, version=8, storage_plugin=_STORAGE[storage])
            self._writer.open()
        except WriterError as exc:
            raise SourceError(f"cannot record to {self.path}: {exc}") from exc
        except OSError as exc:  # a folder that cannot hold a directory (/proc, read-only, missing)
            raise SourceError(f"cannot record to {self.path} ({exc.strerror or exc})") from exc
        self._connections: dict[str, object] = {}
        self._last_odometry: dict[str, tuple[float, Pose2D]] = {}  # per topic, for the twist
        self._odometry_noise = odometry_noise or DeadReckoningNoise()
        self._covariance: dict[str, DeadReckoningCovariance] = {}  # per topic

    def _connection(self, topic: str, msgtype: str):
        conn = self._connections.get(topic)
        if conn is None:
            qos = (OFFERED_QOS.get(topic, DEFAULT_QOS),)
            conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE, offered_qos_profiles=qos)
            self._connections[topic] = conn
        elif conn.msgtype != msgtype:
            raise SourceError(f"topic {topic} already carries {conn.msgtype}, cannot also write {msgtype}")
        return conn

    def _write(self, topic: str, msgtype: str, stamp_s: float, message) -> None:
        data = TYPESTORE.serialize_cdr(message, msgtype)
        self._writer.write(self._connection(topic, msgtype), to_ns(stamp_s), data)

    def write_image(
        self,
        topic: str,
        frame: Frame,
        compressed: bool = False,
        encoding: str = "rgb8",
        image_format: str = "jpeg",
        frame_id: str = CAMERA_OPTICAL_FRAME,
        jpeg_quality: int = 95,
    ) -> None:
        """Write ``frame.image`` (RGB) as Image (``encoding`` rgb8/bgr8/mono8) or CompressedImage
        (``image_format`` jpeg at ``jpeg_quality`` 1..100, or png, which is lossless)."""
        rgb = np.ascontiguousarray(frame.image, dtype=np.uint8)
        header = _header(frame.timestamp, frame_id)
        if compressed:
            ext = {"jpeg": ".jpg", "png": ".png"}.get(image_format)
            if ext is None:
                raise SourceError(f"compressed image format must be jpeg or png, got {image_format!r}")
            if not 1 <= jpeg_quality <= 100:
                raise SourceError(f"jpeg quality must be 1..100, got {jpeg_quality}")
            params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if image_format == "jpeg" else []
            ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
            if not ok:
                raise SourceError(f"cannot encode a {image_format} image for {topic}")
            msg = TYPESTORE.types[COMPRESSED](header=header, format=image_format, data=buf.ravel())
            self._write(topic, COMPRESSED, frame.timestamp, msg)
            return
        if encoding == "rgb8":
            pixels = rgb
        elif encoding == "bgr8":
            pixels = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
        elif encoding == "mono8":
            pixels = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        else:
            raise SourceError(f"image encoding must be rgb8, bgr8 or mono8, got {encoding!r}")
        height, width = pixels.shape[:2]
        channels = 1 if pixels.ndim == 2 else pixels.shape[2]
        msg = TYPESTORE.types[IMAGE](
            header=header,
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=width * channels,
            data=np.ascontiguousarray(pixels).ravel(),
        )
        self._write(topic, IMAGE, frame.timestamp, msg)

    def write_odometry(
        self,
        topic: str,
        timestamp: float,
        odom: Pose2D,
        frame_id: str = "odom",
        child_frame_id: str = "base_link",
    ) -> None:
        t = TYPESTORE.types
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=odom.x, y=odom.y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(odom.yaw / 2.0), w=math.cos(odom.yaw / 2.0)
            ),
        )
        vx = vy = wz = 0.0
        covariance = self._covariance.setdefault(topic, DeadReckoningCovariance(self._odometry_noise))
        previous = self._last_odometry.get(topic)
        if previous is not None and timestamp > previous[0]:
            dt = timestamp - previous[0]
            step = relative_odometry(previous[1], odom)  # in the child frame of the earlier pose
            vx, vy, wz = step.x / dt, step.y / dt, step.yaw / dt
            covariance.step(previous[1], odom, dt)
        self._last_odometry[topic] = (timestamp, odom)
        vector = t["geometry_msgs/msg/Vector3"]
        msg = t[ODOMETRY](
            header=_header(timestamp, frame_id),
            child_frame_id=child_frame_id,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=pose, covariance=covariance.pose_covariance()
            ),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](
                    linear=vector(x=vx, y=vy, z=0.0), angular=vector(x=0.0, y=0.0, z=wz)
                ),
                covariance=covariance.twist_covariance(vx, vy),
            ),
        )
        self._write(topic, ODOMETRY, timestamp, msg)
        self._write_transform(
            TF_TOPIC, timestamp, frame_id, child_frame_id, (odom.x, odom.y, 0.0), pose.orientation
        )

    def write_static_transform(
        self, timestamp: float, parent: str, child: str, translation: tuple[float, float, float], rotation
    ) -> None:
        """A fixed transform on ``/tf_static``; ``rotation`` is the 3x3 matrix taking child-frame
        vectors to the parent frame."""
        self.write_static_transforms(timestamp, [(parent, child, translation, rotation)])

    def write_static_transforms(
        self, timestamp: float, transforms: list[tuple[str, str, tuple[float, float, float], np.ndarray]]
    ) -> None:
        """Fixed transforms ``(parent, child, translation, rotation)`` in one ``/tf_static``
        message: the topic keeps one message for late listeners, so a mount is one message."""
        t = TYPESTORE.types
        stamped = []
        for parent, child, translation, rotation in transforms:
            x, y, z, w = quaternion_xyzw(rotation)
            quaternion = t["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)
            stamped.append(_transform(timestamp, parent, child, translation, quaternion))
        self._write(TF_STATIC_TOPIC, TF, timestamp, t[TF](transforms=stamped))

    def write_camera_mount(
        self, timestamp: float, translation: tuple[float, float, float], optical_to_base: np.ndarray
    ) -> None:
        """The camera's mount on ``base_link``: ``base_link -> camera`` (its body frame, at the
        mount, tilted as the camera is) and ``camera -> camera_optical``; ``optical_to_base`` takes
        optical-frame vectors to ``base_link``."""
        body_to_base = np.asarray(optical_to_base, np.float64) @ CAM_TO_ROBOT.T
        self.write_static_transforms(
            timestamp,
            [
                (BASE_FRAME, CAMERA_FRAME, translation, body_to_base),
                (CAMERA_FRAME, CAMERA_OPTICAL_FRAME, (0.0, 0.0, 0.0), CAM_TO_ROBOT),
            ],
        )

    def _write_transform(self, topic: str, timestamp: float, parent: str, child: str, translation, rotation):
        transform = _transform(timestamp, parent, child, translation, rotation)
        self._write(topic, TF, timestamp, TYPESTORE.types[TF](transforms=[transform]))

    def write_camera_info(
        self, topic: str, timestamp: float, intrinsics: CameraIntrinsics, frame_id: str = CAMERA_OPTICAL_FRAME
    ) -> None:
        k = intrinsics
        msg = TYPESTORE.types[CAMERA_INFO](
            header=_header(timestamp, frame_id),
            height=k.height,
            width=k.width,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=np.array([k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0]),
            r=np.eye(3).ravel(),
            p=np.array([k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0]),
            binning_x=0,
            binning_y=0,
            roi=TYPESTORE.types["sensor_msgs/msg/RegionOfInterest"](
                x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
            ),
        )
        self._write(topic, CAMERA_INFO, timestamp, msg)

    def close(self) -> None:
        """Write the bag's index and metadata; a bag killed before close keeps its storage file."""
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
