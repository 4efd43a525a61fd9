"""Screenshots of ``guidenav map review`` at three window widths, read-only, and a long route.

    python experiments/review_screenshots.py demo_out/routes.gnav demo --out-dir docs/img \
        [--long MAP ROUTE] [--force]

Writes review_800.png, review_1300.png and review_1920.png (the route page at those window
widths), review_panel.png (the first suggestion's keyframe panel, its figures open),
review_read_only.png (1300 px, ``--read-only``) and, with ``--long``, review_long.png
(that route's page: the overview and one part of it). Works on a copy of the map (the original
is never edited): on the copy keyframe 0 gets a door landmark (its label must stay inside the
drawing), one keyframe is motion-blurred and one darkened (re-encoded as teach stores them),
so that the suggestions and the panel's words have something to show. Each page is served by
``guidenav map review`` and photographed in Debian's chromium through Playwright; each PNG is
the window only, reduced to 256 colours so that it stays well under 200 kB.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from PIL import Image
from playwright.sync_api import sync_playwright

from guidenav.mapping.map_blobs import KeyframeImageConfig, checksum, encode_keyframe_image
from guidenav.mapping.store import MapStore
from guidenav.review.server import HEADLESS_CHROMIUM_ARGS

GUIDENAV = str(Path(sys.executable).with_name("guidenav"))
WIDTHS = {800: 900, 1300: 950, 1920: 1080}  # window width: height


def replace_image(path: Path, route: str, index: int, change) -> None:
    """Store ``change(image)`` in place of keyframe ``index``'s image (on the copy only)."""
    with MapStore(path) as store:
        jpeg = store.keyframe_jpeg(route, index)
    image = cv2.cvtColor(cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    data = encode_keyframe_image(change(image), KeyframeImageConfig())
    with sqlite3.connect(path) as db:
        db.execute(
            "UPDATE keyframes SET jpeg=?, jpeg_crc=? "
            "WHERE idx=? AND route_id=(SELECT id FROM routes WHERE name=?)",
            (data, checksum(data), index, route),
        )


def prepare(source: Path, route: str, folder: Path) -> Path:
    copy = folder / source.name
    shutil.copy(source, copy)
    with MapStore(copy) as store:
        count = len(store.keyframe_indices(route))
    annotate = [
        GUIDENAV,
        "map",
        "annotate",
        str(copy),
        route,
        "0",
        "--landmark",
        "door",
        "--note",
        "entrance",
    ]
    subprocess.run(annotate, check=True, capture_output=True)
    replace_image(
        copy, route, count // 3, lambda im: cv2.filter2D(im, -1, np.full((1, 9), 1 / 9, np.float32))
    )
    replace_image(copy, route, count // 2, lambda im: (im * 0.3).astype(np.uint8))
    return copy


@contextlib.contextmanager
def serving(path: Path, route: str, *args: str):
    command = [GUIDENAV, "map", "review", str(path), "--route", route, "--port", "0", "--no-browser", *args]
    server = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        yield re.search(r"http://\S+", server.stdout.readline()).group(0)
    finally:
        server.terminate()
        server.wait(timeout=20)


def photograph(browser, url: str, width: int, height: int, out: Path) -> None:
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_selector('#suggestions-box[aria-busy="false"]', timeout=120_000)  # measured apart
    page.wait_for_load_state("networkidle")  # the panel's images and the strip's thumbnails
    page.screenshot(path=str(out))
    page.close()
    Image.open(out).convert("RGB").quantize(256).save(out, optimize=True)


def photograph_panel(browser, url: str, out: Path) -> None:
    """The keyframe panel of the first suggestion, its figures open."""
    page = browser.new_page(viewport={"width": 1300, "height": 1400})
    page.goto(url)
    page.locator("a.suggestion").first.click()
    page.wait_for_function("() => document.querySelector('#keyframe-panel .keyframe').dataset.kf !== '0'")
    page.locator("details.figures summary").click()
    page.wait_for_load_state("networkidle")
    page.locator("#keyframe-panel").screenshot(path=str(out))
    page.close()
    Image.open(out).convert("RGB").quantize(256).save(out, optimize=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("map", type=Path)
    parser.add_argument("route")
    parser.add_argument("--out-dir", type=Path, default=Path("docs/img"))
    parser.add_argument(
        "--long", nargs=2, metavar=("MAP", "ROUTE"), help="a long route to photograph as well"
    )
    parser.add_argument("--force", action="store_true", help="replace screenshots that exist")
    args = parser.parse_args()
    names = (
        [f"review_{w}.png" for w in WIDTHS]
        + ["review_panel.png", "review_read_only.png"]
        + (["review_long.png"] if args.long else [])
    )
    existing = [n for n in names if (args.out_dir / n).exists()]
    if existing and not args.force:
        print(
            f"{parser.prog}: error: {args.out_dir / existing[0]} exists (--force replaces it)",
            file=sys.stderr,
        )
        return 2
    args.out_dir.mkdir(parents=True, exist_ok=True)
    chromium = {"executable_path": "/usr/bin/chromium", "args": list(HEADLESS_CHROMIUM_ARGS)}
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as driver:
        browser = driver.chromium.launch(**chromium)
        copy = prepare(args.map, args.route, Path(tmp))
        with serving(copy, args.route) as url:
            for width, height in WIDTHS.items():
                photograph(browser, f"{url}&kf=0", width, height, args.out_dir / f"review_{width}.png")
            photograph_panel(browser, url, args.out_dir / "review_panel.png")
        with serving(copy, args.route, "--read-only") as url:
            photograph(browser, url, 1300, 950, args.out_dir / "review_read_only.png")
        if args.long:
            with serving(Path(args.long[0]), args.long[1], "--read-only") as url:
                photograph(browser, f"{url}&kf=2500", 1300, 950, args.out_dir / "review_long.png")
        browser.close()
    for name in names:
        print(f"wrote {args.out_dir / name} ({(args.out_dir / name).stat().st_size / 1000:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
