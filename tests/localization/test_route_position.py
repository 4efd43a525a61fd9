"""A metric route position from the tracked pose holds the belief where the robot is, but never pins it."""

from __future__ import annotations

import numpy as np

from guidenav.localization.localizer import Localizer, LocalizerConfig
from guidenav.types import LocalizerState, RoutePosition


def _corridor(n: int = 40, dim: int = 32) -> np.ndarray:
    """Keyframes that all look nearly alike: the place recogniser alone cannot tell them apart."""
    rng = np.random.default_rng(3)
    base = rng.normal(size=dim)
    d = base + 0.05 * rng.normal(size=(n, dim))
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


def test_route_position_pulls_the_belief_to_the_metric_position():
    route = _corridor()
    distances = np.arange(40) * 0.5
    look_alike = route[20]  # every live frame looks most like keyframe 20
    loc = Localizer(route, distances_m=distances)
    belief = loc.update(route[0], 0.0)
    for _ in range(8):
        belief = loc.update(route[0], 0.0)
    assert loc.state is LocalizerState.TRACKING
    held = Localizer(route, distances_m=distances)
    held.update(route[0], 0.0)
    for _ in range(8):
        held.update(route[0], 0.0)
    for k in range(1, 6):
        belief = loc.update(look_alike, 0.5)
        kept = held.update(look_alike, 0.5, RoutePosition(0.5 * k, 0.2))
    assert abs(kept.node - 5) <= 1  # 2.5 m along: where odometry and the track say
    assert belief.node > kept.node  # without it the look-alike drags the belief ahead


def test_a_far_route_position_cannot_zero_the_belief():
    route = _corridor()
    loc = Localizer(route, LocalizerConfig(route_position_floor=0.05), distances_m=np.arange(40) * 0.5)
    for _ in range(8):
        loc.update(route[0], 0.0)
    belief = loc.update(route[0], 0.0, RoutePosition(15.0, 0.1))
    assert np.all(np.isfinite(belief.probabilities)) and belief.probabilities.sum() > 0.99


def test_route_position_is_ignored_without_odometry_or_while_localizing():
    route = _corridor()
    plain = Localizer(route).update(route[0], None, RoutePosition(15.0, 0.1))
    assert plain.node == Localizer(route).update(route[0], None).node
