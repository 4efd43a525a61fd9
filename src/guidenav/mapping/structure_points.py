"""The route's 3D points (steps 4 and 5 of ``mapping.structure``): feature tracks chained over
keyframe pairs, triangulated from the pose graph and bundle-adjusted with it, the gates a point
must pass, the floor's scale measured from them, and each keyframe's points in its own optical
frame, best known first.

Observations are parallel arrays: per observation its keyframe (``obs_cam``), its keypoint in
that keyframe (``obs_kp``), its track (``obs_pt``) and its pixel (``obs_uv``); ``keep_obs`` says
which of them survive the gates.
"""

from __future__ import annotations

import math

import numpy as np

from guidenav.mapping.bundle_adjustment import Camera, Problem, Terms
from guidenav.mapping.keyframe_pairs import KeyframePair
from guidenav.mapping.structure_config import StructureConfig
from guidenav.types import KeyframePoints


def feature_tracks(pairs: list[KeyframePair], sizes: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def triangulate_tracks(camera: Camera, poses, obs_cam, obs_pt, obs_uv, count) -> np.ndarray:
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


def bundle_adjust(camera: Camera, poses: np.ndarray, terms: list[Terms], tracks, config: StructureConfig):
    """Triangulate the tracks, then two rounds of bundle adjustment (poses, points, the pose
    priors), dropping observations beyond 4x and then 1x ``max_reprojection_px``. Returns the
    poses, the points and which observations are kept."""
    obs_cam, obs_pt, obs_uv, track_count = tracks
    points = triangulate_tracks(camera, poses, obs_cam, obs_pt, obs_uv, track_count)
    keep_obs = np.ones(len(obs_cam), bool)
    problem = Problem(camera, terms, config.huber_sigmas, config.pixel_sigma)
    for threshold in (4.0 * config.max_reprojection_px, config.max_reprojection_px):
        keep_obs &= _observation_ok(camera, poses, points, obs_cam, obs_pt, obs_uv, threshold, config)
        valid_pt = points_ok(camera, poses, points, obs_cam, obs_pt, keep_obs, track_count, config)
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


def ground_scales(camera, poses, points, obs_cam, obs_pt, keep_obs, config) -> np.ndarray:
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
    info = point_information(camera, poses, points, obs_cam, obs_pt, keep_obs, config)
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


def fill_scales(scales: np.ndarray) -> np.ndarray:
    """A running median of the known scales (9 keyframes), carried over the gaps."""
    known = np.flatnonzero(np.isfinite(scales))
    out = np.empty_like(scales)
    for k in range(len(scales)):
        near = known[np.abs(known - k) <= 4]
        if len(near) == 0:
            near = known[[int(np.argmin(np.abs(known - k)))]]
        out[k] = float(np.median(scales[near]))
    return out


def _observation_ok(camera, poses, points, obs_cam, obs_pt, obs_uv, threshold, config) -> np.ndarray:
    uv, z, _, _ = camera.project(poses[obs_cam], points[obs_pt])
    err = np.linalg.norm(uv - obs_uv, axis=1)
    return (err <= threshold) & (z >= config.min_depth_m) & (z <= config.max_depth_m) & np.isfinite(err)


def points_ok(camera, poses, points, obs_cam, obs_pt, keep_obs, count, config) -> np.ndarray:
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


def point_information(camera, poses, points, obs_cam, obs_pt, keep_obs, config) -> np.ndarray:
    """(P, 3, 3) information matrix of each point from its kept observations, poses held fixed,
    in units of ``pixel_sigma``: its inverse is the point's covariance in square metres."""
    info = np.zeros((len(points), 3, 3))
    sel = np.flatnonzero(keep_obs)
    if len(sel):
        _, _, _, jp = camera.project(poses[obs_cam[sel]], points[obs_pt[sel]], jacobians=True)
        jp = jp / config.pixel_sigma
        np.add.at(info, obs_pt[sel], np.einsum("omi,omj->oij", jp, jp))
    return info


def per_keyframe_points(
    camera, poses, points, info_matrix, features, obs_cam, obs_kp, obs_pt, keep_obs, count, config
):
    """Each keyframe's points in its optical frame, level (a walking teach's tilt, solved in
    ``poses``, taken out: repeat solves the live camera's tilt against a level keyframe): those
    whose depth is known well enough, best first.

    A point's depth uncertainty (along the keyframe's ray, from its covariance) relative to its
    distance is what makes it useful to a metric PnP: far points on a forward-moving route have
    small triangulation angles and poorly known depths; they still pass the angle floor but rank
    after the points that pin the translation down.

    A point seen by several keyframes is stored in each (2.6 on average on the simulator), each
    time with that keyframe's own descriptor and keypoint: stored once only, in the keyframe that
    knows it best, the points take fewer bytes but a live frame matched to three keyframes'
    points finds about half the PnP inliers."""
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
            out[k] = no_points(dim)
            continue
        level = np.repeat(poses[k : k + 1, :3], len(mine), axis=0)
        xyz = camera.to_camera(level, points[obs_pt[mine]])
        desc = f.descriptors[obs_kp[mine]].astype(np.float32)
        desc /= np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)
        out[k] = KeyframePoints(xyz.astype(np.float32), f.keypoints[obs_kp[mine]].astype(np.float32), desc)
    return out


def no_points(dim: int) -> KeyframePoints:
    return KeyframePoints(
        np.zeros((0, 3), np.float32), np.zeros((0, 2), np.float32), np.zeros((0, dim), np.float32)
    )
