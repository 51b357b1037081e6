"""The window-length slider in a real browser: Debian's chromium (headless, via playwright) against
``vcnode-app serve`` on free 127.0.0.1 ports (the shipped default model).

The slider is in the page's control panel; moving it with the keyboard re-identifies from the
last N steps (read back through ``/api/sessions``), the readout under it gives the new window
length and posterior width, and the window-and-prediction chart draws the steps the model did
not read in their own grey series.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from chromium import chromium_context, viser_frame
from serve_process import get_json, wait_for

pytestmark = pytest.mark.browser

LABEL = "window length N (steps)"
#: the slider whose row carries LABEL: marked so playwright can find it
MARK_SLIDER = """(label) => { const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return false;
  for (let el = l.parentElement; el; el = el.parentElement) { const s = el.querySelector('[role=slider]');
    if (s) { s.setAttribute('data-test', 'window-length'); return true; } }
  return false; }"""
#: finite points of the identification chart's series labelled so (its time axis ends at 1.5 s)
UNREAD_POINTS = """(label) => { const c = Object.values(window.__viserTestpoints?.uplots ?? {}).map(e => e.chart)
  .find(c => c.axes[1]?.label === 'θ (rad)' && c.scales.x.max < 5);
  if (!c) return -1;
  return c.series.map((s, i) => [s.label, (c.data[i] || []).filter(v => v !== null && isFinite(v)).length])
    .filter(([l]) => l === label).reduce((n, [, k]) => n + k, 0); }"""


def _session(url: str) -> dict[str, Any]:
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "busy": True}


def _identified(url: str, n: int) -> dict[str, Any] | None:
    s = _session(url)
    return s if s.get("identify", {}).get("window_length") == n and not s["busy"] else None



def test_the_slider_moves_the_window_length_and_the_readout(start_explorer, tmp_path: Path) -> None:
    server = start_explorer(recordings="off")
    url = server.url
    with chromium_context(tmp_path / "profile", 1200, 900) as ctx:
        page = ctx.new_page()
        page.goto(url + "/")
        full = wait_for("the first identification", lambda: _identified(url, 30), timeout=120)["identify"]
        frame = viser_frame(page)
        frame.locator("p", has_text=re.compile(r"identified from the last 30 of 30 steps")).first.wait_for(
            timeout=30_000)
        assert frame.evaluate(UNREAD_POINTS, "window, not read") == 0  # all 30 steps read

        frame.wait_for_function(f"() => ({MARK_SLIDER})({LABEL!r})", timeout=30_000)
        slider = frame.locator("[data-test=window-length]")
        assert slider.get_attribute("aria-valuemax") == "30" and slider.get_attribute("aria-valuenow") == "30"
        slider.focus()
        slider.press("Home")  # to the smallest window: 1 step
        one = wait_for("the identification from 1 step", lambda: _identified(url, 1), timeout=60)
        assert one["params"]["window_length"] == 1 and one["params"]["g"] == pytest.approx(10.0)
        width = one["identify"]["posterior_width"]
        assert width > 3 * full["posterior_width"], (width, full["posterior_width"])
        readout = frame.locator("p", has_text=re.compile(r"identified from the last 1 of 30 steps")).first
        readout.wait_for(timeout=30_000)
        assert f"{width:.3f}" in (readout.text_content() or "")
        # the chart draws the 29 steps (and the one they meet) the model did not read
        frame.wait_for_function(f"() => ({UNREAD_POINTS})('window, not read') >= 29", timeout=30_000)

        slider.press("ArrowRight")
        two = wait_for("the identification from 2 steps", lambda: _identified(url, 2), timeout=60)
        assert two["identify"]["pred_theta"] != one["identify"]["pred_theta"]
        frame.locator("p", has_text=re.compile(r"identified from the last 2 of 30 steps")).first.wait_for(
            timeout=30_000)
        page.screenshot(path=str(tmp_path / "window_length_2.png"))
    assert server.stop() is not None
