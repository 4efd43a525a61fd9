"""Spoken distance cues for the route's landmarks: "Turn left in 8 metres", "Curb in 3 metres".

A traveller with a guide dog feels a turn coming; with a robot, the turn must be said early
enough to prepare for it, and said again when it is near. Each landmark of the taught route
(a ``turn`` that teach proposed, a ``curb`` or ``crossing`` the trainer marked) is announced
when the robot, tracking on the taught path, comes within each of ``distances_m`` of it: once
per distance, with the distance left rounded to a metre. A robot that starts (or relocalizes)
nearer than the farthest distance says only the nearest cue it is within, so two cues for one
landmark never come in one tick, and a landmark reached or passed is not announced. Cues need
the route-frame position, so a route without a metric path gets none (its ``turn_ahead``
events come from the taught headings, as before).

The events (``cue:KIND:DIRECTION:METRES``) go to the announcer and, with ``--dds-traveller``,
onto ``/guidenav/events``, where a phone app or a haptic handle can render them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from guidenav.config import check_ranges, setting
from guidenav.localization.taught_path import TaughtPath
from guidenav.types import Keyframe

DIRECTIONS = ("left", "right")


@dataclass(frozen=True)
class CueConfig:
    # each landmark is announced when it is this far ahead, and again at each nearer distance
    distances_m: tuple[float, ...] = setting((8.0, 3.0), gt=0)
    passed_m: float = setting(1.0, ge=0)  # a landmark this far behind is passed: no more cues

    def __post_init__(self) -> None:
        check_ranges(self, "cues")


@dataclass(frozen=True)
class RouteLandmark:
    along_m: float  # along the taught path, from its first keyframe
    kind: str  # turn | curb | crossing | door | destination
    direction: str = ""  # left | right for a turn whose note says which way


def route_landmarks(keyframes: Sequence[Keyframe], path: TaughtPath) -> list[RouteLandmark]:
    """The landmarks stored on the keyframes, placed along the path, in route order."""
    found = []
    for keyframe in keyframes:
        for mark in keyframe.annotations.get("landmarks", []):
            first = str(mark.get("note", "")).split(",")[0].strip().lower()
            direction = first if first in DIRECTIONS else ""
            found.append(RouteLandmark(float(path.along_m[keyframe.index]), str(mark["type"]), direction))
    return sorted(found, key=lambda landmark: landmark.along_m)


def cue_event(landmark: RouteLandmark, metres: int) -> str:
    return f"cue:{landmark.kind}:{landmark.direction}:{metres}"


def cue_text(event: str) -> str | None:
    """The words of a cue event ("Turn left in 8 metres."); None for any other event."""
    parts = event.split(":")
    if len(parts) != 4 or parts[0] != "cue" or not parts[3].isdigit():
        return None
    _, kind, direction, metres = parts
    what = f"{kind} {direction}".strip().capitalize()
    unit = "metre" if metres == "1" else "metres"
    return f"{what} in {metres} {unit}."


class LandmarkCues:
    """Which cues are due as the robot moves along the path (see the module docstring)."""

    def __init__(self, landmarks: Sequence[RouteLandmark], config: CueConfig | None = None) -> None:
        self.landmarks = list(landmarks)
        self.config = config or CueConfig()
        self._distances = sorted(self.config.distances_m, reverse=True)
        self._said: set[tuple[int, float]] = set()

    @property
    def has_turns(self) -> bool:
        return any(landmark.kind == "turn" for landmark in self.landmarks)

    def update(self, along_m: float | None) -> tuple[str, ...]:
        """The cues due at ``along_m`` (None: not tracking on the path, nothing is said)."""
        if along_m is None:
            return ()
        events = []
        for i, landmark in enumerate(self.landmarks):
            ahead = landmark.along_m - along_m
            if ahead < -self.config.passed_m:
                continue
            due = [d for d in self._distances if ahead <= d and (i, d) not in self._said]
            if not due:
                continue
            self._said.update((i, d) for d in due)
            if ahead > 0:  # one cue for every distance crossed at once; none at or past it
                events.append(cue_event(landmark, max(1, round(ahead))))
        return tuple(events)


__all__ = ["CueConfig", "LandmarkCues", "RouteLandmark", "cue_event", "cue_text", "route_landmarks"]
