"""Matching a frame to a keyframe's 3D-point features gives the full mutual match restricted to them."""

import numpy as np
import pytest

from guidenav.perception.features.base import LocalFeatures
from guidenav.perception.features.mnn import MnnConfig, MnnMatcher, match_to_subset, mutual_best


def _unit(rng, n):
    x = rng.normal(size=(n, 64)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _features(descriptors):
    n = len(descriptors)
    return LocalFeatures(np.zeros((n, 2), np.float32), descriptors, np.ones(n, np.float32), (320, 240))


@pytest.mark.parametrize("floor", [0.0, MnnConfig().min_similarity, 0.995])
def test_subset_match_equals_the_full_mutual_match_on_the_subset(floor):
    rng = np.random.default_rng(0)
    keyframe = _unit(rng, 1024)
    live = np.concatenate([keyframe[:500] + 0.05 * _unit(rng, 500), _unit(rng, 524)])
    live /= np.linalg.norm(live, axis=1, keepdims=True)
    subset = np.sort(rng.choice(1024, 100, replace=False))
    full = MnnMatcher(MnnConfig(min_similarity=floor)).match(_features(live), _features(keyframe))
    expected = {(int(a), int(b)) for a, b in zip(full.index0, full.index1, strict=True) if b in set(subset)}
    live_index, position = match_to_subset(live, keyframe, subset, floor)
    assert {(int(a), int(subset[p])) for a, p in zip(live_index, position, strict=True)} == expected
    assert len(expected) > 20 or floor > 0.99  # the scene has true partners in the subset
    empty = match_to_subset(live, keyframe, np.zeros(0, np.int64), 0.8)
    assert len(empty[0]) == 0


def test_mutual_best_is_the_mutual_check_of_two_argmaxes():
    """One maximum across rows gives the same mutual pairs as an argmax down every column."""
    rng = np.random.default_rng(3)
    for rows, columns in ((300, 500), (500, 300), (1, 7), (7, 1)):
        sim = rng.normal(size=(rows, columns)).astype(np.float32)
        best01, mutual = mutual_best(sim)
        assert np.array_equal(best01, np.argmax(sim, axis=1))
        assert np.array_equal(mutual, np.argmax(sim, axis=0)[best01] == np.arange(rows))
        assert mutual.sum() > 0


def test_mutual_best_gives_a_tied_column_to_its_first_row():
    sim = np.array([[0.2, 0.9], [0.1, 0.9], [0.8, 0.3]], np.float32)
    best01, mutual = mutual_best(sim)
    assert best01.tolist() == [1, 1, 0]
    assert mutual.tolist() == [True, False, True]
