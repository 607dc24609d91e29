"""The dashboard in a headless Chromium (Playwright): one set-up for its checks and
screenshots.

The tests of the page (tests/outputs/test_dashboard*.py) and the screenshots of the
docs (scripts/views/dashboard_screenshot.py) open the page the same way: Debian's
Chromium, headless, with the arguments below; a phone (390x844, device scale 2) or a
laptop viewport; the page's console errors collected. Playwright (Apache-2.0, PyPI) is
a test dependency: imported by the caller, never here.

SYNOPSIS
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        browser = launch(p)
        errors: list[str] = []
        page = open_page(browser, dash.url, errors=errors, **PHONE)
"""

from __future__ import annotations

from typing import Any

__all__ = ["BROWSER_ARGS", "CHROMIUM", "LAPTOP", "PHONE", "launch", "open_page"]

CHROMIUM = "/usr/bin/chromium"
BROWSER_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
PHONE: dict[str, Any] = {
    "viewport": {"width": 390, "height": 844},
    "device_scale_factor": 2,
    "is_mobile": True,
}
LAPTOP: dict[str, Any] = {"viewport": {"width": 1280, "height": 800}}


def launch(playwright: Any) -> Any:
    """A headless Chromium (:data:`CHROMIUM`, :data:`BROWSER_ARGS`) of a started
    ``sync_playwright()``."""
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=BROWSER_ARGS)


def open_page(browser: Any, url: str, *, errors: list[str] | None = None, **options: Any) -> Any:
    """A new page of ``browser`` (``options``: :data:`PHONE`, :data:`LAPTOP`, or
    Playwright's ``new_page`` options) at ``url``; console errors and uncaught page
    errors are appended to ``errors`` when given."""
    page = browser.new_page(**options)
    if errors is not None:
        sink = errors

        def on_console(m: Any) -> None:
            if m.type == "error":
                sink.append(m.text)

        page.on("console", on_console)
        page.on("pageerror", lambda e: sink.append(str(e)))
    page.goto(url)
    return page
