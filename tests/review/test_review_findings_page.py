"""The page without its findings yet, in Debian's chromium: it says it is looking, fills in the
suggestions and the flagged rings once the server has measured the route, and says so when the
server has gone meanwhile."""

from __future__ import annotations

from review_browser import chromium_or_skip, findings_shown, launched, new_page
from review_maps import BLURRED, ROUTE, long_route_map, teach_review_map
from review_server import review_process, review_server

sync_api = chromium_or_skip()


def test_the_suggestions_and_rings_come_once_measured(tmp_path):
    review_map = teach_review_map(tmp_path)
    with (
        launched(sync_api) as browser,
        review_server(review_map, "--route", ROUTE) as url,
        new_page(browser) as (page, errors),
    ):
        page.goto(url)
        findings_shown(page)
        assert page.locator("#suggestions-pending").count() == 0
        assert page.locator("#suggestions li").all_inner_texts() == [f"Keyframe {BLURRED}: blurred"]
        assert page.locator("#route-map circle.kf.flagged").count() == 1
        assert page.locator(f'#route-map circle.kf.flagged[data-kf="{BLURRED}"]').count() == 1
        page.locator("#strip").evaluate(f"(strip) => {{ strip.scrollLeft = {BLURRED} * 112; }}")
        page.wait_for_selector(f'#strip img.flagged[data-kf="{BLURRED}"]')
        assert errors == []


def test_the_page_says_so_when_the_server_goes_before_the_findings(tmp_path):
    path = long_route_map(tmp_path / "long.gnav", 6000, odometry=True)
    with launched(sync_api) as browser, new_page(browser) as (page, _):
        with review_process(path, "--route", "long") as (url, server):
            page.goto(url, wait_until="domcontentloaded")
            assert page.locator("#suggestions-pending").inner_text() == "Looking for keyframes worth a look…"
            server.terminate()
            server.wait(timeout=20)
            page.wait_for_selector("#suggestions-error", timeout=10_000)
        assert "not answering" in page.locator("#suggestions-error").inner_text()
        assert "not answering" in page.locator("#message").inner_text()
        assert page.locator('#suggestions-box[aria-busy="false"]').count() == 1
