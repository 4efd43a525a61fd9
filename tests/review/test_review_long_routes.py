"""A 5 km route on the review page: every keyframe can be seen and clicked, the page stays small
and the thumbnail strip fills as it is scrolled (issue 32, 2), in Debian's chromium.

Two routes, built once: 1020 keyframes without odometry (drawn in teach order) and 6000 with
odometry (drawn from above), each shown a part at a time under an overview of the whole.
"""

from __future__ import annotations

import contextlib

import pytest
from review_browser import chromium_or_skip, launched, new_page, panel_keyframe
from review_maps import long_route_map
from review_server import get, review_server

sync_api = chromium_or_skip()
ROUTES = {"plain-1020": (1020, False), "odometry-6000": (6000, True)}


@pytest.fixture(scope="module")
def browser():
    with launched(sync_api) as browser:
        yield browser


@pytest.fixture(scope="module")
def long_urls(tmp_path_factory):
    """One server per route for the module: the tests only look (the first view measures every
    keyframe once, a second or two for 6000)."""
    folder = tmp_path_factory.mktemp("long")
    with contextlib.ExitStack() as servers:
        yield {
            key: servers.enter_context(
                review_server(long_route_map(folder / f"{key}.gnav", n, odometry=odo), "--route", "long")
            )
            for key, (n, odo) in ROUTES.items()
        }


_DRAWN = """svg => {
    svg.scrollIntoView();
    const box = svg.viewBox.baseVal;
    const ctm = svg.getScreenCTM();
    return [...svg.querySelectorAll('circle.kf')].map(c => {
        const [x, y, r] = [c.cx.baseVal.value, c.cy.baseVal.value, c.r.baseVal.value];
        const inside = x - r >= 0 && y - r >= 0 && x + r <= box.width && y + r <= box.height;
        const centre = new DOMPoint(x, y).matrixTransform(ctm);
        const clickable = document.elementFromPoint(centre.x, centre.y) === c;  // no other dot on top
        return {kf: +c.dataset.kf, inside, clickable};
    });
}"""


@pytest.mark.parametrize("key", ROUTES)
def test_every_keyframe_can_be_seen_and_clicked(browser, long_urls, key):
    count = ROUTES[key][0]
    with new_page(browser) as (page, errors):
        page.goto(long_urls[key])
        seen: set[int] = set()
        while True:
            drawn = page.locator("#route-map").evaluate(_DRAWN)
            assert len(drawn) <= 400, "a part of the route, not all of it, is drawn at once"
            outside = [d["kf"] for d in drawn if not d["inside"]]
            assert not outside, f"keyframes {outside[:5]} lie outside the drawing"
            hidden = [d["kf"] for d in drawn if not d["clickable"]]
            assert not hidden, f"keyframes {hidden[:5]} are covered by others: a click at them misses"
            seen |= {d["kf"] for d in drawn}
            if page.locator("#part-later").is_disabled():
                break
            page.click("#part-later")
        assert seen == set(range(count))
        page.click(f'#route-map circle.kf[data-kf="{count - 1}"]')
        page.wait_for_selector(f'#keyframe-panel .keyframe[data-kf="{count - 1}"]')
        assert errors == []


@pytest.mark.parametrize("key", ROUTES)
def test_the_overview_takes_the_drawing_anywhere(browser, long_urls, key):
    count = ROUTES[key][0]
    with new_page(browser) as (page, _):
        page.goto(long_urls[key])
        overview = page.locator("#route-overview")
        end = overview.evaluate(
            """svg => {
                const line = svg.querySelector('polyline.path');
                const last = line.points.getItem(line.points.numberOfItems - 1);
                const screen = last.matrixTransform(line.getScreenCTM());
                const box = svg.getBoundingClientRect();
                return {x: screen.x - box.left, y: screen.y - box.top};
            }"""
        )
        overview.click(position=end)
        page.wait_for_function(
            f"() => +document.querySelector('#keyframe-panel .keyframe').dataset.kf > {count - 30}"
        )
        shown = panel_keyframe(page)
        assert page.locator(f'#route-map circle.kf[data-kf="{shown}"]').count() == 1


def test_a_6000_keyframe_page_is_small_and_its_strip_fills_as_it_scrolls(browser, long_urls):
    count, url = ROUTES["odometry-6000"][0], long_urls["odometry-6000"]
    with new_page(browser) as (page, _):
        status, html = get(url)
        assert status == 200 and len(html) < 40 * count, f"{len(html)} bytes of HTML for {count} keyframes"
        page.goto(url)
        assert page.locator("#strip img").count() < 100
        page.locator("#strip").evaluate("strip => { strip.scrollLeft = strip.scrollWidth; }")
        page.wait_for_selector(f'#strip img[data-kf="{count - 1}"]')
        assert page.locator("#strip img").count() < 100
        page.click(f'#strip img[data-kf="{count - 2}"]')
        page.wait_for_selector(f'#keyframe-panel .keyframe[data-kf="{count - 2}"]')
