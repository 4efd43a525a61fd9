"""A small taught route for the review tests: one keyframe of it blurred by a jolt.

Taught from an MCAP bag with odometry, with a keyframe at every frame, so that which keyframe
is blurred is known. The blur is moderate: the teach's quality gate lets it pass (its absolute
threshold suits any scene), and only the comparison with the route's other keyframes flags it.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import cv2
import numpy as np

from guidenav.cli import main
from guidenav.mapping.map_blobs import KeyframeImageConfig
from guidenav.mapping.store import MapStore
from guidenav.recording.bag_writer import BagWriter
from guidenav.registry import config_hash
from guidenav.types import Frame, Keyframe, Pose2D

FRAMES = 24
BLURRED = 9  # the teach stream's frame (and, with a keyframe per frame, the keyframe) that is blurred
ROUTE = "corridor"


def street_panorama(seed: int = 5) -> np.ndarray:
    """Coarse colour blobs with fine grain: sharp views have a lot of Laplacian energy."""
    rng = np.random.default_rng(seed)
    blobs = rng.integers(0, 256, (8, 60, 3), dtype=np.uint8)
    coarse = cv2.resize(blobs, (640, 120), interpolation=cv2.INTER_CUBIC)
    grain = rng.integers(-30, 31, coarse.shape)
    return np.clip(coarse.astype(np.int16) + grain, 0, 255).astype(np.uint8)


def teach_review_map(folder: Path, route: str = ROUTE) -> Path:
    """``folder/review.gnav`` with ``route`` taught into it (the bag is recorded once per folder)."""
    bag = folder / "walk"
    if not bag.exists():
        _record(bag)
    out = folder / "review.gnav"
    code = main(
        [
            "teach",
            f"bag:{bag}#/cam/image/compressed",
            "--odom-topic",
            "/odom",
            "--out",
            str(out),
            "--route",
            route,
            "--selector",
            "distance",
            "--set",
            "selector.min_distance_m=0.4",
            "--quiet",
        ]
    )
    assert code == 0
    return out


def _record(bag: Path) -> None:
    pano = street_panorama()
    with BagWriter(bag, storage="mcap") as writer:
        for i in range(FRAMES):
            image = pano[:, 18 * i : 18 * i + 160].copy()
            if i == BLURRED:  # a jolt: 9 px of sideways motion blur
                image = cv2.filter2D(image, -1, np.full((1, 9), 1 / 9, np.float32))
            frame = Frame(image, i / 5.0, i)
            writer.write_image("/cam/image/compressed", frame, compressed=True)
            writer.write_odometry("/odom", frame.timestamp, Pose2D(0.5 * i, 0.02 * i * i / FRAMES, 0.0))


def long_route_map(path: Path, keyframes: int, *, odometry: bool, route: str = "long") -> Path:
    """A map file at ``path`` with one route of ``keyframes`` small keyframes (a 5 km route holds
    some 6000), with or without odometry, built in seconds: a block of distinct keyframes is
    taught through ``MapStore`` (one commit each, as teach does) and then repeated in SQL along a
    gently curving path, so the drawing has a route to follow and every keyframe its own place."""
    block = min(keyframes, 60)
    pano = street_panorama(seed=11)
    with MapStore(path, create=True) as store:
        store.begin_route(
            route,
            source="test",
            descriptor_name="thumbnail",
            descriptor_config={"width": 4},
            fingerprint=config_hash("thumbnail", {"width": 4}),
            descriptor_dim=4,
            selector_name="distance",
            selector_config={},
            intrinsics=None,
        )
        for i in range(block):
            image = pano[:, 8 * i : 8 * i + 160][::2, ::2].copy()  # 80x60: small, and each its own
            store.add_keyframe(
                route,
                Keyframe(i, image, np.full(4, 0.5, np.float32), 0.2 * i, 0.8 * i, 1.0, None, source_index=i),
                KeyframeImageConfig(),
            )
        store.finish_route(route)
    with sqlite3.connect(path) as db:
        columns = "route_id, timestamp, jpeg, descriptor, quality, annotations, jpeg_crc, descriptor_crc"
        for start in range(block, keyframes, block):
            db.execute(
                f"INSERT INTO keyframes (idx, source_index, distance_m, x, y, yaw, {columns}) "
                f"SELECT idx + ?, source_index + ?, 0.8 * (idx + ?), NULL, NULL, NULL, {columns} "
                "FROM keyframes WHERE idx < ? AND idx + ? < ?",
                (start, start, start, block, start, keyframes),
            )
        if odometry:  # a path that curves slowly: an eighth of a turn every 150 keyframes
            rows = db.execute("SELECT id, idx FROM keyframes ORDER BY idx").fetchall()
            pose, updates = [0.0, 0.0, 0.0], []
            for key, _ in rows:
                updates.append((pose[0], pose[1], pose[2], key))
                pose[2] += math.pi / 4 / 150 * math.sin(len(updates) / 700)
                pose[0] += 0.8 * math.cos(pose[2])
                pose[1] += 0.8 * math.sin(pose[2])
            db.executemany("UPDATE keyframes SET x=?, y=?, yaw=? WHERE id=?", updates)
    return path
