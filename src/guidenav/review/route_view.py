"""What the review page draws: the file's routes, one route top-down, one keyframe in detail.

Built from ``MapStore`` reads only, and a route's view from its rows alone: a 5 km route
holds some 6000 keyframes, whose images are served one by one from the file and measured
apart (review.measuring). Where the dots go on screen is the page script's work: it draws a
part of a long route at a time, fitted to the drawing, under an overview of the whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from guidenav.mapping.statistics import RouteInfo
from guidenav.mapping.store import MapStore
from guidenav.review.findings import RouteFindings

VIEW_WIDTH, VIEW_HEIGHT = 880, 520  # the drawing's own units; the page scales it to its column


@dataclass(frozen=True)
class RouteRow:
    """One line of the route list."""

    info: RouteInfo

    @property
    def state(self) -> str:
        return "complete" if self.info.complete else self.info.teach_state


@dataclass(frozen=True)
class KeyframeDot:
    index: int
    x: float | None  # the teach odometry seen from above, in metres (None without odometry)
    y: float | None  # northwards, in metres
    distance_m: float
    score: float  # the quality score stored at teach time, in [0, 1]
    landmarks: tuple[dict[str, Any], ...]
    stored_bytes: int


@dataclass(frozen=True)
class RouteView:
    info: RouteInfo
    revision: str
    layout: str  # "odometry" (top-down) or "order" (no odometry: teach order, row by row)
    dots: tuple[KeyframeDot, ...]

    def drawing(self) -> dict[str, Any]:
        """What the page's script draws, as one compact JSON object: column per figure, and the few
        landmarks by keyframe. A 5 km route (6000 keyframes) stays some 150 kB, where an element
        per keyframe in the HTML would be megabytes (the script draws a part at a time). The
        flags come later, from ``GET /findings`` (``findings_json``)."""
        odometry = self.layout == "odometry"
        return {
            "layout": self.layout,
            "x": [round(d.x, 2) for d in self.dots] if odometry else [],
            "y": [round(d.y, 2) for d in self.dots] if odometry else [],
            "distance": [round(d.distance_m, 2) for d in self.dots] if odometry else [],
            "score": [round(d.score, 2) for d in self.dots],
            "bytes": [d.stored_bytes for d in self.dots],
            "flags": {},
            "landmarks": {
                d.index: ", ".join(m.get("type", "?") for m in d.landmarks) for d in self.dots if d.landmarks
            },
        }


def findings_json(findings: RouteFindings) -> dict[str, Any]:
    """``GET /findings`` once the route is measured: the keyframes worth a look, in route order,
    each with its flags and the sentences behind them, and the flags by keyframe for the drawing."""
    return {
        "ready": True,
        "suggestions": [
            {"index": k.index, "flags": list(k.flags), "reasons": list(k.reasons)}
            for k in findings.suggestions
        ],
        "flags": {k.index: ", ".join(k.flags) for k in findings.suggestions},
    }


def route_rows(store: MapStore) -> list[RouteRow]:
    return [RouteRow(store.route_info(name)) for name in store.route_names()]


def route_view(store: MapStore, route: str, revision: str) -> RouteView:
    """The route ``route`` (at ``revision``, as the caller read it) from its rows alone: no image is
    decoded, so a route of any length opens at once (the findings are measured apart)."""
    info = store.route_info(route)
    outline = store.route_outline(route)
    odometry = bool(outline) and all(k.odometry is not None for k in outline)
    dots = tuple(
        KeyframeDot(
            index=k.index,
            x=k.odometry.x if odometry else None,
            y=k.odometry.y if odometry else None,
            distance_m=k.distance_m,
            score=k.quality,
            landmarks=k.landmarks,
            stored_bytes=k.stored_bytes,
        )
        for k in outline
    )
    return RouteView(info, revision, "odometry" if odometry else "order", dots)
