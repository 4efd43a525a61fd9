"""What the review page draws: the file's routes, one route top-down, one keyframe in detail.

Built from ``MapStore`` reads only. A route's view keeps no images (a 1 km route holds
about a thousand): the findings are measured once per route revision, and images are served
one by one from the file. Where the dots go on screen is the page script's work: it draws a
part of a long route at a time, fitted to the drawing, under an overview of the whole.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from guidenav.mapping.statistics import RouteInfo
from guidenav.mapping.store import MapStore
from guidenav.review.findings import KeyframeFindings, ReviewConfig, review_route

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
    landmarks: tuple[dict[str, Any], ...]
    stored_bytes: int
    findings: KeyframeFindings


@dataclass(frozen=True)
class RouteView:
    info: RouteInfo
    revision: str
    layout: str  # "odometry" (top-down) or "order" (no odometry: teach order, row by row)
    dots: tuple[KeyframeDot, ...]

    @property
    def suggestions(self) -> list[KeyframeDot]:
        return [d for d in self.dots if d.findings.flagged]

    def drawing(self) -> dict[str, Any]:
        """What the page's script draws, as one compact JSON object: column per figure, and the few
        flags and landmarks by keyframe. A 5 km route (6000 keyframes) stays some 150 kB, where an
        element per keyframe in the HTML would be megabytes (the script draws a part at a time)."""
        odometry = self.layout == "odometry"
        return {
            "layout": self.layout,
            "x": [round(d.x, 2) for d in self.dots] if odometry else [],
            "y": [round(d.y, 2) for d in self.dots] if odometry else [],
            "distance": [round(d.distance_m, 2) for d in self.dots] if odometry else [],
            "score": [round(d.findings.score, 2) for d in self.dots],
            "bytes": [d.stored_bytes for d in self.dots],
            "flags": {d.index: ", ".join(d.findings.flags) for d in self.dots if d.findings.flagged},
            "landmarks": {
                d.index: ", ".join(m.get("type", "?") for m in d.landmarks) for d in self.dots if d.landmarks
            },
        }


def route_rows(store: MapStore) -> list[RouteRow]:
    return [RouteRow(store.route_info(name)) for name in store.route_names()]


def route_view(store: MapStore, route: str, revision: str, config: ReviewConfig | None = None) -> RouteView:
    """Load ``route`` (at ``revision``, as the caller read it) once and measure it; the result holds
    figures and positions, no images."""
    info = store.route_info(route)
    topo = store.load_route(route)
    findings = review_route(topo, config)
    odometry = topo.has_odometry  # once: it looks at every keyframe
    dots = tuple(
        KeyframeDot(
            index=kf.index,
            x=kf.odometry.x if odometry else None,
            y=kf.odometry.y if odometry else None,
            distance_m=float(kf.distance_m),
            landmarks=tuple(kf.annotations.get("landmarks", [])),
            stored_bytes=size,
            findings=found,
        )
        for kf, size, found in zip(
            topo.keyframes, store.keyframe_bytes(route), findings.keyframes, strict=True
        )
    )
    return RouteView(info, revision, "odometry" if odometry else "order", dots)
