"""The dashboard as a carer sees it, on the drinking scene (issue 20): the real live
runner with ``--targets cup-rim,fixed:MOUTH,name=mouth`` on the simulator's drinking
approach (``tests/live/test_drinking.py``'s clean videos, decoded once, played at
15 fps in a loop: 80 mm to the lips in 4 s), the real dashboard server, a real headless
Chromium with a phone's viewport (390x844).

What is asserted, each on what the page itself shows (so that a loaded machine, which
delays the page, cannot make the checks race with the stream):

- the page names the pair: "cup rim → mouth";
- on every look, the picture is the picture of the state shown (same pair) or the page
  marks it stale (the criterion is >= 95 % of looks; the page does it on all);
- the chart has its unit (mm) and a visible ±2σ band (canvas pixels of the band's
  colour, and the band's drawn width);
- a time to contact is shown on >= 80 % of the displayed states that are VALID and
  closer than 30 mm;
- no console error; the page is no wider than the phone (390 px).

The picture being drawn on the rim is checked apart (``test_rim_drawn_on_the_rim``),
against the simulator's true rim.
"""

from __future__ import annotations

import json
import re
import threading
import time

import cv2
import numpy as np
import pytest

from stereodist.live.runner import run_live
from stereodist.outputs.dashboard import DRAW_BGR, DashboardPublisher
from stereodist.outputs.dashboard.headless import PHONE, launch, open_page
from stereodist.rig import StereoRig
from stereodist.sources.base import FramePair
from stereodist.sources.memory import PlayedPairs, decode_video_pairs
from tests.live.test_drinking import drinking_root  # noqa: F401  (session fixture)
from tests.outputs.test_dashboard import _browser

FPS = 15.0


@pytest.fixture(scope="module")
def approach(drinking_root):  # noqa: F811
    d = drinking_root / "clean"
    frames = decode_video_pairs(d / "left.avi", d / "right.avi")
    truth = json.loads((d / "truth.json").read_text())
    rig = StereoRig.load(drinking_root / "rig.yaml")
    x, y, z = truth["mouth_rest_mm"]
    return rig, frames, truth, f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f},name=mouth"


# every update of the shown state, as the page applies it (the page's own looks)
WATCH = """() => {
  window.__looks = [];
  const el = (id) => document.getElementById(id);
  const look = () => window.__looks.push({
    frame: el('distance').dataset.frame, state: el('distance').dataset.state,
    d: el('distance').textContent, ttc: el('ttc').textContent,
    picture: el('image').dataset.frame, stale: el('picture').dataset.stale,
  });
  new MutationObserver(look).observe(el('distance'),
    { attributes: true, attributeFilter: ['data-frame'] });
}"""

LOOK = """() => {
  const el = (id) => document.getElementById(id);
  return { frame: el('distance').dataset.frame, picture: el('image').dataset.frame,
           stale: el('picture').dataset.stale, tag: el('stale').textContent };
}"""

# canvas pixels of the ±2σ band (rgba(37, 99, 235, 0.32); the canvas is transparent,
# the line over it is opaque)
BAND_PIXELS = """() => {
  const c = document.getElementById('plot');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] > 40 && d[i + 3] < 200 && d[i + 2] > 200 && d[i] < 80) n++;
  }
  return n;
}"""


def test_drinking_scene_as_a_carer_sees_it(approach):
    sync_playwright = _browser()
    rig, frames, _truth, targets = approach
    src = PlayedPairs(frames, fps=FPS)
    dash = DashboardPublisher("127.0.0.1", 0, rig)
    th = threading.Thread(
        target=run_live,
        args=(src, rig, targets),
        kwargs={"publishers": [dash], "duration_s": 120.0},
        daemon=True,
    )
    th.start()
    errors: list[str] = []
    try:
        with sync_playwright() as p:
            browser = launch(p)
            try:
                page = open_page(browser, dash.url, errors=errors, **PHONE)
                page.wait_for_selector('#banner[data-state="VALID"]', timeout=60000)
                # from the second approach on (the first one starts the tracker cold)
                n = len(frames)
                deadline = time.monotonic() + 60.0
                while int(page.evaluate(LOOK)["frame"] or -1) < n:  # (the CSP forbids eval)
                    assert time.monotonic() < deadline, "the second approach never came"
                    time.sleep(0.05)
                page.evaluate(WATCH)
                looks = []
                t_end = time.monotonic() + 3 * n / FPS  # three approaches
                while time.monotonic() < t_end:
                    looks.append(page.evaluate(LOOK))
                    time.sleep(0.05)
                shown = page.evaluate("window.__looks")
                # 1. what is measured, in words
                assert page.inner_text("#pair") == "cup rim → mouth"
                assert "cup rim → mouth" in page.inner_text("#what")
                # 2. the picture is the state's pair, or it is marked stale
                assert len(looks) > 40, len(looks)
                ok = [lk["picture"] == lk["frame"] or lk["stale"] == "true" for lk in looks]
                assert sum(ok) >= 0.95 * len(looks), looks
                honest = [lk for lk in looks if lk["stale"] == "false"]
                assert all(lk["picture"] == lk["frame"] for lk in honest)
                assert all(lk["tag"] for lk in looks if lk["stale"] == "true")
                in_step = len(honest) / len(looks)
                # the picture follows its message by the worker's drawing and encoding
                # time: mostly the state's own pair or the one before, never far behind
                behind = sorted(int(lk["frame"]) - int(lk["picture"] or -99) for lk in looks)
                print("pairs behind:", behind)
                assert behind[len(behind) // 2] <= 1, behind
                # 3. the chart: unit and a visible band
                assert "mm" in page.inner_text(".axis")
                assert int(page.evaluate("document.getElementById('plot').dataset.band")) >= 6
                assert page.evaluate(BAND_PIXELS) > 200
                # 4. a time to contact while VALID and closer than 30 mm
                near = [
                    s
                    for s in shown
                    if s["state"] == "VALID"
                    and re.fullmatch(r"\d+\.\d", s["d"])
                    and float(s["d"]) < 30
                ]
                assert len(near) >= 20, shown
                with_ttc = [s for s in near if re.fullmatch(r"\d+\.\d s", s["ttc"])]
                print("no TTC:", [(s["frame"], s["d"]) for s in near if s not in with_ttc])
                assert len(with_ttc) >= 0.8 * len(near), (len(with_ttc), len(near))
                # 5. fits the phone, no console errors
                assert page.evaluate("document.documentElement.scrollWidth") <= 390
                assert errors == []
            finally:
                browser.close()
    finally:
        src.stop.set()
        th.join(10)
        dash.close()
    print(f"in step {in_step:.2f} of {len(looks)} looks; TTC on {len(with_ttc)}/{len(near)}")


def test_rim_drawn_on_the_rim(approach):
    """The picture's ring is the rim's fitted circle projected into the image: every
    drawn ring pixel lies within 2 px (of the 480 px picture) of the simulator's *true*
    rim projected with OpenCV, and the ring covers that true outline; the mouth mark is
    at the projected mouth point. (The old drawing, a 9 px ring at the centre's pixel,
    lies ~30 px from the outline.)"""
    rig, frames, truth, targets = approach
    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.outputs.foxglove import ring_points

    k = 30  # mid-approach, 45 mm
    pipe = MeasurementPipeline(rig, targets)
    for j in range(k - 3, k + 1):  # a few pairs: tracked, then the pair itself
        left, right = frames[j]
        msg = pipe.process(
            FramePair(index=j, left=left, right=right, t_left_s=j / FPS, t_right_s=j / FPS)
        )
    assert msg["state"] == "VALID", msg["reasons"]
    dash = DashboardPublisher("127.0.0.1", 0, rig)
    try:
        left = frames[k][0]
        jpeg = dash.render_image(
            FramePair(index=k, left=left, right=left, t_left_s=0, t_right_s=0), msg
        )
    finally:
        dash.close()
    drawn = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    s = drawn.shape[1] / left.shape[1]
    colour = np.array(DRAW_BGR["VALID"], int)
    mask = np.all(np.abs(drawn.astype(int) - colour) < 40, axis=2)
    rim = truth["frames"][k]["rim"]
    true_px, _ = cv2.projectPoints(
        ring_points(rim["centre_mm"], rim["normal"], rim["radius_mm"], n=720),
        np.zeros(3),
        np.zeros(3),
        rig.left.K,
        rig.left.dist,
    )
    true_px = (true_px.reshape(-1, 2) + 0.5) * s - 0.5
    mouth = cv2.projectPoints(
        np.asarray(truth["mouth_rest_mm"], float).reshape(1, 3),
        np.zeros(3),
        np.zeros(3),
        rig.left.K,
        rig.left.dist,
    )[0].reshape(2)
    mouth = (mouth + 0.5) * s - 0.5
    ys, xs = np.nonzero(mask)
    pts = np.stack([xs, ys], axis=1).astype(float)
    far_from_mouth = np.hypot(*(pts - mouth).T) > 12  # the mouth's mark and label aside
    ring_px = pts[far_from_mouth]
    assert len(ring_px) > 200
    d_to_true = np.min(np.linalg.norm(ring_px[:, None, :] - true_px[None, ::4, :], axis=2), axis=1)
    # the label's letters are drawn in the same colour: the ring pixels are the rest
    on = d_to_true <= 2.0
    assert on.mean() > 0.8, on.mean()
    cover = np.min(np.linalg.norm(true_px[::8, None, :] - pts[None, :, :], axis=2), axis=1)
    assert np.mean(cover <= 2.0) > 0.9
    # the mouth point is marked where it is
    near_mouth = pts[np.hypot(*(pts - mouth).T) <= 12]
    assert len(near_mouth) > 20
    assert np.linalg.norm(near_mouth.mean(axis=0) - mouth) < 3.0
