"""The explorer as a lecture tool, in a real browser: Debian's chromium (headless, via
playwright) at 1600 × 1000 against ``vcnode-app serve`` on free 127.0.0.1 ports.

Checks, in one session (the page takes ~15 s to parse viser's client under SwiftShader):
the lecture layout puts the window-and-prediction plot, the torque strip, the eigenvalues and
the MPC plot on screen at once, none overlapping; the presentation scale's fonts are ≥ 16 px;
the arrow keys turn the camera when the 3-D view has the focus (the control) but not when a
slider has it, while the slider still moves g; slider -> plots time in the browser (printed);
the swing-up streams (the counter advances while the run is not finished, the first step
within a few seconds of the click); the finished swing-up has the true-dynamics reference
(iLQR) drawn in the MPC plot for the same pendulum and both returns shown; a parameter change
marks it stale; the step-through's next/back move through its stages. Screenshots go to the
test's tmp folder (``lecture_side_by_side.png``: everything on screen after a swing-up).
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Frame
from chromium import chromium_context, viser_frame
from serve_process import get_json, wait_for

pytestmark = pytest.mark.browser

WIDTH, HEIGHT = 1600, 1000
#: the label of the true-dynamics reference's series (app.views.REFERENCE_LABEL)
REFERENCE = "true dynamics (iLQR)"
#: the plots the lecture layout must show at once, by their (x axis, y axis) titles
PLOTS = {"window and prediction": ("", "θ (rad)"), "torque": ("time t (s), 0 = now", "N·m"),
         "eigenvalues": ("Re λ", "Im λ"), "MPC closed loop": ("time t (s)", "θ (rad)")}

#: in the viser page: the uPlot charts (viser's own testpoint registry) with these axis titles
#: (the MPC's time axis runs to 11 s, the identification's to 1.5 s)
FIND_CHART = """([x, y, mpc]) => Object.values(window.__viserTestpoints?.uplots ?? {}).map(e => e.chart)
  .find(c => c.axes[0]?.label === x && c.axes[1]?.label === y && (c.scales.x.max > 5) === mpc)"""

#: the part of a chart that is visible: its box cut by every scrolling or clipping ancestor
VISIBLE_BOX = """(chart) => { const r = chart.root.getBoundingClientRect();
  let [x0, y0, x1, y1] = [r.left, r.top, r.right, r.bottom];
  for (let el = chart.root.parentElement; el; el = el.parentElement) {
    const s = getComputedStyle(el);
    if (s.overflowX !== 'visible' || s.overflowY !== 'visible') { const b = el.getBoundingClientRect();
      x0 = Math.max(x0, b.left); y0 = Math.max(y0, b.top); x1 = Math.min(x1, b.right); y1 = Math.min(y1, b.bottom); } }
  return {x: r.left, y: r.top, width: r.width, height: r.height, visible: Math.max(0, x1 - x0) * Math.max(0, y1 - y0)}; }"""


def _chart_args(name: str) -> list[Any]:
    x, y = PLOTS[name]
    return [x, y, name == "MPC closed loop"]


def _session(url: str) -> dict[str, Any]:
    """The one tab's session (empty before the tab connects)."""
    sessions = get_json(f"{url}/api/sessions")
    assert len(sessions) <= 1, sessions
    return sessions[0] if sessions else {"identify_count": 0, "view": {}, "busy": True, "mpc_count": 0}



def _boxes(frame: Frame) -> dict[str, dict[str, float] | None]:
    return {name: frame.evaluate(f"""(args) => {{ const c = ({FIND_CHART})(args);
        return c ? ({VISIBLE_BOX})(c) : null; }}""", _chart_args(name)) for name in PLOTS}


def _on_screen(boxes: dict[str, dict[str, float] | None], offset: dict[str, float]) -> list[str]:
    """Problems with the plots' boxes (page coordinates): missing, clipped by a scrolling
    panel, outside the viewport, overlapping."""
    problems = []
    placed = {}
    for title, b in boxes.items():
        if b is None or b["width"] < 150 or b["height"] < 60:
            problems.append(f"{title}: missing or tiny {b}")
            continue
        if b["visible"] < 0.99 * b["width"] * b["height"]:
            problems.append(f"{title}: partly hidden (scrolled or clipped by its panel)")
        x0, y0 = b["x"] + offset["x"], b["y"] + offset["y"]
        x1, y1 = x0 + b["width"], y0 + b["height"]
        if x0 < 0 or y0 < 0 or x1 > WIDTH + 0.5 or y1 > HEIGHT + 0.5:
            problems.append(f"{title}: outside the viewport ({x0:.0f}, {y0:.0f})–({x1:.0f}, {y1:.0f})")
        placed[title] = (x0, y0, x1, y1)
    names = list(placed)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = placed[a], placed[b]
            if min(ax1, bx1) - max(ax0, bx0) > 0.5 and min(ay1, by1) - max(ay0, by0) > 0.5:
                problems.append(f"{a} overlaps {b}")
    return problems


def _camera(url: str) -> list[float] | None:
    return _session(url)["view"].get("camera_position")


def _settled_camera(url: str, quiet_s: float = 0.8, timeout: float = 20.0) -> list[float]:
    """The camera once it has not moved for ``quiet_s`` seconds."""
    deadline = time.time() + timeout
    last, since = _camera(url), time.time()
    while time.time() < deadline:
        time.sleep(0.1)
        now = _camera(url)
        if now != last:
            last, since = now, time.time()
        elif now is not None and time.time() - since >= quiet_s:
            return now
    raise AssertionError(f"the camera did not settle (last {last})")


def _hold(page: Any, key: str, seconds: float = 0.3) -> None:
    page.keyboard.down(key)
    time.sleep(seconds)
    page.keyboard.up(key)


@pytest.mark.slow  # about 1.5 minutes: viser's client under SwiftShader and a 10 s swing-up
def test_lecture_layout_keys_stream_and_stale(start_explorer, tmp_path: Path) -> None:
    server = start_explorer(recordings="off")
    url = server.url
    with chromium_context(tmp_path / "profile", WIDTH, HEIGHT) as ctx:
        page = ctx.new_page()
        page.goto(url + "/")
        assert "lecture" in page.evaluate("document.body.className")  # ≥ 1400 px: the page folds its sidebar
        wait_for("the first identification", lambda: _session(url)["identify_count"] >= 1, timeout=120)
        frame = viser_frame(page)
        offset = page.locator("#viser").bounding_box()
        assert offset is not None

        # -- the lecture layout: the four plots on screen at once, none overlapping
        def laid_out() -> bool:
            return not _on_screen(_boxes(frame), offset)

        try:
            wait_for("the lecture layout", laid_out, timeout=60, interval=0.5)
        finally:
            page.screenshot(path=str(tmp_path / "lecture_layout.png"))
            print("\nplot boxes:", _boxes(frame), _on_screen(_boxes(frame), offset))
        assert _on_screen(_boxes(frame), offset) == []
        ticks = frame.evaluate(f"""(args) => {{ const c = ({FIND_CHART})(args);
            return (c.axes[1]._values || []).map(String); }}""", _chart_args("MPC closed loop"))
        assert {"−π", "0", "π"} <= set(ticks), f"θ ticks in multiples of π, drawn: {ticks}"
        label_px = frame.evaluate("""() => parseFloat(getComputedStyle(
            [...document.querySelectorAll('label')].find(l => l.textContent.includes('g (m/s²)'))).fontSize)""")
        assert label_px >= 16, f"presentation scale: the slider's label is {label_px} px"

        # -- keys: the control (3-D view focused) turns the camera, a focused slider does not
        canvas = frame.locator("canvas").first.bounding_box()
        assert canvas is not None
        page.mouse.click(canvas["x"] + 0.5 * canvas["width"], canvas["y"] + 0.9 * canvas["height"])
        before = _settled_camera(url)
        _hold(page, "ArrowRight")
        turned = _settled_camera(url)
        assert np.max(np.abs(np.subtract(turned, before))) > 1e-2, "ArrowRight on the 3-D view should turn it"

        slider = frame.locator("[role=slider]").first
        slider.focus()
        g0 = _session(url)["params"]["g"]
        for _ in range(3):
            _hold(page, "ArrowRight")
        wait_for("the identification for g + 0.3", lambda: (lambda s: abs(s.get("identify", {}).get("g", 0) -
                 (g0 + 0.3)) < 1e-6 and not s["busy"])(_session(url)), timeout=60)
        after = _settled_camera(url)
        assert after == turned, f"keys in the slider moved the camera: {turned} -> {after}"

        # -- slider -> plots, measured in the browser
        ms = []
        for _ in range(5):
            frame.evaluate(f"""(args) => {{ const c = ({FIND_CHART})(args); const before = c.data;
                window.__dt = undefined; const t0 = performance.now();
                (function poll() {{ if (c.data !== before) window.__dt = performance.now() - t0;
                                    else requestAnimationFrame(poll); }})(); }}""", _chart_args("window and prediction"))
            slider.press("ArrowRight")
            frame.wait_for_function("() => window.__dt !== undefined", timeout=30_000)
            ms.append(frame.evaluate("() => window.__dt"))
            wait_for("the tab to be idle", lambda: not _session(url)["busy"], timeout=30)
        print(f"\nbrowser: slider -> window/prediction plot redrawn: median {np.median(ms):.0f} ms, "
              f"max {np.max(ms):.0f} ms over {len(ms)} key presses")

        # -- the swing-up streams as it computes
        button = frame.get_by_role("button", name=re.compile("Run MPC"))
        t_click = time.perf_counter()
        button.click()
        first = wait_for("the first streamed step", lambda: (_session(url)["view"].get("mpc_stream_step") or 0) >= 1,
                         timeout=30, interval=0.05)
        t_first = time.perf_counter() - t_click
        seen = []
        for _ in range(3):
            s = _session(url)
            seen.append((s["view"].get("mpc_stream_step"), s["mpc_count"]))
            time.sleep(1.0)
        page.screenshot(path=str(tmp_path / "lecture_mpc_streaming.png"))
        counter = frame.get_by_text(re.compile(r"step \d+ / 200")).first.text_content()
        print(f"browser: first streamed MPC step {t_first:.2f} s after the click; steps seen {seen}; "
              f"counter {counter!r}")
        assert first and all(count == 0 for _, count in seen), seen  # the run was not finished yet
        steps = [k for k, _ in seen]
        assert steps == sorted(steps) and steps[0] < steps[-1] < 200, steps
        done = wait_for("the swing-up", lambda: _session(url)["mpc_count"] >= 1, timeout=120)
        assert done

        # -- side by side: the same pendulum swung up with the true dynamics (iLQR), and both returns
        mpc = _session(url)["mpc"]
        assert "reference" in mpc, mpc
        ref = mpc["reference"]
        assert (ref["controller"], ref["g"], ref["m"], ref["l"]) == ("ilqr", mpc["g"], mpc["m"], mpc["l"])
        drawn = frame.evaluate(f"""(args) => {{ const c = ({FIND_CHART})(args);
            return c.series.map((s, i) => [s.label, c.data[i].filter(v => v !== null && isFinite(v)).length])
                           .filter(([label]) => label === {REFERENCE!r}).reduce((n, [, k]) => n + k, 0); }}""",
                               _chart_args("MPC closed loop"))
        assert drawn > 100, f"the iLQR curve has {drawn} points in the MPC plot"
        returns = frame.get_by_text(re.compile(r"true dynamics \(iLQR\) -?\d+\.\d")).first
        returns.wait_for(timeout=10_000)
        text = returns.text_content() or ""
        assert f"{-ref['total_cost']:.1f}" in text and f"{-mpc['total_cost']:.1f}" in text, text
        page.screenshot(path=str(tmp_path / "lecture_side_by_side.png"))
        print(f"browser: returns shown {text!r}")

        # -- a parameter change marks the finished swing-up stale
        frame.locator("[role=slider]").nth(1).focus()  # m
        page.keyboard.press("ArrowRight")
        wait_for("the stale mark", lambda: _session(url)["view"].get("mpc_stale") is True, timeout=30)
        stale = frame.locator("p", has_text=re.compile(r"stale: this swing-up ran with g = [\d.]+ m/s², m = 1\.00 kg"))
        stale.first.wait_for(timeout=10_000)
        page.screenshot(path=str(tmp_path / "lecture_stale.png"))

        # -- the step-through: next enters "Excite", then "Identify" (its line says what to notice)
        step = frame.get_by_role("button", name="next ▶")
        step.click()
        frame.get_by_text(re.compile(r"1 / 4 · Excite")).first.wait_for(timeout=10_000)
        step.click()
        frame.get_by_text(re.compile(r"2 / 4 · Identify")).first.wait_for(timeout=10_000)
        wait_for("the Identify stage", lambda: _session(url)["view"].get("stage") == "Identify", timeout=20)
        frame.get_by_role("button", name="◀ back").click()
        frame.get_by_text(re.compile(r"1 / 4 · Excite")).first.wait_for(timeout=10_000)
    assert server.stop() is not None
