"""The review's findings, measured off the request path: a 6000-keyframe route takes seconds to
measure (a decode and two passes over every image), and the route view must open at once.

``FindingsWorker`` measures a route in a thread of its own, with its own read-only connection
to the map file (an SQLite connection must not cross threads), once per route revision, and
keeps what it found; the page asks for it (``GET /findings``) until it is there. Each
keyframe's measures depend on its image alone, so they are kept by the image's content: after a
drop, only the judging against the neighbours, which is cheap, is done again.

The keyframe panel does not wait for the route: ``keyframe_findings`` measures the keyframe and
its neighbours (a few images) on the spot, and judges it exactly as the route's findings would,
except that "almost the same as the one before" needs the whole route's median image change and
waits for it.
"""

from __future__ import annotations

import hashlib
import queue
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from guidenav.errors import GuideNavError, MapFileError
from guidenav.mapping.store import MapStore
from guidenav.review.findings import (
    KeyframeFindings,
    KeyframeMeasures,
    ReviewConfig,
    RouteFindings,
    judge,
    measure,
)

_MEASURES_KEPT = 20_000  # keyframes' measures kept by image (about 1 kB each)
_ROUTES_KEPT = 8  # route revisions whose findings are kept


@dataclass(frozen=True)
class Outcome:
    """What measuring a route revision gave: its findings, or why there are none."""

    findings: RouteFindings | None
    error: str = ""


class MeasureCache:
    """Keyframe measures by the SHA-1 of the stored JPEG, shared by the worker and the panel."""

    def __init__(self, config: ReviewConfig, capacity: int = _MEASURES_KEPT) -> None:
        self.config = config
        self.capacity = capacity
        self.measured = 0  # images decoded and measured so far (the tests count them)
        self._kept: OrderedDict[bytes, KeyframeMeasures] = OrderedDict()
        self._lock = threading.Lock()

    def of(self, jpeg: bytes, what: str) -> KeyframeMeasures:
        """The measures of one stored image; ``what`` names it in the error of one that does not decode."""
        key = hashlib.sha1(jpeg).digest()
        with self._lock:
            if key in self._kept:
                self._kept.move_to_end(key)
                return self._kept[key]
        bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR) if jpeg else None
        if bgr is None:
            raise GuideNavError(f"{what}: its image does not decode; `guidenav map check` says more")
        found = measure(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), self.config)
        with self._lock:
            self.measured += 1
            self._kept[key] = found
            while len(self._kept) > self.capacity:
                self._kept.popitem(last=False)
        return found


def measure_route(store: MapStore, route: str, cache: MeasureCache) -> tuple[str, RouteFindings]:
    """(the revision measured, its findings). The images are read one at a time (a 5 km route
    holds some 100 MB of them), and the revision before and after: where another writer changed
    the route in between, it is measured again (mostly from the cache)."""
    while True:
        revision = store.route_revision(route)
        outline = store.route_outline(route)
        try:
            measured = [
                cache.of(store.keyframe_jpeg(route, k.index), f"route {route!r} keyframe {k.index}")
                for k in outline
            ]
        except MapFileError:
            if store.route_revision(route) == revision:
                raise
            continue  # a keyframe went while it was read
        if store.route_revision(route) == revision:
            scores = [k.quality for k in outline]
            return revision, judge(measured, [k.index for k in outline], scores, cache.config)


def keyframe_findings(
    store: MapStore, route: str, index: int, scores: list[float], cache: MeasureCache, median: float
) -> KeyframeFindings:
    """Keyframe ``index``'s findings from itself and its neighbours; ``median``: the route's median
    image change (nan while it is not known). ``scores``: every keyframe's stored quality."""
    span = cache.config.neighbours
    lo, hi = max(0, index - span), min(len(scores), index + span + 1)
    measured = [
        cache.of(store.keyframe_jpeg(route, i), f"route {route!r} keyframe {i}") for i in range(lo, hi)
    ]
    stretch = judge(measured, list(range(lo, hi)), scores[lo:hi], cache.config, median)
    return stretch.keyframes[index - lo]


class FindingsWorker:
    """Measures routes in one background thread, a route revision at a time, and keeps the outcomes."""

    def __init__(self, path: Path, cache: MeasureCache) -> None:
        self.path = path
        self.cache = cache
        self._jobs: queue.Queue[tuple[str, str] | None] = queue.Queue()
        self._outcomes: OrderedDict[tuple[str, str], Outcome] = OrderedDict()
        self._asked: set[tuple[str, str]] = set()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="guidenav-review-findings", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Ends the thread after the route it measures, waiting for it a moment only: the thread
        writes nothing, so a server that stops need not wait for a long route to be measured."""
        self._jobs.put(None)
        self._thread.join(timeout=2)

    def outcome(self, route: str, revision: str) -> Outcome | None:
        """The route revision's findings, or None while they are measured (asking starts it)."""
        key = (route, revision)
        with self._lock:
            if key in self._outcomes:
                return self._outcomes[key]
            if key not in self._asked:
                self._asked.add(key)
                self._jobs.put(key)
        return None

    def _keep(self, key: tuple[str, str], outcome: Outcome) -> None:
        with self._lock:
            self._outcomes[key] = outcome
            while len(self._outcomes) > _ROUTES_KEPT:
                self._outcomes.popitem(last=False)

    def _run(self) -> None:
        try:
            store = MapStore(self.path, read_only=True)  # this thread's own connection
        except GuideNavError as exc:
            store, opened = None, str(exc)
        while (key := self._jobs.get()) is not None:
            route, revision = key
            try:
                if store is None:
                    raise GuideNavError(opened)
                measured, findings = measure_route(store, route, self.cache)
                self._keep((route, measured), Outcome(findings))
            except GuideNavError as exc:
                self._keep(key, Outcome(None, str(exc)))
            with self._lock:
                self._asked.discard(key)  # measured at another revision: asked again, if still wanted
        if store is not None:
            store.close()
