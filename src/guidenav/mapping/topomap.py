"""TopoMap: one taught route as an ordered list of keyframes, ready for repeat.

It is what ``MapStore.load_route`` returns and what the localizer and the relative-pose
stage consume: the keyframes (image, descriptor, odometry, distance, quality, landmarks, and
where teach built them, the refined path pose and metric 3D points), the (N, D) float32
descriptor matrix, and the identity of the descriptor that made them. ``scale_source`` says
where the 3D points' metres come from: "odometry" (the teach odometry's step lengths),
"ground_plane" (the camera height over the floor) or "none" (no points).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidenav.geometry import wrap_angle
from guidenav.types import CameraIntrinsics, Keyframe


@dataclass(frozen=True)
class TopoMap:
    route: str
    keyframes: list[Keyframe]
    descriptors: np.ndarray  # (N, D) float32, unit rows
    descriptor_name: str
    descriptor_config: dict[str, Any]
    fingerprint: str
    intrinsics: CameraIntrinsics | None  # of the stored keyframe images (already scaled to their size)
    complete: bool = True  # False when teach was interrupted; the keyframes up to then are valid
    scale_source: str = "none"  # of the keyframes' 3D points: odometry | ground_plane | none
    # how the structure was built: local-feature extractor and its settings (repeat must match
    # the stored descriptors with the same), descriptor encoding, statistics; {} when none
    structure: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.keyframes)

    @property
    def distances_m(self) -> np.ndarray:
        """(N,) distance along the route at each keyframe; zeros when the teach had no odometry."""
        return np.array([k.distance_m for k in self.keyframes], dtype=np.float64)

    @property
    def has_points(self) -> bool:
        """Some keyframe carries metric 3D points."""
        return any(k.points is not None and len(k.points) > 0 for k in self.keyframes)

    @property
    def has_odometry(self) -> bool:
        return bool(self.keyframes) and all(k.odometry is not None for k in self.keyframes)

    @property
    def length_m(self) -> float:
        return float(self.keyframes[-1].distance_m - self.keyframes[0].distance_m) if self.keyframes else 0.0

    def turn_angles_rad(self) -> np.ndarray | None:
        """(N-1,) heading change from each keyframe to the next (CCW positive), None without odometry."""
        if not self.has_odometry:
            return None
        yaws = [k.odometry.yaw for k in self.keyframes]  # type: ignore[union-attr]
        return np.array(
            [wrap_angle(b - a) for a, b in zip(yaws[:-1], yaws[1:], strict=True)], dtype=np.float64
        )
