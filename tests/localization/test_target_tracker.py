"""The target keyframe tracked in the odometry frame: outliers, restarts, coasting, route position."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.geometry import relative_odometry
from guidenav.localization.target_tracker import TargetTracker, TargetTrackerConfig
from guidenav.types import Odometry, Pose2D, PoseEstimate, ScaleSource

KEYFRAMES = tuple(Odometry(float(x), 0.0, 0.0) for x in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0))
DISTANCES = np.array([k.x for k in KEYFRAMES])


def seen(pose: Pose2D, source: ScaleSource = ScaleSource.ODOMETRY) -> PoseEstimate:
    return PoseEstimate(True, pose, source, inliers=50, matches=80)


def truth(robot: Odometry, target: int) -> Pose2D:
    return relative_odometry(robot, KEYFRAMES[target])


NO_VIEW = PoseEstimate(False, None, ScaleSource.UNIT, reason="too few matches")


def drive(tracker: TargetTracker, target: int, steps: int, noise: float, seed: int = 0,
          start_x: float = 0.0) -> list[tuple[Pose2D, Pose2D, Pose2D]]:
    """Robot drives along y = 0.3 towards ``target``; returns (truth, measured, fused) per step."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(steps):
        robot = Odometry(start_x + 0.1 * i, 0.3, 0.0)
        true = truth(robot, target)
        measured = Pose2D(true.x, true.y + rng.normal(0.0, noise), true.yaw + rng.normal(0.0, 0.02))
        fused = tracker.update(seen(measured), target, robot).pose
        out.append((true, measured, fused))
    return out


def test_without_odometry_disabled_or_unit_scale_the_view_passes_through():
    estimate = seen(Pose2D(2.0, 0.5, 0.1))
    assert TargetTracker(keyframe_odometry=KEYFRAMES).update(estimate, 3, None) is estimate
    disabled = TargetTracker(TargetTrackerConfig(enabled=False), KEYFRAMES)
    assert disabled.update(estimate, 3, Odometry(0, 0, 0)) is estimate
    unit = seen(Pose2D(1.0, 0.0, 0.0), ScaleSource.UNIT)
    assert TargetTracker(keyframe_odometry=KEYFRAMES).update(unit, 3, Odometry(0, 0, 0)) is unit


def test_fused_pose_is_closer_to_the_truth_than_noisy_views():
    steps = drive(TargetTracker(keyframe_odometry=KEYFRAMES), 3, 15, noise=0.25)
    raw = [abs(m.y - t.y) for t, m, _ in steps[5:]]
    fused = [abs(f.y - t.y) for t, _, f in steps[5:]]
    assert np.mean(fused) < 0.6 * np.mean(raw)


def test_a_wild_view_is_set_aside_and_a_run_of_them_restarts_the_track():
    tracker = TargetTracker(keyframe_odometry=KEYFRAMES)
    drive(tracker, 3, 5, noise=0.0)
    robot = Odometry(0.5, 0.3, 0.0)
    wild = Pose2D(2.5, 1.6, 0.0)  # 1.9 m to the left of the truth
    first = tracker.update(seen(wild), 3, robot)
    assert "set aside" in first.reason
    assert first.pose.y == pytest.approx(truth(robot, 3).y, abs=0.05)
    assert tracker.route_position(DISTANCES) is None  # an unconfirmed view gives the localizer nothing
    for _ in range(TargetTrackerConfig().max_rejections):
        last = tracker.update(seen(wild), 3, robot)
    assert "restarted" in last.reason
    assert last.pose.y == pytest.approx(wild.y)
    assert tracker.route_position(DISTANCES) is None  # a restarted track must earn its feedback


def test_a_new_target_starts_where_the_taught_odometry_puts_it():
    tracker = TargetTracker(keyframe_odometry=KEYFRAMES)
    drive(tracker, 2, 6, noise=0.0)
    robot = Odometry(0.6, 0.3, 0.0)
    moved = tracker.update(NO_VIEW, 4, robot)  # no view of keyframe 4 yet: coasting from keyframe 2's track
    assert moved.valid and "coasting" in moved.reason
    assert (moved.pose.x, moved.pose.y) == pytest.approx((truth(robot, 4).x, truth(robot, 4).y), abs=0.02)


def test_coasting_ends_after_coast_m_without_a_view():
    config = TargetTrackerConfig(coast_m=0.5)
    tracker = TargetTracker(config, KEYFRAMES)
    drive(tracker, 3, 5, noise=0.0)
    valid = [tracker.update(NO_VIEW, 3, Odometry(0.4 + 0.1 * i, 0.3, 0.0)).valid for i in range(1, 10)]
    assert valid[:5] == [True] * 5 and not any(valid[6:])


def test_route_position_is_the_target_distance_less_the_gap():
    tracker = TargetTracker(keyframe_odometry=KEYFRAMES)
    drive(tracker, 3, 6, noise=0.0)  # last robot position x = 0.5
    position = tracker.route_position(DISTANCES)
    assert position is not None
    assert position.distance_m == pytest.approx(0.5, abs=0.05)
    assert 0.0 < position.sigma_m < 0.5


def test_turning_keyframes_are_tracked_in_their_own_heading():
    tracker = TargetTracker(keyframe_odometry=(Odometry(0, 0, 0), Odometry(1.0, 1.0, math.pi / 2)))
    robot = Odometry(0.0, 0.0, 0.0)
    for _ in range(TargetTrackerConfig().confirm_views):
        tracker.update(seen(Pose2D(1.0, 1.0, math.pi / 2)), 1, robot)
    rotated = Odometry(0.0, 0.0, math.pi / 4)
    out = tracker.update(NO_VIEW, 1, rotated)
    assert out.pose.yaw == pytest.approx(math.pi / 4, abs=1e-6)
    assert (out.pose.x, out.pose.y) == pytest.approx((math.sqrt(2.0), 0.0), abs=1e-6)


@pytest.mark.parametrize("field", ["bearing_sigma_rad", "track_sigma_m", "gate_chi2", "coast_m"])
def test_bad_settings_are_one_line_errors(field):
    with pytest.raises(GuideNavError, match=field):
        TargetTrackerConfig(**{field: -1.0})
