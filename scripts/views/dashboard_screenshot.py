"""The dashboard screenshots in docs/img (dashboard.png, dashboard-invalid.png).

Renders one period of the benchmark's two-marker motion (24 pairs), plays it at 6 fps
through the live runner with the dashboard, opens the page in headless Chromium at a
390x844 phone viewport (device scale 2), screenshots it VALID, then freezes the left
camera (its last image repeated) and screenshots it INVALID.

    python scripts/views/dashboard_screenshot.py docs/img
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from stereodist.bench.live import TARGET_SPECS, render_frames
from stereodist.errors import EndOfStreamError
from stereodist.live.runner import run_live
from stereodist.outputs.dashboard import DashboardPublisher
from stereodist.sources.base import FramePair, Source

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


class Player(Source):
    kind = "screenshot"

    def __init__(self, frames, fps):
        super().__init__()
        self.frames, self.period = frames, 1.0 / fps
        self.freeze, self.stop = threading.Event(), threading.Event()
        self._last = None

    @property
    def clock(self):
        return "monotonic"

    @property
    def is_live(self):
        return True

    def _open(self):
        self._t0 = time.monotonic()

    def _close(self):
        pass

    def _properties(self):
        return {"fps": 1.0 / self.period}

    def _read(self, index):
        if self.stop.is_set():
            raise EndOfStreamError("stopped")
        t = self._t0 + index * self.period
        time.sleep(max(0.0, t - time.monotonic()))
        left, right = self.frames[index % len(self.frames)]
        if self.freeze.is_set() and self._last is not None:
            left = self._last
        self._last = left
        return FramePair(index=index, left=left, right=right, t_left_s=t, t_right_s=t)


def main(out: Path) -> None:
    from playwright.sync_api import sync_playwright

    rig, frames = render_frames("markers", n=24)
    src = Player(frames, fps=6.0)
    dash = DashboardPublisher("127.0.0.1", 0, rig)
    th = threading.Thread(
        target=run_live,
        args=(src, rig, TARGET_SPECS["markers"]),
        kwargs={"publishers": [dash], "duration_s": 120.0},
        daemon=True,
    )
    th.start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": 390, "height": 844}, device_scale_factor=2)
            page.goto(dash.url)
            page.wait_for_selector('#banner[data-state="VALID"]', timeout=20000)
            page.wait_for_timeout(9000)  # most of the 10 s plot filled
            page.screenshot(path=str(out / "dashboard.png"))
            src.freeze.set()
            page.wait_for_selector('#banner[data-state="INVALID"]', timeout=5000)
            page.wait_for_timeout(800)
            page.screenshot(path=str(out / "dashboard-invalid.png"))
            browser.close()
    finally:
        src.stop.set()
        th.join(10)
        dash.close()


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img"))
