"""The page in a real browser (headless Chromium driven by Playwright) during a simulated mission.

``labdrone run trees/student_mission.xml --web 127.0.0.1:0 --record DIR`` flies in a subprocess,
paced to the wall clock; two browser contexts are two students. Then ``labdrone report DIR --web``
replays the record in the same browser. Skipped, with the reason, when Chromium (``/usr/bin/chromium``,
Debian's package) or Playwright's Python package is missing; Playwright's own browsers are never
used or downloaded.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from labdrone.executive.web import mint_token
from labdrone.lab import default_lab_path, load_lab

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TREE = Path(__file__).resolve().parents[3] / "labdrone" / "trees" / "student_mission.xml"
SECRET = "secret-of-the-browser-test"

playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright's Python package is not installed "
                                                                   "(pip install playwright; no browser download)")
if not os.access(CHROMIUM, os.X_OK):
    pytest.skip(f"{CHROMIUM} is missing (apt-get install -y chromium)", allow_module_level=True)

pytestmark = [pytest.mark.slow, pytest.mark.network]


class Proc:
    """A labdrone subprocess whose output is read on a thread (the pipe never fills)."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.p = subprocess.Popen([sys.executable, "-m", "labdrone.executive.cli", *args], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, env=env)
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> re.Match:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for line in list(self.lines):
                m = re.search(pattern, line)
                if m:
                    return m
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r}; output:\n" + "\n".join(self.lines))

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.p.kill()


def green_outline_box(png: bytes) -> tuple[tuple[int, int, int, int], tuple[int, int]]:
    """(x0, y0, x1, y1) of the page's outline colour (#00ff00) in a screenshot, and its (w, h)."""
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    b, g, r = (image[..., k].astype(int) for k in range(3))
    ys, xs = np.nonzero((g > 180) & (r < 90) & (b < 90))
    assert xs.size > 50, "no outline drawn on the camera view"
    return (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())), (image.shape[1], image.shape[0])


def statuses(page) -> list[str]:
    return page.evaluate("() => [...document.querySelectorAll('#tree g.bt-node')].map(g => g.dataset.status || '')")


def test_students_watch_command_and_hand_over_control_then_the_record_replays(tmp_path):
    """The page loads; frames change; tree colours change as it ticks; a click starts the inspection
    and the stage advances; a second student is refused control with the message shown and takes
    it when the first leaves; a screenshot during the inspection (kept in the record) shows the
    outline in the middle third; the finished record replays on the same page."""
    expect = playwright_api.expect
    record = tmp_path / "record"
    env = dict(os.environ, LABDRONE_WEB_SECRET=SECRET)
    run = Proc(["run", str(TREE), "--web", "127.0.0.1:0", "--record", str(record), "--inspect-s", "5",
                "--video", str(record / "camera.mp4"), "--quiet", "--max-time", "240"], env)
    replay = None
    try:
        url = run.wait_for(r"web: (http://\S+)").group(1)
        alice = mint_token(SECRET.encode(), "alice", expires_unix=time.time() + 900)
        bob = mint_token(SECRET.encode(), "bob", expires_unix=time.time() + 900)
        with playwright_api.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
            ctx_a = browser.new_context(viewport={"width": 1400, "height": 1000})
            page_a = ctx_a.new_page()
            errors: list[str] = []
            page_a.on("pageerror", lambda e: errors.append(str(e)))
            page_a.goto(url + "#token=" + alice)
            expect(page_a.locator("#access")).to_contain_text("You are in control", timeout=20_000)
            expect(page_a.locator("#stage")).to_have_text("IDLE", timeout=20_000)

            # live frames change
            expect(page_a.locator("#frame-seq")).not_to_have_text("-", timeout=20_000)
            seq0 = int(page_a.inner_text("#frame-seq"))
            page_a.wait_for_timeout(1000)
            seq1 = int(page_a.inner_text("#frame-seq"))
            assert seq1 > seq0 + 10, (seq0, seq1)  # ~30 frames a second
            idle_tree = statuses(page_a)
            assert "running" in idle_tree  # waiting for the start: the wait node runs
            rgb = page_a.evaluate("() => getComputedStyle(document.querySelector('#tree g.s-R rect')).fill")
            assert rgb == "rgb(255, 193, 7)"

            # a second student: refused, with the message shown
            ctx_b = browser.new_context(viewport={"width": 1400, "height": 1000})
            page_b = ctx_b.new_page()
            page_b.goto(url + "#token=" + bob)
            expect(page_b.locator("#access")).to_contain_text("place 1 in the queue", timeout=20_000)
            page_b.click("#btn-start")
            refused = page_b.locator("#acks li").first
            expect(refused).to_have_attribute("data-result", "REFUSED", timeout=10_000)
            expect(refused).to_contain_text("another student controls the drone")
            expect(page_b.locator("#stage")).to_have_text("IDLE")

            # the first starts an inspection by clicking
            page_a.select_option("#instrument", "oscilloscope")
            page_a.fill("#inspect-s", "5")
            page_a.click("#btn-start")
            expect(page_a.locator("#acks li[data-result=IN_PROGRESS]")).to_have_count(1, timeout=10_000)
            expect(page_a.locator("#acks li[data-result=ACCEPTED]")).to_have_count(1, timeout=15_000)
            expect(page_a.locator("#stage")).to_have_text("INITIALISE", timeout=15_000)
            flying_tree = statuses(page_a)
            assert flying_tree != idle_tree
            expect(page_a.locator("#stage")).to_have_text("DETECT", timeout=60_000)
            expect(page_a.locator("#stages li.done")).to_have_count(1)
            expect(page_a.locator("#stage")).to_have_text("INSPECT", timeout=90_000)
            assert statuses(page_a) not in (idle_tree, flying_tree)
            page_a.wait_for_timeout(1500)

            # the inspection, seen: the outline in the middle third (around the optical axis)
            camera_png = page_a.locator("#video").screenshot()
            page_a.screenshot(path=str(record / "web_inspection.png"))
            (record / "web_inspection_camera.png").write_bytes(camera_png)
            (x0, y0, x1, y1), (w, h) = green_outline_box(camera_png)
            cam = load_lab(default_lab_path()).front_camera
            cy = cam.cy * h / cam.height  # the AR.Drone's calibrated principal point: 136 px of 360
            assert w / 3 <= x0 and x1 <= 2 * w / 3, ((x0, x1), w)
            assert cy - h / 6 <= y0 and y1 <= cy + h / 6, ((y0, y1), h, cy)

            # the first leaves: control passes to the second, whose command now reaches the bridge
            ctx_a.close()
            expect(page_b.locator("#access")).to_contain_text("You are in control", timeout=10_000)
            page_b.click("#btn-release")
            answered = page_b.locator("#acks li").first
            expect(answered).not_to_have_attribute("data-result", "REFUSED", timeout=10_000)
            expect(answered).to_contain_text("release teacher")
            expect(page_b.locator("#stage")).to_have_text("LAND", timeout=120_000)
            assert not errors, errors
            assert run.p.wait(timeout=120) == 0, "\n".join(run.lines)
            assert (record / "web" / "tree.svg").is_file() and (record / "camera.mp4").is_file()

            # the record, replayed on the same page
            replay = Proc(["report", str(record), "--web", "127.0.0.1:0"], env)
            replay_url = replay.wait_for(r"web: replaying .* at (http://\S+)").group(1)
            page_r = browser.new_context(viewport={"width": 1400, "height": 1000}).new_page()
            page_r.goto(replay_url)
            expect(page_r.locator("#mode")).to_contain_text("replay", timeout=20_000)
            expect(page_r.locator("#replay-panel")).to_be_visible()
            expect(page_r.locator("#controls-panel")).to_be_hidden()
            page_r.select_option("#speed", "4")
            expect(page_r.locator("#frame-seq")).not_to_have_text("-", timeout=20_000)
            seen_stages, seqs = set(), set()
            for _ in range(40):
                seen_stages.add(page_r.inner_text("#stage"))
                seqs.add(page_r.inner_text("#frame-seq"))
                page_r.wait_for_timeout(250)
            assert len(seqs) > 10 and len(seen_stages & {"IDLE", "INITIALISE", "DETECT", "INSPECT"}) >= 3, \
                (seqs, seen_stages)
            assert "success" in statuses(page_r)
            browser.close()
    finally:
        run.stop()
        if replay is not None:
            replay.stop()
