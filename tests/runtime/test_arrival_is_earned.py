"""'You have arrived' is earned: frames of another place go LOST and never arrive; the route's own
frames still arrive. Synthetic image folders here; the real-image table is `guidenav eval wrong-route`."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from guidenav.eval.wrong_route import frames_of, play, real_cases, teach_map


def _street(seed: int, n: int) -> list[np.ndarray]:
    """A textured panorama walked sideways: each frame a step further along it."""
    rng = np.random.default_rng(seed)
    coarse = cv2.resize(rng.integers(0, 256, (12, 120, 3), dtype=np.uint8), (4 * n + 160, 120))
    fine = np.clip(coarse.astype(np.int16) + rng.integers(-30, 31, coarse.shape), 0, 255).astype(np.uint8)
    return [np.ascontiguousarray(fine[:, 4 * i : 4 * i + 160]) for i in range(n)]


@pytest.fixture(scope="module")
def street_map(tmp_path_factory):
    path = tmp_path_factory.mktemp("arrival") / "m.gnav"
    images = _street(0, 40)
    teach_map(images, path, "r")
    return path, images


def test_frames_of_another_street_go_lost_and_never_arrive(street_map):
    path, _ = street_map
    result = play(path, "r", iter(frames_of(_street(7, 60))), "synthetic", "another street")
    assert not result.false_arrival
    assert result.frames_to_lost is not None and result.frames_to_lost <= 20
    assert result.lost_announced  # the traveller is told


def test_the_routes_own_frames_still_arrive(street_map):
    path, images = street_map
    shown = images + [images[-1]] * 10  # the robot stands at the end
    result = play(path, "r", iter(frames_of(shown)), "synthetic", "own frames", wrong=False)
    assert result.arrival_frame is not None and result.frames_to_lost is None


def test_real_images_of_another_place_never_arrive(shared_data, tmp_path):
    data = shared_data("corridor_vprbench").parent
    shared_data("nordland_640x360_f900-950")
    shared_data("nordland_64x32_timquelch")
    results = real_cases(data, tmp_path, segments=2, progress=False)
    wrong = [r for r in results if r.wrong]
    assert wrong and not any(r.false_arrival for r in wrong)
    assert all(r.frames_to_lost is not None and r.frames_to_lost <= 20 for r in wrong)
    assert all(r.arrival_frame is not None for r in results if not r.wrong)  # the controls arrive
