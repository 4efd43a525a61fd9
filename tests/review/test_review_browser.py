"""The review page end to end in a real browser: Debian's Chromium, driven by Playwright.

The trainer's session: open the page, find the blurred keyframe among the suggestions, drop
it, undo, drop it again, mark a crossing, then check with ``map info`` and ``map export``
that the file changed exactly so.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess

import pytest
from review_browser import findings_shown
from review_maps import BLURRED, FRAMES, ROUTE, teach_review_map
from review_server import GUIDENAV, review_server

from guidenav.review.server import HEADLESS_CHROMIUM_ARGS

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is installed by make install")
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip("Debian's chromium comes with make install (install_system.sh)", allow_module_level=True)


@pytest.fixture
def browser_page():
    """A page, and the script errors and refused resources it has met (to be checked while the
    server still runs: afterwards, thumbnails still loading would be refused)."""
    with playwright.sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        page = browser.new_page(viewport={"width": 1300, "height": 950})
        errors: list[str] = []
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
        yield page, errors
        browser.close()


def _map_info(path) -> dict[str, str]:
    command = [GUIDENAV, "map", "info", str(path), ROUTE]
    out = subprocess.run(command, capture_output=True, text=True, check=True)
    return dict(line.split(None, 1) for line in out.stdout.strip().splitlines())


def _exported(path, folder) -> list[dict[str, str]]:
    command = [GUIDENAV, "map", "export", str(path), ROUTE, str(folder)]
    subprocess.run(command, check=True, capture_output=True)
    with (folder / "keyframes.csv").open() as fh:
        return list(csv.DictReader(fh))


def _open_blurred_suggestion(page) -> None:
    findings_shown(page)
    suggestion = page.locator("#suggestions li", has_text="blurred")
    assert suggestion.count() == 1
    suggestion.locator("a.suggestion").click()
    page.wait_for_selector(f'#keyframe-title:has-text("Keyframe {BLURRED} ")')
    assert "blurred" in page.locator("#verdict").inner_text()


def test_trainer_cleans_and_marks_a_route(tmp_path, browser_page):
    review_map = teach_review_map(tmp_path)
    before = _exported(review_map, tmp_path / "before")
    page, errors = browser_page
    with review_server(review_map, "--route", ROUTE) as url:
        page.goto(url)
        assert page.locator("circle.kf").count() == FRAMES
        assert page.locator("#summary").inner_text().startswith(f"{FRAMES} keyframes")

        _open_blurred_suggestion(page)
        preview = page.locator("#after").inner_text()
        assert preview.startswith(f"Dropping keyframe {BLURRED} would leave {FRAMES - 1} keyframes")
        with page.expect_navigation():
            page.click("#drop")
        assert page.locator("#message").inner_text().startswith(f"dropped keyframe(s) {BLURRED};")
        assert page.locator("#summary").inner_text().startswith(f"{FRAMES - 1} keyframes")
        findings_shown(page)
        assert page.locator("#suggestions li", has_text="blurred").count() == 0

        with page.expect_navigation():
            page.click("#undo")
        assert page.locator("#message").inner_text().startswith("undid: dropped")
        assert page.locator("#summary").inner_text().startswith(f"{FRAMES} keyframes")

        _open_blurred_suggestion(page)
        with page.expect_navigation():
            page.click("#drop")

        page.click('circle.kf[data-kf="3"]')
        page.wait_for_selector('#keyframe-title:has-text("Keyframe 3 ")')
        page.keyboard.press("ArrowRight")  # the arrow keys step through the keyframes
        page.wait_for_selector('#keyframe-title:has-text("Keyframe 4 ")')
        page.keyboard.press("ArrowLeft")
        page.wait_for_selector('#keyframe-title:has-text("Keyframe 3 ")')
        page.select_option("#landmark-type", "crossing")
        page.fill("#landmark-note", "zebra, push button on the left")
        with page.expect_navigation():
            page.click("#mark")
        assert page.locator("#landmarks").inner_text().startswith("crossing · zebra, push button on the left")
        assert page.locator("text.landmark-label").text_content() == "crossing"
        page.wait_for_load_state("networkidle")
        page.goto("about:blank")  # leave before the server stops
        assert errors == [], errors  # no script error and no refused resource on any page

    info = _map_info(review_map)
    assert info["keyframes"] == str(FRAMES - 1) and info["landmarks"] == "1"
    after = _exported(review_map, tmp_path / "after")
    expected = [dict(row) for row in before if row["source_index"] != str(BLURRED)]
    for n, row in enumerate(expected):  # the rest renumbered, each keyframe otherwise as it was
        row["index"], row["file"] = str(n), f"keyframe_{n:05d}.jpg"
    expected[3]["landmarks"] = "crossing(zebra, push button on the left)"
    assert after == expected
    for row in after:  # and the images are the stored ones, byte for byte
        old = next(r for r in before if r["source_index"] == row["source_index"])
        image = (tmp_path / "after" / row["file"]).read_bytes()
        assert image == (tmp_path / "before" / old["file"]).read_bytes()
