"""Metric structure at teach time on a synthetic scene with known truth.

A random 3D scene (two building fronts and the pavement) is projected through known planar
poses with pixel noise; a stand-in extractor hands out those projections with per-point
descriptors, so the whole pipeline (pairs, essential matrices, pose graph, tracks, bundle
adjustment, point selection) runs as on real keyframes, fast and with the truth known.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.geometry import wrap_angle
from guidenav.mapping.structure import StructureConfig, build_structure, mount_of
from guidenav.perception.features import LocalFeatures
from guidenav.types import CameraIntrinsics, Keyframe, Pose2D

K = CameraIntrinsics.from_fov(320, 240, 70.0)
DIM = 64


def _scene(rng, ground: bool = True, count: int = 5000) -> np.ndarray:
    """World points (x forward along the street, y left, z up): facades at y = +-4 m, pavement."""
    parts = []
    for side in (-4.0, 4.0):
        parts.append(
            np.column_stack(
                [
                    rng.uniform(-2, 40, count // 3),
                    side + rng.normal(0, 0.3, count // 3),
                    rng.uniform(0.6, 4.0, count // 3),
                ]
            )
        )
    if ground:
        parts.append(
            np.column_stack(
                [rng.uniform(0, 12, count // 3), rng.uniform(-3.5, 3.5, count // 3), np.zeros(count // 3)]
            )
        )
    else:  # a far wall instead of a pavement: nothing below the camera
        parts.append(
            np.column_stack(
                [np.full(count // 3, 45.0), rng.uniform(-4, 4, count // 3), rng.uniform(0.6, 6, count // 3)]
            )
        )
    return np.concatenate(parts)


def _true_poses(n: int = 8, step: float = 1.0) -> np.ndarray:
    """A gentle curve with a weave: yaw changes a few degrees per metre."""
    poses = [(0.0, 0.0, 0.0)]
    for i in range(1, n):
        x, y, yaw = poses[-1]
        yaw_next = yaw + math.radians(3.0 * math.sin(0.9 * i) + 1.0)
        mid = 0.5 * (yaw + yaw_next)
        poses.append((x + step * math.cos(mid), y + step * math.sin(mid), yaw_next))
    return np.array(poses)


def _camera_points(world: np.ndarray, pose: np.ndarray, height: float) -> np.ndarray:
    """World points in the optical frame of a camera on ``pose`` (x, y, yaw[, pitch, roll]: the
    body tilted nose down by pitch, then rolled) at ``height``."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = world - np.array([pose[0], pose[1], height])
    robot = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    if len(pose) == 5:
        cp, sp, cr, sr = math.cos(pose[3]), math.sin(pose[3]), math.cos(pose[4]), math.sin(pose[4])
        pitch = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        roll = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        robot = robot @ (pitch @ roll)  # (pitch roll)^T per row: level -> body
    return robot @ mount_of(StructureConfig()).camera_to_robot()  # M^T per row


class _Stub:
    """An extractor that knows each keyframe's features (the image's first pixel is its index)."""

    name = "xfeat"
    config = None

    def __init__(self, features: list[LocalFeatures]) -> None:
        self.features = features

    def extract(self, image: np.ndarray) -> LocalFeatures:
        return self.features[int(image[0, 0, 0])]


def _views(world, poses, rng, pixel_noise=0.4):
    """Per keyframe: features of the visible points (with noisy pixels and descriptors)."""
    height = StructureConfig().camera_height_m
    codes = rng.normal(size=(len(world), DIM))
    codes /= np.linalg.norm(codes, axis=1, keepdims=True)
    features, visible = [], []
    for pose in poses:
        cam = _camera_points(world, pose, height)
        z = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.column_stack([K.fx * cam[:, 0] / z + K.cx, K.fy * cam[:, 1] / z + K.cy])
        seen = (
            (z > 0.5)
            & (z < 40)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] < K.width)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] < K.height)
        )
        ids = np.flatnonzero(seen)
        ids = ids[rng.permutation(len(ids))[:900]]
        desc = codes[ids] + rng.normal(0, 0.03, (len(ids), DIM))
        desc /= np.linalg.norm(desc, axis=1, keepdims=True)
        pixels = uv[ids] + rng.normal(0, pixel_noise, (len(ids), 2))
        features.append(
            LocalFeatures(
                pixels.astype(np.float32),
                desc.astype(np.float32),
                rng.uniform(0.1, 1, len(ids)).astype(np.float32),
                (K.width, K.height),
            )
        )
        visible.append(ids)
    return features, visible


def _keyframes(poses, odometry):
    distances = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))])
    out = []
    for i in range(len(poses)):
        image = np.full((K.height, K.width, 3), i, np.uint8)
        out.append(
            Keyframe(
                i,
                image,
                np.ones(4, np.float32) / 2,
                float(i),
                float(distances[i]) if odometry is not None else 0.0,
                1.0,
                odometry[i] if odometry is not None else None,
            )
        )
    return out


def _drifting_odometry(poses, yaw_bias_deg_per_m=0.6, length_noise=0.005, seed=1):
    """The teach odometry: every step's yaw change is off by a bias (the base turns more than
    it knows), lengths a little noisy; integrated like a real odometry."""
    rng = np.random.default_rng(seed)
    odo = [Pose2D(0.0, 0.0, 0.0)]
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        dx, dy = b[0] - a[0], b[1] - a[1]
        c, s = math.cos(a[2]), math.sin(a[2])
        fwd, left = c * dx + s * dy, -s * dx + c * dy
        length = math.hypot(fwd, left)
        dyaw = wrap_angle(b[2] - a[2]) - math.radians(yaw_bias_deg_per_m) * length
        scale = 1.0 + rng.normal(0, length_noise)
        last = odo[-1]
        heading = last.yaw + 0.5 * dyaw
        odo.append(
            Pose2D(
                last.x + scale * length * math.cos(heading),
                last.y + scale * length * math.sin(heading),
                last.yaw + dyaw,
            )
        )
    return odo


def _relative(poses: np.ndarray) -> np.ndarray:
    a, b = poses[:-1], poses[1:]
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.column_stack(
        [c * dx + s * dy, -s * dx + c * dy, np.arctan2(np.sin(b[:, 2] - a[:, 2]), np.cos(b[:, 2] - a[:, 2]))]
    )


def _point_errors(structure, world, poses, features, visible):
    """Distance of every stored point from the true point it was made from, in its keyframe frame,
    with the point's true depth."""
    errors = []
    height = StructureConfig().camera_height_m
    for k, pts in enumerate(structure.points):
        if pts is None or len(pts) == 0:
            continue
        # which scene point each stored keypoint came from
        lookup = {tuple(np.round(features[k].keypoints[n], 3)): visible[k][n] for n in range(len(visible[k]))}
        ids = np.array([lookup[tuple(np.round(p, 3))] for p in pts.keypoints])
        truth = _camera_points(world[ids], poses[k][:3], height)  # stored level
        errors.append(np.column_stack([np.linalg.norm(pts.xyz - truth, axis=1), truth[:, 2]]))
    return np.concatenate(errors)  # (N, 2): error (m), true depth (m)


@pytest.fixture(scope="module")
def street():
    rng = np.random.default_rng(0)
    world = _scene(rng)
    poses = _true_poses()
    features, visible = _views(world, poses, rng)
    return world, poses, features, visible


def test_points_and_path_poses_recover_the_truth_without_the_odometry_yaw_bias(street):
    world, poses, features, visible = street
    odometry = _drifting_odometry(poses)
    odo = np.array([[o.x, o.y, o.yaw] for o in odometry])
    odo_yaw_error = np.degrees(np.abs(_relative(odo)[:, 2] - _relative(poses)[:, 2]))
    assert np.median(odo_yaw_error) > 0.5  # the odometry really is biased

    structure = build_structure(_keyframes(poses, odometry), K, StructureConfig(), extractor=_Stub(features))
    assert structure.scale_source == "odometry"
    assert structure.keyframes_with_points == len(poses)
    assert 60 <= structure.mean_points <= StructureConfig().max_points

    est = np.array([[p.x, p.y, p.yaw] for p in structure.path_poses])
    err = _relative(est) - _relative(poses)
    yaw_err = np.degrees(np.abs(err[:, 2]))
    assert np.max(yaw_err) < 0.15, yaw_err  # the bias (0.6 deg per step) is not inherited
    assert np.max(np.abs(err[:, :2])) < 0.03
    # the path starts on the first odometry pose and follows the refined chain: near the
    # odometry over a short route, off it by the odometry's own drift over a long one
    assert np.max(np.linalg.norm(est[:, :2] - odo[:, :2], axis=1)) < 0.3

    error, depth = _point_errors(structure, world, poses, features, visible).T
    relative = error / depth
    assert np.median(relative) < 0.015 and np.percentile(relative, 95) < 0.05
    assert np.median(error[depth < 8]) < 0.05  # a few cm within 8 m

    for pts in structure.points:
        assert pts.xyz.dtype == np.float32 and pts.descriptors.shape[1] == DIM
        np.testing.assert_allclose(np.linalg.norm(pts.descriptors, axis=1), 1.0, atol=1e-5)
        assert np.all(pts.xyz[:, 2] > 0)


def test_a_walking_cameras_tilt_is_solved_and_its_points_are_stored_level():
    rng = np.random.default_rng(4)
    world = _scene(rng)
    planar = _true_poses(n=10, step=0.8)
    tilt = np.radians(rng.normal(0.0, 2.0, (len(planar), 2)))  # a trot's pitch and roll, per keyframe
    poses = np.column_stack([planar, tilt])
    features, visible = _views(world, poses, rng)
    keyframes = _keyframes(planar, _drifting_odometry(planar))
    results = {}
    for sigma in (2.0, 0.0):
        structure = build_structure(
            keyframes, K, StructureConfig(tilt_sigma_deg=sigma), extractor=_Stub(features)
        )
        error, depth = _point_errors(structure, world, poses, features, visible).T
        results[sigma] = (structure, np.median(error / depth), len(error))
    solved, pinned = results[2.0], results[0.0]
    assert solved[0].info["tilt_deg_p95"] >= 1.0  # it found the tilt, not a level camera
    assert solved[1] < 0.02  # points as good as a level camera's (the test above)
    assert solved[1] < 0.5 * pinned[1]  # pinned level, the tilt bends every point
    assert solved[2] > pinned[2]  # and fewer pass the reprojection gates


def test_without_odometry_the_floor_gives_the_scale(street):
    world, poses, features, visible = street
    structure = build_structure(_keyframes(poses, None), K, StructureConfig(), extractor=_Stub(features))
    assert structure.scale_source == "ground_plane"
    est = np.array([[p.x, p.y, p.yaw] for p in structure.path_poses])
    lengths = np.linalg.norm(_relative(est)[:, :2], axis=1)
    true_lengths = np.linalg.norm(_relative(poses)[:, :2], axis=1)
    assert np.all(np.abs(lengths / true_lengths - 1.0) < 0.1)
    assert np.max(np.degrees(np.abs(_relative(est)[:, 2] - _relative(poses)[:, 2]))) < 0.2
    error, depth = _point_errors(structure, world, poses, features, visible).T
    assert np.median(error / depth) < 0.08


def test_without_odometry_or_floor_there_are_no_points():
    rng = np.random.default_rng(3)
    world = _scene(rng, ground=False)
    poses = _true_poses(6)
    features, _ = _views(world, poses, rng)
    structure = build_structure(_keyframes(poses, None), K, StructureConfig(), extractor=_Stub(features))
    assert structure.scale_source == "none"
    assert all(p is None for p in structure.points) and all(p is None for p in structure.path_poses)
    assert "scale" in structure.info["reason"]


def test_disabled_or_too_short_routes_build_nothing(street):
    _, poses, features, _ = street
    kfs = _keyframes(poses, _drifting_odometry(poses))
    off = build_structure(kfs, K, StructureConfig(enabled=False), extractor=_Stub(features))
    one = build_structure(kfs[:1], K, StructureConfig(), extractor=_Stub(features))
    assert off.scale_source == one.scale_source == "none" and off.keyframes_with_points == 0
    assert len(one.points) == 1 and one.path_poses == [None]


# -- a rendered corridor: real XFeat on real pixels, through `guidenav teach` -------------------

RES_M = 0.01  # texture metres per pixel


def _texture(rng, width: int, height: int) -> np.ndarray:
    import cv2

    out = np.zeros((height, width), np.float32)
    for blob, weight in ((2, 0.8), (6, 1.0), (20, 0.7)):
        small = rng.normal(size=(height // blob + 2, width // blob + 2)).astype(np.float32)
        out += (
            weight
            * cv2.resize(small, (width + blob, height + blob), interpolation=cv2.INTER_CUBIC)[:height, :width]
        )
    out = (out - out.min()) / (out.max() - out.min())
    return np.repeat((40 + 180 * out).astype(np.uint8)[:, :, None], 3, axis=2)


# (origin, u, v, columns, rows) of each plane: texture column and row directions in world metres
_PLANES = (
    ((-5.0, -2.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 21.0, 4.0),  # floor, y from -2 to 2
    ((-5.0, 2.0, 3.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), 21.0, 3.0),  # left wall
    ((-5.0, -2.0, 3.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0), 21.0, 3.0),  # right wall
    ((16.0, 2.0, 3.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), 4.0, 3.0),  # the end of the corridor
)
SUPERSAMPLE = 3  # render larger and shrink: a texture minified by a plain warp aliases into noise


def _render(textures, pose) -> np.ndarray:
    """The corridor seen from a camera at ``pose`` (x, y, yaw), 0.4 m up: plane homographies."""
    import cv2

    M = mount_of(StructureConfig()).camera_to_robot()
    c, s = math.cos(pose[2]), math.sin(pose[2])
    R = (np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ M).T  # world -> optical
    centre = np.array([pose[0], pose[1], 0.4])
    big = K.scaled(K.width * SUPERSAMPLE, K.height * SUPERSAMPLE)
    size = (big.width, big.height)
    image = np.full((big.height, big.width, 3), 128, np.uint8)
    for texture, (origin, u, v, _, _) in zip(textures, _PLANES, strict=True):
        first = 0
        if u[0] > 0:  # only what is in front of the camera
            first = max(0, math.ceil((pose[0] + 0.3 - origin[0]) / RES_M))
        o = np.array(origin) + first * RES_M * np.array(u)
        H = big.matrix() @ np.column_stack(
            [R @ np.array(u) * RES_M, R @ np.array(v) * RES_M, R @ (o - centre)]
        )
        crop = np.ascontiguousarray(texture[:, first:])
        warped = cv2.warpPerspective(crop, H, size, flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.ones(crop.shape[:2], np.uint8), H, size, flags=cv2.INTER_NEAREST)
        image[mask > 0] = warped[mask > 0]
    return cv2.resize(image, (K.width, K.height), interpolation=cv2.INTER_AREA)


def _corridor_bag(path, frames: int = 34, step: float = 0.25):
    from guidenav.recording.bag_writer import BagWriter
    from guidenav.types import Frame

    rng = np.random.default_rng(11)
    textures = [_texture(rng, int(cols / RES_M), int(rows / RES_M)) for *_, cols, rows in _PLANES]
    yaws = np.radians(3.0 * np.sin(0.15 * np.arange(frames)))
    poses = [(0.0, 0.0, yaws[0])]
    for yaw in yaws[1:]:  # a base that moves along its heading, as teach odometry assumes
        x, y, last = poses[-1]
        mid = 0.5 * (last + yaw)
        poses.append((x + step * math.cos(mid), y + step * math.sin(mid), yaw))
    poses = np.array(poses)
    odometry = _drifting_odometry(poses, yaw_bias_deg_per_m=0.6, length_noise=0.0)
    with BagWriter(path, storage="mcap") as writer:
        writer.write_camera_info("/camera/camera_info", 0.0, K)
        for i, pose in enumerate(poses):
            frame = Frame(_render(textures, pose), i / 10.0, i)
            writer.write_image("/camera/image_raw", frame, compressed=True, jpeg_quality=95)
            writer.write_odometry("/odom", frame.timestamp, odometry[i])
    return poses


def test_teach_of_a_rendered_corridor_puts_metric_points_on_its_walls(tmp_path, capsys):
    from guidenav.cli import main
    from guidenav.mapping.store import MapStore

    poses = _corridor_bag(tmp_path / "walk")
    out = tmp_path / "walk.gnav"
    spec = f"bag:{tmp_path / 'walk'}#/camera/image_raw"
    args = ["--odom-topic", "/odom", "--out", str(out), "--route", "c", "--quiet", "--selector", "distance"]
    assert main(["teach", spec, *args, "--set", "selector.min_distance_m=0.75"]) == 0
    assert "metric scale from odometry" in capsys.readouterr().out
    assert main(["map", "info", str(out), "c"]) == 0
    info = dict(line.split(None, 1) for line in capsys.readouterr().out.strip().splitlines())
    assert info["scale"].startswith("odometry")
    assert int(info["points"].split()[0]) > 20 and "MB of the size" in info["points"]
    with MapStore(out) as store:
        topo = store.load_route("c")
    assert topo.scale_source == "odometry" and topo.structure["extractor"] == "xfeat"
    assert sum(len(k.points) > 20 for k in topo.keyframes if k.points is not None) >= len(topo) - 1
    # every point lies on a wall, the floor or the corridor's end: as near as its features allow
    # (built from the true poses instead, the points are no closer: XFeat's keypoint noise)
    M = mount_of(StructureConfig()).camera_to_robot()
    offsets, distances = [], []
    for kf in topo.keyframes:
        if kf.points is None:
            continue
        x, y, yaw = poses[kf.source_index]
        c, s = math.cos(yaw), math.sin(yaw)
        world = kf.points.xyz @ (np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ M).T + np.array([x, y, 0.4])
        planes = np.column_stack([world[:, 1] - 2, world[:, 1] + 2, world[:, 2], world[:, 0] - 16])
        offsets.append(np.min(np.abs(planes), axis=1))
        distances.append(np.linalg.norm(kf.points.xyz, axis=1))
    off, dist = np.concatenate(offsets), np.concatenate(distances)
    assert np.median(off[dist < 8]) < 0.08, np.median(off[dist < 8])
    assert np.median(off / dist) < 0.025 and np.percentile(off / dist, 90) < 0.1
    est = np.array([[k.path_pose.x, k.path_pose.y, k.path_pose.yaw] for k in topo.keyframes])
    truth = poses[[k.source_index for k in topo.keyframes]]
    yaw_err = np.degrees(np.abs(_relative(est)[:, 2] - _relative(truth)[:, 2]))
    assert np.max(yaw_err) < 0.3, yaw_err  # the odometry's 0.6 deg/m yaw bias is gone


def test_a_refined_step_the_odometry_contradicts_takes_the_odometry_step():
    from guidenav.mapping.structure_graph import repair_steps

    # keyframes 0.8 m apart along x, turning 2 deg a step; the refinement snapped step 3 by 40 deg
    truth = np.array([(0.8 * i, 0.0, math.radians(2.0 * i)) for i in range(8)])
    keyframes = [
        Keyframe(
            i,
            np.zeros((4, 4, 3), np.uint8),
            np.zeros(4, np.float32),
            float(i),
            0.8 * i,
            1.0,
            odometry=Pose2D(*truth[i]),
        )
        for i in range(8)
    ]
    refined = truth.copy()
    refined[4:, 2] += math.radians(40.0)
    repaired, bad = repair_steps(refined, keyframes, StructureConfig())
    assert bad.tolist() == [3]
    steps = np.diff(repaired[:, 2])
    assert np.allclose(steps, math.radians(2.0), atol=1e-9)  # every step turns as the odometry did
    unchanged, none = repair_steps(truth, keyframes, StructureConfig())
    assert len(none) == 0 and np.allclose(unchanged, truth)


def test_the_pose_graph_starts_from_the_visual_turns_not_the_drifted_odometry():
    from guidenav.mapping.keyframe_pairs import KeyframePair
    from guidenav.mapping.structure_graph import chained_start

    # A straight 80 m route, keyframes 0.8 m apart; the odometry's yaw drifts 0.6 deg/m, so it
    # believes the base curved (each step along half the step's drifted turn, as a base on an arc).
    count, step = 100, 0.8
    drift = math.radians(0.6) * step
    odometry = np.zeros((count, 3))
    for n in range(count - 1):
        heading = odometry[n, 2] + 0.5 * drift
        odometry[n + 1] = (
            odometry[n, 0] + step * math.cos(heading),
            odometry[n, 1] + step * math.sin(heading),
            odometry[n, 2] + drift,
        )
    assert math.degrees(odometry[-1, 2]) > 45  # the far end turned by tens of degrees
    empty = np.zeros(0, np.int64)
    pairs = [KeyframePair(n, n + 1, empty, empty, 0.0, np.array([1.0, 0.0])) for n in range(count - 1)]
    start = chained_start(odometry, pairs)
    assert np.allclose(start[:, 2], 0.0, atol=1e-12)  # vision saw no turn
    assert np.allclose(start[:, 1], 0.0, atol=1e-9)  # so the chain is straight ...
    assert np.allclose(np.diff(start[:, 0]), step)  # ... with the odometry's step lengths
    # a step vision did not measure keeps the odometry's turn
    gap = chained_start(odometry, pairs[:10] + pairs[11:])
    assert math.isclose(gap[11, 2] - gap[10, 2], drift, abs_tol=1e-12)
