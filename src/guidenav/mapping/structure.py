"""Metric structure at teach time: 3D points per keyframe and the refined keyframe poses.

Repeat localizes a live frame by PnP against the 3D points of nearby keyframes, so each
keyframe needs metric points in its own camera frame, with the local descriptors that repeat
will match them by. This module builds them from the route's keyframes once teach has chosen
them, from the images as the map file stores them (decoded JPEG: exactly what repeat sees).

Why not triangulate with the teach odometry as it is: the odometry's yaw drifts (a base's
uneven wheels turn it without the odometry knowing), and on the simulator matches between
keyframes 1.5 m apart lie a median 2-3 px off the epipolar lines the odometry predicts,
5-11 px at 3-5 m. Vision measures a keyframe pair's rotation and translation direction far
better; what it cannot see is the scale. So:

1. XFeat features of every keyframe (the extractor and settings repeat uses), matched by
   mutual nearest neighbour to the next two keyframes and to two more 0.7-4 m further on.
2. Per pair, the two-view geometry (poselib): RANSAC on the essential matrix and, with teach
   odometry, a robust refinement seeded by the odometry's relative pose (RANSAC alone returned
   wrong models with as much support as the right one on the longer pairs); the model with most
   inliers among those within the odometry's yaw gate gives the visual yaw change and, where
   the pair has parallax, the step direction.
3. A planar pose graph over all keyframes (x, y, yaw of the robot base): visual yaw and
   direction constraints; from the odometry the step lengths (the scale), the step direction
   less half the yaw change (where a yaw-rate bias cancels) and, weakly, the yaw change. The
   first keyframe sits on its odometry pose; the rest follow the refined chain. A pull of every
   pose towards the odometry (``anchor_sigma_m``) re-imports the odometry's drift and is off.
4. Tracks (matches chained over pairs), triangulated from the pose graph, then a bundle
   adjustment of poses and points together (Levenberg-Marquardt with the points eliminated by
   the Schur complement, Huber loss), with the same odometry priors.
5. Only well-conditioned points are kept: seen in two or more keyframes, reprojection error
   within ``max_reprojection_px`` in every view, a triangulation angle of at least
   ``min_triangulation_deg``, in front of every camera within a sane depth, depth known to
   ``max_depth_sigma_frac``. Each keyframe keeps its ``max_points`` best known, in its own
   optical frame.

Without odometry the chain is built in unit steps, bundle-adjusted, and then scaled by the
floor (Clement, Kelly and Barfoot 2017): the reconstruction keeps every camera at the mount
height, so the floor's depth below a camera, in the reconstruction's units, is the scale there;
it is measured per keyframe from the well-triangulated points below the horizon near it, and
the chain is rescaled and adjusted again. (On the simulator's plain pavement too few floor
points survive and such a route gets no scale.)

Without odometry and without a usable floor there is no scale: no points, no path poses, and
the route says ``scale_source = "none"``.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.errors import GuideNavError
from guidenav.geometry import compose, relative_odometry, wrap_angle
from guidenav.perception.features import FeatureExtractor, LocalFeatures, create_extractor
from guidenav.perception.twoview.essential import camera_dict, solve_poselib
from guidenav.perception.twoview.mounting import CameraMount, keyframe_in_robot, tilt_deg
from guidenav.perception.twoview.rotation import angular_residuals, kabsch
from guidenav.perception.twoview.triangulation import (
    bearings,
)
from guidenav.progress import progress_bar
from guidenav.types import CameraIntrinsics, Keyframe, KeyframePoints, Odometry, Pose2D

SCALE_SOURCES = ("odometry", "ground_plane", "none")


@dataclass(frozen=True)
class StructureConfig:
    """How teach builds the metric points and refined poses of a route (``--set structure.KEY=V``)."""

    enabled: bool = True
    # Local features: the extractor repeat matches with (relative_pose.PoseConfig), so the stored
    # descriptors are the ones a live frame's XFeat features are compared to.
    extractor: str = "xfeat"
    max_keypoints: int = setting(1024, ge=1)
    min_similarity: float = setting(0.82, ge=-1, le=1)  # mutual-NN cosine floor, as repeat's matcher
    camera_height_m: float = setting(0.4, gt=0)  # the camera mount (perception.twoview.mounting.CameraMount)
    camera_pitch_deg: float = setting(0.0, ge=-90, le=90)
    # Which keyframes are paired: 0.7-4 m apart along the route (by index without odometry).
    min_pair_m: float = setting(0.7, ge=0)
    max_pair_m: float = setting(4.0, gt=0)
    max_pairs_per_keyframe: int = setting(2, ge=0)  # beyond the next two: on the simulator 2 did as well as 4
    max_pair_gap: int = setting(5, ge=1)  # keyframes apart, when the route has no odometry distances
    max_epipolar_px: float = setting(1.0, gt=0)
    # 1000 found the same inliers on the simulator at 3x the time
    ransac_iterations: int = setting(250, ge=1, le=1_000_000)
    min_pair_inliers: int = setting(20, ge=0)
    max_pair_rotation_deg: float = setting(60.0, gt=0, le=180)
    # a ground robot's pair that tips further is a wrong model
    max_pair_tilt_deg: float = setting(5.0, gt=0, le=180)
    # the step direction must be near the ground plane
    max_step_elevation_deg: float = setting(12.0, ge=0, le=90)
    # median inlier parallax below which the direction is unused
    min_direction_parallax_deg: float = setting(0.5, ge=0)
    # The points that are kept.
    max_reprojection_px: float = setting(1.5, gt=0)
    min_views: int = setting(2, ge=2)  # keyframes a point is seen in (within max_reprojection_px in each)
    min_triangulation_deg: float = setting(1.5, ge=0)
    min_depth_m: float = setting(0.3, ge=0)
    max_depth_m: float = setting(40.0, gt=0)
    # Depth uncertainty along the keyframe's ray, relative to the distance, for 1 pixel_sigma of
    # keypoint noise (from the point's covariance): points beyond it say little about metres.
    max_depth_sigma_frac: float = setting(0.15, gt=0)
    # Per keyframe, the best known first: the map-size budget. On the demo route 96 kept the
    # held-out-frame PnP as it was with 160 (few keyframes have more); 64 cost 15 % in p95.
    max_points: int = setting(96, ge=1)
    # Pose graph and bundle adjustment: sigmas of the measurements (1-sigma).
    # one essential matrix (the pose graph only; the BA uses pixels)
    visual_yaw_sigma_deg: float = setting(0.3, gt=0)
    visual_direction_sigma_deg: float = setting(2.0, gt=0)
    # The odometry's step lengths: the only metric source. Step to step, not the absolute scale:
    # a scale bias common to the run shifts every step alike and no camera can see it. Vision's
    # own hold on the ratio of step lengths is weak (forward motion), so these are tight.
    odom_length_sigma_frac: float = setting(0.01, ge=0)
    odom_length_sigma_m: float = setting(0.005, gt=0)
    # The odometry's step direction less half its yaw change (see _arc_terms): its yaw drift
    # cancels there, so this is tight; a legged base's side-steps are what it allows for.
    odom_direction_sigma_deg: float = setting(0.5, gt=0)
    odom_yaw_sigma_deg: float = setting(1.0, gt=0)
    odom_yaw_sigma_deg_per_m: float = setting(1.0, ge=0)
    # A pull of every path pose towards its teach odometry pose; 0 (the default): only the first
    # keyframe is pinned to its odometry pose and the rest follow the refined chain. Any global
    # pull re-imports the odometry's yaw drift (0.6 deg/m in the simulator: tens of metres over a
    # route), and it snapped single weakly-seen turn steps by 25 deg on the demo route.
    anchor_sigma_m: float = setting(0.0, ge=0)
    anchor_sigma_deg: float = setting(10.0, gt=0)
    # A visual pair that disagrees with the teach odometry by more than this is a wrong model
    # (repeated texture, a degenerate scene), not a correction: the odometry's yaw drifts by
    # about half a degree per metre, far less than these gates.
    gate_yaw_deg: float = setting(2.0, ge=0)
    gate_yaw_deg_per_m: float = setting(1.5, ge=0)
    gate_direction_deg: float = setting(10.0, ge=0)
    ground_length_sigma_frac: float = setting(0.05, ge=0)  # step lengths from the floor scale, smoothed
    # Without odometry, the floor: per keyframe, the points below the horizon near it (its own and
    # those of ground_window neighbours each side) give the floor's depth below the camera.
    ground_window: int = setting(3, ge=0)
    ground_min_points: int = setting(15, ge=3)
    # of the points below the horizon, on the floor band
    ground_min_fraction: float = setting(0.3, ge=0, le=1)
    ground_min_depression_deg: float = setting(5.0, ge=0, le=90)
    ground_max_height_sigma_frac: float = setting(0.05, gt=0)
    # of the keyframes that must see the floor, else no scale
    min_ground_frac: float = setting(0.3, ge=0, le=1)
    pixel_sigma: float = setting(1.0, gt=0)
    huber_sigmas: float = setting(2.0, gt=0)  # robust loss: residuals beyond this many sigmas count linearly
    iterations: int = setting(20, ge=0, le=1000)

    def __post_init__(self) -> None:
        check_ranges(self, "structure")
        if self.min_pair_m > self.max_pair_m:
            raise GuideNavError("structure.min_pair_m must not exceed max_pair_m")
        if self.min_depth_m >= self.max_depth_m:
            raise GuideNavError("structure.min_depth_m must be below max_depth_m")


@dataclass(frozen=True)
class RouteStructure:
    """The structure of one route: per keyframe, its refined pose and its points (None: none)."""

    scale_source: str  # "odometry", "ground_plane" or "none"
    path_poses: list[Odometry | None]
    points: list[KeyframePoints | None]
    info: dict[str, Any] = field(default_factory=dict)  # extractor, descriptor encoding, statistics

    @property
    def keyframes_with_points(self) -> int:
        return sum(1 for p in self.points if p is not None and len(p) > 0)

    @property
    def mean_points(self) -> float:
        return float(np.mean([len(p) if p is not None else 0 for p in self.points])) if self.points else 0.0


@dataclass
class _Pair:
    i: int
    j: int
    kp_i: np.ndarray  # inlier keypoint indices in i and j
    kp_j: np.ndarray
    yaw: float  # yaw of j's base in i's base frame
    direction: np.ndarray | None  # unit (2,) step direction in i's frame, None without parallax


_EXTRACTOR_CACHE: dict[tuple[str, int], FeatureExtractor] = {}


def structure_extractor(config: StructureConfig) -> FeatureExtractor:
    """The feature extractor of ``config`` (created once per process: loading XFeat takes a while)."""
    key = (config.extractor, config.max_keypoints)
    if key not in _EXTRACTOR_CACHE:
        _EXTRACTOR_CACHE[key] = create_extractor(config.extractor, {"max_keypoints": config.max_keypoints})
    return _EXTRACTOR_CACHE[key]


def mount_of(config: StructureConfig) -> CameraMount:
    return CameraMount(height_m=config.camera_height_m, pitch_deg=config.camera_pitch_deg)


# -- camera model ---------------------------------------------------------------------------


def _rz(yaw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((*np.shape(yaw), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


class _Camera:
    """A camera at the mount on a planar base pose (x, y, yaw); world z up, camera at mount height."""

    def __init__(self, intrinsics: CameraIntrinsics, mount: CameraMount) -> None:
        self.k = intrinsics
        self.M = mount.camera_to_robot()  # optical -> robot axes
        self.height = mount.height_m

    def centres(self, poses: np.ndarray) -> np.ndarray:
        return np.column_stack([poses[:, 0], poses[:, 1], np.full(len(poses), self.height)])

    def world_rotations(self, poses: np.ndarray) -> np.ndarray:
        """(K, 3, 3) optical -> world."""
        return _rz(poses[:, 2]) @ self.M

    def to_camera(self, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
        """World points (O, 3) into the optical frames of the matching poses (O, 3)."""
        q = points - self.centres(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        robot = np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])
        return robot @ self.M  # M^T applied to each row

    def project(
        self, poses: np.ndarray, points: np.ndarray, jacobians: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Pixels (O, 2), depths (O,), and d(pixel)/d(pose) and d(pixel)/d(point), each (O, 2, 3)."""
        k = self.k
        q = points - self.centres(poses)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        robot = np.column_stack([c * q[:, 0] + s * q[:, 1], -s * q[:, 0] + c * q[:, 1], q[:, 2]])
        cam = robot @ self.M
        z = cam[:, 2]
        zs = np.where(np.abs(z) > 1e-6, z, 1e-6)
        uv = np.column_stack([k.fx * cam[:, 0] / zs + k.cx, k.fy * cam[:, 1] / zs + k.cy])
        if not jacobians:
            return uv, z, None, None
        n = len(z)
        d_pi = np.zeros((n, 2, 3))
        d_pi[:, 0, 0] = k.fx / zs
        d_pi[:, 0, 2] = -k.fx * cam[:, 0] / zs**2
        d_pi[:, 1, 1] = k.fy / zs
        d_pi[:, 1, 2] = -k.fy * cam[:, 1] / zs**2
        d_cam_robot = self.M.T  # cam = M^T robot
        rot = np.zeros((n, 3, 3))  # d robot / d point = Rz(-yaw)
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, s, -s, c, 1.0
        d_robot_pose = np.zeros((n, 3, 3))
        d_robot_pose[:, :, 0] = -rot[:, :, 0]
        d_robot_pose[:, :, 1] = -rot[:, :, 1]
        d_robot_pose[:, 0, 2] = robot[:, 1]
        d_robot_pose[:, 1, 2] = -robot[:, 0]
        d_uv_robot = d_pi @ d_cam_robot
        return uv, z, d_uv_robot @ d_robot_pose, d_uv_robot @ rot

    def rays_world(self, poses: np.ndarray, pixels: np.ndarray) -> np.ndarray:
        return np.einsum("oij,oj->oi", self.world_rotations(poses), bearings(pixels, self.k))


# -- pose-only terms (odometry, visual pair constraints, anchors) ----------------------------


@dataclass
class _Terms:
    """One kind of residual on one or two poses: ``fn(pa, pb) -> (T, m)`` residuals in sigmas."""

    a: np.ndarray
    b: np.ndarray  # same as a for one-pose terms
    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    robust: bool = True


def _step_in_a(pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    dx, dy = pb[:, 0] - pa[:, 0], pb[:, 1] - pa[:, 1]
    c, s = np.cos(pa[:, 2]), np.sin(pa[:, 2])
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _yaw_terms(a, b, measured, sigma) -> _Terms:
    return _Terms(a, b, lambda pa, pb: (_wrap(pb[:, 2] - pa[:, 2] - measured) / sigma)[:, None])


def _direction_terms(a, b, direction, sigma) -> _Terms:
    def fn(pa, pb):
        d = _step_in_a(pa, pb)
        cross = direction[:, 0] * d[:, 1] - direction[:, 1] * d[:, 0]
        dot = np.einsum("ij,ij->i", direction, d)
        return (np.arctan2(cross, dot) / sigma)[:, None]

    return _Terms(a, b, fn)


def _length_terms(a, b, length, sigma, robust=True) -> _Terms:
    return _Terms(
        a, b, lambda pa, pb: ((np.linalg.norm(_step_in_a(pa, pb), axis=1) - length) / sigma)[:, None], robust
    )


def _arc_terms(a, b, measured, sigma) -> _Terms:
    """Step direction minus half the yaw change: for a base moving along its heading on an arc,
    a yaw-rate bias shifts both and cancels here, so this holds the odometry's lateral motion
    without its yaw drift."""

    def fn(pa, pb):
        d = _step_in_a(pa, pb)
        arc = np.arctan2(d[:, 1], d[:, 0]) - 0.5 * _wrap(pb[:, 2] - pa[:, 2])
        return (_wrap(arc - measured) / sigma)[:, None]

    return _Terms(a, b, fn)


def _offset_terms(a, b, offset, sigma) -> _Terms:
    return _Terms(a, b, lambda pa, pb: (_step_in_a(pa, pb) - offset) / sigma[:, None])


def _anchor_terms(a, target, sigma_m, sigma_rad) -> _Terms:
    def fn(pa, _pb):
        return np.column_stack(
            [
                (pa[:, 0] - target[:, 0]) / sigma_m,
                (pa[:, 1] - target[:, 1]) / sigma_m,
                _wrap(pa[:, 2] - target[:, 2]) / sigma_rad,
            ]
        )

    return _Terms(a, a, fn, robust=False)


def _term_jacobians(term: _Terms, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals (T, m) and central-difference Jacobians wrt pose a and pose b, (T, m, 3) each."""
    pa, pb = poses[term.a], poses[term.b]
    r = term.fn(pa, pb)
    eps = 1e-6
    ja = np.zeros((*r.shape, 3))
    jb = np.zeros((*r.shape, 3))
    for d in range(3):
        step = np.zeros(3)
        step[d] = eps
        ja[:, :, d] = (term.fn(pa + step, pb) - term.fn(pa - step, pb)) / (2 * eps)
        jb[:, :, d] = (term.fn(pa, pb + step) - term.fn(pa, pb - step)) / (2 * eps)
    same = term.a == term.b
    if np.any(same):  # one-pose terms: the function reads pa only
        ja[same] += jb[same]
        jb[same] = 0.0
    return r, ja, jb


def _huber(norms: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """IRLS weights and costs of residual norms (in sigmas)."""
    if not np.isfinite(k):
        return np.ones_like(norms), 0.5 * norms**2
    weights = np.where(norms <= k, 1.0, k / np.maximum(norms, 1e-12))
    costs = np.where(norms <= k, 0.5 * norms**2, k * norms - 0.5 * k * k)
    return weights, costs


# -- the solver: Levenberg-Marquardt over poses and points, points eliminated ---------------


def _tmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Stacked a^T b: (T, m, i), (T, m, j) -> (T, i, j) (a batched matmul beats einsum here)."""
    return np.matmul(a.transpose(0, 2, 1), b)


def _tvec(a: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Stacked a^T r: (T, m, i), (T, m) -> (T, i)."""
    return np.matmul(a.transpose(0, 2, 1), r[:, :, None])[:, :, 0]


def _vector_index(ix: np.ndarray) -> np.ndarray:
    """Flat indices of the 3-vectors of entities ``ix``, (T,) -> (3T,)."""
    return (3 * ix[:, None] + np.arange(3)).ravel()


def _block_index(ix: np.ndarray, iy: np.ndarray, n3: int) -> np.ndarray:
    """Flat indices into an (n3, n3) matrix of the 3x3 blocks (ix, iy), (T,) -> (9T,)."""
    rows = 3 * ix[:, None, None] + np.arange(3)[None, :, None]
    cols = 3 * iy[:, None, None] + np.arange(3)[None, None, :]
    return (rows * n3 + cols).ravel()


class _Problem:
    """Planar poses (K, 3) and world points (P, 3) with pixel observations and pose terms."""

    def __init__(self, camera: _Camera, terms: list[_Terms], huber: float, pixel_sigma: float) -> None:
        self.camera, self.terms, self.huber, self.sigma = camera, terms, huber, pixel_sigma
        self.obs_cam = np.zeros(0, np.int64)
        self.obs_pt = np.zeros(0, np.int64)
        self.obs_uv = np.zeros((0, 2))

    def set_observations(self, obs_cam: np.ndarray, obs_pt: np.ndarray, obs_uv: np.ndarray) -> None:
        order = np.argsort(obs_pt, kind="stable")
        self.obs_cam, self.obs_pt, self.obs_uv = obs_cam[order], obs_pt[order], obs_uv[order]
        # every ordered pair of observations of the same point, for the Schur complement
        counts = np.bincount(self.obs_pt) if len(self.obs_pt) else np.zeros(0, np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(counts) else np.zeros(0, np.int64)
        length = counts[self.obs_pt]
        first = starts[self.obs_pt]
        rep = np.repeat(np.arange(len(self.obs_pt)), length)
        offsets = np.arange(len(rep)) - np.repeat(np.cumsum(length) - length, length)
        self.pair_a, self.pair_b = rep, np.repeat(first, length) + offsets

    def cost(self, poses: np.ndarray, points: np.ndarray) -> float:
        total = 0.0
        if len(self.obs_cam):
            uv, z, _, _ = self.camera.project(poses[self.obs_cam], points[self.obs_pt])
            norms = np.linalg.norm(uv - self.obs_uv, axis=1) / self.sigma
            norms = np.where(z > 1e-3, norms, 1e3)
            total += float(_huber(norms, self.huber)[1].sum())
        for term in self.terms:
            norms = np.linalg.norm(term.fn(poses[term.a], poses[term.b]), axis=1)
            total += float(_huber(norms, self.huber if term.robust else np.inf)[1].sum())
        return total

    def solve(
        self, poses: np.ndarray, points: np.ndarray, iterations: int, fixed: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        k_count, p_count = len(poses), len(points)
        lam = 1e-3
        cost = self.cost(poses, points)
        for _ in range(iterations):
            H, g, V, gp, W = self._normal_equations(poses, points)
            improved = False
            for _attempt in range(8):
                step_c, step_p = self._step(H, g, V, gp, W, lam, k_count, p_count, fixed)
                if step_c is None:
                    lam *= 10.0
                    continue
                new_poses = poses + step_c.reshape(k_count, 3)
                new_poses[:, 2] = _wrap(new_poses[:, 2])
                new_points = points + step_p
                new_cost = self.cost(new_poses, new_points)
                if np.isfinite(new_cost) and new_cost < cost:
                    converged = cost - new_cost < 1e-6 * cost
                    poses, points, cost = new_poses, new_points, new_cost
                    lam = max(lam / 3.0, 1e-7)
                    improved = True
                    break
                lam *= 10.0
            if not improved or converged:
                break
        return poses, points

    def _normal_equations(self, poses: np.ndarray, points: np.ndarray):
        """Gauss-Newton blocks: dense pose Hessian and gradient, per-point (3, 3) Hessians and
        gradients, and the per-observation pose-point blocks ``W``."""
        n3 = 3 * len(poses)
        keys: list[np.ndarray] = []
        values: list[np.ndarray] = []
        grad_keys: list[np.ndarray] = []
        grad_values: list[np.ndarray] = []
        for term in self.terms:
            r, ja, jb = _term_jacobians(term, poses)
            w = _huber(np.linalg.norm(r, axis=1), self.huber if term.robust else np.inf)[0]
            blocks = ((term.a, ja), (term.b, jb))
            for ix, jx in blocks:
                grad_keys.append(_vector_index(ix))
                grad_values.append(_tvec(jx, r * w[:, None]).ravel())
                for iy, jy in blocks:
                    keys.append(_block_index(ix, iy, n3))
                    values.append(_tmul(jx, jy * w[:, None, None]).ravel())
        p_count = len(points)
        V = np.zeros((p_count, 3, 3))
        gp = np.zeros((p_count, 3))
        W = np.zeros((0, 3, 3))
        if len(self.obs_cam):
            uv, z, jc, jp = self.camera.project(poses[self.obs_cam], points[self.obs_pt], jacobians=True)
            r = (uv - self.obs_uv) / self.sigma
            jc, jp = jc / self.sigma, jp / self.sigma
            w = _huber(np.linalg.norm(r, axis=1), self.huber)[0] * (z > 1e-3)
            jcw = jc * w[:, None, None]
            keys.append(_block_index(self.obs_cam, self.obs_cam, n3))
            values.append(_tmul(jcw, jc).ravel())
            grad_keys.append(_vector_index(self.obs_cam))
            grad_values.append(_tvec(jcw, r).ravel())
            jpw = jp * w[:, None, None]
            V = np.bincount(
                (9 * self.obs_pt[:, None] + np.arange(9)).ravel(),
                _tmul(jpw, jp).ravel(),
                9 * p_count,
            ).reshape(p_count, 3, 3)
            gp = np.bincount(_vector_index(self.obs_pt), _tvec(jpw, r).ravel(), 3 * p_count).reshape(
                p_count, 3
            )
            W = _tmul(jcw, jp)  # (O, 3 pose, 3 point)
        H = (
            np.bincount(np.concatenate(keys), np.concatenate(values), n3 * n3).reshape(n3, n3)
            if keys
            else np.zeros((n3, n3))
        )
        g = (
            np.bincount(np.concatenate(grad_keys), np.concatenate(grad_values), n3)
            if grad_keys
            else np.zeros(n3)
        )
        return H, g, V, gp, W

    def _step(self, H, g, V, gp, W, lam, k_count, p_count, fixed):
        n3 = 3 * k_count
        Hd = H + lam * np.diag(np.maximum(np.diag(H), 1e-9)) + 1e-9 * np.eye(n3)
        step_p = np.zeros((p_count, 3))
        rhs = -g.copy()
        if p_count:
            Vd = V + lam * (np.eye(3)[None] * np.maximum(np.einsum("pii->pi", V), 1e-9)[:, :, None])
            Vd += 1e-9 * np.eye(3)[None]
            try:
                Vinv = np.linalg.inv(Vd)
            except np.linalg.LinAlgError:
                return None, None
            Y = np.matmul(W, Vinv[self.obs_pt])  # W V^-1 per observation
            blocks = np.matmul(Y[self.pair_a], W[self.pair_b].transpose(0, 2, 1))
            index = _block_index(self.obs_cam[self.pair_a], self.obs_cam[self.pair_b], n3)
            Hd = Hd - np.bincount(index, blocks.ravel(), n3 * n3).reshape(n3, n3)
            rhs += np.bincount(
                _vector_index(self.obs_cam), np.matmul(Y, gp[self.obs_pt][:, :, None])[:, :, 0].ravel(), n3
            )
        if fixed is not None and np.any(fixed):
            idx = (3 * np.flatnonzero(fixed)[:, None] + np.arange(3)).ravel()
            Hd[idx, :] = 0.0
            Hd[:, idx] = 0.0
            Hd[idx, idx] = 1.0
            rhs[idx] = 0.0
        try:
            step_c = np.linalg.solve(Hd, rhs)
        except np.linalg.LinAlgError:
            return None, None
        if not np.all(np.isfinite(step_c)):
            return None, None
        if p_count:
            back = -gp - np.bincount(
                _vector_index(self.obs_pt),
                _tvec(W, step_c.reshape(k_count, 3)[self.obs_cam]).ravel(),
                3 * p_count,
            ).reshape(p_count, 3)
            step_p = np.matmul(Vinv, back[:, :, None])[:, :, 0]
        return step_c, step_p


# -- the builder ------------------------------------------------------------------------------


def _route_distances(keyframes: Sequence[Keyframe]) -> np.ndarray | None:
    if not keyframes or any(k.odometry is None for k in keyframes):
        return None
    return np.array([k.distance_m for k in keyframes], np.float64)


def _choose_pairs(count: int, distances: np.ndarray | None, config: StructureConfig) -> list[tuple[int, int]]:
    """Each keyframe with its next two (their rotation ties turns together, where keyframes are
    dense) and up to ``max_pairs_per_keyframe`` later ones spread over 0.7-4 m (the baselines
    that triangulate)."""
    pairs = []
    for i in range(count):
        if distances is None:
            later = list(range(i + 1, min(count, i + 1 + config.max_pair_gap)))
        else:
            gaps = distances[i + 1 :] - distances[i]
            near = [i + 1 + n for n in range(min(2, len(gaps))) if gaps[n] <= config.max_pair_m]
            far = [
                i + 1 + int(n)
                for n in np.flatnonzero((gaps >= config.min_pair_m) & (gaps <= config.max_pair_m))
            ]
            if len(far) > config.max_pairs_per_keyframe:
                picks = np.linspace(0, len(far) - 1, config.max_pairs_per_keyframe).round().astype(int)
                far = [far[p] for p in sorted(set(picks))]
            later = sorted(set(near) | set(far))
        pairs += [(i, int(j)) for j in later]
    return pairs


def mutual_nearest(d0: np.ndarray, d1: np.ndarray, min_similarity: float) -> tuple[np.ndarray, np.ndarray]:
    """Mutual nearest neighbours of unit descriptor rows with a cosine floor: the matches repeat's
    ``mnn`` matcher finds (without its ratio test), from one product instead of two."""
    if len(d0) == 0 or len(d1) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    a, b = np.ascontiguousarray(d0, np.float32), np.ascontiguousarray(d1, np.float32)
    if "torch" in sys.modules:  # torch is there with XFeat: one thread, and a fast column argmax
        import torch

        with torch.inference_mode():
            sim_t = torch.from_numpy(a) @ torch.from_numpy(b).T
            best01 = sim_t.argmax(dim=1).numpy()
            best10 = sim_t.argmax(dim=0).numpy()
            sim = sim_t.numpy()
    else:
        sim = a @ b.T
        best01 = np.argmax(sim, axis=1)
        best10 = np.argmax(b @ a.T, axis=1)  # a second product beats a strided column argmax
    index0 = np.arange(len(a))
    keep = (best10[best01] == index0) & (sim[index0, best01] >= min_similarity)
    return index0[keep].astype(np.int64), best01[keep].astype(np.int64)


class _Builder:
    def __init__(self, intrinsics: CameraIntrinsics, config: StructureConfig, mount: CameraMount) -> None:
        self.k, self.config, self.mount = intrinsics, config, mount
        self.camera = _Camera(intrinsics, mount)

    def pair(
        self, i: int, j: int, fi: LocalFeatures, fj: LocalFeatures, prior: np.ndarray | None = None
    ) -> _Pair | None:
        """Two-view geometry of keyframes i and j.

        ``prior`` (x, y, yaw of j in i's base frame, from the teach odometry) does two things: it
        drops matches far off the epipolar lines it predicts (a band as wide as the odometry's yaw
        could be wrong by), and it seeds a robust refinement of its own. RANSAC alone, on the
        1.5-4 m pairs where only a sixth of the matches are inliers, returned wrong models with as
        much support as the right one (yaw 10-30 deg off); the odometry-seeded model starts in
        the right basin. The model with the most inliers among those the odometry allows wins."""
        c = self.config
        index_i, index_j = mutual_nearest(fi.descriptors, fj.descriptors, c.min_similarity)
        gate = math.inf
        if prior is not None and len(index_i):
            length = float(np.hypot(prior[0], prior[1]))
            gate = math.radians(c.gate_yaw_deg + c.gate_yaw_deg_per_m * length)
            near = self._epipolar_angle(prior, fi.keypoints[index_i], fj.keypoints[index_j]) <= gate
            index_i, index_j = index_i[near], index_j[near]
        if len(index_i) < c.min_pair_inliers:
            return None
        pts_i = fi.keypoints[index_i].astype(np.float64)
        pts_j = fj.keypoints[index_j].astype(np.float64)
        candidates = []
        geometry = solve_poselib(pts_i, pts_j, self.k, self.k, c.max_epipolar_px, c.ransac_iterations)
        if geometry is not None:
            candidates.append((geometry.R, geometry.t))
        if prior is not None:
            seeded = self._refine_from(prior, pts_i, pts_j)
            if seeded is not None:
                candidates.append(seeded)
        best = None
        for R_c, t_c in candidates:
            if prior is not None:
                yaw_c = keyframe_in_robot(R_c, t_c, self.mount)[0].yaw
                if abs(wrap_angle(yaw_c - prior[2])) > gate:
                    continue
            inliers_c = _sampson_px(R_c, t_c, pts_i, pts_j, self.k) <= c.max_epipolar_px
            if best is None or inliers_c.sum() > best[2].sum():
                best = (R_c, t_c, inliers_c)
        if best is None or int(best[2].sum()) < c.min_pair_inliers:
            return None
        R, t, inl = best
        pose, R_robot = keyframe_in_robot(R, t, self.mount)
        if math.degrees(abs(pose.yaw)) > c.max_pair_rotation_deg or tilt_deg(R_robot) > c.max_pair_tilt_deg:
            return None
        rays_i, rays_j = bearings(pts_i[inl], self.k), bearings(pts_j[inl], self.k)
        # parallax: how far the inliers stray from their best pure rotation (as relative_pose does);
        # without it the step direction is not observable and the rotation alone is better fitted
        R_only = kabsch(rays_i, rays_j)
        parallax = float(np.degrees(np.median(angular_residuals(R_only, rays_i, rays_j))))
        centre = self.mount.camera_to_robot() @ (-R.T @ t)  # j's camera centre in i's robot frame, unit
        elevation = math.degrees(math.asin(min(1.0, abs(float(centre[2])))))
        direction = None
        yaw = pose.yaw
        if parallax >= c.min_direction_parallax_deg and elevation <= c.max_step_elevation_deg:
            direction = centre[:2] / max(float(np.linalg.norm(centre[:2])), 1e-12)
        else:
            yaw = keyframe_in_robot(R_only, np.zeros(3), self.mount)[0].yaw
        return _Pair(i, j, index_i[inl], index_j[inl], yaw, direction)

    def _refine_from(self, prior: np.ndarray, pts_i: np.ndarray, pts_j: np.ndarray):
        """Relative pose refined from the odometry's (poselib, Cauchy loss on all matches)."""
        import poselib

        R, t = self._prior_pose(prior)
        norm = float(np.linalg.norm(t))
        if norm < 1e-6:
            return None
        start = poselib.CameraPose()
        start.R, start.t = R, t / norm
        camera = camera_dict(self.k)
        options = {"loss_type": "CAUCHY", "loss_scale": self.config.max_epipolar_px, "max_iterations": 50}
        pose, _ = poselib.refine_relative_pose(pts_i, pts_j, start, camera, camera, options)
        R_r, t_r = np.asarray(pose.R, np.float64), np.asarray(pose.t, np.float64)
        norm = float(np.linalg.norm(t_r))
        if not (np.all(np.isfinite(R_r)) and np.isfinite(norm) and norm > 1e-9):
            return None
        return R_r, t_r / norm

    def _prior_pose(self, prior: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x_j = R x_i + t`` (optical frames, metres) of a planar pose of j in i's base frame."""
        M = self.mount.camera_to_robot()
        R = M.T @ _rz(np.array(-prior[2])) @ M
        centre_j = M.T @ np.array([prior[0], prior[1], 0.0])  # j's camera centre in i's optical frame
        return R, -R @ centre_j

    def _epipolar_angle(self, prior: np.ndarray, pts_i: np.ndarray, pts_j: np.ndarray) -> np.ndarray:
        """Angle (rad) between each ray of j and the epipolar plane the prior pose predicts."""
        R, t = self._prior_pose(prior)
        rays_i, rays_j = (
            bearings(pts_i.astype(np.float64), self.k),
            bearings(pts_j.astype(np.float64), self.k),
        )
        if np.linalg.norm(t) < 1e-6:  # no baseline: the rotation alone predicts the ray
            return np.arccos(np.clip(np.einsum("ij,ij->i", rays_i @ R.T, rays_j), -1.0, 1.0))
        normals = np.cross(t / np.linalg.norm(t), rays_i @ R.T)  # epipolar plane normals in j
        norms = np.maximum(np.linalg.norm(normals, axis=1), 1e-12)
        return np.abs(np.arcsin(np.clip(np.einsum("ij,ij->i", normals, rays_j) / norms, -1.0, 1.0)))


def _gate_by_odometry(
    pairs: list[_Pair], keyframes: Sequence[Keyframe], config: StructureConfig
) -> list[_Pair]:
    """Pairs whose visual yaw agrees with the odometry's; a direction that disagrees is dropped."""
    kept = []
    for p in pairs:
        a, b = keyframes[p.i].odometry, keyframes[p.j].odometry
        assert a is not None and b is not None
        dx, dy = b.x - a.x, b.y - a.y
        c, s = math.cos(a.yaw), math.sin(a.yaw)
        step = np.array([c * dx + s * dy, -s * dx + c * dy])
        length = float(np.linalg.norm(step))
        gate = config.gate_yaw_deg + config.gate_yaw_deg_per_m * length
        if abs(math.degrees(wrap_angle(p.yaw - wrap_angle(b.yaw - a.yaw)))) > gate:
            continue
        if p.direction is not None and length > 0.2:
            cos = float(step @ p.direction) / length
            if math.degrees(math.acos(max(-1.0, min(1.0, cos)))) > config.gate_direction_deg:
                p.direction = None
        kept.append(p)
    return kept


def _sampson_px(R: np.ndarray, t: np.ndarray, pts_i: np.ndarray, pts_j: np.ndarray, k: CameraIntrinsics):
    """Sampson distance (pixels) of each match to the epipolar geometry ``x_j = R x_i + t``."""
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    K_inv = np.linalg.inv(k.matrix())
    F = K_inv.T @ tx @ R @ K_inv
    hi = np.column_stack([pts_i, np.ones(len(pts_i))])
    hj = np.column_stack([pts_j, np.ones(len(pts_j))])
    Fx = hi @ F.T
    Ftx = hj @ F
    num = np.einsum("ij,ij->i", hj, Fx) ** 2
    den = Fx[:, 0] ** 2 + Fx[:, 1] ** 2 + Ftx[:, 0] ** 2 + Ftx[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-18))


def _odometry_prior(keyframes: Sequence[Keyframe], i: int, j: int) -> np.ndarray:
    a, b = keyframes[i].odometry, keyframes[j].odometry
    assert a is not None and b is not None
    pa, pb = np.array([[a.x, a.y, a.yaw]]), np.array([[b.x, b.y, b.yaw]])
    step = _step_in_a(pa, pb)[0]
    return np.array([step[0], step[1], wrap_angle(b.yaw - a.yaw)])


def _tracks(pairs: list[_Pair], sizes: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Chains of matches over pairs, as observations (keyframe, keypoint, track) sorted by track.

    A track that holds two keypoints of one keyframe is ambiguous and dropped."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    empty = np.zeros(0, np.int64)
    if not pairs:
        return empty, empty, empty
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    a = np.concatenate([offsets[p.i] + p.kp_i for p in pairs])
    b = np.concatenate([offsets[p.j] + p.kp_j for p in pairs])
    n = int(offsets[-1])
    _, labels = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False)
    nodes = np.unique(np.concatenate([a, b]))
    frame = np.searchsorted(offsets, nodes, side="right") - 1
    label = labels[nodes]
    order = np.lexsort((frame, label))
    nodes, frame, label = nodes[order], frame[order], label[order]
    twice = (label[1:] == label[:-1]) & (frame[1:] == frame[:-1])
    bad = np.zeros(labels.max() + 1, bool)
    bad[label[1:][twice]] = True
    size = np.bincount(label, minlength=len(bad))
    keep = ~bad[label] & (size[label] >= 2)
    nodes, frame, label = nodes[keep], frame[keep], label[keep]
    track = np.unique(label, return_inverse=True)[1].astype(np.int64)
    return frame.astype(np.int64), (nodes - offsets[frame]).astype(np.int64), track


def _triangulate_tracks(camera: _Camera, poses, obs_cam, obs_pt, obs_uv, count) -> np.ndarray:
    """Least-squares intersection of each track's rays (world frame)."""
    rays = camera.rays_world(poses[obs_cam], obs_uv)
    centres = camera.centres(poses[obs_cam])
    proj = np.eye(3)[None] - rays[:, :, None] * rays[:, None, :]
    A = np.zeros((count, 3, 3))
    b = np.zeros((count, 3))
    np.add.at(A, obs_pt, proj)
    np.add.at(b, obs_pt, np.einsum("oij,oj->oi", proj, centres))
    A += 1e-9 * np.eye(3)[None]
    return np.linalg.solve(A, b[:, :, None])[:, :, 0]


def build_structure(
    keyframes: Sequence[Keyframe],
    intrinsics: CameraIntrinsics | None,
    config: StructureConfig | None = None,
    *,
    extractor: FeatureExtractor | None = None,
    progress: bool = False,
    label: str = "structure",
) -> RouteStructure:
    """Points and refined path poses of ``keyframes`` (decoded stored images, as repeat sees them)."""
    config = config or StructureConfig()
    start = time.perf_counter()
    count = len(keyframes)
    if not config.enabled:
        return RouteStructure("none", [None] * count, [None] * count, {"reason": "disabled"})
    if intrinsics is None or count < 2:
        reason = "no camera intrinsics" if intrinsics is None else "fewer than two keyframes"
        return RouteStructure("none", [None] * count, [None] * count, {"reason": reason})
    height, width = keyframes[0].image.shape[:2]
    if (intrinsics.width, intrinsics.height) != (width, height):
        raise GuideNavError(
            f"structure: intrinsics are for {intrinsics.width}x{intrinsics.height}, "
            f"keyframes are {width}x{height}"
        )
    mount = mount_of(config)
    builder = _Builder(intrinsics, config, mount)
    extractor = extractor or structure_extractor(config)
    distances = _route_distances(keyframes)
    pair_list = _choose_pairs(count, distances, config)
    timings: dict[str, float] = {}
    bar = progress_bar(
        total=count + len(pair_list),
        unit="step",
        desc=label,
        file=sys.stderr,
        disable=not progress,
        leave=False,
    )
    try:
        features = []
        for kf in keyframes:
            features.append(extractor.extract(kf.image))
            bar.update(1)
        timings["extract_s"] = time.perf_counter() - start
        pairs = []
        for i, j in pair_list:
            prior = _odometry_prior(keyframes, i, j) if distances is not None else None
            found = builder.pair(i, j, features[i], features[j], prior)
            if found is not None:
                pairs.append(found)
            bar.update(1)
    finally:
        bar.close()
    timings["pairs_s"] = time.perf_counter() - start - timings["extract_s"]
    if distances is not None:
        pairs = _gate_by_odometry(pairs, keyframes, config)
    info: dict[str, Any] = {
        "extractor": config.extractor,
        "extractor_config": {"max_keypoints": config.max_keypoints},
        "pairs_tried": len(pair_list),
        "pairs": len(pairs),
    }

    if distances is not None:
        odometry_poses, terms = _odometry_terms(keyframes, config)
        init = _chained_start(odometry_poses, pairs)
        scale_source = "odometry"
    else:
        init, terms = _unscaled_terms(pairs, count)
        scale_source = "ground_plane"
    vis_terms = _visual_terms(pairs, config)
    poses, _ = _Problem(builder.camera, terms + vis_terms, config.huber_sigmas, config.pixel_sigma).solve(
        init, np.zeros((0, 3)), config.iterations
    )
    timings["graph_s"] = time.perf_counter() - start - sum(timings.values())

    obs_cam, obs_kp, obs_pt = _tracks(pairs, [len(f) for f in features])
    track_count = int(obs_pt.max()) + 1 if len(obs_pt) else 0
    info["tracks"] = track_count
    if track_count == 0:
        info["reason"] = "no feature track across keyframes (too little texture or overlap)"
        timings["ba_s"] = time.perf_counter() - start - sum(timings.values())
        info["seconds"] = {k: round(v, 2) for k, v in timings.items()}
        if scale_source == "ground_plane":
            return RouteStructure("none", [None] * count, [None] * count, info)
        return RouteStructure("none", _as_odometry(poses), [None] * count, info)
    obs_uv = np.zeros((len(obs_cam), 2))
    for k in np.unique(obs_cam):
        at = obs_cam == k
        obs_uv[at] = features[k].keypoints[obs_kp[at]]
    tracks = (obs_cam, obs_pt, obs_uv, track_count)
    poses, points, keep_obs = _bundle_adjust(builder.camera, poses, terms, tracks, config)
    if scale_source == "ground_plane":
        scales = _ground_scales(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, config)
        info["ground_keyframes"] = int(np.isfinite(scales).sum())
        if np.isfinite(scales).sum() < max(2, config.min_ground_frac * count):
            info["reason"] = (
                "no odometry, and too little of the floor seen for a scale from the camera height"
            )
            info["seconds"] = {k: round(v, 2) for k, v in timings.items()}
            return RouteStructure("none", [None] * count, [None] * count, info)
        poses, terms = _rescaled(poses, _fill(scales), config)
        points = _triangulate_tracks(builder.camera, poses, obs_cam, obs_pt, obs_uv, track_count)
        poses, points, keep_obs = _bundle_adjust(builder.camera, poses, terms, tracks, config)
    valid_pt = _points_ok(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, track_count, config)
    keep_obs &= valid_pt[obs_pt]
    info["points_3d"] = int(valid_pt.sum())
    information = _point_information(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, config)
    points_out = _per_keyframe(
        builder.camera, poses, points, information, features, obs_cam, obs_kp, obs_pt, keep_obs, count, config
    )
    if distances is not None:
        poses, repaired = _repair_steps(poses, keyframes, config)
        info["steps_repaired"] = [int(n) for n in repaired]
        for n in repaired:  # points placed through a step the refinement got wrong: not trusted
            for k in (n, n + 1):
                kept = points_out[k]
                if kept is not None:
                    points_out[k] = _no_points(kept.descriptors.shape[1])
    if not any(p is not None and len(p) for p in points_out):
        # the path poses stand (odometry refined where vision could), but no metric points do
        info["reason"] = "no point passed the checks (too little texture or parallax)"
        scale_source = "none"
    timings["ba_s"] = time.perf_counter() - start - sum(timings.values())
    info["seconds"] = {k: round(v, 2) for k, v in timings.items()}
    return RouteStructure(scale_source, _as_odometry(poses), points_out, info)


def _repair_steps(
    poses: np.ndarray, keyframes: Sequence[Keyframe], config: StructureConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Refined steps whose yaw change the teach odometry contradicts, replaced by the odometry's.

    The refinement can still snap one weakly-seen step at a corner: on a dev route (overcast,
    objects added) one 0.64 m step turned by 43 deg where the base turned by 9 and the odometry
    said 10, and the robot followed that kink off the sidewalk. The odometry's yaw drifts by
    about half a degree per metre, so a step that disagrees with it by more than the pair gate
    (``gate_yaw_deg`` + ``gate_yaw_deg_per_m`` per metre) is the refinement's failure, not a
    correction. Each such step takes the odometry's relative pose, and the poses after it
    follow their refined steps from there: local geometry stays as refined. Returns the poses
    and the index of each step replaced (keyframe n to n + 1).
    """
    odo = np.array([[k.odometry.x, k.odometry.y, k.odometry.yaw] for k in keyframes])  # type: ignore[union-attr]
    a = np.arange(len(poses) - 1)
    yaw_refined = _wrap(poses[a + 1, 2] - poses[a, 2])
    yaw_odometry = _wrap(odo[a + 1, 2] - odo[a, 2])
    length = np.linalg.norm(_step_in_a(odo[a], odo[a + 1]), axis=1)
    limit = math.radians(config.gate_yaw_deg) + math.radians(config.gate_yaw_deg_per_m) * length
    bad = np.abs(_wrap(yaw_refined - yaw_odometry)) > limit
    if not bad.any():
        return poses, np.flatnonzero(bad)
    out = poses.copy()
    for n in a:
        frame = odo if bad[n] else poses
        step = relative_odometry(Pose2D(*frame[n]), Pose2D(*frame[n + 1]))
        nxt = compose(Pose2D(*out[n]), step)
        out[n + 1] = (nxt.x, nxt.y, nxt.yaw)
    return out, np.flatnonzero(bad)


def _no_points(dim: int) -> KeyframePoints:
    return KeyframePoints(
        np.zeros((0, 3), np.float32), np.zeros((0, 2), np.float32), np.zeros((0, dim), np.float32)
    )


def _as_odometry(poses: np.ndarray) -> list[Odometry | None]:
    return [Odometry(float(p[0]), float(p[1]), float(wrap_angle(p[2]))) for p in poses]


def _odometry_terms(
    keyframes: Sequence[Keyframe], config: StructureConfig
) -> tuple[np.ndarray, list[_Terms]]:
    """Initial poses (the odometry's) and its priors: step lengths (the scale, tight), the step
    direction less half the yaw change (tight: yaw drift cancels there), the yaw change (weak)."""
    deg = math.radians
    init = np.array([[k.odometry.x, k.odometry.y, k.odometry.yaw] for k in keyframes])  # type: ignore[union-attr]
    a = np.arange(len(init) - 1)
    b = a + 1
    steps = _step_in_a(init[a], init[b])
    lengths = np.linalg.norm(steps, axis=1)
    dyaw = _wrap(init[b, 2] - init[a, 2])
    terms: list[_Terms] = []
    moving = lengths >= 0.2
    if np.any(moving):
        sig_len = config.odom_length_sigma_frac * lengths + config.odom_length_sigma_m
        terms.append(_length_terms(a[moving], b[moving], lengths[moving], sig_len[moving], robust=False))
        arc = np.arctan2(steps[moving, 1], steps[moving, 0]) - 0.5 * dyaw[moving]
        terms.append(_arc_terms(a[moving], b[moving], arc, deg(config.odom_direction_sigma_deg)))
    if np.any(~moving):  # turning on the spot or standing: the offset itself
        sig = np.full(int((~moving).sum()), config.odom_length_sigma_m + 0.03)
        terms.append(_offset_terms(a[~moving], b[~moving], steps[~moving], sig))
    yaw_prior = _yaw_terms(
        a, b, dyaw, deg(config.odom_yaw_sigma_deg) + deg(config.odom_yaw_sigma_deg_per_m) * lengths
    )
    yaw_prior.robust = False  # an odometry does not fail like a match: no single step may snap
    terms.append(yaw_prior)
    terms.append(_anchor_terms(np.array([0]), init[:1], 1e-3, 1e-4))  # gauge: the first odometry pose
    if config.anchor_sigma_m > 0:
        terms.append(
            _anchor_terms(np.arange(len(init)), init, config.anchor_sigma_m, deg(config.anchor_sigma_deg))
        )
    return init, terms


def _chained_start(odometry_poses: np.ndarray, pairs: list[_Pair]) -> np.ndarray:
    """The pose graph's starting point: the odometry's steps with each step's yaw change taken
    from vision where the pair (n, n + 1) was measured.

    Starting from the odometry poses as they are puts the solver far from the optimum: the
    odometry's yaw drift (about half a degree per metre) has turned the far end of a 300 m route
    by tens of degrees. Levenberg-Marquardt then rotated the whole chain about the pinned first
    keyframe through one kinked step: on a test route the first step came out turned by 18 deg
    (cost 2415), where the same solve started from the unkinked chain reached cost 1701 with
    that step at 0.4 deg; the repair (``_repair_steps``) then had to take that step back, and
    the first two keyframes, where a repeat starts, lost their points. Chaining the measured
    steps starts the solver next to the answer. The step keeps its odometry length and its
    direction relative to half the yaw change (as ``_arc_terms`` holds it), so the base's
    sideways motion is the odometry's and only the drift is gone.
    """
    visual = {p.i: p.yaw for p in pairs if p.j == p.i + 1}
    out = odometry_poses.copy()
    for n in range(len(out) - 1):
        a, b = odometry_poses[n], odometry_poses[n + 1]
        step = _step_in_a(a[None], b[None])[0]
        turn_odometry = float(_wrap(np.array(b[2] - a[2])))
        turn = visual.get(n, turn_odometry)
        length = float(np.hypot(*step))
        heading = math.atan2(step[1], step[0]) - 0.5 * turn_odometry + 0.5 * turn if length > 0 else 0.0
        c, s = math.cos(out[n, 2] + heading), math.sin(out[n, 2] + heading)
        out[n + 1] = (out[n, 0] + length * c, out[n, 1] + length * s, wrap_angle(out[n, 2] + turn))
    return out


def _unscaled_terms(pairs: list[_Pair], count: int) -> tuple[np.ndarray, list[_Terms]]:
    """Without odometry: consecutive keyframes chained by their visual yaw and direction, one unit
    apart, with a weak pull to that unit (the scale comes later, from the floor)."""
    by_pair = {(p.i, p.j): p for p in pairs}
    init = np.zeros((count, 3))
    for n in range(count - 1):
        p = by_pair.get((n, n + 1))
        yaw = p.yaw if p is not None else 0.0
        direction = p.direction if p is not None and p.direction is not None else np.array([1.0, 0.0])
        c, s = math.cos(init[n, 2]), math.sin(init[n, 2])
        init[n + 1] = [
            init[n, 0] + c * direction[0] - s * direction[1],
            init[n, 1] + s * direction[0] + c * direction[1],
            wrap_angle(init[n, 2] + yaw),
        ]
    a = np.arange(count - 1)
    terms = [
        _length_terms(a, a + 1, np.ones(count - 1), np.full(count - 1, 0.5), robust=False),
        _anchor_terms(np.array([0]), init[:1], 1e-3, 1e-4),
    ]
    return init, terms


def _visual_terms(pairs: list[_Pair], config: StructureConfig) -> list[_Terms]:
    """Each pair's visual yaw change and, where it had parallax, step direction (pose graph only)."""
    if not pairs:
        return []
    deg = math.radians
    pa = np.array([p.i for p in pairs])
    pb = np.array([p.j for p in pairs])
    yaws = np.array([p.yaw for p in pairs])
    terms = [_yaw_terms(pa, pb, yaws, np.full(len(pairs), deg(config.visual_yaw_sigma_deg)))]
    with_dir = [n for n, p in enumerate(pairs) if p.direction is not None]
    if with_dir:
        dirs = np.array([pairs[n].direction for n in with_dir])
        sigma = np.full(len(with_dir), deg(config.visual_direction_sigma_deg))
        terms.append(_direction_terms(pa[with_dir], pb[with_dir], dirs, sigma))
    return terms


def _bundle_adjust(camera: _Camera, poses: np.ndarray, terms: list[_Terms], tracks, config: StructureConfig):
    """Triangulate the tracks, then two rounds of bundle adjustment (poses, points, the pose
    priors), dropping observations beyond 4x and then 1x ``max_reprojection_px``. Returns the
    poses, the points and which observations are kept."""
    obs_cam, obs_pt, obs_uv, track_count = tracks
    points = _triangulate_tracks(camera, poses, obs_cam, obs_pt, obs_uv, track_count)
    keep_obs = np.ones(len(obs_cam), bool)
    problem = _Problem(camera, terms, config.huber_sigmas, config.pixel_sigma)
    for threshold in (4.0 * config.max_reprojection_px, config.max_reprojection_px):
        keep_obs &= _observation_ok(camera, poses, points, obs_cam, obs_pt, obs_uv, threshold, config)
        valid_pt = _points_ok(camera, poses, points, obs_cam, obs_pt, keep_obs, track_count, config)
        keep_obs &= valid_pt[obs_pt]
        remap = np.cumsum(valid_pt) - 1
        problem.set_observations(obs_cam[keep_obs], remap[obs_pt[keep_obs]], obs_uv[keep_obs])
        poses, new_points = problem.solve(poses, points[valid_pt], config.iterations)
        points = points.copy()
        points[valid_pt] = new_points
    keep_obs &= _observation_ok(
        camera, poses, points, obs_cam, obs_pt, obs_uv, config.max_reprojection_px, config
    )
    return poses, points, keep_obs


def _ground_scales(camera, poses, points, obs_cam, obs_pt, keep_obs, config) -> np.ndarray:
    """Per keyframe, camera height / the floor's depth below the camera in the reconstruction's
    units (NaN where the floor is not seen well enough): the scale of Clement et al. (2017).

    The reconstruction keeps every camera at the mount height over a level world, whatever its
    scale, so a floor point at true depth h below the camera sits at s*h in a reconstruction of
    scale s. The floor is the densest band of depths among the well-triangulated points well
    below the horizon near each keyframe (its own and its neighbours' within ``ground_window``).
    """
    count = len(poses)
    seen = np.flatnonzero(keep_obs)
    views = np.bincount(obs_pt[seen], minlength=len(points))
    info = _point_information(camera, poses, points, obs_cam, obs_pt, keep_obs, config)
    scales = np.full(count, np.nan)
    centres = camera.centres(poses)
    tan_min = math.tan(math.radians(config.ground_min_depression_deg))
    for k in range(count):
        near = seen[np.abs(obs_cam[seen] - k) <= config.ground_window]
        ids = np.unique(obs_pt[near])
        ids = ids[views[ids] >= 2]
        if len(ids) < config.ground_min_points:
            continue
        rel = points[ids] - centres[k]
        below = -rel[:, 2]  # depth below the camera (reconstruction units)
        reach = np.linalg.norm(rel[:, :2], axis=1)
        candidate = (below > 0) & (below >= reach * tan_min)
        if candidate.sum() < config.ground_min_points:
            continue
        ids, below, rel = ids[candidate], below[candidate], rel[candidate]
        # only points whose height is known to within a few per cent (their covariance, 1 px)
        cov = np.linalg.inv(info[ids] + 1e-9 * np.eye(3)[None])
        sigma_z = np.sqrt(np.maximum(cov[:, 2, 2], 0.0))
        depth = below[sigma_z <= config.ground_max_height_sigma_frac * below]
        if len(depth) < config.ground_min_points:
            continue
        # 1-D consensus: the depth with most points within +-5 % (a level floor: one depth)
        support = np.abs(depth[None, :] - depth[:, None]) <= 0.05 * depth[:, None]
        counts = support.sum(axis=1)
        best = int(np.argmax(counts))
        if counts[best] < config.ground_min_points or counts[best] < config.ground_min_fraction * len(depth):
            continue
        scales[k] = camera.height / float(np.median(depth[support[best]]))
    return scales


def _fill(scales: np.ndarray) -> np.ndarray:
    """A running median of the known scales (9 keyframes), carried over the gaps."""
    known = np.flatnonzero(np.isfinite(scales))
    out = np.empty_like(scales)
    for k in range(len(scales)):
        near = known[np.abs(known - k) <= 4]
        if len(near) == 0:
            near = known[[int(np.argmin(np.abs(known - k)))]]
        out[k] = float(np.median(scales[near]))
    return out


def _rescaled(
    poses: np.ndarray, scales: np.ndarray, config: StructureConfig
) -> tuple[np.ndarray, list[_Terms]]:
    """The chain with each step scaled by its keyframes' floor scale, and length priors to match."""
    a = np.arange(len(poses) - 1)
    steps = _step_in_a(poses[a], poses[a + 1])
    factor = 0.5 * (scales[a] + scales[a + 1])
    out = poses.copy()
    for n in a:
        c, s = math.cos(out[n, 2]), math.sin(out[n, 2])
        step = steps[n] * factor[n]
        out[n + 1] = [
            out[n, 0] + c * step[0] - s * step[1],
            out[n, 1] + s * step[0] + c * step[1],
            poses[n + 1, 2],
        ]
    lengths = np.linalg.norm(steps, axis=1) * factor
    terms = [
        _length_terms(a, a + 1, lengths, config.ground_length_sigma_frac * lengths + 1e-3, robust=False),
        _anchor_terms(np.array([0]), out[:1], 1e-3, 1e-4),
    ]
    return out, terms


def _observation_ok(camera, poses, points, obs_cam, obs_pt, obs_uv, threshold, config) -> np.ndarray:
    uv, z, _, _ = camera.project(poses[obs_cam], points[obs_pt])
    err = np.linalg.norm(uv - obs_uv, axis=1)
    return (err <= threshold) & (z >= config.min_depth_m) & (z <= config.max_depth_m) & np.isfinite(err)


def _points_ok(camera, poses, points, obs_cam, obs_pt, keep_obs, count, config) -> np.ndarray:
    """Points seen (after filtering) in two or more keyframes with enough triangulation angle."""
    views = np.bincount(obs_pt[keep_obs], minlength=count)
    ok = views >= max(2, config.min_views)
    # the widest angle between the point's rays: against the mean ray, doubled is an upper bound;
    # the max over observations of the angle to the first kept ray is a lower bound of the widest
    rays = points[obs_pt] - camera.centres(poses[obs_cam])
    rays /= np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-12)
    first = np.full(count, -1)
    kept_idx = np.flatnonzero(keep_obs)
    rev = kept_idx[::-1]
    first[obs_pt[rev]] = rev  # the first kept observation of each point
    has = first >= 0
    ref = np.zeros((len(obs_pt), 3))
    ref[keep_obs] = rays[first[obs_pt[keep_obs]]]
    cos = np.where(keep_obs, np.einsum("ij,ij->i", rays, ref), 1.0)
    widest = np.full(count, 1.0)
    np.minimum.at(widest, obs_pt, cos)
    angle = np.degrees(np.arccos(np.clip(widest, -1.0, 1.0)))
    return ok & has & (angle >= config.min_triangulation_deg) & np.all(np.isfinite(points), axis=1)


def _point_information(camera, poses, points, obs_cam, obs_pt, keep_obs, config) -> np.ndarray:
    """(P, 3, 3) information matrix of each point from its kept observations, poses held fixed,
    in units of ``pixel_sigma``: its inverse is the point's covariance in square metres."""
    info = np.zeros((len(points), 3, 3))
    sel = np.flatnonzero(keep_obs)
    if len(sel):
        _, _, _, jp = camera.project(poses[obs_cam[sel]], points[obs_pt[sel]], jacobians=True)
        jp = jp / config.pixel_sigma
        np.add.at(info, obs_pt[sel], np.einsum("omi,omj->oij", jp, jp))
    return info


def _per_keyframe(
    camera, poses, points, info_matrix, features, obs_cam, obs_kp, obs_pt, keep_obs, count, config
):
    """Each keyframe's points in its optical frame: those whose depth is known well enough, best first.

    A point's depth uncertainty (along the keyframe's ray, from its covariance) relative to its
    distance is what makes it useful to a metric PnP: far points on a forward-moving route have
    small triangulation angles and poorly known depths; they still pass the angle floor but rank
    after the points that pin the translation down.

    A point seen by several keyframes is stored in each (2.6 on average on the simulator), each
    time with that keyframe's own descriptor and keypoint: storing it once only, in the keyframe
    that knows it best, took 58 % off the points' bytes but cost half the PnP inliers of a live
    frame matched to three keyframes' points (lateral p95 0.05 -> 0.08 m)."""
    out: list[KeyframePoints | None] = [None] * count
    sel = np.flatnonzero(keep_obs)
    ray = points[obs_pt[sel]] - camera.centres(poses[obs_cam[sel]])
    distance = np.linalg.norm(ray, axis=1)
    ray /= np.maximum(distance[:, None], 1e-12)
    cov = np.linalg.inv(info_matrix[obs_pt[sel]] + 1e-9 * np.eye(3)[None])
    sigma = np.sqrt(np.maximum(np.einsum("oi,oij,oj->o", ray, cov, ray), 0.0))
    relative = np.where(np.isfinite(sigma), sigma / np.maximum(distance, 1e-6), np.inf)
    usable = relative <= config.max_depth_sigma_frac
    for k in range(count):
        at = np.flatnonzero((obs_cam[sel] == k) & usable)
        at = at[np.argsort(relative[at], kind="stable")[: config.max_points]]
        mine = sel[at]
        f = features[k]
        dim = f.descriptors.shape[1] if f.descriptors.ndim == 2 else 0
        if len(mine) == 0:
            out[k] = _no_points(dim)
            continue
        xyz = camera.to_camera(np.repeat(poses[k : k + 1], len(mine), axis=0), points[obs_pt[mine]])
        desc = f.descriptors[obs_kp[mine]].astype(np.float32)
        desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
        out[k] = KeyframePoints(xyz.astype(np.float32), f.keypoints[obs_kp[mine]].astype(np.float32), desc)
    return out


__all__ = [
    "SCALE_SOURCES",
    "RouteStructure",
    "StructureConfig",
    "build_structure",
    "mount_of",
    "structure_extractor",
]
