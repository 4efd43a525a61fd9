"""What a trainer trips over on the review page (issue 32, 1-7), each seen in Debian's chromium.

One browser for the module, one taught route (keyframe 9 blurred by a jolt) copied per test.
"""

from __future__ import annotations

import subprocess

import pytest
from review_browser import (
    chromium_or_skip,
    copy_map,
    findings_shown,
    launched,
    new_page,
    open_keyframe,
    panel_keyframe,
)
from review_maps import BLURRED, FRAMES, ROUTE, long_route_map, teach_review_map
from review_server import GUIDENAV, review_server

sync_api = chromium_or_skip()


@pytest.fixture(scope="module")
def browser():
    with launched(sync_api) as browser:
        yield browser


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    return teach_review_map(tmp_path_factory.mktemp("taught"))


@pytest.fixture
def review_map(taught, tmp_path):
    return copy_map(taught, tmp_path)


@pytest.fixture(scope="module")
def shared_url(taught, tmp_path_factory):
    """One server for the tests that only look: on a copy with a door on keyframe 0."""
    path = copy_map(taught, tmp_path_factory.mktemp("shared"))
    subprocess.run([GUIDENAV, "map", "annotate", str(path), ROUTE, "0", "--landmark", "door"], check=True)
    with review_server(path, "--route", ROUTE) as url:
        yield url


def _undo_label(page) -> str:
    return page.locator("#undo").inner_text()


def _mark(page, index: int, landmark: str) -> None:
    open_keyframe(page, index)
    page.select_option("#landmark-type", landmark)
    with page.expect_navigation():
        page.click("#mark")


def test_a_stale_tab_cannot_undo_another_edit(browser, review_map):
    with (
        review_server(review_map, "--route", ROUTE) as url,
        new_page(browser) as (a, _),
        new_page(browser) as (b, _),
    ):
        a.goto(url)
        open_keyframe(a, 5)
        with a.expect_navigation():
            a.click("#drop")
        b.goto(url)
        assert _undo_label(b).startswith("Undo: dropped keyframe(s) 5;")
        _mark(a, 3, "door")
        b.click("#undo")  # B still shows the route before the door
        b.wait_for_selector("#message.error")
        assert "reload" in b.locator("#message").inner_text()
        assert b.locator("#summary").inner_text().startswith(f"{FRAMES - 1} keyframes")  # B's page kept
        a.reload()
        assert a.locator("#summary").inner_text().startswith(f"{FRAMES - 1} keyframes · ")
        assert "1 landmark(s)" in a.locator("#summary").inner_text()  # the door and the drop both stay
        b.reload()
        assert _undo_label(b) == "Undo: marked a door on keyframe 3"
        with b.expect_navigation():
            b.click("#undo")
        assert "0 landmark(s)" in b.locator("#summary").inner_text()
        assert _undo_label(b).startswith("Undo: dropped keyframe(s) 5;")
        with b.expect_navigation():
            b.click("#undo")
        assert b.locator("#summary").inner_text().startswith(f"{FRAMES} keyframes")


def test_a_narrow_window_keeps_the_page_and_the_panel_on_screen(browser, shared_url):
    with new_page(browser, {"width": 800, "height": 900}) as (page, _):
        page.goto(shared_url)
        width = page.evaluate("() => document.documentElement.scrollWidth")
        assert width <= 800, f"the page is {width} px wide in an 800 px window"
        box = page.locator("#keyframe-panel").bounding_box()
        assert box["x"] >= 0 and box["x"] + box["width"] <= 800


def test_labels_are_drawn_above_the_dots_and_inside_the_drawing(browser, shared_url):
    with new_page(browser) as (page, _):
        page.goto(shared_url)
        drawing = page.locator("#route-map")
        labels = drawing.evaluate(
            """svg => {
                const dots = svg.querySelectorAll('circle.kf');
                const lastDot = dots[dots.length - 1];
                const box = svg.viewBox.baseVal;
                return [...svg.querySelectorAll('text')].map(t => {
                    const b = t.getBBox();
                    const inside = b.x >= 0 && b.y >= 0 && b.x + b.width <= box.width
                        && b.y + b.height <= box.height;
                    return {text: t.textContent, above: !!(lastDot.compareDocumentPosition(t) & 4), inside};
                });
            }"""
        )
        assert page.locator("#route-overview").is_hidden()  # a short route is drawn whole
        assert {label["text"] for label in labels} >= {"start", "end", "door"}
        assert all(label["above"] for label in labels), labels
        assert all(label["inside"] for label in labels), labels


def test_read_only_says_nothing_about_dropping(browser, review_map):
    with review_server(review_map, "--route", ROUTE, "--read-only") as url, new_page(browser) as (page, _):
        page.goto(url)
        open_keyframe(page, 4)
        page.locator("#route-map").click(modifiers=["Shift"], position={"x": 5, "y": 5})
        assert "drop" not in page.locator("main").inner_text().lower()


def test_clicks_when_the_server_has_gone_say_so(browser, review_map):
    with new_page(browser) as (page, _):
        with review_server(review_map, "--route", ROUTE) as url:
            page.goto(url)
            page.wait_for_load_state("networkidle")
        page.click('#route-map circle.kf[data-kf="4"]')
        page.wait_for_selector("#message.error")
        assert "not answering" in page.locator("#message").inner_text()
        assert panel_keyframe(page) == 0
        assert page.locator("#route-map circle.kf.current").get_attribute("data-kf") == "0"  # the ring stays
        page.evaluate(
            "() => { const m = document.getElementById('message'); m.hidden = true; m.textContent = ''; }"
        )
        page.click("#drop")
        page.wait_for_selector("#message.error")
        assert "not answering" in page.locator("#message").inner_text()


def test_no_odometry_shows_no_distance_and_kf_scrolls_the_strip(browser, tmp_path):
    path = long_route_map(tmp_path / "plain.gnav", 120, odometry=False)
    with review_server(path, "--route", "long") as url, new_page(browser) as (page, _):
        page.goto(f"{url}&kf=90")
        assert panel_keyframe(page) == 90
        assert "along the route" not in page.locator("#keyframe-panel").inner_text()
        strip = page.locator("#strip").bounding_box()
        thumb = page.locator('#strip img[data-kf="90"]').bounding_box()
        assert (
            thumb and strip["x"] <= thumb["x"] and thumb["x"] + thumb["width"] <= strip["x"] + strip["width"]
        )


def test_a_selected_range_is_drawn_as_a_band(browser, shared_url):
    with new_page(browser) as (page, _):
        page.goto(shared_url)
        open_keyframe(page, 3)
        page.click('#route-map circle.kf[data-kf="7"]', modifiers=["Shift"])
        band = page.locator("#route-map .selection-band")
        assert band.count() == 1 and band.get_attribute("data-range") == "3..7"
        assert page.locator("#route-map circle.kf.selected").count() == 5
        assert page.locator("#drop").inner_text().startswith("Drop the 5 selected keyframes (3..7)")


def test_drop_is_above_the_fold(browser, shared_url):
    with new_page(browser) as (page, _):
        page.goto(shared_url)
        box = page.locator("#drop").bounding_box()
        assert box["y"] + box["height"] <= 950, box


def test_the_keyboard_alone_steps_opens_drops_and_renames(browser, review_map):
    with review_server(review_map, "--route", ROUTE) as url, new_page(browser) as (page, _):
        page.goto(url)
        stops = []
        for _ in range(12):
            page.keyboard.press("Tab")
            stops.append(page.evaluate("() => document.activeElement.id || document.activeElement.tagName"))
        assert stops.count("route-map") == 1 and "circle" not in stops, stops
        page.locator("#route-map").focus()
        page.keyboard.press("ArrowRight")
        page.wait_for_selector('#keyframe-panel .keyframe[data-kf="1"]')
        assert page.locator("#route-map").get_attribute("aria-valuenow") == "1"
        page.keyboard.press("Enter")
        assert page.evaluate(
            "() => document.getElementById('keyframe-panel').contains(document.activeElement)"
        )
        page.locator("#route-map").focus()
        dialogs = []
        page.once("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.accept()))
        with page.expect_navigation():
            page.keyboard.press("Delete")
        assert "keyframe 1" in dialogs[0]
        assert page.locator("#message").inner_text().startswith("dropped keyframe(s) 1;")
        page.fill("#new-name", "corridor-2")  # and Enter in the rename box renames
        with page.expect_navigation(timeout=5000):
            page.press("#new-name", "Enter")
        assert page.locator("#route-name").inner_text() == "corridor-2"


def test_the_panel_speaks_a_trainers_words_with_the_figures_one_click_away(browser, shared_url):
    with new_page(browser) as (page, _):
        page.goto(f"{shared_url}&kf={BLURRED}")
        findings_shown(page)
        words = page.locator("#keyframe-panel .verdict").inner_text()
        assert "blurred" in words and "sharpness" not in words
        figures = page.locator("#keyframe-panel details.figures")
        assert not figures.get_attribute("open")
        figures.locator("summary").click()
        assert "sharpness ratio" in figures.inner_text()
