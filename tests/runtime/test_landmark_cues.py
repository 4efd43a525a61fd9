"""Spoken distance cues of the route's landmarks: once per distance, the nearest one only when
several are crossed at once, none for a landmark reached or passed, nothing while not tracking."""

from __future__ import annotations

import numpy as np

from guidenav.localization.taught_path import TaughtPath
from guidenav.runtime.announcer import message_for
from guidenav.runtime.cues import CueConfig, LandmarkCues, RouteLandmark, route_landmarks
from guidenav.types import Keyframe

TURN = RouteLandmark(20.0, "turn", "left")
CURB = RouteLandmark(30.0, "curb")


def _walk(cues: LandmarkCues, along: list[float | None]) -> list[tuple[float | None, str]]:
    return [(s, event) for s in along for event in cues.update(s)]


def test_each_landmark_is_announced_at_each_distance_once():
    cues = LandmarkCues([TURN, CURB])
    said = _walk(cues, [float(s) for s in np.arange(0.0, 35.0, 0.1)])
    events = [e for _, e in said]
    assert events == ["cue:turn:left:8", "cue:turn:left:3", "cue:curb::8", "cue:curb::3"]
    assert [message_for(e) for e in events] == [
        "Turn left in 8 metres.",
        "Turn left in 3 metres.",
        "Curb in 8 metres.",
        "Curb in 3 metres.",
    ]
    assert _walk(cues, [25.0, 29.0]) == []  # said is said, even if the robot steps back


def test_a_start_near_a_landmark_says_only_the_nearest_cue_with_the_distance_left():
    cues = LandmarkCues([TURN])
    assert cues.update(18.2) == ("cue:turn:left:2",)
    assert cues.update(19.0) == ()
    assert message_for("cue:turn:left:1") == "Turn left in 1 metre."


def test_nothing_is_said_while_not_tracking_or_for_a_landmark_reached_or_passed():
    cues = LandmarkCues([TURN], CueConfig(distances_m=(5.0,)))
    assert _walk(cues, [None, None]) == []
    assert cues.update(20.5) == ()  # relocalized past it
    assert cues.update(10.0) == ()  # and it stays said


def test_landmarks_are_placed_along_the_path_in_route_order():
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 3.0, np.pi / 2]])
    path = TaughtPath(poses)
    blank = np.zeros((2, 2, 3), np.uint8)

    def keyframe(i: int, marks: list[dict]) -> Keyframe:
        return Keyframe(i, blank, np.zeros(4, np.float32), 0.0, 0.0, 1.0, annotations={"landmarks": marks})

    keyframes = [
        keyframe(0, []),
        keyframe(1, [{"type": "crossing"}]),
        keyframe(2, [{"type": "turn", "note": "left, 90 deg, proposed from the teach motion"}]),
        keyframe(3, [{"type": "curb", "note": "kerb is high"}]),
    ]
    assert route_landmarks(keyframes, path) == [
        RouteLandmark(2.0, "crossing"),
        RouteLandmark(4.0, "turn", "left"),
        RouteLandmark(7.0, "curb"),
    ]
    assert LandmarkCues(route_landmarks(keyframes, path)).has_turns
