"""`guidenav eval route-frame`: the odometry noise model, the KITTI frame convention, and a short
real-image run (the first 31 frames of KITTI_sequence_1) where $GUIDENAV_DATA holds it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.cli import main
from guidenav.eval.degradations import degrade, parse_degradations
from guidenav.eval.kitti_route_frame import run as run_module
from guidenav.eval.kitti_route_frame.protocol import OdometryNoise, noisy_odometry, planar_poses
from guidenav.eval.kitti_route_frame.report import result_rows
from guidenav.eval.kitti_route_frame.run import evaluate_sequence
from guidenav.eval.pose_datasets import load_kitti


def _straight_then_turn() -> np.ndarray:
    yaw = np.r_[np.zeros(5), np.linspace(0.0, math.pi / 2, 6)[1:]]
    poses = [np.zeros(3)]
    for n in range(1, len(yaw)):
        x, y, _ = poses[-1]
        poses.append(np.array([x + math.cos(yaw[n - 1]), y + math.sin(yaw[n - 1]), yaw[n]]))
    return np.array(poses)


def test_noise_free_odometry_is_the_truth():
    truth = _straight_then_turn()
    assert np.allclose(noisy_odometry(truth, OdometryNoise(0.0, 0.0)), truth, atol=1e-9)


def test_odometry_scale_error_and_yaw_drift():
    truth = _straight_then_turn()
    length = np.sum(np.linalg.norm(np.diff(truth[:, :2], axis=0), axis=1))
    scaled = noisy_odometry(truth, OdometryNoise(0.02, 0.0))
    assert np.sum(np.linalg.norm(np.diff(scaled[:, :2], axis=0), axis=1)) == pytest.approx(1.02 * length)
    assert np.allclose(scaled[:, 2], truth[:, 2])
    drift = math.radians(0.5)
    drifted = noisy_odometry(truth, OdometryNoise(0.0, drift))
    assert drifted[-1, 2] - truth[-1, 2] == pytest.approx(drift * length)
    assert not np.allclose(drifted[:, :2], truth[:, :2])  # the drift bends the positions too


def test_kitti_camera_poses_to_planar():
    # camera moved 2 m forward (z) and 1 m right (x), turned 10 deg to the right (about camera y, down)
    a = math.radians(10.0)
    pose = np.eye(4)
    pose[:3, :3] = [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0], [-math.sin(a), 0.0, math.cos(a)]]
    pose[:3, 3] = [1.0, 0.0, 2.0]
    x, y, yaw = planar_poses(pose[None])[0]
    assert (x, y) == pytest.approx((2.0, -1.0))
    assert yaw == pytest.approx(-a)  # a right turn is clockwise: negative yaw


def test_missing_data_is_one_line_and_exit_code_2(tmp_path, capsys):
    assert main(["eval", "route-frame", "--data", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "kitti_odometry_excerpts" in err[0]


def test_short_kitti_run_pnp_beats_two_view_along_track(shared_data, monkeypatch):
    sequences = {s.name: s for s in load_kitti(shared_data("kitti_odometry_excerpts"))}
    degraded_keys = []

    def recording_degrade(image, level, fx, key):
        degraded_keys.append(key)
        return degrade(image, level, fx, key)

    monkeypatch.setattr(run_module, "degrade", recording_degrade)
    result = evaluate_sequence(
        sequences["KITTI_sequence_1"],
        frames=31,
        modes=("pnp", "two_view"),
        progress=False,
        levels=tuple(parse_degradations("night")),
    )
    # the odd (query) frames only, once each; the taught even frames are never degraded
    assert degraded_keys == [f"KITTI_sequence_1/{f}" for f in range(1, 31, 2)]
    assert list(result["degraded"]) == ["night"]
    assert result["degraded"]["night"]["summary"]["frames"] == 15
    structure = result["structure"]
    assert structure["keyframes"] == 16 and structure["scale_source"] == "odometry"
    assert structure["path_source"] == "structure"
    assert structure["keyframes_with_points"] >= 12
    # the refined path's steps are far closer to the truth than the drifting teach odometry's yaw
    assert structure["path"]["step_yaw_error_deg_p50"] < structure["teach_odometry"]["step_yaw_error_deg_p50"]
    pnp, two_view = (result["modes"][m]["summary"] for m in ("pnp", "two_view"))
    assert pnp["frames"] == two_view["frames"] == 15
    assert pnp["pnp_fix_share"] >= 0.8
    assert pnp["lateral_m_p50"] < 0.15 and pnp["along_m_p50"] < 0.2 and pnp["heading_deg_p50"] < 1.0
    # two-view takes its scale from the state: the repeat odometry's 2 % scale error goes unseen
    assert two_view["along_m_p50"] > pnp["along_m_p50"]
    rows = result_rows([result], ("pnp", "two_view"))
    assert [(r["sequence"], r["mode"]) for r in rows] == [
        ("KITTI_sequence_1", "pnp"),
        ("KITTI_sequence_1", "two_view"),
        ("pooled", "pnp"),
        ("pooled", "two_view"),
    ]
