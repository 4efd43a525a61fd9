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


def _tracking_at_start(floor: float) -> Localizer:
    loc = Localizer(_corridor(), LocalizerConfig(route_position_floor=floor), distances_m=np.arange(40) * 0.5)
    for _ in range(9):
        loc.update(_corridor()[0], 0.0)
    assert loc.state is LocalizerState.TRACKING
    return loc


def test_a_far_route_position_cannot_pin_the_belief():
    # Every view says keyframe 0; a wrong track says 3 m on (keyframe 6). The floor keeps the views' word.
    wrong = RoutePosition(3.0, 0.2)
    belief = _tracking_at_start(0.05).update(_corridor()[0], 0.0, wrong)
    assert belief.node == 0 and belief.probabilities[4:9].sum() < 0.1
    unfloored = _tracking_at_start(0.0).update(_corridor()[0], 0.0, wrong)
    assert abs(unfloored.node - 6) <= 1  # without the floor the track alone decides: what the floor is for


def _two_updates(loc: Localizer, frame: np.ndarray, position: RoutePosition | None) -> np.ndarray:
    loc.update(frame, 0.0 if loc.metric_positions else None)
    return loc.update(frame, 0.0 if loc.metric_positions else None, position).probabilities


def test_route_position_is_ignored_without_odometry_or_while_localizing():
    route, far = _corridor(), RoutePosition(15.0, 0.1)
    assert np.array_equal(_two_updates(Localizer(route), route[0], far),
                          _two_updates(Localizer(route), route[0], None))
    metric = Localizer(route, distances_m=np.arange(40) * 0.5)
    with_position = _two_updates(metric, route[0], far)
    assert metric.state is LocalizerState.LOCALIZING
    assert np.array_equal(with_position, _two_updates(Localizer(route, distances_m=np.arange(40) * 0.5),
                                                      route[0], None))
