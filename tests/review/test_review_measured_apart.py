"""A route of any length opens at once: the route view is read from the rows alone, and the
findings, which decode every image, are measured apart and asked for (``GET /findings``).

The app runs in this process (uvicorn in a thread), so the tests can count the image decodes.
"""

from __future__ import annotations

import contextlib
import json
import math
import socket
import sqlite3
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import uvicorn
from review_maps import street_panorama
from review_server import get, page_state, post, ready_findings

from guidenav.mapping.map_blobs import KeyframeImageConfig
from guidenav.mapping.store import MapStore
from guidenav.registry import config_hash
from guidenav.review.app import create_app
from guidenav.review.findings import ReviewConfig, review_route
from guidenav.review.measuring import MeasureCache, keyframe_findings
from guidenav.types import Keyframe, Pose2D

ROUTE = "street"
BLURRED, DARK = 6, 12
FRAMES = 20


def _street_map(path: Path) -> Path:
    """20 views along a street, taught through MapStore: one blurred by a jolt, one darkened."""
    pano = street_panorama()
    with MapStore(path, create=True) as store:
        fingerprint = config_hash("thumbnail", {"width": 4})
        store.begin_route(
            ROUTE,
            source="test",
            descriptor_name="thumbnail",
            descriptor_config={"width": 4},
            fingerprint=fingerprint,
            descriptor_dim=4,
            selector_name="distance",
            selector_config={},
            intrinsics=None,
        )
        for i in range(FRAMES):
            image = pano[:, 18 * i : 18 * i + 160].copy()
            if i == BLURRED:
                image = cv2.filter2D(image, -1, np.full((1, 9), 1 / 9, np.float32))
            if i == DARK:
                image = (image * 0.35).astype(np.uint8)
            descriptor = np.full(4, 0.5, np.float32)
            keyframe = Keyframe(
                i, image, descriptor, 0.2 * i, 0.8 * i, 0.9, Pose2D(0.8 * i, 0, 0), source_index=i
            )
            store.add_keyframe(ROUTE, keyframe, KeyframeImageConfig())
        store.finish_route(ROUTE)
    return path


@contextlib.contextmanager
def _served(path: Path):
    """The review app on a free loopback port, in this process; yields its base URL."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(create_app(path), log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        while not server.started:
            time.sleep(0.02)
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=20)
        sock.close()


@pytest.fixture
def decodes(monkeypatch):
    """The number of images decoded so far, every decoder call of OpenCV counted."""
    counted = {"n": 0}
    decode = cv2.imdecode

    def counting(*args, **kwargs):
        counted["n"] += 1
        return decode(*args, **kwargs)

    monkeypatch.setattr(cv2, "imdecode", counting)
    return counted


def _synchronous(path: Path) -> list[tuple[int, list[str], list[str]]]:
    """The suggestions as the route view made them before it measured apart: all at once."""
    with MapStore(path, read_only=True) as store:
        found = review_route(store.load_route(ROUTE))
    return [(k.index, list(k.flags), list(k.reasons)) for k in found.suggestions]


def _suggestions(found: dict) -> list[tuple[int, list[str], list[str]]]:
    return [(s["index"], s["flags"], s["reasons"]) for s in found["suggestions"]]


def test_the_route_view_decodes_no_image_and_the_findings_come_apart(tmp_path, decodes):
    path = _street_map(tmp_path / "street.gnav")
    expected = _synchronous(path)
    assert [index for index, *_ in expected] == [BLURRED, DARK]
    with _served(path) as base:
        decodes["n"] = 0
        status, html = get(f"{base}/route?name={ROUTE}")
        assert status == 200 and b"Looking for keyframes worth a look" in html
        assert decodes["n"] == 0  # neither the route's images nor the panel's
        found = ready_findings(base, ROUTE)
        assert found["ready"] and _suggestions(found) == expected
        assert found["flags"] == {str(BLURRED): "blurred", str(DARK): "too dark"}
        assert decodes["n"] == FRAMES  # each image once

        token, revision = page_state(base, ROUTE)
        status, done = post(base, "drop", {"route": ROUTE, "indices": [3], "revision": revision}, token)
        assert status == 200, done
        decodes["n"] = 0
        found = ready_findings(base, ROUTE)
        assert decodes["n"] == 0  # every image was measured before: only the judging is redone
        assert _suggestions(found) == _synchronous(path)
        assert [index for index, *_ in _suggestions(found)] == [BLURRED - 1, DARK - 1]
        status, body = get(f"{base}/findings?name={ROUTE}&revision={revision}")
        assert status == 409 and b"reload" in body  # the page before the drop is told to reload


def test_the_panel_is_judged_from_its_neighbours_as_the_route_would_judge_it(tmp_path):
    path = _street_map(tmp_path / "street.gnav")
    config = ReviewConfig()
    with MapStore(path, read_only=True) as store:
        whole = review_route(store.load_route(ROUTE), config)
        scores = [0.9] * FRAMES
        cache = MeasureCache(config)
        for index in (0, 3, BLURRED, DARK, FRAMES - 1):
            alone = keyframe_findings(store, ROUTE, index, scores, cache, whole.median_change)
            assert repr(alone) == repr(whole.keyframes[index])  # repr: nan equals nan
        fresh = MeasureCache(config)
        early = keyframe_findings(store, ROUTE, BLURRED, scores, fresh, math.nan)
    assert early.flags == ("blurred",) and math.isnan(early.change_ratio)
    assert fresh.measured == 2 * config.neighbours + 1  # itself and its neighbours, not the route


def test_a_route_whose_image_does_not_decode_says_so(tmp_path):
    path = _street_map(tmp_path / "street.gnav")
    with sqlite3.connect(path) as db:  # damage made outside GuideNav, as a disk would
        db.execute("UPDATE keyframes SET jpeg=?, jpeg_crc=NULL WHERE idx=4", (b"not a jpeg",))
    with _served(path) as base:
        status, html = get(f"{base}/route?name={ROUTE}")
        assert status == 200  # the view opens: it reads no image
        deadline = time.monotonic() + 30
        while (answer := get(f"{base}/findings?name={ROUTE}"))[0] == 200 and time.monotonic() < deadline:
            assert not json.loads(answer[1])["ready"]
            time.sleep(0.05)
        status, body = answer
        assert status == 400 and "keyframe 4: its image does not decode" in json.loads(body)["error"]
