"""Landmarks the trainer marks while teaching land on the nearest keyframe with the distance
from it, from the terminal's keys and from the trainer's DDS topic alike."""

from __future__ import annotations

import os
import pty
import time

import numpy as np
import pytest

from guidenav.mapping.store import MapStore
from guidenav.perception.descriptors import create_descriptor
from guidenav.sources import FrameListSource
from guidenav.teach.marks import KeyboardMarks, PlacedMark, RecentFrames, TeachMark, backdated, place_marks
from guidenav.teach.run import teach, teach_config
from guidenav.teach.selection import SELECTORS
from guidenav.types import CameraIntrinsics
from walk_frames import pan_frames

STEP_M = 0.5  # odometry per frame


class _Trainer:
    """Marks ``kind`` when the teach reaches frame ``at`` (a mark source is polled once per frame)."""

    def __init__(self, marks: dict[int, str]) -> None:
        self.marks, self.polls = marks, 0

    def poll(self) -> list[str]:
        self.polls += 1
        kind = self.marks.get(self.polls - 1)
        return [kind] if kind else []

    def close(self) -> None:
        """Nothing to release."""


def test_marks_are_placed_on_the_nearest_keyframe_with_the_distance_from_it():
    keyframes = [(0, 0, 0.0), (1, 6, 3.0), (2, 12, 6.0)]
    marks = [TeachMark("curb", 7, 3.4), TeachMark("door", 11, 5.1), TeachMark("bench", 3, 1.0)]
    assert place_marks(marks, keyframes, True, 10.0) == [
        PlacedMark(1, "curb", 0.4),
        PlacedMark(2, "door", -0.9),  # before the keyframe it is stored on
    ]  # and a word that is no landmark is dropped
    assert place_marks([TeachMark("curb", 7, 0.0)], keyframes, False, 10.0) == [PlacedMark(1, "curb", 0.0)]
    assert place_marks([TeachMark("curb", 99, 40.0)], keyframes, True, 10.0) == [PlacedMark(2, "curb", 10.0)]


@pytest.mark.parametrize("reaction_s", [0.0, 0.5])
def test_teach_stores_the_trainers_marks_where_the_robot_was_a_reaction_time_before(tmp_path, reaction_s):
    trainer = _Trainer({20: "curb", 29: "crossing"})
    with MapStore(tmp_path / "m.gnav", create=True) as store:
        result = teach(
            FrameListSource(pan_frames(), CameraIntrinsics(40, 40, 32, 24, 64, 48)),
            create_descriptor("thumbnail"),
            SELECTORS.create("distance"),
            store,
            "r",
            config=teach_config({"mark_reaction_s": reaction_s}),
            progress=False,
            marks=[trainer],
        )
        keyframes = store.load_route("r").keyframes
    assert [m.kind for m in result.marks] == ["curb", "crossing"]
    frames_back = round(reaction_s * 10)  # the frames come at 10 Hz, STEP_M apart
    for mark, frame in zip(result.marks, (20, 29), strict=True):
        entry = next(e for e in keyframes[mark.keyframe].annotations["landmarks"] if e["type"] == mark.kind)
        placed = keyframes[mark.keyframe].distance_m + entry.get("at_m", 0.0)
        assert placed == pytest.approx(STEP_M * (frame - frames_back), abs=1e-6)
        assert abs(entry.get("at_m", 0.0)) <= STEP_M * 4


def test_a_mark_is_backdated_by_time_so_a_standing_robot_keeps_its_place():
    recent = RecentFrames(keep_s=2.0)
    for i in range(30):  # walks 1 m/s for 2 s, then stands
        recent.add(i / 10.0, i, min(i, 20) / 10.0)
    assert recent.mark("curb", 1.5, 0.5) == TeachMark("curb", 10, pytest.approx(1.0))
    assert recent.mark("curb", 2.9, 0.5).distance_m == pytest.approx(2.0)  # stood: where it stands
    assert backdated(np.array([5.0, 6.0]), np.array([1.0, 2.0]), 5.2, 0.5) == 1.0  # no older frame


def test_the_terminal_keys_mark_landmarks():
    controller, terminal = pty.openpty()
    with os.fdopen(terminal, "r", closefd=True) as stream:
        keys = KeyboardMarks(stream)
        assert keys.active
        os.write(controller, b"1x2")
        deadline, marked = time.monotonic() + 5, []
        while time.monotonic() < deadline and len(marked) < 2:
            marked += keys.poll()
        keys.close()
    os.close(controller)
    assert marked == ["curb", "crossing"]
    with open(os.devnull) as devnull:
        assert not KeyboardMarks(devnull).active  # a pipe or a service has no keys


@pytest.mark.timeout(60)
def test_the_trainer_topic_marks_landmarks_over_dds(dds_domain):
    pytest.importorskip("cyclonedds")
    from guidenav.transport.msgs import String
    from guidenav.transport.participant import Participant, default_qos
    from guidenav.traveller.topic import DdsTrainerMarks, TravellerTopicConfig

    config = TravellerTopicConfig(domain_id=dds_domain)
    marks = DdsTrainerMarks(config)
    writer = Participant(dds_domain).publication(config.trainer_topic, String, default_qos())
    try:
        deadline = time.monotonic() + 20
        while writer.subscribers == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        for word in ("curb", "lamp post", "Crossing"):
            writer.write(String(word))
        got: list[str] = []
        while time.monotonic() < deadline and len(got) < 2:
            got += marks.poll()
            time.sleep(0.02)
    finally:
        writer.close()
        marks.close()
    assert got == ["curb", "crossing"]  # the word that is no landmark is dropped with a warning
    assert marks.poll() == []
