"""Round a corner the image is compared with the last keyframe it still overlaps, and the subgoal's
pose follows from it by teach odometry."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from guidenav.runtime.pipeline import PipelineConfig
from guidenav.types import Belief, LocalizerState, Odometry, Pose2D, PoseEstimate, ScaleSource

sys.path.insert(0, str(Path(__file__).parent))
from repeat_fakes import frame, make_pipeline  # noqa: E402

# Keyframes 1.5 m apart; the route turns left by 30 degrees per keyframe from keyframe 4 on.
YAWS = [0.0, 0.0, 0.0, 0.0, 0.0, math.radians(30), math.radians(60), math.radians(90), math.radians(90)]
ODOMETRY = tuple(Odometry(1.5 * i, 0.0, yaw) for i, yaw in enumerate(YAWS))
AT_3 = Belief(node=3, confidence=0.9, state=LocalizerState.TRACKING, subgoal=7)
SEEN = PoseEstimate(True, Pose2D(1.5, 0.1, 0.0), ScaleSource.ODOMETRY, inliers=50)  # keyframe 4, seen
NO_PURSUIT = PipelineConfig(pursuit_lookahead_m=0.0)  # the chained pose itself, not a pursuit point


def test_anchor_is_the_last_keyframe_before_the_turn_and_the_target_the_first_past_it():
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(SEEN,), keyframe_odometry=ODOMETRY, config=NO_PURSUIT)
    result = pipe.step(frame(0, 0.0), 0.0)
    assert pipe.pose_estimator.calls[0][0] == 4  # compared with keyframe 4 (within 20 deg of node 3)
    taught = (1.5 * 5 - 1.5 * 4, 0.0)  # keyframe 5 seen from keyframe 4, by teach odometry
    assert result.pose.pose.x == pytest.approx(1.5 + taught[0])
    assert result.pose.pose.y == pytest.approx(0.1 + taught[1])
    assert result.pose.pose.yaw == pytest.approx(math.radians(30))
    assert "via keyframe 4" in result.pose.reason


def test_without_teach_odometry_or_when_disabled_the_subgoal_itself_is_compared():
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(SEEN,))
    pipe.step(frame(0, 0.0), 0.0)
    assert pipe.pose_estimator.calls[0][0] == 7
    config = PipelineConfig(chain_through_anchor=False)
    pipe, _ = make_pipeline(beliefs=(AT_3,), estimates=(SEEN,), keyframe_odometry=ODOMETRY, config=config)
    pipe.step(frame(0, 0.0), 0.0)
    assert pipe.pose_estimator.calls[0][0] == 7
