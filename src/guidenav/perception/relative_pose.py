"""Relative pose, current image -> subgoal keyframe, as an SE(2) target for the controller.

Local features (keyframe side cached once per map load) -> essential matrix with RANSAC
(poselib) -> rotation and translation direction -> through the camera mount into the robot
frame -> metric scale from the ground plane under the camera, or from teach odometry, or unit
length (the paper's behaviour), always flagged in ``PoseEstimate.scale_source``.

Right next to a keyframe the baseline is too small for an essential matrix to say anything
about translation; we then return the rotation alone (heading, zero translation) so the
controller can still turn onto the taught heading. Anything we cannot trust is
``PoseEstimate(valid=False, pose=None, reason=...)``; no NaN ever leaves this module.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.geometry import rotation_angle_deg
from guidenav.perception.features import (
    FeatureExtractor,
    FeatureMatcher,
    KeyframeFeatureCache,
    create_extractor,
)
from guidenav.perception.features import create_matcher as _create_matcher
from guidenav.perception.reloc3r import Reloc3rConfig, Reloc3rPoseEstimator
from guidenav.perception.twoview.essential import SOLVERS
from guidenav.perception.twoview.mounting import CameraMount, keyframe_in_robot, tilt_deg
from guidenav.perception.twoview.planar import PlanarConfig, planar_two_view
from guidenav.perception.twoview.rotation import angular_residuals, fit_rotation, kabsch
from guidenav.perception.twoview.triangulation import (
    GroundPlaneConfig,
    bearings,
    ground_distance,
    triangulate,
)
from guidenav.types import CameraIntrinsics, Pose2D, PoseEstimate, ScaleSource

ROTATION_ONLY = "rotation only: baseline too small for a translation"
SCALE_SOURCES = ("ground_plane", "odometry")
# reloc3r: the paper's learned pose, a pose stage of its own (``create_pose_stage``), no matching
POSE_SOLVERS = ("planar", *SOLVERS, "reloc3r")


@dataclass(frozen=True)
class PoseConfig:
    extractor: str = "xfeat"
    extractor_config: dict[str, Any] = field(default_factory=lambda: {"max_keypoints": 1024})
    matcher: str = "mnn"
    matcher_config: dict[str, Any] = field(default_factory=lambda: {"min_similarity": 0.82})
    # planar (ours: yaw vote, then the step direction; twoview.planar) | poselib | opencv (essential matrix)
    solver: str = setting("planar", choices=POSE_SOLVERS)
    planar: PlanarConfig = field(default_factory=PlanarConfig)
    max_epipolar_error_px: float = setting(1.0, gt=0)
    ransac_iterations: int = setting(1000, ge=1, le=1_000_000)  # cap per frame; see twoview.essential
    min_matches: int = setting(20, ge=3)
    min_inliers: int = setting(15, ge=0)
    min_inlier_ratio: float = setting(0.2, ge=0, le=1)
    # a subgoal keyframe further round than this is not a neighbour
    max_rotation_deg: float = setting(60.0, gt=0, le=180)
    max_tilt_deg: float = setting(15.0, gt=0, le=180)  # roll/pitch change between two poses of a ground robot
    # median inlier parallax below which translation is not observable
    min_parallax_deg: float = setting(0.3, ge=0)
    # tried in order; unit length when none applies
    scale_sources: tuple[str, ...] = setting(SCALE_SOURCES, choices=SCALE_SOURCES)
    # ground-plane scale this far (either way) from the teach gap: refused
    max_scale_ratio: float = setting(2.0, ge=1)
    ground: GroundPlaneConfig = field(default_factory=GroundPlaneConfig)
    # ground candidates: rays at least this far below the horizon
    ground_min_depression_deg: float = setting(3.0, ge=0, le=90)
    reloc3r: Reloc3rConfig = field(default_factory=Reloc3rConfig)  # solver=reloc3r only

    def __post_init__(self) -> None:
        check_ranges(self, "pose")


def _invalid(reason: str, matches: int = 0, inliers: int = 0) -> PoseEstimate:
    return PoseEstimate(False, None, ScaleSource.UNIT, inliers=inliers, matches=matches, reason=reason)


def check_intrinsics(k: CameraIntrinsics) -> None:
    values = (k.fx, k.fy, k.cx, k.cy)
    if not all(math.isfinite(v) for v in values) or k.fx <= 0 or k.fy <= 0 or k.width <= 0 or k.height <= 0:
        raise GuideNavError(f"camera intrinsics must be finite with positive focal lengths and size, got {k}")


def pose_matcher(config: PoseConfig) -> FeatureMatcher:
    """The pose stage's matcher alone (``eval heading`` puts it beside the heading's own)."""
    return _create_matcher(config.matcher, dict(config.matcher_config))


def pose_features(config: PoseConfig) -> tuple[FeatureExtractor, FeatureMatcher]:
    """The local features the pose stage extracts and matches, which the route frame's PnP and
    heading measurements share; evaluations build the robot's configuration through this too."""
    return create_extractor(config.extractor, dict(config.extractor_config)), pose_matcher(config)


class RelativePoseEstimator:
    """Pose of a map keyframe's camera in the current robot frame, from the current image.

    With ``solver=reloc3r`` the pipeline's pose stage is Reloc3r (``create_pose_stage``); this
    estimator still extracts and matches the features the route frame needs, and its own
    estimates from matched points (the route frame's ``two_view`` mode) use ``planar``.
    """

    def __init__(
        self,
        config: PoseConfig,
        intrinsics: CameraIntrinsics,
        mount: CameraMount | None = None,
        keyframes: Sequence[np.ndarray] | KeyframeFeatureCache | None = None,
        extractor: FeatureExtractor | None = None,
        matcher: FeatureMatcher | None = None,
    ) -> None:
        check_intrinsics(intrinsics)
        self.config = dataclasses.replace(config, solver="planar") if config.solver == "reloc3r" else config
        self.intrinsics = intrinsics
        self.mount = mount or CameraMount()
        made = pose_features(config) if extractor is None or matcher is None else (extractor, matcher)
        if isinstance(keyframes, KeyframeFeatureCache):
            self.extractor = keyframes.extractor
            self.cache: KeyframeFeatureCache | None = keyframes
        else:
            self.extractor = extractor or made[0]
            self.cache = None if keyframes is None else KeyframeFeatureCache(keyframes, self.extractor)
        self.matcher = matcher or made[1]

    def _check_size(self, shape: tuple[int, ...], what: str) -> None:
        k = self.intrinsics
        if tuple(shape[:2]) != (k.height, k.width):
            raise GuideNavError(
                f"{what} is {shape[1]}x{shape[0]} but the camera intrinsics are for {k.width}x{k.height}; "
                "resize the image or give the intrinsics of this camera"
            )

    def estimate(
        self, current_image: np.ndarray, keyframe_index: int, scale_hint_m: float | None = None
    ) -> PoseEstimate:
        if self.cache is None:
            raise GuideNavError("the relative pose estimator was built without the map's keyframes")
        self._check_size(np.shape(current_image), "the current image")
        self._check_size(self.cache.image_shape(keyframe_index), f"keyframe {keyframe_index}")
        current = self.extractor.extract(current_image)
        keyframe = self.cache.get(keyframe_index)
        matches = self.matcher.match(current, keyframe)
        points_cur, points_kf = matches.points(current, keyframe)
        return self.estimate_from_points(points_cur, points_kf, scale_hint_m)

    def estimate_from_points(
        self, points_cur: np.ndarray, points_kf: np.ndarray, scale_hint_m: float | None = None
    ) -> PoseEstimate:
        """The whole verdict from matched pixels (current image, keyframe image)."""
        c, k = self.config, self.intrinsics
        n = int(len(points_cur))
        if n < c.min_matches:
            return _invalid(f"only {n} matches (need {c.min_matches})", n)
        if not (np.all(np.isfinite(points_cur)) and np.all(np.isfinite(points_kf))):
            return _invalid("non-finite match coordinates", n)
        if not all(math.isfinite(v) for v in (k.fx, k.fy, k.cx, k.cy)) or k.fx <= 0 or k.fy <= 0:
            return _invalid("non-finite camera intrinsics", n)
        rays_cur, rays_kf = bearings(points_cur, k), bearings(points_kf, k)
        threshold_rad = c.max_epipolar_error_px / (0.5 * (k.fx + k.fy))
        if c.solver == "planar":
            geometry = planar_two_view(rays_cur, rays_kf, self.mount, threshold_rad, c.planar)
        else:
            geometry = SOLVERS[c.solver](
                points_cur, points_kf, k, k, c.max_epipolar_error_px, c.ransac_iterations
            )
        if geometry is not None and geometry.inliers.sum() >= 3:
            # A pure rotation explains a tiny-baseline pair as well as the essential matrix does;
            # how far the E-inliers stray from their best rotation is the parallax that makes
            # translation observable.
            inliers = geometry.inliers
            R_only = kabsch(rays_cur[inliers], rays_kf[inliers])
            parallax = float(
                np.degrees(np.median(angular_residuals(R_only, rays_cur[inliers], rays_kf[inliers])))
            )
            if parallax >= c.min_parallax_deg:
                return self._verdict(geometry.R, geometry.t, inliers, n, rays_cur, rays_kf, scale_hint_m)
        rotation = fit_rotation(rays_cur, rays_kf, 3.0 * threshold_rad)
        if rotation is None:
            return _invalid("no consistent two-view geometry", n)
        R, inliers = rotation
        return self._verdict(R, None, inliers, n, rays_cur, rays_kf, scale_hint_m)

    def _verdict(
        self,
        R: np.ndarray,
        t: np.ndarray | None,
        inliers: np.ndarray,
        n: int,
        rays_cur: np.ndarray,
        rays_kf: np.ndarray,
        scale_hint_m: float | None,
    ) -> PoseEstimate:
        c = self.config
        count = int(inliers.sum())
        if count < c.min_inliers:
            return _invalid(f"only {count} inliers (need {c.min_inliers})", n, count)
        if count < c.min_inlier_ratio * n:
            return _invalid(f"inlier ratio {count / n:.2f} below {c.min_inlier_ratio}", n, count)
        angle = rotation_angle_deg(R)
        if not math.isfinite(angle) or angle > c.max_rotation_deg:
            return _invalid(
                f"rotation of {angle:.0f} deg is implausible for a neighbouring keyframe", n, count
            )
        unit_t = np.zeros(3) if t is None else t
        pose, R_robot = keyframe_in_robot(R, unit_t, self.mount)
        tilt = tilt_deg(R_robot)
        if tilt > c.max_tilt_deg:
            return _invalid(f"rotation tips the robot by {tilt:.0f} deg (a ground robot cannot)", n, count)
        if t is None:
            return PoseEstimate(
                True, Pose2D(0.0, 0.0, pose.yaw), ScaleSource.UNIT, count, n, ROTATION_ONLY, R, np.zeros(3)
            )
        scale, source = self._scale(R, t, inliers, rays_cur, rays_kf, scale_hint_m)
        planar = Pose2D(pose.x * scale, pose.y * scale, pose.yaw)
        if not all(math.isfinite(v) for v in (planar.x, planar.y, planar.yaw)):
            return _invalid("non-finite pose", n, count)
        return PoseEstimate(True, planar, source, count, n, "", R, t * scale)

    def _agrees_with_hint(self, scale: float, scale_hint_m: float | None) -> bool:
        """A ground-plane scale far from the teach-odometry gap is a failed floor fit, not a fact.

        Triangulated floor points at grazing angles are fragile: in the simulator a few fits put a
        keyframe 1.6 m ahead at 14-28 m. Where teach odometry says how far the subgoal is, a scale
        more than ``max_scale_ratio`` away from it is rejected and the next source is tried.
        """
        if not math.isfinite(scale) or scale <= 0:
            return False
        if scale_hint_m is None or not math.isfinite(scale_hint_m) or scale_hint_m <= 0:
            return True
        ratio = scale / scale_hint_m
        return 1.0 / self.config.max_scale_ratio <= ratio <= self.config.max_scale_ratio

    def _scale(
        self,
        R: np.ndarray,
        t: np.ndarray,
        inliers: np.ndarray,
        rays_cur: np.ndarray,
        rays_kf: np.ndarray,
        scale_hint_m: float | None,
    ) -> tuple[float, ScaleSource]:
        for source in self.config.scale_sources:
            if source == "ground_plane":
                down = self.mount.down_in_camera()
                below = inliers & (
                    rays_cur @ down >= math.sin(math.radians(self.config.ground_min_depression_deg))
                )
                points, ok = triangulate(rays_cur[below], rays_kf[below], R, t)
                distance = ground_distance(points[ok], down, self.config.ground)
                if distance is not None and self.mount.height_m > 0:
                    scale = self.mount.height_m / distance
                    if self._agrees_with_hint(scale, scale_hint_m):
                        return scale, ScaleSource.GROUND_PLANE
            elif scale_hint_m is not None and math.isfinite(scale_hint_m) and scale_hint_m > 0:
                return float(scale_hint_m), ScaleSource.ODOMETRY
        return 1.0, ScaleSource.UNIT


def create_pose_stage(
    config: PoseConfig,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    keyframes: Sequence[np.ndarray],
    features: RelativePoseEstimator,
) -> RelativePoseEstimator | Reloc3rPoseEstimator:
    """The pipeline's pose stage for ``config.solver``: ``features`` itself, or Reloc3r on the
    keyframe images (its checkpoint from ``config.reloc3r``; absent or wrong: ModelWeightsError)."""
    if config.solver != "reloc3r":
        return features
    return Reloc3rPoseEstimator(config.reloc3r, intrinsics, mount, keyframes=keyframes)


__all__ = [
    "CameraMount",
    "PoseConfig",
    "RelativePoseEstimator",
    "ROTATION_ONLY",
    "check_intrinsics",
    "create_pose_stage",
]
