"""Image-shift heading: the votes on hand-made displacements, and the estimator on real images."""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidenav.config import Choice
from guidenav.errors import GuideNavError
from guidenav.eval.pose_datasets import load_grief, read_rgb
from guidenav.perception.features import create_extractor
from guidenav.perception.heading import (
    HeadingConfig,
    HeadingEstimator,
    vote_histogram,
    vote_median,
    vote_shift2d,
    yaw_from_shift,
)


def _displacements(shift=37.0, dy=6.0, inliers=60, outliers=140, seed=0):
    rng = np.random.default_rng(seed)
    good = np.column_stack([rng.normal(shift, 1.5, inliers), rng.normal(dy, 1.5, inliers)])
    bad = rng.uniform(-400, 400, (outliers, 2))
    # a decoy that agrees in dx only: a 1-D histogram counts it, the 2-D consensus does not
    decoy = np.column_stack([rng.normal(-110, 1.5, 70), rng.uniform(-200, 200, 70)])
    return np.vstack([good, bad, decoy])


def test_shift2d_finds_the_common_shift_despite_a_dx_only_decoy():
    d = _displacements()
    shift, inliers = vote_shift2d(d, 10.0, 20.0)
    assert shift == pytest.approx(37.0, abs=1.0)
    assert 55 <= inliers.sum() <= 70
    hist, _ = vote_histogram(d[:, 0], 20.0)
    assert abs(hist + 110) < 20  # the histogram vote falls for the decoy
    assert abs(vote_median(d[:, 0])[0] - 37.0) > 10


def test_votes_on_nothing_do_not_crash():
    empty = np.zeros((0, 2))
    assert vote_shift2d(empty, 10, 20)[0] == 0.0
    assert vote_histogram(empty[:, 0], 20)[0] == 0.0


def test_estimator_flags_too_few_matches_and_unknown_votes():
    est = HeadingEstimator(HeadingConfig(extractor=Choice("orb")))
    out = est.shift_from_points(np.zeros((3, 2)), np.ones((3, 2)), 320)
    assert not out.valid and out.reason
    with pytest.raises(GuideNavError):
        HeadingEstimator(HeadingConfig(vote="mode", extractor=Choice("orb")))


def test_yaw_sign_content_right_means_keyframe_clockwise():
    assert yaw_from_shift(50.0, 500.0) == pytest.approx(-math.atan(0.1))
    assert yaw_from_shift(-50.0, 500.0) > 0


def test_grief_pairs_within_tolerance(shared_data):
    """Three sessions of place 1 (6 ordered pairs) against the hand-registered ground truth."""
    place = load_grief(shared_data("grief_stromovka"))[0]
    est = HeadingEstimator(HeadingConfig(extractor=Choice("xfeat", {"max_keypoints": 2048})))
    sessions = [0, 3, 6]
    features = {s: est.extractor.extract(read_rgb(place.image_paths[s])) for s in sessions}
    for a in sessions:
        for b in sessions:
            if a != b:
                out = est.shift_from_features(features[a], features[b])
                assert out.valid
                assert abs(out.shift_px - place.shift_px[a, b]) <= 35.0, (a, b, out, place.shift_px[a, b])


def test_shift_of_an_image_against_its_rolled_copy(shared_data):
    place = load_grief(shared_data("grief_stromovka"))[1]
    image = read_rgb(place.image_paths[0])
    config = HeadingConfig(extractor=Choice("xfeat", {"max_keypoints": 1024}))
    est = HeadingEstimator(config, create_extractor("orb"))
    out = est.shift(image, np.roll(image, 40, axis=1))
    assert out.valid and out.shift_px == pytest.approx(40.0, abs=2.0)


def _all_pairs_vote(d, window_x, window_y, max_hypotheses):
    """The vote by comparing every hypothesis with every displacement (the reference)."""
    step = max(1, int(np.ceil(len(d) / max_hypotheses)))
    h = d[::step]
    close = (np.abs(h[:, None, 0] - d[None, :, 0]) <= window_x) & (
        np.abs(h[:, None, 1] - d[None, :, 1]) <= window_y
    )
    best = close[int(np.argmax(close.sum(axis=1)))]
    centre = np.median(d[best], axis=0)
    inliers = (np.abs(d[:, 0] - centre[0]) <= window_x) & (np.abs(d[:, 1] - centre[1]) <= window_y)
    return float(np.median(d[inliers, 0])), inliers


@pytest.mark.parametrize("seed", range(6))
def test_shift2d_band_equals_the_all_pairs_vote(seed):
    rng = np.random.default_rng(seed)
    d = _displacements(seed=seed)
    d[rng.random(len(d)) < 0.1, 0] = 37.0  # exact repeats of one dx, at a window's edge for some
    rng.shuffle(d)
    for hypotheses in (2048, 50):
        shift, inliers = vote_shift2d(d, 10.0, 20.0, hypotheses)
        ref_shift, ref_inliers = _all_pairs_vote(d, 10.0, 20.0, hypotheses)
        assert shift == ref_shift
        assert np.array_equal(inliers, ref_inliers)
