"""The explorer in a real browser: Debian's chromium (headless, via playwright) against
``vcnode-app serve`` on free 127.0.0.1 ports.

Checks: the page loads and embeds the viser client, which connects (a session appears);
ArrowRight on the gravity slider changes g and, with it, the identified eigenvalues and the
prediction (read back through ``/api/sessions``); a second tab has its own state; the MPC
button runs a swing-up; the 3D canvas is not blank (screenshot under the test's tmp dir);
recordings are listed while open and complete after SIGTERM.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import sync_playwright

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]
VCNODE_APP = shutil.which("vcnode-app") or str(Path(sys.executable).with_name("vcnode-app"))


def _get(url: str) -> Any:
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.load(r)


def _wait(what: str, check: Callable[[], Any], timeout: float = 60.0) -> Any:
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.25)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    recordings = tmp_path_factory.mktemp("recordings")
    env = {**os.environ, "MUJOCO_GL": "egl", "RERUN_ANALYTICS": "0"}
    proc = subprocess.Popen([VCNODE_APP, "serve", "--port", "0", "--viser-port", "0", "--recordings", str(recordings)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    url, lines, deadline = None, [], time.time() + 120
    while url is None and time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if line.startswith("vcnode explorer: http://"):
            url = line.split()[2].rstrip("/")
    if url is None:
        proc.kill()
        raise AssertionError("server did not start:\n" + "".join(lines) + (proc.stderr.read() if proc.stderr else ""))
    info = {"url": url, "proc": proc, "recordings": recordings}
    yield info
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)


def _sessions(url: str) -> list[dict[str, Any]]:
    return _get(f"{url}/api/sessions")


def _blankness(path: Path) -> tuple[float, int]:
    """(standard deviation of the pixel values, number of distinct colours) of a PNG."""
    img = np.asarray(Image.open(path).convert("RGB"))
    return float(img.std()), int(len(np.unique(img.reshape(-1, 3), axis=0)))


@pytest.mark.slow  # about a minute: chromium parses viser's client for ~15 s under SwiftShader
def test_explorer_in_chromium(server: dict[str, Any], tmp_path: Path) -> None:
    url = server["url"]
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is needed: apt-get install -y chromium (scripts/test.sh does it)"
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=chromium, headless=True,
                                                   args=CHROMIUM_FLAGS, viewport={"width": 1400, "height": 1000})
        try:
            page = ctx.new_page()
            page.goto(url + "/")
            assert "explorer" in page.title() and page.locator("iframe#viser").count() == 1
            first = _wait("the viser client to connect and identify",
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

            after = _wait("the identification for g = 10.3", moved)
            assert after["params"]["g"] == pytest.approx(10.3)
            ident = after["identify"]
            assert ident["eigenvalues"] != before["eigenvalues"]
            assert ident["pred_theta"] != before["pred_theta"]
            assert ident["true_frequency"] == pytest.approx(np.sqrt(3 * 10.3 / 2))

            # the page lists this tab's recording (open, still being written)
            page.click("#refresh-recordings")
            page.wait_for_selector("#recordings a", timeout=10_000)
            listed = _get(f"{url}/api/recordings")["recordings"]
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
            second = _wait("the second tab", lambda: [s for s in _sessions(url)
                                                      if s["id"] != first["id"] and s["identify_count"] >= 1])[0]
            assert second["params"]["g"] == pytest.approx(10.0)
            mine = next(s for s in _sessions(url) if s["id"] == first["id"])
            assert mine["params"]["g"] == pytest.approx(10.3)

            # the swing-up runs from the GUI
            mpc_button = viser.locator("button", has_text="Run MPC")
            mpc_button.focus()
            mpc_button.press("Enter")
            done = _wait("the MPC episode", lambda: next(
                (s for s in _sessions(url) if s["id"] == first["id"] and s["mpc_count"] >= 1), None), timeout=90)
            assert done["mpc"]["steps"] == 200 and done["mpc"]["g"] == pytest.approx(10.3)
            time.sleep(2.0)  # playback: plan and trail in the scene
            page.screenshot(path=str(tmp_path / "explorer_mpc.png"))
        finally:
            ctx.close()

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
