"""The review page's accessibility pass: axe-core in Debian's chromium finds nothing serious or
critical on the route list, the route page and a read-only route page (issue 32, 8).

axe-core comes from the pinned dev package axe-playwright-python (its bundled axe.min.js), never
from the network. It is run through Playwright's evaluate, which goes around the page's CSP
(script-src 'self') without loosening it for the page's own scripts.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from review_browser import chromium_or_skip, launched, new_page, open_keyframe
from review_maps import ROUTE, teach_review_map
from review_server import review_server

sync_api = chromium_or_skip()
axe_package = pytest.importorskip("axe_playwright_python", reason="axe-playwright-python is in the dev extra")
AXE = (Path(axe_package.__file__).parent / "axe.min.js").read_text()
SEVERE = {"serious", "critical"}


@pytest.fixture(scope="module")
def browser():
    with launched(sync_api) as browser:
        yield browser


def _severe_findings(page) -> list[str]:
    page.evaluate(AXE)
    results = page.evaluate("() => axe.run(document, {resultTypes: ['violations']})")
    return [
        f"{v['id']} ({v['impact']}): {v['help']} at {[n['target'] for n in v['nodes']][:3]}"
        for v in results["violations"]
        if v["impact"] in SEVERE
    ]


@pytest.fixture(scope="module")
def review_map(tmp_path_factory):
    return teach_review_map(tmp_path_factory.mktemp("a11y"))


@pytest.mark.parametrize("read_only", [False, True], ids=["editable", "read-only"])
def test_no_serious_or_critical_accessibility_findings(browser, review_map, read_only):
    args = ["--read-only"] if read_only else []
    with review_server(review_map, *args) as url, new_page(browser) as (page, errors):
        page.goto(url)
        assert _severe_findings(page) == []
        page.click(f'a:has-text("{ROUTE}")')
        page.wait_for_selector("#route-map circle.kf")
        open_keyframe(page, 3)
        assert _severe_findings(page) == []
        assert errors == []
