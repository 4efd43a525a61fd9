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
   the Schur complement, Huber loss), with the same odometry priors. Here each keyframe's pose
   also takes its body's pitch and roll, under a level prior (``tilt_sigma_deg``): a walking
   robot's camera tilts by degrees with each step, and points triangulated as if it were level
   lie off by as much. The points are then stored in the frame of a level camera at the
   keyframe, which is the frame repeat solves the live camera's tilt against.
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

This module runs the steps in order; the pose graph's terms, start and repair (3) are
structure_graph's, the tracks, bundle adjustment, point gates and floor scale (4, 5)
structure_points', and the pairs (1, 2) keyframe_pairs'.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from guidenav.config import Choice
from guidenav.errors import GuideNavError
from guidenav.geometry import wrap_angle
from guidenav.mapping.bundle_adjustment import PLANAR, Problem, tilt_terms, with_tilt
from guidenav.mapping.keyframe_pairs import (
    PairBuilder,
    choose_pairs,
    gate_by_odometry,
    odometry_prior,
    route_distances,
)
from guidenav.mapping.structure_config import ROUTE_SCALE_SOURCES, StructureConfig, mount_of
from guidenav.mapping.structure_graph import (
    chained_start,
    odometry_terms,
    repair_steps,
    rescaled_chain,
    unscaled_terms,
    visual_terms,
)
from guidenav.mapping.structure_points import (
    bundle_adjust,
    feature_tracks,
    fill_scales,
    ground_scales,
    no_points,
    per_keyframe_points,
    point_information,
    points_ok,
    triangulate_tracks,
)
from guidenav.perception.features import EXTRACTORS, FeatureExtractor
from guidenav.progress import progress_bar
from guidenav.types import CameraIntrinsics, Keyframe, KeyframePoints, Pose2D


@dataclass(frozen=True)
class RouteStructure:
    """The structure of one route: per keyframe, its refined pose and its points (None: none)."""

    scale_source: str  # "odometry", "ground_plane" or "none"
    path_poses: list[Pose2D | None]
    points: list[KeyframePoints | None]
    info: dict[str, Any] = field(default_factory=dict)  # extractor, descriptor encoding, statistics

    @property
    def keyframes_with_points(self) -> int:
        return sum(1 for p in self.points if p is not None and len(p) > 0)

    @property
    def mean_points(self) -> float:
        return float(np.mean([len(p) if p is not None else 0 for p in self.points])) if self.points else 0.0


_EXTRACTOR_CACHE: dict[str, FeatureExtractor] = {}


def structure_extractor(config: StructureConfig) -> FeatureExtractor:
    """The feature extractor of ``config`` (created once per process: loading XFeat takes a while)."""
    key = json.dumps(config.extractor.as_mapping(), sort_keys=True)
    if key not in _EXTRACTOR_CACHE:
        _EXTRACTOR_CACHE[key] = EXTRACTORS.build(config.extractor)
    return _EXTRACTOR_CACHE[key]


def described_by(extractor: Choice) -> dict[str, Any]:
    """What decides a stored point's descriptor: the extractor and its keypoint count (its
    runtime, ONNX or torch, computes the same descriptors), as the map records it."""
    resolved = EXTRACTORS.make_config(extractor.name, extractor.settings)
    return {
        "extractor": extractor.name,
        "extractor_config": {"max_keypoints": getattr(resolved, "max_keypoints", None)},
    }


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
    builder = PairBuilder(intrinsics, config, mount)
    extractor = extractor or structure_extractor(config)
    distances = route_distances(keyframes)
    pair_list = choose_pairs(count, distances, config)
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
            prior = odometry_prior(keyframes, i, j) if distances is not None else None
            found = builder.pair(i, j, features[i], features[j], prior)
            if found is not None:
                pairs.append(found)
            bar.update(1)
    finally:
        bar.close()
    timings["pairs_s"] = time.perf_counter() - start - timings["extract_s"]
    if distances is not None:
        pairs = gate_by_odometry(pairs, keyframes, config)
    info: dict[str, Any] = {
        **described_by(config.extractor),
        "pairs_tried": len(pair_list),
        "pairs": len(pairs),
    }

    if distances is not None:
        odometry_poses, terms = odometry_terms(keyframes, config)
        init = chained_start(odometry_poses, pairs)
        scale_source = "odometry"
    else:
        init, terms = unscaled_terms(pairs, count)
        scale_source = "ground_plane"
    vis_terms = visual_terms(pairs, config)
    poses, _ = Problem(builder.camera, terms + vis_terms, config.huber_sigmas, config.pixel_sigma).solve(
        init, np.zeros((0, 3)), config.iterations
    )
    timings["graph_s"] = time.perf_counter() - start - sum(timings.values())

    obs_cam, obs_kp, obs_pt = feature_tracks(pairs, [len(f) for f in features])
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
    if config.tilt_sigma_deg > 0:
        poses = with_tilt(poses)
        terms = [*terms, tilt_terms(count, np.radians(config.tilt_sigma_deg))]
    poses, points, keep_obs = bundle_adjust(builder.camera, poses, terms, tracks, config)
    if scale_source == "ground_plane":
        scales = ground_scales(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, config)
        info["ground_keyframes"] = int(np.isfinite(scales).sum())
        if np.isfinite(scales).sum() < max(2, config.min_ground_frac * count):
            info["reason"] = (
                "no odometry, and too little of the floor seen for a scale from the camera height"
            )
            info["seconds"] = {k: round(v, 2) for k, v in timings.items()}
            return RouteStructure("none", [None] * count, [None] * count, info)
        planar, terms = rescaled_chain(poses[:, :PLANAR], fill_scales(scales), config)
        if config.tilt_sigma_deg > 0:  # the tilt as the first adjustment found it
            planar = np.column_stack([planar, poses[:, PLANAR:]])
            terms = [*terms, tilt_terms(count, np.radians(config.tilt_sigma_deg))]
        poses = planar
        points = triangulate_tracks(builder.camera, poses, obs_cam, obs_pt, obs_uv, track_count)
        poses, points, keep_obs = bundle_adjust(builder.camera, poses, terms, tracks, config)
    valid_pt = points_ok(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, track_count, config)
    keep_obs &= valid_pt[obs_pt]
    info["points_3d"] = int(valid_pt.sum())
    information = point_information(builder.camera, poses, points, obs_cam, obs_pt, keep_obs, config)
    points_out = per_keyframe_points(
        builder.camera, poses, points, information, features, obs_cam, obs_kp, obs_pt, keep_obs, count, config
    )
    tilt = poses[:, PLANAR:]
    poses = poses[:, :PLANAR]
    if tilt.size:
        info["tilt_deg_p95"] = round(float(np.degrees(np.percentile(np.abs(tilt), 95))), 2)
    if distances is not None:
        poses, repaired = repair_steps(poses, keyframes, config)
        info["steps_repaired"] = [int(n) for n in repaired]
        for n in repaired:  # points placed through a step the refinement got wrong: not trusted
            for k in (n, n + 1):
                kept = points_out[k]
                if kept is not None:
                    points_out[k] = no_points(kept.descriptors.shape[1])
    if not any(p is not None and len(p) for p in points_out):
        # the path poses stand (odometry refined where vision could), but no metric points do
        info["reason"] = "no point passed the checks (too little texture or parallax)"
        scale_source = "none"
    timings["ba_s"] = time.perf_counter() - start - sum(timings.values())
    info["seconds"] = {k: round(v, 2) for k, v in timings.items()}
    return RouteStructure(scale_source, _as_odometry(poses), points_out, info)


def _as_odometry(poses: np.ndarray) -> list[Pose2D | None]:
    return [Pose2D(float(p[0]), float(p[1]), float(wrap_angle(p[2]))) for p in poses]


__all__ = [
    "ROUTE_SCALE_SOURCES",
    "RouteStructure",
    "StructureConfig",
    "build_structure",
    "mount_of",
    "described_by",
    "structure_extractor",
]
