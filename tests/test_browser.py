"""The explorer in a real browser: Debian's chromium (headless, via playwright) against
``vcnode-app serve`` on free 127.0.0.1 ports.

Checks: the page loads and embeds the viser client, which connects (a session appears);
ArrowRight on the gravity slider changes g and, with it, the identified eigenvalues and the
prediction (read back through ``/api/sessions``); a second tab has its own state; the MPC
button runs a swing-up; the 3D canvas is not blank (screenshot under the test's tmp dir);
recordings are listed while open and complete after SIGTERM.
"""

from __future__ import annotations

import signal
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from chromium import chromium_context
from serve_process import get_json, start_serve, wait_for

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    recordings = tmp_path_factory.mktemp("recordings")
    proc, url, _ = start_serve(recordings)
    info = {"url": url, "proc": proc, "recordings": recordings}
    yield info
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)


def _sessions(url: str) -> list[dict[str, Any]]:
    return get_json(f"{url}/api/sessions")


def _blankness(path: Path) -> tuple[float, int]:
    """(standard deviation of the pixel values, number of distinct colours) of a PNG."""
    img = np.asarray(Image.open(path).convert("RGB"))
    return float(img.std()), int(len(np.unique(img.reshape(-1, 3), axis=0)))


@pytest.mark.slow  # about a minute: chromium parses viser's client for ~15 s under SwiftShader
def test_explorer_in_chromium(server: dict[str, Any], tmp_path: Path) -> None:
    url = server["url"]
    with chromium_context(tmp_path / "profile", 1400, 1000) as ctx:
        page = ctx.new_page()
        page.goto(url + "/")
        assert "explorer" in page.title() and page.locator("iframe#viser").count() == 1
        first = wait_for("the viser client to connect and identify",
                      lambda: [s for s in _sessions(url) if s["identify_count"] >= 1])[0]
        before = first["identify"]
        assert first["params"]["g"] == pytest.approx(10.0) and before["g"] == pytest.approx(10.0)

        viser = page.frame_locator("#viser")
        gravity = viser.locator("[role=slider]").first
        gravity.focus()
        for _ in range(3):
            gravity.press("ArrowRight")

        def moved() -> dict[str, Any] | None:
            s = next(s for s in _sessions(url) if s["id"] == first["id"])
            ident = s.get("identify", {})
            return s if abs(ident.get("g", 0.0) - 10.3) < 1e-6 and not s["busy"] else None

        after = wait_for("the identification for g = 10.3", moved)
        assert after["params"]["g"] == pytest.approx(10.3)
        ident = after["identify"]
        assert ident["eigenvalues"] != before["eigenvalues"]
        assert ident["pred_theta"] != before["pred_theta"]
        assert ident["true_frequency"] == pytest.approx(np.sqrt(3 * 10.3 / 2))

        # the page lists this tab's recording (open, still being written); at ≥ 1400 px the
        # lecture layout folds the model card and recordings away: unfold them
        if "side-folded" in page.evaluate("document.body.className"):
            page.click("#toggle-side")
        page.click("#refresh-recordings")
        page.wait_for_selector("#recordings a", timeout=10_000)
        listed = get_json(f"{url}/api/recordings")["recordings"]
        assert any(r["active"] for r in listed)
        href = page.locator("#recordings a").first.get_attribute("href")
        with urllib.request.urlopen(url + href, timeout=10) as r:  # the download link works
            assert r.status == 200 and len(r.read()) > 0

        # the 3D view is drawn
        time.sleep(1.0)
        shot = tmp_path / "explorer.png"
        page.screenshot(path=str(shot))
        canvas = tmp_path / "canvas.png"
        viser.locator("canvas").first.screenshot(path=str(canvas))
        std, colours = _blankness(canvas)
        assert std > 5.0 and colours > 50, f"canvas looks blank: std {std:.1f}, {colours} colours ({shot})"

        # a second tab has its own session and state
        page2 = ctx.new_page()
        page2.goto(url + "/")
        second = wait_for("the second tab", lambda: [s for s in _sessions(url)
                                                  if s["id"] != first["id"] and s["identify_count"] >= 1])[0]
        assert second["params"]["g"] == pytest.approx(10.0)
        mine = next(s for s in _sessions(url) if s["id"] == first["id"])
        assert mine["params"]["g"] == pytest.approx(10.3)

        # the swing-up runs from the GUI
        mpc_button = viser.locator("button", has_text="Run MPC")
        mpc_button.focus()
        mpc_button.press("Enter")
        done = wait_for("the MPC episode", lambda: next(
            (s for s in _sessions(url) if s["id"] == first["id"] and s["mpc_count"] >= 1), None), timeout=90)
        assert done["mpc"]["steps"] == 200 and done["mpc"]["g"] == pytest.approx(10.3)
        assert done["mpc"]["excitation"] == "pump"
        time.sleep(2.0)  # playback: plan and trail in the scene
        page.screenshot(path=str(tmp_path / "explorer_mpc.png"))

    # SIGTERM: clean exit, every tab's recording flushed into a readable file
    proc = server["proc"]
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    files = sorted(server["recordings"].glob("*.rrd"))
    assert len(files) == 2, files
    from rerun.chunk import RrdReader

    rows = {}
    for f in files:
        store = RrdReader(str(f)).stream().collect()
        rows[f.name] = {
            "identify": len(store.reader(index="step", contents="/eigenvalues/identified").to_pandas()),
            "mpc": sum(line.startswith("/mpc/summary ") for line in store.summary().splitlines()),
        }
    # the first tab: g = 10 and 10.3 identified (at least), one MPC episode; the second: g = 10
    assert sorted((r["identify"] >= 2, r["mpc"]) for r in rows.values()) == [(False, 0), (True, 1)], rows
