"""Essential-matrix relative pose with RANSAC: poselib (default) and OpenCV (baseline).

RANSAC is capped at ``max_iterations`` (1000 by default): on a frame with no geometry (a
covered lens, another route) an uncapped search runs to 100k iterations and blows the frame
budget, while a real pair with a fair inlier ratio converges within a few hundred.

Both return the same ``TwoViewPose``: ``x_b = R x_a + t`` for points in camera a's optical
frame mapped to camera b's, ``t`` of unit length, and the inlier mask over the given matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidenav.types import CameraIntrinsics


@dataclass(frozen=True)
class TwoViewPose:
    R: np.ndarray  # 3x3
    t: np.ndarray | None  # (3,), unit norm; None: a rotation without an observable step
    inliers: np.ndarray  # (M,) bool


def camera_dict(k: CameraIntrinsics) -> dict:
    """poselib's pinhole camera description of ``k``."""
    return {"model": "PINHOLE", "width": k.width, "height": k.height, "params": [k.fx, k.fy, k.cx, k.cy]}


def _normalised(t: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(t))
    return t / n if np.isfinite(n) and n > 1e-12 else None


def solve_poselib(
    points_a: np.ndarray,
    points_b: np.ndarray,
    intrinsics_a: CameraIntrinsics,
    intrinsics_b: CameraIntrinsics,
    max_epipolar_error_px: float = 1.0,
    max_iterations: int = 1000,
) -> TwoViewPose | None:
    """5-point RANSAC + non-linear refinement (poselib.estimate_relative_pose); None on failure."""
    import poselib

    if points_a.shape[0] < 5:
        return None
    pose, info = poselib.estimate_relative_pose(
        np.ascontiguousarray(points_a, np.float64),
        np.ascontiguousarray(points_b, np.float64),
        camera_dict(intrinsics_a),
        camera_dict(intrinsics_b),
        {
            "max_epipolar_error": max_epipolar_error_px,
            "seed": 0,
            "max_iterations": max_iterations,
            "min_iterations": 50,
        },
        {},
    )
    inliers = np.asarray(info.get("inliers", []), bool)
    t = _normalised(np.asarray(pose.t, np.float64))
    R = np.asarray(pose.R, np.float64)
    if t is None or inliers.shape[0] != points_a.shape[0] or not np.all(np.isfinite(R)):
        return None
    return TwoViewPose(R, t, inliers)


def solve_opencv(
    points_a: np.ndarray,
    points_b: np.ndarray,
    intrinsics_a: CameraIntrinsics,
    intrinsics_b: CameraIntrinsics,
    max_epipolar_error_px: float = 1.0,
    max_iterations: int = 1000,
) -> TwoViewPose | None:
    """cv2.findEssentialMat (RANSAC) + recoverPose on normalised coordinates; None on failure."""
    import cv2

    if points_a.shape[0] < 5:
        return None

    def normalise(p: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
        return np.stack([(p[:, 0] - k.cx) / k.fx, (p[:, 1] - k.cy) / k.fy], axis=1)

    na, nb = normalise(points_a, intrinsics_a), normalise(points_b, intrinsics_b)
    focal = (intrinsics_a.fx + intrinsics_a.fy + intrinsics_b.fx + intrinsics_b.fy) / 4.0
    E, mask = cv2.findEssentialMat(
        na,
        nb,
        np.eye(3),
        method=cv2.RANSAC,
        prob=0.9999,
        threshold=max_epipolar_error_px / focal,
        maxIters=max_iterations,
    )
    if E is None or E.shape != (3, 3) or mask is None:
        return None
    _, R, t, mask_pose = cv2.recoverPose(E, na, nb, np.eye(3), mask=mask.copy())
    t = _normalised(t.ravel().astype(np.float64))
    if t is None or not np.all(np.isfinite(R)):
        return None
    return TwoViewPose(R.astype(np.float64), t, mask_pose.ravel() > 0)


SOLVERS = {"poselib": solve_poselib, "opencv": solve_opencv}
