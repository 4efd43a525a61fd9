"""The protocol's data: KITTI's poses on the ground plane, the odometry noise model, and the
images and 3D points as a map file gives them back (see the package's docstring)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from guidenav.geometry import relative_odometry, wrap_angle
from guidenav.mapping.map_blobs import (
    KeyframeImageConfig,
    decode_points,
    encode_keyframe_image,
    encode_points,
)
from guidenav.mapping.structure import StructureConfig
from guidenav.types import KeyframePoints, Pose2D

KITTI_CAMERA_HEIGHT_M = 1.65
KITTI_FRAME_DT_S = 0.1  # 10 Hz
DEFAULT_WIDTH = 640
SEED = 0
DISTANCE_ERROR = 0.02  # scale error of the odometry's distances
YAW_DRIFT_DEG_PER_M = 0.5


@dataclass(frozen=True)
class OdometryNoise:
    """One run's odometry errors: a distance scale error and a yaw drift per metre (signed)."""

    scale: float  # odometry distance = (1 + scale) * true distance
    yaw_drift_rad_per_m: float

    @staticmethod
    def draw(rng: np.random.Generator) -> OdometryNoise:
        signs = rng.choice([-1.0, 1.0], size=2)
        return OdometryNoise(
            float(signs[0] * DISTANCE_ERROR), float(signs[1] * math.radians(YAW_DRIFT_DEG_PER_M))
        )


def planar_poses(poses: np.ndarray) -> np.ndarray:
    """(N, 3) robot poses (x forward, y left, yaw) from KITTI camera poses (x right, y down, z forward)."""
    poses = np.asarray(poses)
    x = poses[:, 2, 3]
    y = -poses[:, 0, 3]
    # the camera's optical axis (its z) in frame 0, on the ground plane: forward = z, left = -x
    yaw = np.arctan2(-poses[:, 0, 2], poses[:, 2, 2])
    return np.column_stack([x, y, yaw])


def as_pose(row: np.ndarray) -> Pose2D:
    """One (x, y, yaw) row of a pose array as a ``Pose2D``."""
    return Pose2D(float(row[0]), float(row[1]), float(row[2]))


def noisy_odometry(truth: np.ndarray, noise: OdometryNoise) -> np.ndarray:
    """Odometry along ``truth`` (N, 3): each true step, its length scaled, its yaw drifted, integrated."""
    out = np.zeros_like(truth, dtype=np.float64)
    out[0] = truth[0]
    for n in range(1, len(truth)):
        step = relative_odometry(as_pose(truth[n - 1]), as_pose(truth[n]))
        length = math.hypot(step.x, step.y)
        yaw = float(out[n - 1, 2])
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = (1.0 + noise.scale) * step.x, (1.0 + noise.scale) * step.y
        out[n] = [
            out[n - 1, 0] + c * dx - s * dy,
            out[n - 1, 1] + s * dx + c * dy,
            wrap_angle(yaw + step.yaw + noise.yaw_drift_rad_per_m * length),
        ]
    return out


def resized(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` at ``size`` (width, height), untouched when it already is."""
    if (image.shape[1], image.shape[0]) == size:
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


def image_as_stored(image: np.ndarray, config: KeyframeImageConfig) -> np.ndarray:
    """The image as a map file gives it back (its JPEG encoding, at the image's own width)."""
    at_width = dataclasses.replace(config, max_width=max(config.max_width, image.shape[1]))
    blob = np.frombuffer(encode_keyframe_image(image, at_width), np.uint8)
    return cv2.cvtColor(cv2.imdecode(blob, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def points_as_stored(points: list[KeyframePoints | None], encoding: str) -> list[KeyframePoints | None]:
    """The 3D points as a map file gives them back (``encoding`` of their descriptors)."""
    return [
        None if p is None else decode_points(*encode_points(p, encoding), encoding, "3D points")
        for p in points
    ]


def structure_config(config: StructureConfig | None = None) -> StructureConfig:
    """The teach-time structure settings for KITTI: ``config`` (the defaults when None), with
    KITTI's camera mount."""
    return dataclasses.replace(
        config or StructureConfig(), camera_height_m=KITTI_CAMERA_HEIGHT_M, camera_pitch_deg=0.0
    )
