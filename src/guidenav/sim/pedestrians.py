"""Pedestrians walking along the route's sidewalks, in both directions.

They walk at about arm's length on the robot's building side of the taught path, so they
occlude the view (the hard part for place recognition). They do not step aside: a robot that
drifts towards them touches them, and the closed loop counts that as a collision intervention
(kind ``pedestrian``), checked every tick against the robot's footprint (``contact``), just as
it counts touching a static obstacle.
"""

from __future__ import annotations

import numpy as np

from guidenav.sim.paths import Polyline

PEDESTRIAN_RADIUS_M = 0.25  # a walker's footprint: the rendered body (0.22 m capsule) plus swinging arms


class Crowd:
    def __init__(
        self,
        route: Polyline,
        count: int,
        seed: int,
        side_offset_m: float = -1.0,
        radius_m: float = PEDESTRIAN_RADIUS_M,
    ) -> None:
        rng = np.random.default_rng(seed)
        self.route = route
        self.radius_m = radius_m
        self.start_s = rng.uniform(0.0, route.length_m, count)
        self.speed = rng.uniform(1.0, 1.5, count) * rng.choice([-1.0, 1.0], count)
        self.offset = side_offset_m + rng.uniform(-0.15, 0.15, count)

    def positions(self, t: float) -> np.ndarray:
        """(P, 2) positions at time ``t``; each walker wraps around at the ends of the route."""
        length = self.route.length_m
        out = np.empty((len(self.start_s), 2))
        for k, (s0, v, off) in enumerate(zip(self.start_s, self.speed, self.offset, strict=True)):
            s = (s0 + v * t) % length
            h = self.route.heading_at(s)
            out[k] = self.route.point_at(s) + off * np.array([-np.sin(h), np.cos(h)])
        return out

    def contact(self, positions: np.ndarray, x: float, y: float, radius_m: float) -> int | None:
        """Index of the first walker (at ``positions``, from ``positions(t)``) whose footprint
        overlaps a disc of ``radius_m`` at (x, y), or None."""
        if len(positions) == 0:
            return None
        d = np.hypot(positions[:, 0] - x, positions[:, 1] - y)
        hit = np.flatnonzero(d < radius_m + self.radius_m)
        return int(hit[0]) if hit.size else None
