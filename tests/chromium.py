"""Debian's chromium through playwright, for the browser tests (never ``playwright install``)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from playwright.sync_api import BrowserContext, Frame, Page, sync_playwright

#: headless, and nothing that reaches outside 127.0.0.1
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]


@contextmanager
def chromium_context(profile: Path, width: int, height: int) -> Iterator[BrowserContext]:
    """A headless chromium context with its profile in ``profile`` and a ``width`` × ``height``
    viewport (px), closed on exit."""
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is needed: apt-get install -y chromium (scripts/test.sh does it)"
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(profile), executable_path=chromium, headless=True,
                                                   args=CHROMIUM_FLAGS, viewport={"width": width, "height": height})
        try:
            yield ctx
        finally:
            ctx.close()


def viser_frame(page: Page) -> Frame:
    """The explorer page's iframe once it shows viser's client (served at /viser/)."""
    page.wait_for_function("document.getElementById('viser').src.includes('/viser/')", timeout=30_000)
    frame = page.locator("#viser").element_handle().content_frame()
    assert frame is not None
    frame.wait_for_function("() => location.pathname === '/viser/' && !!window.__viserTestpoints", timeout=60_000)
    return frame
