"""What the review page costs on a long route: ``python bench/review.py --json OUT``.

Builds synthetic maps through the real ``MapStore`` (320 px wide JPEGs at the teach's own
quality, as teach stores them): routes of 100 and 6000 keyframes (a 5 km route holds some
6000), each with odometry and without. Each map is served by ``guidenav map review`` in its
own process, on loopback, as a trainer starts it, and asked over HTTP (one kept-alive
connection, as a browser tab asks) for:

- the route view (``GET /route``): the first open, which reads the route's rows and decodes no
  image, and a later one (the view is kept per route revision);
- the keyframe view (``GET /keyframe``) asked at once after the first open, while the route's
  findings are still measured (the panel then measures itself and its neighbours);
- the findings: seconds from the first open until ``GET /findings`` (asked every 0.5 s, as the
  page asks) says they are ready, measured apart from the requests;
- the keyframe view once the findings are there, at keyframes spread over the route;
- thumbnails (``GET /thumb``), each asked for the first time, so each is decoded and shrunk:
  thumbnails per second, the rate at which the page's strip fills.

Each figure of the 6000-keyframe routes is also given as a ratio to the 100-keyframe route of
the same kind, measured in the same run. The issue's targets: the route view opens in under
2 s, and a thumbnail costs the same on either route.
"""

from __future__ import annotations

import argparse
import http.client
import json
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from guidenav.errors import GuideNavError
from guidenav.mapping.map_blobs import KeyframeImageConfig
from guidenav.mapping.store import MapStore
from guidenav.output_paths import add_force_flag, claim_for_script
from guidenav.progress import progress_bar
from guidenav.provenance import write_json
from guidenav.registry import config_hash
from guidenav.types import Keyframe, Pose2D

ROUTE = "long walk"
DESCRIPTOR_DIM = 64
IMAGE_SIZE = (320, 240)  # width, height: as teach stores a keyframe (KeyframeImageConfig.max_width)
STEP_M = 0.8  # metres between keyframes: 6000 of them make about 5 km
GUIDENAV = str(Path(sys.executable).with_name("guidenav"))


def _scene(rng: np.random.Generator) -> np.ndarray:
    """A panorama of colour blobs with grain, wide enough for every keyframe to see its own part."""
    blobs = rng.integers(0, 256, (12, 400, 3), dtype=np.uint8)
    coarse = cv2.resize(blobs, (8000, IMAGE_SIZE[1]), interpolation=cv2.INTER_CUBIC)
    grain = rng.integers(-25, 26, coarse.shape)
    return np.clip(coarse.astype(np.int16) + grain, 0, 255).astype(np.uint8)


def _pose(i: int) -> Pose2D:
    """A walk through town: straight stretches joined by slow bends."""
    heading = 0.6 * np.sin(i / 400.0) + 0.002 * i
    return Pose2D(STEP_M * i * np.cos(heading), STEP_M * i * np.sin(heading), float(heading))


def build_map(path: Path, keyframes: int, odometry: bool) -> None:
    """``path``: one route of ``keyframes`` synthetic keyframes, written through ``MapStore``."""
    rng = np.random.default_rng(keyframes)
    scene = _scene(rng)
    images = KeyframeImageConfig()
    with MapStore(path, create=True) as store:
        # A teach commits each keyframe with a full sync, for a crash; a benchmark's fixture need not.
        store.connection.db.execute("PRAGMA synchronous=OFF")
        name = store.begin_route(
            ROUTE,
            source="bench/review.py",
            descriptor_name="bench",
            descriptor_config={},
            fingerprint=config_hash("bench", {}),
            descriptor_dim=DESCRIPTOR_DIM,
            selector_name="distance",
            selector_config={},
            intrinsics=None,
        )
        kind = "with odometry" if odometry else "without odometry"
        for i in progress_bar(range(keyframes), desc=f"{keyframes} keyframes {kind}", unit="kf"):
            start = (37 * i) % (scene.shape[1] - IMAGE_SIZE[0])
            descriptor = rng.normal(size=DESCRIPTOR_DIM).astype(np.float32)
            keyframe = Keyframe(
                index=i,
                image=np.ascontiguousarray(scene[:, start : start + IMAGE_SIZE[0]]),
                descriptor=descriptor / np.linalg.norm(descriptor),
                timestamp=i * 0.5,
                distance_m=STEP_M * i if odometry else 0.0,
                quality=0.9,
                odometry=_pose(i) if odometry else None,
                source_index=i,
            )
            store.add_keyframe(name, keyframe, images)
        store.finish_route(name)


class Page:
    """One kept-alive HTTP connection to a review server, as a browser tab holds one."""

    def __init__(self, port: int) -> None:
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=600)

    def get(self, path: str) -> float:
        """Seconds until the whole answer to ``GET path`` is read; a failure is an error."""
        start = time.perf_counter()
        self.read(path)
        return time.perf_counter() - start

    def read(self, path: str) -> bytes:
        """The answer to ``GET path``; a failure is an error."""
        self.connection.request("GET", path)
        response = self.connection.getresponse()
        body = response.read()
        if response.status != 200:
            raise GuideNavError(f"GET {path}: HTTP {response.status}: {body[:200]!r}")
        return body


def _serve(path: Path) -> tuple[subprocess.Popen, int]:
    process = subprocess.Popen(
        [GUIDENAV, "map", "review", str(path), "--port", "0", "--no-browser"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    found = re.search(r"http://127\.0\.0\.1:(\d+)/", process.stdout.readline())
    if not found:
        process.kill()
        raise GuideNavError(f"map review printed no URL: {process.stderr.read()[-500:]}")
    return process, int(found.group(1))


def measure(path: Path, keyframes: int, thumbs: int) -> dict:
    """The page's figures for the map at ``path``, served by its own ``map review`` process."""
    process, port = _serve(path)
    try:
        page = Page(port)
        deadline = time.monotonic() + 60
        while True:  # ready once it answers (the socket is bound before uvicorn starts)
            try:
                page.get("/")
                break
            except (ConnectionError, http.client.HTTPException):
                if time.monotonic() > deadline:
                    raise
                page = Page(port)
                time.sleep(0.1)
        name = ROUTE.replace(" ", "%20")
        opened = time.perf_counter()
        first = page.get(f"/route?name={name}")
        early = page.get(f"/keyframe?name={name}&kf={keyframes // 2}")
        while not json.loads(page.read(f"/findings?name={name}"))["ready"]:
            time.sleep(0.5)
        findings = time.perf_counter() - opened
        again = statistics.median(page.get(f"/route?name={name}&kf={keyframes // 2}") for _ in range(3))
        spread = np.linspace(0, keyframes - 1, 20).round().astype(int)
        keyframe_view = statistics.median(page.get(f"/keyframe?name={name}&kf={i}") for i in spread)
        asked = np.linspace(0, keyframes - 1, min(thumbs, keyframes)).round().astype(int)
        start = time.perf_counter()
        for i in asked:
            page.get(f"/thumb?name={name}&kf={i}")
        thumb_s = time.perf_counter() - start
    finally:
        process.terminate()
        process.wait(timeout=30)
    return {
        "keyframes": keyframes,
        "map_mb": round(path.stat().st_size / 1e6, 1),
        "route_view_first_s": round(first, 3),
        "route_view_again_s": round(again, 3),
        "keyframe_view_early_ms": round(early * 1e3, 2),
        "findings_ready_s": round(findings, 2),
        "keyframe_view_ms": round(keyframe_view * 1e3, 2),
        "thumbnails": len(asked),
        "thumbnails_per_s": round(len(asked) / thumb_s, 1),
        "ms_per_thumbnail": round(thumb_s / len(asked) * 1e3, 3),
    }


RATIOS = (
    "route_view_first_s",
    "route_view_again_s",
    "findings_ready_s",
    "keyframe_view_ms",
    "ms_per_thumbnail",
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="bench/review.py",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 6000], help="keyframes per route")
    parser.add_argument("--thumbs", type=int, default=300, help="thumbnails asked for per route")
    parser.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    add_force_flag(parser)
    args = parser.parse_args(argv)
    json_out = claim_for_script(parser.prog, args.json, "--json", force=args.force)
    if min(args.sizes) < 2 or args.thumbs < 1:
        raise SystemExit("bench/review.py: --sizes must be 2 keyframes or more, --thumbs 1 or more")
    folder = Path(tempfile.mkdtemp(prefix="guidenav-review-bench-"))
    rows = []
    try:
        for odometry in (True, False):
            for size in sorted(args.sizes):
                path = folder / f"{size}-{'odom' if odometry else 'none'}.gnav"
                build_map(path, size, odometry)
                rows.append({"odometry": odometry, **measure(path, size, args.thumbs)})
                path.unlink()
    except GuideNavError as exc:
        raise SystemExit(f"bench/review.py: {exc}") from exc
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    base = {row["odometry"]: row for row in rows if row["keyframes"] == min(args.sizes)}
    for row in rows:
        row["ratio_to_smallest"] = {key: round(row[key] / base[row["odometry"]][key], 2) for key in RATIOS}
    print(
        f"{'keyframes':>9s} {'odometry':>8s} {'MB':>6s} {'route view s':>12s} {'again s':>8s} "
        f"{'early kf ms':>11s} {'findings s':>10s} {'keyframe ms':>11s} {'thumbs/s':>9s} {'ms/thumb':>9s}"
        "  ratios to the smallest route"
    )
    for r in rows:
        ratios = " ".join(f"{k}={v:g}" for k, v in r["ratio_to_smallest"].items())
        print(
            f"{r['keyframes']:9d} {'yes' if r['odometry'] else 'no':>8s} {r['map_mb']:6.1f} "
            f"{r['route_view_first_s']:12.3f} {r['route_view_again_s']:8.3f} "
            f"{r['keyframe_view_early_ms']:11.2f} {r['findings_ready_s']:10.2f} "
            f"{r['keyframe_view_ms']:11.2f} "
            f"{r['thumbnails_per_s']:9.1f} {r['ms_per_thumbnail']:9.3f}  {ratios}"
        )
    write_json(json_out, {"image_size": list(IMAGE_SIZE), "routes": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
