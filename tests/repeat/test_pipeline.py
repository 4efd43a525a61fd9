"""RepeatPipeline: the per-frame path ends in the safety layer and the robot."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.repeat.result import STAGES
from guidenav.types import Belief, LocalizerState, PoseEstimate, ScaleSource
from repeat_fakes import AHEAD, LOST, TRACKING, frame, make_pipeline


def test_tracking_drives_forward_and_every_command_reaches_the_robot():
    pipe, robot = make_pipeline()
    for i in range(20):
        result = pipe.step(frame(i, 0.1 * i), 0.1 * i)
    assert result.command.v > 0.5 and result.fresh and set(result.timings_ms) == set(STAGES)
    assert len(robot.recent) == 20 and robot.recent[-1][1] == result.command
    # the metric scale comes from teach odometry: subgoal 5 - node 3 = 2 keyframes x 1.5 m
    assert pipe.pose_estimator.calls[-1] == (5, 3.0)


def test_lost_stops_the_robot_and_emits_an_event():
    pipe, robot = make_pipeline(beliefs=[TRACKING] * 20 + [LOST])
    for i in range(20):
        pipe.step(frame(i, 0.1 * i), 0.1 * i)
    events = []
    for i in range(20, 50):  # braked by the speed profile
        result = pipe.step(frame(i, 0.1 * i), 0.1 * i)
        events += result.events
    assert events == ["lost"] and result.command.v == 0.0 and robot.recent[-1][1].v == 0.0
    assert len(pipe.pose_estimator.calls) == 20  # no pose is estimated against a node we are lost at


def test_frames_stop_arriving_the_robot_stands_within_the_profiles_stop():
    pipe, robot = make_pipeline()
    for i in range(30):
        pipe.step(frame(i, 0.1 * i), 0.1 * i)
    last = 2.9
    assert robot.recent[-1][1].v > 0.5
    speeds = {}
    for k in range(1, 41):
        result = pipe.step(None, last + 0.1 * k)
        speeds[k] = result.command.v
    # stale after 0.3 s, then the speed profile's stop from walking pace (about 2.2 s)
    assert all(speeds[k] == 0.0 for k in range(27, 41))
    assert speeds[1] > 0.5 and all(
        b <= a for a, b in zip(list(speeds.values()), list(speeds.values())[1:], strict=False)
    )


def test_localizing_waits_standing():
    localizing = Belief(node=0, confidence=0.2, state=LocalizerState.LOCALIZING, subgoal=1)
    pipe, robot = make_pipeline(beliefs=[localizing])
    for i in range(5):
        result = pipe.step(frame(i, 0.1 * i), 0.1 * i)
    assert result.command.v == 0.0 and pipe.pose_estimator.calls == []


def test_invalid_poses_slow_then_stop():
    bad = PoseEstimate(valid=False, pose=None, scale_source=ScaleSource.UNIT, reason="few inliers")
    pipe, _ = make_pipeline(estimates=[AHEAD] * 30 + [bad])
    for i in range(30):
        cruising = pipe.step(frame(i, 0.1 * i), 0.1 * i).command.v
    speeds = [pipe.step(frame(i, 0.1 * i), 0.1 * i).command.v for i in range(30, 60)]
    assert speeds[0] < cruising and speeds[-1] == 0.0


def test_goal_reached_stops():
    arrived = Belief(node=9, confidence=0.9, state=LocalizerState.TRACKING, subgoal=9, goal_reached=True)
    walking = [dataclasses.replace(TRACKING, node=k // 2, subgoal=min(k // 2 + 2, 9)) for k in range(18)]
    pipe, _ = make_pipeline(beliefs=walking + [arrived])  # the route walked from its start
    events = []
    for i in range(60):
        result = pipe.step(frame(i, 0.1 * i), 0.1 * i)
        events += result.events
    assert "arrived" in events and result.command.v == 0.0


def test_goal_reached_without_the_route_walked_does_not_arrive():
    arrived = Belief(node=9, confidence=0.9, state=LocalizerState.TRACKING, subgoal=9, goal_reached=True)
    pipe, _ = make_pipeline(beliefs=[TRACKING] * 20 + [arrived])  # locked at node 3 of 10
    events = []
    for i in range(40):
        events += pipe.step(frame(i, 0.1 * i), 0.1 * i).events
    assert "arrived" not in events


def test_turn_ahead_is_announced_once_and_slows_down():
    angles = np.zeros(9)
    angles[6:8] = math.pi / 4  # a left turn of 90 degrees right after the subgoal
    pipe, _ = make_pipeline(turn_angles=angles)
    events = []
    for i in range(30):
        result = pipe.step(frame(i, 0.1 * i), 0.1 * i)
        events += result.events
    assert events == ["turn_ahead:left"] and "turn_ahead" in result.command.reason
    assert math.isclose(result.yaw_ahead_rad, math.pi / 2)


def test_frames_of_another_size_are_resized_and_other_aspect_ratios_refused():
    pipe, _ = make_pipeline()
    pipe.step(frame(0, 0.0, size=(64, 48)), 0.0)
    with pytest.raises(GuideNavError, match="aspect ratio"):
        pipe.step(frame(1, 0.1, size=(64, 24)), 0.1)


def test_odometry_deltas_reach_the_localizer():
    from guidenav.types import Pose2D

    pipe, _ = make_pipeline()
    for i in range(3):
        f = frame(i, 0.1 * i)
        f.odometry = Pose2D(0.3 * i, 0.0, 0.0)
        pipe.step(f, 0.1 * i)
    assert pipe.localizer.calls[0] is None and all(math.isclose(d, 0.3) for d in pipe.localizer.calls[1:])


def test_a_lock_the_pose_stage_never_confirms_asks_the_localizer_to_search_again():
    bad = PoseEstimate(valid=False, pose=None, scale_source=ScaleSource.UNIT, reason="few inliers")
    pipe, _ = make_pipeline(estimates=[bad])
    states = [pipe.step(frame(i, 0.1 * i), 0.1 * i).belief.state for i in range(15)]
    assert states[-1] is LocalizerState.LOST and LocalizerState.LOST not in states[:-1]
    assert pipe.localizer.asked == ["relocalize"]
    pipe.reset()
    assert pipe.localizer.asked == ["relocalize", "reset"]
