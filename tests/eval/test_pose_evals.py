"""Loaders and metrics of `guidenav eval heading` / `eval pose`, on slices of $GUIDENAV_DATA."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.eval import heading as heading_eval
from guidenav.eval import pose as pose_eval
from guidenav.eval.pose_datasets import load_grief, load_kitti, load_scannet_pairs


def test_pose_auc_matches_hand_computed_values():
    # errors 1, 3 and one failure: recall steps to 1/3 at 1 deg, 2/3 at 3 deg
    auc5, auc10 = pose_eval.pose_auc(np.array([1.0, 3.0, np.inf]), (5.0, 10.0))
    expected5 = (0.5 * 1 * (1 / 3) + 2 * (1 / 3) + 0.5 * 2 * (1 / 3) + 2 * (2 / 3)) / 5
    assert auc5 == pytest.approx(expected5)
    assert auc10 == pytest.approx((expected5 * 5 + 5 * (2 / 3)) / 10)
    assert pose_eval.pose_auc(np.zeros(4), (5.0,))[0] == pytest.approx(1.0)


def test_grief_loader_sign_and_layout(shared_data):
    places = load_grief(shared_data("grief_stromovka"))
    assert [p.place for p in places] == [1, 2, 3, 4, 5]
    for p in places:
        assert len(p.image_paths) == 12 and p.shift_px.shape == (12, 12)
        assert np.allclose(p.shift_px, -p.shift_px.T)  # shift j vs i is minus shift i vs j
    assert places[0].shift_px[0, 1] == 69  # location_1.txt, row 1 column 2


def test_scannet_and_kitti_loaders(shared_data):
    pairs = load_scannet_pairs(shared_data("scannet_superglue_sample_pairs"))
    assert len(pairs) == 15 and all(p.path_a.is_file() for p in pairs)
    assert np.allclose(pairs[0].T_ab[3], [0, 0, 0, 1])
    assert pairs[0].intrinsics_a.scaled(640, 480).fx == pytest.approx(1163.45 * 640 / 1296)
    sequences = load_kitti(shared_data("kitti_odometry_excerpts"))
    assert [len(s.image_paths) for s in sequences] == [51, 51]
    s = sequences[0]
    assert np.allclose(s.poses[0], np.eye(4), atol=1e-6)
    forward = s.relative(0, 5)[:3, 3]
    assert forward[2] < -1.0  # driving forward: the scene moves towards the camera (x_5 = T x_0)


def test_missing_data_is_one_line_error(tmp_path):
    with pytest.raises(GuideNavError, match="grief_stromovka not found"):
        heading_eval.run(tmp_path)
    (tmp_path / "grief_stromovka").mkdir()
    with pytest.raises(GuideNavError, match="does not look like GRIEF"):
        heading_eval.run(tmp_path)


def test_heading_eval_on_a_three_session_copy(shared_data, tmp_path, capsys):
    """`--data` pointed at a user folder of the same format: place 1, sessions 1-3."""
    source = shared_data("grief_stromovka")
    root = tmp_path / "grief_stromovka"
    (root / "images").mkdir(parents=True)
    (root / "ground_truth").mkdir()
    for s in (1, 2, 3):
        (root / "images" / f"{s:02d}01.ppm").symlink_to(source / "images" / f"{s:02d}01.ppm")
    truth = np.loadtxt(source / "ground_truth" / "location_1.txt")[:3, :3]
    np.savetxt(root / "ground_truth" / "location_1.txt", truth, fmt="%d")
    out = tmp_path / "heading.json"
    args = argparse.Namespace(
        data=str(tmp_path),
        json=str(out),
        xfeat_keypoints=1024,
        lighterglue_keypoints=256,
        force=False,
        degrade="noise=4",
        degrade_sessions=2,
    )
    assert heading_eval._main(args) == 0
    written = json.loads(out.read_text())
    rows = written["rows"]
    measured = [r for r in rows if not r["published"]]
    assert {r["method"] for r in measured} == {m.name for m in heading_eval.METHODS}
    assert all(r["pairs"] == 6 and 0.0 <= r["error_rate"] <= 1.0 for r in measured)
    assert sum(r["default"] for r in rows) == 1
    # a degraded row per level, on 2 query sessions each against the other 2
    degraded = written["degraded_rows"]
    assert [(r["level"], r["default"], r["pairs"]) for r in degraded] == [
        ("none", True, 4),
        ("noise=4", False, 4),
    ]
    printed = capsys.readouterr().out
    assert "| method |" in printed and "| query images |" in printed


def test_the_heading_default_row_is_what_the_robot_runs():
    """Built from RepeatSettings on both sides: the eval's default estimator and the route frame's."""
    from guidenav.localization.fine.route_measurement import RouteMeasurer
    from guidenav.localization.fine.taught_path import TaughtPath
    from guidenav.perception.relative_pose import RelativePoseEstimator
    from guidenav.repeat.build import RepeatSettings
    from guidenav.types import CameraIntrinsics

    settings = RepeatSettings()
    evaluated = heading_eval.runtime_heading(settings)
    default = next(m for m in heading_eval.METHODS if m.default)
    assert default.features == "runtime" and default.vote == settings.measurement.heading.vote
    intrinsics = CameraIntrinsics.from_fov(320, 240)
    pose_stage = RelativePoseEstimator(
        settings.pose, intrinsics, settings.mount, keyframes=[np.zeros((240, 320, 3), np.uint8)] * 2
    )
    path = TaughtPath(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    measurer = RouteMeasurer(
        settings.measurement,
        path,
        [None, None],
        intrinsics,
        settings.mount,
        pose_stage.matcher,
        pose_stage.cache,
    )
    robot = measurer.heading
    assert evaluated.config == robot.config
    assert evaluated.extractor.config == robot.extractor.config
    assert type(evaluated.matcher) is type(robot.matcher) and evaluated.matcher.config == robot.matcher.config


def test_the_pose_default_row_is_the_robots_pose_stage():
    from guidenav.repeat.build import RepeatSettings

    settings = RepeatSettings().pose
    defaults = [m for m in pose_eval.METHODS if m.default]
    assert len(defaults) == 1 and defaults[0].solver == settings.solver.name
    bank = pose_eval.FeatureBank(2048)
    extractor, matcher = bank.extractors[defaults[0].features], bank.matchers[defaults[0].matcher]
    assert extractor.config.max_keypoints == settings.extractor.settings["max_keypoints"]
    assert matcher.config.min_similarity == settings.matcher.settings["min_similarity"]


def _small_pose_sets(shared_data, root):
    """Two ScanNet pairs and the first 12 frames of one KITTI sequence, in the loaders' layout."""
    scannet = shared_data("scannet_superglue_sample_pairs")
    kitti = shared_data("kitti_odometry_excerpts") / "KITTI_sequence_1"
    copy = root / "scannet_superglue_sample_pairs"
    (copy / "scannet_sample_images").mkdir(parents=True)
    lines = (scannet / "scannet_sample_pairs_with_gt.txt").read_text().splitlines()[:2]
    (copy / "scannet_sample_pairs_with_gt.txt").write_text("\n".join(lines) + "\n")
    for name in {field for line in lines for field in line.split()[:2]}:
        (copy / "scannet_sample_images" / name).symlink_to(scannet / "scannet_sample_images" / name)
    sequence = root / "kitti_odometry_excerpts" / "KITTI_sequence_1"
    (sequence / "image_l").mkdir(parents=True)
    (sequence / "calib.txt").symlink_to(kitti / "calib.txt")
    poses = (kitti / "poses.txt").read_text().splitlines()[:12]
    (sequence / "poses.txt").write_text("\n".join(poses) + "\n")
    for image in sorted((kitti / "image_l").glob("*.png"))[:12]:
        (sequence / "image_l" / image.name).symlink_to(image)


def test_pose_eval_runs_reloc3r_from_a_local_checkpoint(shared_data, tmp_path, capsys):
    """With --reloc3r-weights (here a random stand-in) its rows are computed; without, not measured."""
    pytest.importorskip("torch")
    from reloc3r_stand_in import write_stand_in_hub

    _small_pose_sets(shared_data, tmp_path)
    hub = write_stand_in_hub(tmp_path / "hub")
    out = tmp_path / "pose.json"
    args = argparse.Namespace(
        data=str(tmp_path), json=str(out), keypoints=256, reloc3r_weights=str(hub), force=False
    )
    assert pose_eval._main(args) == 0
    rows = {(r["dataset"], r["method"]): r for r in json.loads(out.read_text())["rows"]}
    scannet = rows[(pose_eval.SCANNET, pose_eval.RELOC3R)]
    kitti = rows[(pose_eval.KITTI, pose_eval.RELOC3R)]
    assert scannet["pairs"] == 2 and 0.0 <= scannet["auc_at_20"] <= 1.0
    assert kitti["pairs"] == 11 and kitti["valid_fraction"] == 1.0  # k = 0 (n = 1..10) and k = 10 (n = 1)
    assert 0.0 <= kitti["median_rotation_error_deg"] < 180.0
    calls = (hub / "calls.txt").read_text().count("call")
    assert calls == 2 + 11  # one network call per pair
    assert pose_eval.RELOC3R in capsys.readouterr().out
    without = pose_eval.run_kitti(tmp_path, pose_eval.FeatureBank(256))
    assert without[-1]["median_rotation_error_deg"] == pose_eval.NOT_MEASURED


def test_pose_eval_with_absent_reloc3r_weights_is_a_one_line_error(tmp_path, capsys):
    from guidenav.cli import main

    assert main(["eval", "pose", "--data", str(tmp_path), "--reloc3r-weights", str(tmp_path / "no.pth")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
