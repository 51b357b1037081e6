"""The cart-pole in a real browser: Debian's chromium (headless, via playwright) at 1600 × 1000
against ``vcnode-app serve`` on free 127.0.0.1 ports.

In one session (viser's client takes ~15 s to parse under SwiftShader): the system selector
switches the tab to the cart-pole; its plots are drawn (the charts titled ``x (m)`` hold finite
points) while the pendulum's are gone, and the 3-D view is not blank; ArrowRight on the first
slider (the cart-pole's g) identifies again and redraws the θ plot (slider -> plot time
printed); *Run MPC* streams the swing-up (a controlled step arrives before the run ends);
switching back brings the pendulum's plots, and its g slider still identifies. Screenshots go
to the test's tmp folder (``cartpole.png``, ``cartpole_mpc.png``, ``pendulum_again.png``).
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import Frame
from chromium import chromium_context
from serve_process import get_json, wait_for

pytestmark = pytest.mark.browser


#: the drawn charts: y axis title and the number of finite points of their series, per chart
CHARTS = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(e => e.chart).map(c =>
  [c.axes[1]?.label, c.data.slice(1).reduce((n, s) => n + s.filter(v => v !== null && isFinite(v)).length, 0)])"""
#: the cart-pole identification's θ chart (its x axis ends at 0.6 s; the swing-up's at 12 s)
FIND_THETA = """() => Object.values(window.__viserTestpoints?.uplots ?? {}).map(e => e.chart)
  .find(c => c.axes[1]?.label === "θ (rad)" && c.scales.x.max < 5)"""


def _tab(url: str) -> dict[str, Any]:
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "system": None, "view": {}}


def _cartpole(url: str) -> dict[str, Any]:
    return _tab(url).get("cartpole") or {"identify_count": 0, "view": {}, "busy": True, "mpc_count": 0}


def _charts(frame: Frame) -> dict[str, int]:
    """y axis title -> finite points over the mounted charts with that title."""
    out: dict[str, int] = {}
    for title, points in frame.evaluate(CHARTS):
        out[title] = out.get(title, 0) + int(points)
    return out


def _pick_system(frame: Frame, label: str) -> None:
    """Choose ``label`` in the tab's system selector (viser's searchable Mantine select)."""
    for_id = frame.locator("label", has_text=re.compile("^system$")).first.get_attribute("for")
    frame.locator(f"[id='{for_id}']").click()
    frame.get_by_role("option", name=label).click()


def _blankness(path: Path) -> tuple[float, int]:
    img = np.asarray(Image.open(path).convert("RGB"))
    return float(img.std()), int(len(np.unique(img.reshape(-1, 3), axis=0)))


@pytest.mark.slow  # about a minute: viser's client under SwiftShader and a streamed swing-up
def test_cartpole_in_chromium_and_back(start_explorer, tmp_path: Path) -> None:
    server = start_explorer(recordings="off")
    url = server.url
    with chromium_context(tmp_path / "profile", 1600, 1000) as ctx:
        page = ctx.new_page()
        page.goto(url + "/")
        wait_for("the pendulum's first identification", lambda: _tab(url)["identify_count"] >= 1, timeout=120)
        page.wait_for_function("document.getElementById('viser').src.includes('/viser/')", timeout=30_000)
        frame = page.locator("#viser").element_handle().content_frame()
        assert frame is not None
        frame.wait_for_function("() => !!window.__viserTestpoints?.uplots", timeout=60_000)
        wait_for("the pendulum's plots", lambda: _charts(frame).get("N·m", 0) > 0, timeout=60)
        assert "x (m)" not in _charts(frame)

        # -- the cart-pole: its plots drawn, the pendulum's gone, the 3-D view drawn
        _pick_system(frame, "cart-pole")
        wait_for("the cart-pole's identification", lambda: _cartpole(url)["view"].get("cartpole_plots_drawn"),
                 timeout=60)
        wait_for("the cart-pole's x plots drawn", lambda: _charts(frame).get("x (m)", 0) > 60, timeout=30)
        charts = _charts(frame)
        assert "N·m" not in charts and charts.get("F (N)", 0) >= 60, charts
        assert _tab(url)["system"] == "cartpole"
        time.sleep(1.0)
        page.screenshot(path=str(tmp_path / "cartpole.png"))
        frame.locator("canvas").first.screenshot(path=str(tmp_path / "canvas.png"))
        std, colours = _blankness(tmp_path / "canvas.png")
        assert std > 5.0 and colours > 50, f"the cart-pole's 3-D view looks blank: std {std:.1f}, {colours} colours"

        # -- a slider (the first one now is the cart-pole's g): identified again and redrawn
        slider = frame.locator("[role=slider]").first
        slider.focus()
        ms = []
        for k in range(3):  # timed in the browser, as tests/test_lecture_browser.py times the pendulum's
            frame.evaluate(f"""() => {{ const c = ({FIND_THETA})(); const before = c.data;
                window.__dt = undefined; const t0 = performance.now();
                (function poll() {{ if (c.data !== before) window.__dt = performance.now() - t0;
                                    else requestAnimationFrame(poll); }})(); }}""")
            slider.press("ArrowRight")
            frame.wait_for_function("() => window.__dt !== undefined", timeout=30_000)
            ms.append(frame.evaluate("() => window.__dt"))
            g = round(9.8 + 0.1 * (k + 1), 6)
            wait_for(f"the cart-pole identified at g = {g}", lambda: _cartpole(url)["view"].get("identify_shown_g")
                     == pytest.approx(g) and not _cartpole(url)["busy"], timeout=60)
        print(f"\nbrowser: cart-pole slider -> θ plot redrawn: median {np.median(ms):.0f} ms, max {np.max(ms):.0f} ms "
              f"over {len(ms)} key presses")
        assert _cartpole(url)["params"]["g"] == pytest.approx(10.1)

        # -- the swing-up streams
        t_click = time.perf_counter()
        frame.get_by_role("button", name=re.compile(r"Run MPC \(cart-pole")).click()
        wait_for("a controlled step streamed", lambda: (_cartpole(url)["view"].get("mpc_stream_step") or 0) > 31,
                 timeout=60, interval=0.05)
        first = time.perf_counter() - t_click
        assert _cartpole(url)["mpc_count"] == 0  # streamed while it runs, not after
        wait_for("the streamed steps drawn", lambda: frame.get_by_text(re.compile(r"step \d+ / 500")).count() > 0,
                 timeout=20)
        time.sleep(1.0)
        page.screenshot(path=str(tmp_path / "cartpole_mpc.png"))
        print(f"browser: a controlled cart-pole step (> 30) streamed {first:.2f} s after the click")

        # -- back to the pendulum: its plots again, its slider still identifies
        _pick_system(frame, "pendulum")
        wait_for("the pendulum shown", lambda: _tab(url)["system"] == "pendulum", timeout=30)
        wait_for("the pendulum's plots again", lambda: (lambda c: c.get("N·m", 0) > 0 and "x (m)" not in c)(
            _charts(frame)), timeout=30)
        g0 = _tab(url)["params"]["g"]
        pendulum_slider = frame.locator("[role=slider]").first
        pendulum_slider.focus()
        pendulum_slider.press("ArrowRight")
        wait_for("the pendulum identified again", lambda: abs(_tab(url).get("identify", {}).get("g", 0) - (g0 + 0.1))
                 < 1e-6, timeout=60)
        assert _cartpole(url)["params"]["g"] == pytest.approx(10.1)
        time.sleep(1.0)
        page.screenshot(path=str(tmp_path / "pendulum_again.png"))
    assert server.stop() is not None
