"""Turns proposed at teach time from the route's own motion, as ``turn`` landmarks.

Orientation and mobility practice travels in straight lines with turns made on purpose, and a
traveller needs to hear of a turn before it comes; the trainer should not have to mark each one
by hand. A turn is where the heading changes by more than ``min_turn_deg`` within ``window_m``
of travel (a street corner turns 90 degrees within a few metres; a curving path or the drift of
odometry does not). The heading comes from the keyframes' refined path poses where the route
has them (teach-time structure), else from the teach odometry; a route without either gets no
proposals. Each turn is marked once, on the keyframe where the heading changes fastest, with its
direction, so that the trainer can review, move or remove it (``map review``, ``map annotate``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from guidenav.config import check_ranges, setting
from guidenav.types import Keyframe, Odometry

PROPOSED_NOTE = "proposed from the teach motion"


@dataclass(frozen=True)
class TurnConfig:
    propose: bool = True
    min_turn_deg: float = setting(60.0, gt=0, le=180)  # heading change that makes a turn ...
    window_m: float = setting(4.0, gt=0)  # ... within this much travel

    def __post_init__(self) -> None:
        check_ranges(self, "teach.turns")


@dataclass(frozen=True)
class ProposedTurn:
    index: int  # the keyframe it is marked on
    direction: str  # left | right (the robot's yaw grows to the left)
    angle_deg: float  # heading change over the window, signed (left positive)

    @property
    def note(self) -> str:
        return f"{self.direction}, {abs(self.angle_deg):.0f} deg, {PROPOSED_NOTE}"


def route_headings(poses: Sequence[Odometry | None]) -> tuple[np.ndarray, np.ndarray] | None:
    """(distance along the route, heading) per keyframe pose, in metres and radians (unwrapped);
    None when some keyframe has no pose."""
    if len(poses) < 2 or any(p is None for p in poses):
        return None
    xy = np.array([[p.x, p.y] for p in poses], np.float64)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    headings = np.unwrap(np.array([p.yaw for p in poses], np.float64))
    return along, headings


def propose_turns(along_m: np.ndarray, headings: np.ndarray, config: TurnConfig) -> list[ProposedTurn]:
    """The turns of a route given its headings by distance (see the module docstring)."""
    if len(along_m) < 2 or not np.all(np.isfinite(along_m)) or not np.all(np.isfinite(headings)):
        return []
    half = 0.5 * config.window_m
    change = np.interp(along_m + half, along_m, headings) - np.interp(along_m - half, along_m, headings)
    turning = np.abs(change) >= math.radians(config.min_turn_deg)
    turns = []
    start = None
    for i, inside in enumerate([*turning, False]):  # a False past the end closes the last run
        if inside and start is None:
            start = i
        elif not inside and start is not None:
            run = np.arange(start, i)
            peak = int(run[np.argmax(np.abs(change[run]))])
            angle = math.degrees(float(change[peak]))
            turns.append(ProposedTurn(peak, "left" if angle > 0 else "right", angle))
            start = None
    return turns


def proposed_turns(keyframes: Sequence[Keyframe], config: TurnConfig) -> list[ProposedTurn]:
    """The turns to mark on a taught route, from its refined path poses, else its odometry; none
    when proposing is off or the route has no poses."""
    if not config.propose:
        return []
    found = route_headings([k.path_pose for k in keyframes])
    found = found or route_headings([k.odometry for k in keyframes])
    return [] if found is None else propose_turns(*found, config)


__all__ = ["PROPOSED_NOTE", "ProposedTurn", "TurnConfig", "propose_turns", "proposed_turns", "route_headings"]
