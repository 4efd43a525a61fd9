"""Landmarks the trainer marks while teaching: a key in the terminal, or a word on a DDS topic.

Teaching a route for a blind traveller is walking it with someone who knows where the curbs,
the crossings and the doors are. The trainer stands the robot where it must stop (its front at
the curb edge) and presses a key (``MARK_KEYS``), or a handheld app publishes the landmark's
name. A key pressed while the robot still walks comes a reaction time late, so the mark is
placed where the robot was that long before the press (``backdated``); standing still, that is
where it stands. Marks are rarely on a keyframe, so each one is placed on
the keyframe nearest it and carries ``at_m``, the teach-odometry distance from that keyframe to
where the robot stood (without odometry: the nearest keyframe by frame number, ``at_m`` 0).
Repeat stops the robot's centre on that place (``traveller.stops``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import IO, Protocol

import numpy as np

from guidenav.mapping.map_schema import LANDMARKS
from guidenav.terminal import KeyPresses

MARK_KEYS = {"1": "curb", "2": "crossing", "3": "door", "4": "destination", "5": "turn"}
MARK_KEY_HELP = "marking keys: 1 curb, 2 crossing, 3 door, 4 destination, 5 turn (where the robot stands now)"


class MarkSource(Protocol):
    def poll(self) -> list[str]:
        """Landmark kinds (``LANDMARKS``) marked since the last poll; returns at once."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class TeachMark:
    kind: str
    frame_index: int  # the source frame it is placed at (``reaction_s`` before the key press)
    distance_m: float  # teach odometry distance at that moment (0 without odometry)


class RecentFrames:
    """The last few seconds of the teach's frames (stamp, source index, odometry distance), so
    that a mark can be placed where the robot was a reaction time before the key press."""

    def __init__(self, keep_s: float) -> None:
        self.keep_s = keep_s
        self.frames: deque[tuple[float, int, float]] = deque()

    def add(self, stamp_s: float, index: int, distance_m: float) -> None:
        self.frames.append((stamp_s, index, distance_m))
        while self.frames[0][0] < stamp_s - self.keep_s:
            self.frames.popleft()

    def mark(self, kind: str, pressed_s: float, reaction_s: float) -> TeachMark:
        stamps, indices, distances = (np.array(column) for column in zip(*self.frames, strict=True))
        at_s = pressed_s - reaction_s
        nearest = int(np.argmin(np.abs(stamps - at_s)))
        return TeachMark(kind, int(indices[nearest]), backdated(stamps, distances, pressed_s, reaction_s))


def backdated(stamps_s: np.ndarray, distances_m: np.ndarray, pressed_s: float, reaction_s: float) -> float:
    """The distance the robot had driven ``reaction_s`` before a key press at ``pressed_s``
    (clamped to the first stamp given). A trainer watching a walking robot presses a mark key
    late, and a late curb mark is the dangerous side: repeat would stop the robot past the edge.
    Standing still, the distance did not change, so a stopped robot's mark is where it stands."""
    return float(np.interp(pressed_s - reaction_s, stamps_s, distances_m))


@dataclass(frozen=True)
class PlacedMark:
    keyframe: int  # index of the keyframe it is stored on
    kind: str
    at_m: float  # along the path from that keyframe


class KeyboardMarks(KeyPresses[str]):
    """The trainer's marking keys (``MARK_KEYS``) from the terminal; inactive without a TTY."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        super().__init__(MARK_KEYS, stream)


def place_marks(
    marks: Sequence[TeachMark],
    keyframes: Sequence[tuple[int, int, float]],
    has_odometry: bool,
    max_offset_m: float,
) -> list[PlacedMark]:
    """Each mark on its nearest keyframe (``keyframes``: index, source frame, distance), with the
    distance from it; a mark further than ``max_offset_m`` from every keyframe is kept on the
    nearest at that distance, the most a landmark entry may hold."""
    placed = []
    for mark in marks:
        if mark.kind not in LANDMARKS or not keyframes:
            continue
        if has_odometry:
            index, _, distance = min(keyframes, key=lambda k: abs(k[2] - mark.distance_m))
            at_m = max(-max_offset_m, min(max_offset_m, mark.distance_m - distance))
        else:
            index, _, _ = min(keyframes, key=lambda k: abs(k[1] - mark.frame_index))
            at_m = 0.0
        placed.append(PlacedMark(index, mark.kind, round(at_m, 3)))
    return placed


__all__ = [
    "MARK_KEYS",
    "MARK_KEY_HELP",
    "KeyboardMarks",
    "MarkSource",
    "PlacedMark",
    "RecentFrames",
    "TeachMark",
    "backdated",
    "place_marks",
]
