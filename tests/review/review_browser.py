"""One headless Debian chromium per test module, driven by Playwright, for the review page's tests.

A module imports ``chromium`` (skipped where playwright or chromium is missing) and opens a
fresh context per test, so the tests share the browser's start-up and nothing else."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

import pytest

from guidenav.review.server import HEADLESS_CHROMIUM_ARGS

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DESKTOP = {"width": 1300, "height": 950}


def chromium_or_skip():
    """Playwright's sync API, or a skip of the whole module that says what to install."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is installed by make install")
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip("Debian's chromium comes with make install (install_system.sh)", allow_module_level=True)
    return sync_api


@contextlib.contextmanager
def launched(sync_api):
    with sync_api.sync_playwright() as driver:
        browser = driver.chromium.launch(executable_path=CHROMIUM, args=list(HEADLESS_CHROMIUM_ARGS))
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def new_page(browser, viewport: dict[str, int] | None = None, **context_options):
    """A page in a context of its own, and the script errors it has met."""
    context = browser.new_context(viewport=viewport or DESKTOP, **context_options)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        yield page, errors
    finally:
        context.close()


def copy_map(source: Path, folder: Path) -> Path:
    """A copy of a module's map for one test, which may edit it."""
    folder.mkdir(parents=True, exist_ok=True)
    return Path(shutil.copy(source, folder / source.name))


def panel_keyframe(page) -> int:
    return int(page.locator("#keyframe-panel .keyframe").get_attribute("data-kf"))


def open_keyframe(page, index: int) -> None:
    """Click keyframe ``index``'s dot and wait until its panel is shown."""
    page.click(f'#route-map circle.kf[data-kf="{index}"]')
    page.wait_for_selector(f'#keyframe-panel .keyframe[data-kf="{index}"]')


def findings_shown(page) -> None:
    """Wait until the page has its suggestions and its panel the route's findings (both are
    measured apart from the route view, and the page asks for them)."""
    page.wait_for_selector('#suggestions-box[aria-busy="false"]')
    page.wait_for_selector('#keyframe-panel .keyframe[data-findings="route"]')
