"""The pose stage's extraction started early, on a worker thread: same features, its errors, one at a time."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from guidenav.errors import GuideNavError
from guidenav.perception.features.base import LocalFeatures
from guidenav.runtime.early_features import EarlyFeatures


class _Extractor:
    """Features that name the image; a GuideNavError for an image of zeros; records overlap."""

    def __init__(self, gate: threading.Event | None = None) -> None:
        self.gate = gate
        self.running = 0
        self.most_at_once = 0
        self.threads: list[str] = []
        self._lock = threading.Lock()

    def extract(self, image: np.ndarray) -> LocalFeatures:
        with self._lock:
            self.running += 1
            self.most_at_once = max(self.most_at_once, self.running)
        try:
            self.threads.append(threading.current_thread().name)
            if self.gate is not None and not self.gate.wait(timeout=10.0):
                raise AssertionError("the caller never ran beside the extraction")
            if not image.any():
                raise GuideNavError("no features in a black frame")
            value = float(image.flat[0])
            return LocalFeatures(np.full((1, 2), value, np.float32), np.ones((1, 8), np.float32),
                                 np.ones(1, np.float32), (image.shape[1], image.shape[0]))
        finally:
            with self._lock:
                self.running -= 1


def _image(value: int) -> np.ndarray:
    return np.full((4, 6, 3), value, np.uint8)


def test_the_started_extraction_runs_beside_the_caller_and_gives_its_features():
    gate = threading.Event()
    extractor = _Extractor(gate)
    early = EarlyFeatures(extractor)
    early.start(_image(7))
    gate.set()  # would never be reached were start() to extract in this thread: the wait would time out
    features = early.take(_image(9))  # the started image's, not this one's
    assert features.keypoints[0, 0] == 7.0 and features.image_size == (6, 4)
    assert extractor.threads == ["guidenav-features_0"]


def test_without_a_start_take_extracts_here_and_now():
    extractor = _Extractor()
    assert EarlyFeatures(extractor).take(_image(3)).keypoints[0, 0] == 3.0
    assert extractor.threads == [threading.current_thread().name]


def test_an_error_of_a_taken_extraction_is_raised_and_an_unused_one_is_not():
    early = EarlyFeatures(_Extractor())
    early.start(_image(0))
    with pytest.raises(GuideNavError, match="black frame"):
        early.take(_image(0))
    early.start(_image(0))
    early.drop()  # the tick did not need it: its error is nobody's
    early.start(_image(5))
    assert early.take(_image(5)).keypoints[0, 0] == 5.0


def test_one_extraction_at_a_time_even_when_ticks_leave_them_unused():
    extractor = _Extractor()
    early = EarlyFeatures(extractor)
    for value in range(1, 30):
        early.start(_image(value))
        if value % 3:
            early.drop()
        elif value % 2:
            continue  # started and neither taken nor dropped: the next start lets it go
        else:
            assert early.take(_image(value)).keypoints[0, 0] == float(value)
    early.take(_image(1))
    assert extractor.most_at_once == 1
