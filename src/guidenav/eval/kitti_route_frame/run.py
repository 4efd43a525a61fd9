"""One KITTI sequence through the protocol: the even frames taught with their structure, the
odd frames localized by each mode on the same features."""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from guidenav.errors import GuideNavError
from guidenav.eval.degradations import Degradation, degrade
from guidenav.eval.kitti_route_frame.protocol import (
    DEFAULT_WIDTH,
    KITTI_CAMERA_HEIGHT_M,
    KITTI_FRAME_DT_S,
    SEED,
    OdometryNoise,
    as_pose,
    image_as_stored,
    noisy_odometry,
    planar_poses,
    points_as_stored,
    resized,
    structure_config,
)
from guidenav.eval.kitti_route_frame.report import step_errors, summarise
from guidenav.eval.pose_datasets import KittiSequence, read_rgb
from guidenav.geometry import relative_odometry, wrap_angle
from guidenav.localization.fine.route_frame import EstimatorStatus, RouteFrameEstimator
from guidenav.localization.fine.route_measurement import RouteMeasurer
from guidenav.localization.fine.taught_path import TaughtPath
from guidenav.mapping.map_blobs import KeyframeImageConfig
from guidenav.mapping.structure import RouteStructure, build_structure
from guidenav.mapping.structure_config import StructureConfig
from guidenav.mounting import CameraMount
from guidenav.perception.relative_pose import RelativePoseEstimator
from guidenav.progress import progress_bar
from guidenav.repeat.build import RepeatSettings
from guidenav.types import CameraIntrinsics, Keyframe, KeyframePoints, Pose2D

MODES = ("pnp", "two_view", "odometry")


@dataclass
class _Taught:
    keyframes: list[Keyframe]
    truth: np.ndarray  # (K, 3) true keyframe poses
    odometry: np.ndarray  # (K, 3) teach odometry
    structure: RouteStructure
    path: TaughtPath
    path_source: str  # "structure" or "odometry"


def _teach(
    seq: KittiSequence,
    frames: list[int],
    images: dict[int, np.ndarray],
    intrinsics: CameraIntrinsics,
    truth_all: np.ndarray,
    noise: OdometryNoise,
    pose_stage: RelativePoseEstimator,
    config: StructureConfig,
    progress: bool,
) -> _Taught:
    truth = truth_all[frames]
    odometry = noisy_odometry(truth, noise)
    distance = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(odometry[:, :2], axis=0), axis=1))])
    descriptor = np.full(8, 1.0 / math.sqrt(8), np.float32)  # unused by the structure
    keyframes = [
        Keyframe(
            index=k,
            image=images[f],
            descriptor=descriptor,
            timestamp=f * KITTI_FRAME_DT_S,
            distance_m=float(distance[k]),
            quality=1.0,
            odometry=Pose2D(*map(float, odometry[k])),
            source_index=f,
        )
        for k, f in enumerate(frames)
    ]
    structure = build_structure(
        keyframes,
        intrinsics,
        config,
        extractor=pose_stage.extractor,
        progress=progress,
        label=f"{seq.name} structure",
    )
    if structure.path_poses and all(p is not None for p in structure.path_poses):
        poses = np.array([(p.x, p.y, p.yaw) for p in structure.path_poses])  # type: ignore[union-attr]
        source = "structure"
    else:  # as the pipeline does (repeat.build.taught_path_poses): the teach odometry
        poses, source = odometry, "odometry"
    return _Taught(keyframes, truth, odometry, structure, TaughtPath(poses), source)


def _run_mode(
    mode: str,
    taught: _Taught,
    query_frames: list[int],
    query_features: list,
    repeat_odometry: np.ndarray,
    truth_all: np.ndarray,
    intrinsics: CameraIntrinsics,
    mount: CameraMount,
    pose_stage: RelativePoseEstimator,
    points: list[KeyframePoints | None],
    settings: RepeatSettings,
) -> list[dict[str, Any]]:
    path = taught.path
    estimator = RouteFrameEstimator(path, settings.route_frame)
    measurer = None
    if mode != "odometry":
        assert pose_stage.cache is not None
        measurer = RouteMeasurer(
            dataclasses.replace(settings.measurement, mode=mode),
            path,
            points,
            intrinsics,
            mount,
            pose_stage.matcher,
            pose_stage.cache,
            two_view=pose_stage,
        )
    truth_kf = taught.truth
    records = []
    for n, frame in enumerate(query_frames):
        true_pose = as_pose(truth_all[frame])
        # the coarse stage, as an oracle: the keyframe nearest the true position
        coarse = int(np.argmin(np.linalg.norm(truth_kf[:, :2] - [true_pose.x, true_pose.y], axis=1)))
        fresh = estimator.status is EstimatorStatus.UNINITIALISED
        if fresh:  # the first frame, or the frame after LOST
            estimator.start_at(coarse)
        else:
            motion = relative_odometry(as_pose(repeat_odometry[n - 1]), as_pose(repeat_odometry[n]))
            dt = (frame - query_frames[n - 1]) * KITTI_FRAME_DT_S
            estimator.predict(motion, dt)
        report = None
        if measurer is not None:
            along = path.project(estimator.pose, estimator.state_segment).along_m
            report = measurer.measure(query_features[n], estimator, along)
            estimator.check(float(path.along_m[coarse]))
        state = estimator.state()
        truth_rel = relative_odometry(as_pose(truth_kf[state.keyframe]), true_pose)
        est = state.pose_in_keyframe
        records.append(
            {
                "frame": frame,
                "keyframe": state.keyframe,
                "coarse_keyframe": coarse,
                "status": state.status.value,
                "kind": report.kind if report is not None else "none",
                "accepted": bool(report.accepted) if report is not None else False,
                "inliers": report.inliers if report is not None else 0,
                "matches": report.matches if report is not None else 0,
                "reason": report.reason if report is not None else "",
                "along_error_m": est.x - truth_rel.x,
                "lateral_error_m": est.y - truth_rel.y,
                "heading_error_deg": math.degrees(wrap_angle(est.yaw - truth_rel.yaw)),
                "sigma_along_m": state.sigma_along_m,
                "sigma_lateral_m": state.sigma_lateral_m,
                "start": fresh,
            }
        )
        if state.status is EstimatorStatus.LOST:
            estimator.reset()  # the coarse stage restarts it on the next frame
    return records


def evaluate_sequence(
    seq: KittiSequence,
    width: int = DEFAULT_WIDTH,
    modes: tuple[str, ...] = MODES,
    frames: int | None = None,
    seed: int = SEED,
    progress: bool = True,
    points_encoding: str | None = None,
    settings: RepeatSettings | None = None,
    levels: tuple[Degradation, ...] = (),
    structure: StructureConfig | None = None,
) -> dict[str, Any]:
    """One sequence (its first ``frames`` frames, all by default): structure and per-mode records.

    ``points_encoding``: how the 3D points are stored (the map file's default when None), or
    ``memory`` for the points exactly as the structure stage made them. ``settings``: the repeat
    settings the pose stage, the measurements and the estimator take (the defaults when None);
    ``structure``: the teach's structure settings (the defaults when None; the mount is KITTI's).
    ``levels``: degradations of the query images (``eval.degradations``), each localized again
    in ``pnp`` mode on the same taught route (``none`` is the ``pnp`` mode's own run).
    """
    settings = settings or RepeatSettings()
    start = time.perf_counter()
    count = len(seq.image_paths) if frames is None else min(frames, len(seq.image_paths))
    if count < 4:
        raise GuideNavError(f"{seq.name}: {count} frames; the protocol needs at least 4")
    k = seq.intrinsics
    height = max(1, round(k.height * width / k.width))
    intrinsics = k.scaled(width, height)
    mount = CameraMount(height_m=KITTI_CAMERA_HEIGHT_M, pitch_deg=0.0)
    truth_all = planar_poses(seq.poses[:count])
    teach_frames = list(range(0, count, 2))
    query_frames = list(range(1, count, 2))
    rng = np.random.default_rng([seed, sum(map(ord, seq.name))])
    teach_noise, repeat_noise = OdometryNoise.draw(rng), OdometryNoise.draw(rng)
    stored = KeyframeImageConfig()
    images = {}
    for f in progress_bar(
        range(count),
        desc=f"{seq.name} images",
        unit="img",
        file=sys.stderr,
        disable=not progress,
        leave=False,
    ):
        image = resized(read_rgb(seq.image_paths[f]), (width, height))
        images[f] = image_as_stored(image, stored) if f in teach_frames else image
    keyframe_images = [images[f] for f in teach_frames]
    pose_stage = RelativePoseEstimator(settings.pose, intrinsics, mount, keyframes=keyframe_images)
    t0 = time.perf_counter()
    taught = _teach(
        seq,
        teach_frames,
        images,
        intrinsics,
        truth_all,
        teach_noise,
        pose_stage,
        structure_config(structure),
        progress,
    )
    structure_s = time.perf_counter() - t0
    assert pose_stage.cache is not None
    pose_stage.cache.warm()
    query_features = [
        pose_stage.extractor.extract(images[f])
        for f in progress_bar(
            query_frames,
            desc=f"{seq.name} query features",
            unit="frame",
            file=sys.stderr,
            disable=not progress,
            leave=False,
        )
    ]
    repeat_odometry = noisy_odometry(truth_all[query_frames], repeat_noise)
    encoding = points_encoding or KeyframeImageConfig().descriptor_encoding
    points = taught.structure.points
    if encoding != "memory":
        points = points_as_stored(points, encoding)
    results = {}
    timings = {"structure_s": round(structure_s, 2)}

    def localize(mode: str, features: list) -> list:
        """Every query frame localized in ``mode`` from ``features`` (its own or degraded)."""
        return _run_mode(
            mode,
            taught,
            query_frames,
            features,
            repeat_odometry,
            truth_all,
            intrinsics,
            mount,
            pose_stage,
            points,
            settings,
        )

    for mode in modes:
        t0 = time.perf_counter()
        records = localize(mode, query_features)
        timings[f"{mode}_s"] = round(time.perf_counter() - t0, 2)
        results[mode] = {"summary": summarise(records), "records": records}
    degraded = {}
    t0 = time.perf_counter()
    for level in levels:
        if level.is_none:
            continue
        features = [
            pose_stage.extractor.extract(degrade(images[f], level, intrinsics.fx, f"{seq.name}/{f}"))
            for f in query_frames
        ]
        records = localize("pnp", features)
        degraded[level.name] = {"summary": summarise(records), "records": records}
    if degraded:
        timings["degraded_s"] = round(time.perf_counter() - t0, 2)
    s = taught.structure
    points = [len(p) if p is not None else 0 for p in s.points]
    structure_row = {
        "sequence": seq.name,
        "keyframes": len(teach_frames),
        "queries": len(query_frames),
        "route_m": float(taught.path.length_m),
        "true_route_m": float(np.sum(np.linalg.norm(np.diff(taught.truth[:, :2], axis=0), axis=1))),
        "scale_source": s.scale_source,
        "path_source": taught.path_source,
        "keyframes_with_points": s.keyframes_with_points,
        "median_points": float(np.median(points)) if points else 0.0,
        "pairs": s.info.get("pairs"),
        "pairs_tried": s.info.get("pairs_tried"),
        "tracks": s.info.get("tracks"),
        "points_3d": s.info.get("points_3d"),
        "reason": s.info.get("reason", ""),
        "points_per_keyframe": points,
        "path": step_errors(taught.path.poses, taught.truth),
        "teach_odometry": step_errors(taught.odometry, taught.truth),
    }
    return {
        "sequence": seq.name,
        "image_size": [width, height],
        "intrinsics": [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy],
        "teach_noise": vars(teach_noise),
        "repeat_noise": vars(repeat_noise),
        "structure": structure_row,
        "structure_info": {k_: v for k_, v in s.info.items() if isinstance(v, (int, float, str, dict, list))},
        "modes": results,
        "degraded": degraded,
        "seconds": {**timings, "total_s": round(time.perf_counter() - start, 2)},
    }
