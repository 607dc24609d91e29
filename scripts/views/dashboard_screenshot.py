"""The dashboard screenshots in docs/img, from a real headless Chromium on the drinking
scene.

Renders the simulator's drinking approach (``sim.drinking.write_drinking``: 61 pairs at
15 fps, the cup from 80 mm to the lips, a hand over the rim in the left view on pairs
20-35; the true rig), plays it back and forth at 15 fps (approach, then the same frames
backwards: the cup leaving) through the live runner with ``--targets
cup-rim,fixed:MOUTH,name=mouth`` and the dashboard, opens the page in Chromium and
takes:

- ``dashboard.png`` (390x844 phone, device scale 2): VALID, the cup approaching, closer
  than 25 mm, a time to contact shown;
- ``dashboard-invalid.png`` (phone): INVALID while the hand hides the rim, the details
  (the technical reasons) opened with a tap;
- ``dashboard-leaving.png`` (phone): the cup moving away;
- ``dashboard-laptop.png`` (1280x800): VALID, approaching;
- ``dashboard-nodata.png`` (phone): the source stopped: NO DATA, no speed, the picture
  marked not current.

The pages connect after ~12 s of play, so the chart shows history the server kept.

    python scripts/views/dashboard_screenshot.py docs/img [--cache DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

from stereodist.live.runner import run_live
from stereodist.outputs.dashboard import DashboardPublisher
from stereodist.outputs.dashboard.headless import LAPTOP, PHONE, launch, open_page
from stereodist.rig import StereoRig
from stereodist.sources.memory import PlayedPairs, decode_video_pairs

FPS = 15.0
HAND = (20, 36)


def drinking_frames(cache: Path):
    """(rig, frames [(left, right)], truth) of the drinking approach, rendered once."""
    from stereodist.sim.drinking import DrinkingScene, write_drinking

    if not (cache / "truth.json").is_file():
        still = DrinkingScene(head_motion_mm=(0, 0, 0), head_motion_deg=(0, 0, 0))
        write_drinking(
            cache, 61, scene=still, fps=FPS, faults=f"hand:left:{HAND[0]}-{HAND[1]}", seed=13
        )
    truth = json.loads((cache / "truth.json").read_text())
    frames = decode_video_pairs(cache / "left.avi", cache / "right.avi")
    return StereoRig.load(cache / "rig_truth.yaml"), frames, truth


def look(page) -> dict:
    return page.evaluate(
        """() => ({
          state: document.getElementById('banner').dataset.state,
          d: Number(document.getElementById('distance').textContent),
          ttc: document.getElementById('ttc').textContent,
          speed: document.getElementById('speed').textContent,
          mm: document.getElementById('speed-mm').textContent,
        })"""
    )


def wait_for(page, pred, timeout_s=40.0) -> dict:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        s = look(page)
        if pred(s):
            return s
        time.sleep(0.03)
    raise TimeoutError(f"the page never showed what was waited for (last: {s})")


def main(out: Path, cache: Path) -> None:
    from playwright.sync_api import sync_playwright

    rig, frames, truth = drinking_frames(cache)
    n = len(frames)
    # approach and leaving, twice; then the cup moving to and fro behind the hand for
    # 4 s (INVALID long enough for a screenshot on a loaded machine)
    cycle = [*range(n), *range(n - 1, -1, -1)]
    hand = [*range(HAND[0] + 1, HAND[1] - 1), *range(HAND[1] - 2, HAND[0], -1)]
    order = cycle * 2 + hand * 4
    x, y, z = truth["mouth_rest_mm"]
    src = PlayedPairs(frames, fps=FPS, order=order)
    dash = DashboardPublisher("127.0.0.1", 0, rig)
    th = threading.Thread(
        target=run_live,
        args=(src, rig, f"cup-rim,fixed:{x:.3f},{y:.3f},{z:.3f},name=mouth"),
        kwargs={"publishers": [dash], "duration_s": 300.0},
        daemon=True,
    )
    th.start()
    out.mkdir(parents=True, exist_ok=True)
    try:
        time.sleep(12.0)  # history for the chart, kept by the server
        with sync_playwright() as p:
            browser = launch(p)
            laptop = open_page(browser, dash.url, **LAPTOP)
            laptop.wait_for_selector('#banner[data-state="VALID"]', timeout=30000)

            def close(s: dict) -> bool:
                return s["state"] == "VALID" and 10 < s["d"] < 25 and s["ttc"].endswith(" s")

            wait_for(laptop, close)
            laptop.screenshot(path=str(out / "dashboard-laptop.png"))
            laptop.close()  # one page at a time: a page in the background is throttled
            phone = open_page(browser, dash.url, **PHONE)
            phone.wait_for_selector('#banner[data-state="VALID"]', timeout=30000)
            wait_for(phone, close)
            phone.screenshot(path=str(out / "dashboard.png"))
            wait_for(phone, lambda s: s["speed"] == "moving away" and s["d"] > 20)
            phone.screenshot(path=str(out / "dashboard-leaving.png"))
            # the details (technical reasons) as one tap opens them, while the hand is there
            phone.evaluate("document.getElementById('why').open = true")
            while True:  # INVALID for 1.2 s (4 looks): the hand's long stay, not a sweep
                wait_for(phone, lambda s: s["state"] == "INVALID", timeout_s=60.0)
                for _ in range(3):
                    time.sleep(0.4)
                    if look(phone)["state"] != "INVALID":
                        break
                else:
                    break
            phone.screenshot(path=str(out / "dashboard-invalid.png"))
            phone.evaluate("document.getElementById('why').open = false")
            src.stop.set()
            phone.wait_for_selector('#banner[data-state="NODATA"]', timeout=10000)
            time.sleep(0.5)
            phone.screenshot(path=str(out / "dashboard-nodata.png"))
            browser.close()
    finally:
        src.stop.set()
        th.join(10)
        dash.close()
    print(
        f"screenshots in {out}/: dashboard.png, dashboard-laptop.png, dashboard-leaving.png, "
        "dashboard-invalid.png, dashboard-nodata.png"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="?", default="docs/img", type=Path)
    ap.add_argument(
        "--cache", type=Path, help="folder for the rendered scene (default: a temp dir)"
    )
    a = ap.parse_args()
    main(a.out, a.cache or Path(tempfile.mkdtemp(prefix="sd-dash-")))
