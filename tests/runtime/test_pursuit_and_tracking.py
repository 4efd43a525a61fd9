"""The pipeline steers at a point a fixed distance ahead, and feeds the tracked route position back."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.localization.target_tracker import TargetTracker
from guidenav.runtime.pipeline import PipelineConfig
from guidenav.types import Belief, Frame, LocalizerState, Odometry, Pose2D, PoseEstimate, ScaleSource

sys.path.insert(0, str(Path(__file__).parent))
from repeat_fakes import frame, make_pipeline  # noqa: E402

STRAIGHT = tuple(Odometry(1.5 * i, 0.0, 0.0) for i in range(10))  # keyframes 1.5 m apart
AT_3 = Belief(node=3, confidence=0.9, state=LocalizerState.TRACKING, subgoal=5)
CLOSE = PoseEstimate(True, Pose2D(0.5, 0.1, 0.0), ScaleSource.ODOMETRY, inliers=50)  # keyframe 5, 0.5 m


def test_a_close_target_is_moved_on_along_the_taught_path():
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(CLOSE,), keyframe_odometry=STRAIGHT)
    result = pipe.step(frame(0, 0.0), 0.0)
    assert result.target == 6
    assert (result.pose.pose.x, result.pose.pose.y) == pytest.approx((2.0, 0.1))
    assert "pursuit point at keyframe 6" in result.pose.reason


def test_a_target_past_a_corner_is_brought_back_to_the_path_ahead_of_the_robot():
    # Keyframes 1 m apart, a left turn of 90 deg at keyframe 6. The robot stands on the path 1.5 m
    # after keyframe 3; the localizer runs ahead and gives keyframe 8, 2 m past the corner.
    corner = tuple(Odometry(float(i), 0.0, 0.0) for i in range(7))
    corner += tuple(Odometry(6.0, float(i), math.pi / 2) for i in range(1, 5))
    ahead = PoseEstimate(True, Pose2D(1.5, 2.0, math.pi / 2), ScaleSource.ODOMETRY, inliers=50)
    far = Belief(node=6, confidence=0.9, state=LocalizerState.TRACKING, subgoal=8)
    direct = PipelineConfig(chain_through_anchor=False)  # the estimate refers to keyframe 8 itself
    pipe, _ = make_pipeline(beliefs=(far,), estimates=(ahead,), keyframe_odometry=corner, config=direct)
    result = pipe.step(frame(0, 0.0), 0.0)
    assert result.target == 6  # the corner keyframe, 1.5 m ahead: not the one past the corner
    assert (result.pose.pose.x, result.pose.pose.y) == pytest.approx((1.5, 0.0))


def test_pursuit_off_or_unit_translation_keeps_the_target():
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(CLOSE,), keyframe_odometry=STRAIGHT,
                            config=PipelineConfig(pursuit_lookahead_m=0.0))
    assert pipe.step(frame(0, 0.0), 0.0).target == 5
    unit = PoseEstimate(True, Pose2D(1.0, 0.0, 0.0), ScaleSource.UNIT, inliers=50)
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(unit,), keyframe_odometry=STRAIGHT)
    assert pipe.step(frame(0, 0.0), 0.0).pose.pose.x == 1.0


def test_a_confirmed_track_tells_the_localizer_where_the_robot_is():
    # The robot stands 3.0 m short of keyframe 5 (at 7.5 m along the route): it is at 4.5 m.
    seen = PoseEstimate(True, Pose2D(3.0, 0.0, 0.0), ScaleSource.ODOMETRY, inliers=50)
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(seen,), keyframe_odometry=STRAIGHT,
                            tracker=TargetTracker(keyframe_odometry=STRAIGHT))
    image = np.zeros((24, 32, 3), np.uint8)
    for i in range(6):
        pipe.step(Frame(image, 0.2 * i, i, Odometry(0.0, 0.0, 0.0)), 0.2 * i)
    positions = pipe.localizer.positions
    assert positions[0] is None  # nothing before the first view
    given = [p for p in positions if p is not None]
    assert given and given[-1].distance_m == pytest.approx(4.5, abs=0.05)


def test_releasing_an_estop_starts_the_track_afresh():
    # While e-stopped the robot may be carried; its odometry would not see it, so the old track is dropped.
    seen = PoseEstimate(True, Pose2D(3.0, 0.0, 0.0), ScaleSource.ODOMETRY, inliers=50)
    tracker = TargetTracker(keyframe_odometry=STRAIGHT)
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(seen,), keyframe_odometry=STRAIGHT, tracker=tracker)
    image = np.zeros((24, 32, 3), np.uint8)
    for i in range(5):
        pipe.step(Frame(image, 0.2 * i, i, Odometry(0.0, 0.0, 0.0)), 0.2 * i)
    assert tracker.route_position(pipe.route.distances_m) is not None
    pipe.driver.estop()
    pipe.release_estop()
    assert not pipe.driver.safety.estopped
    assert tracker.route_position(pipe.route.distances_m) is None


@pytest.mark.parametrize("bad", [{"pursuit_lookahead_m": -1.0}, {"pursuit_search_back_m": float("nan")}])
def test_bad_pursuit_settings_are_refused(bad):
    with pytest.raises(GuideNavError, match="pipeline.pursuit"):
        PipelineConfig(**bad)
