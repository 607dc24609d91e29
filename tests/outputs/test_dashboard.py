"""``--dashboard``: the page in real headless Chromium (phone viewport), and its server's
security (token, path traversal, rate limit, slow clients)."""

from __future__ import annotations

import http.client
import json
import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

from stereodist.live.runner import run_live
from stereodist.outputs.dashboard import DashboardPublisher
from stereodist.outputs.dashboard.headless import CHROMIUM, PHONE, launch, open_page
from stereodist.sources.memory import PlayedPairs

COLOURS = {  # style.css: --valid, --degraded, --invalid (computed as rgb())
    "VALID": "rgb(41, 166, 69)",
    "DEGRADED": "rgb(245, 158, 11)",
    "INVALID": "rgb(219, 38, 38)",
}


@pytest.fixture()
def live_dashboard(marker_clip):
    """run_live on the freezable source with a dashboard; records (time.time(), msg)."""
    src = PlayedPairs(marker_clip.frames, fps=30.0)
    dash = DashboardPublisher("127.0.0.1", 0, marker_clip.rig)
    records: list[tuple[float, dict]] = []
    th = threading.Thread(
        target=run_live,
        args=(src, marker_clip.rig, marker_clip.targets),
        kwargs={
            "publishers": [dash],
            "duration_s": 60.0,
            "on_message": lambda m: records.append((time.time(), m)),
        },
        daemon=True,
    )
    th.start()
    yield dash, records, src
    src.stop.set()
    th.join(10)
    dash.close()


def _browser():
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        pytest.skip(f"no headless Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    return sync_playwright


WATCH = """() => {
  // record (epoch ms) every change of the banner's state, as the page applies it
  window.__states = [];
  const b = document.getElementById("banner");
  new MutationObserver(() => window.__states.push([Date.now(), b.dataset.state]))
    .observe(b, { attributes: true, attributeFilter: ["data-state"] });
}"""


def test_dashboard_in_headless_chromium_on_a_phone(live_dashboard, tmp_path):
    sync_playwright = _browser()
    dash, records, src = live_dashboard
    errors: list[str] = []
    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = open_page(
                browser, dash.url, errors=errors, viewport=PHONE["viewport"], device_scale_factor=2
            )
            # selector waits: the page's CSP forbids eval, which wait_for_function needs
            page.wait_for_selector('#banner[data-state="VALID"]', timeout=15000)
            page.wait_for_timeout(1000)  # past the page's first layout and image decode
            # 1. the distance shown is the stream's, and fresh: over 10 looks 50 ms apart,
            #    the median look at most one frame behind the newest message published
            #    before it, none more than 3 (100 ms at 30 fps: on a loaded 2-core CI
            #    machine one look was seen 2 frames behind while the browser was
            #    descheduled; a page that stopped updating falls behind by 10+)
            by_frame = {}
            behind = []
            for _ in range(10):
                newest = records[-1][1]["frame"]
                shown = page.evaluate(
                    "() => { const e = document.getElementById('distance');"
                    " return [Number(e.dataset.frame), e.textContent]; }"
                )
                # on_message runs after the publishers, so the page can be a hair ahead
                # of ``records``: give the record of the shown frame up to 1 s to arrive
                deadline = time.monotonic() + 1.0
                while shown[0] not in by_frame and time.monotonic() < deadline:
                    by_frame.update({m["frame"]: m for _, m in list(records)})
                    if shown[0] not in by_frame:
                        time.sleep(0.005)
                behind.append(newest - shown[0])
                assert shown[0] >= newest - 3, (shown, newest)
                assert shown[0] in by_frame, (shown, max(by_frame))
                assert shown[1] == f"{by_frame[shown[0]]['distance_mm']:.1f}"
                time.sleep(0.05)
            assert sorted(behind)[len(behind) // 2] <= 1, behind
            assert (
                page.evaluate("getComputedStyle(document.getElementById('banner')).backgroundColor")
                == COLOURS["VALID"]
            )
            page.wait_for_timeout(600)  # a few images and a plot with history
            page.screenshot(path=str(tmp_path / "dashboard.png"))
            if os.environ.get("STEREODIST_SCREENSHOT_DIR"):
                page.screenshot(
                    path=str(Path(os.environ["STEREODIST_SCREENSHOT_DIR"]) / "dashboard.png")
                )
            # 2. a camera freeze: INVALID (red) within 300 ms of the injection ...
            page.evaluate(WATCH)
            t_freeze = time.time()
            src.freeze.set()
            page.wait_for_selector('#banner[data-state="INVALID"]', timeout=3000)
            t_invalid = next(t for t, s in page.evaluate("window.__states") if s == "INVALID")
            assert (t_invalid / 1000.0) - t_freeze < 0.300
            assert (
                page.evaluate("getComputedStyle(document.getElementById('banner')).backgroundColor")
                == COLOURS["INVALID"]
            )
            # one line in plain words; the technical reason one tap away (details)
            assert "left camera's picture is frozen" in page.inner_text("#say")
            assert "frozen:left" in page.text_content("#reasons")
            page.wait_for_timeout(500)
            # ... and VALID (green) again after it
            src.freeze.clear()
            page.wait_for_selector('#banner[data-state="VALID"]', timeout=5000)
            assert (
                page.evaluate("getComputedStyle(document.getElementById('banner')).backgroundColor")
                == COLOURS["VALID"]
            )
            # the stream agrees: frozen pairs were INVALID with frozen:left
            frozen = [
                m for _, m in records if any(r.startswith("frozen:left") for r in m["reasons"])
            ]
            assert frozen and all(m["state"] == "INVALID" for m in frozen)
            # the calibration verdict and the image are on the page
            assert page.inner_text("#verdict").startswith("calibration: ")
            # a picture follows its message when the picture worker is idle: under load
            # the latest one may still be decoding, so wait for one (at most 5 s)
            # (the picture as the dashboard sends it, 480 px wide: a wrong one never passes)
            # (polled from here: wait_for_function evaluates its string with the page's
            # eval, which the page's CSP forbids; page.evaluate goes through CDP)
            width = 0
            for _ in range(50):
                width = page.evaluate("document.getElementById('image').naturalWidth")
                if width == 480:
                    break
                page.wait_for_timeout(100)
            assert width == 480
            assert errors == []
        finally:
            browser.close()


def _get(port: int, path: str, headers: dict | None = None) -> tuple[int, bytes, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", path, headers=headers or {})  # the path is sent verbatim
    r = conn.getresponse()
    out = r.status, r.read(), dict(r.getheaders())
    conn.close()
    return out


@pytest.fixture()
def exposed_dashboard(marker_clip):
    dash = DashboardPublisher("0.0.0.0", 0, marker_clip.rig)
    yield dash
    dash.close()


def test_without_the_token_everything_is_refused(exposed_dashboard):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    dash = exposed_dashboard
    assert dash.token and f"?token={dash.token}" in dash.url
    for path in ("/", "/index.html", "/app.js", "/?token=nope-nope-nope-nope"):
        assert _get(dash.port, path)[0] == 401
    with pytest.raises(InvalidStatus) as err:
        with connect(f"ws://127.0.0.1:{dash.port}/ws", open_timeout=5):
            pass
    assert err.value.response.status_code == 401
    status, body, headers = _get(dash.port, f"/?token={dash.token}")
    assert status == 200 and b"stereodist" in body
    assert "HttpOnly" in headers["Set-Cookie"] and "SameSite=Strict" in headers["Set-Cookie"]
    # the page's script and socket authenticate with the cookie
    cookie = {"Cookie": headers["Set-Cookie"].split(";")[0]}
    assert _get(dash.port, "/app.js", cookie)[0] == 200
    with connect(f"ws://127.0.0.1:{dash.port}/ws", additional_headers=cookie, open_timeout=5) as ws:
        hello = json.loads(ws.recv(timeout=5))
        assert hello["type"] == "hello" and "verdict" in hello


@pytest.mark.parametrize(
    "path",
    [
        "/../pyproject.toml",
        "/../../../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/..%2f..%2fetc%2fpasswd",
        "/app.js/../../__init__.py",
        "/__init__.py",
        "//etc/passwd",
        "/dashboard/app.js",
    ],
)
def test_path_traversal_is_404(exposed_dashboard, path):
    dash = exposed_dashboard
    sep = "&" if "?" in path else "?"
    status, body, _ = _get(dash.port, f"{path}{sep}token={dash.token}")
    assert status == 404 and b"root:" not in body and b"import" not in body


def test_requests_are_rate_limited_per_client(marker_clip):
    with DashboardPublisher("127.0.0.1", 0, marker_clip.rig) as dash:
        statuses = [_get(dash.port, "/style.css")[0] for _ in range(30)]  # burst 20, 5/s
    assert statuses[:20] == [200] * 20 and statuses[-1] == 429


def test_a_client_that_stops_reading_is_bounded_and_never_blocks_publish(marker_clip):
    """A page that connects and then never reads: its queue stays bounded (the oldest
    messages dropped for it), a reading page gets every message, publish() never waits."""
    from websockets.sync.client import connect

    n = 600
    msg = {
        "schema": "stereodist.measurement/1",
        "frame": 0,
        "state": "INVALID",
        "reasons": ["stale"],
        "distance_mm": None,
        "sigma_mm": None,
        "targets": [],
        "pad": "x" * 20000,  # 12 MB in all: more than any socket buffer holds
    }
    with DashboardPublisher("127.0.0.1", 0, marker_clip.rig, queue_size=16) as dash:
        stuck = socket.create_connection(("127.0.0.1", dash.port))
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stuck.sendall(
            b"GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        with connect(f"ws://127.0.0.1:{dash.port}/ws", open_timeout=5, max_size=None) as ws:
            assert dash.wait_for_clients(2)
            got = []
            reader = threading.Thread(  # the greeting (hello, history), then n messages
                target=lambda: [got.append(ws.recv(timeout=10)) for _ in range(n + 2)]
            )
            reader.start()
            worst = 0.0
            for k in range(n):  # 500 messages/s: 15x a 30 fps camera
                t0 = time.perf_counter()
                dash.publish(dict(msg, frame=k))
                worst = max(worst, time.perf_counter() - t0)
                time.sleep(0.002)
            reader.join(20)
            stats = sorted(dash.client_stats(), key=lambda s: s["dropped"])
        stuck.close()
    assert [json.loads(t)["type"] for t in got[:2]] == ["hello", "history"]
    frames = [json.loads(t)["frame"] for t in got[2:]]
    assert frames == list(range(n))  # the reading page lost nothing
    assert stats[-1]["dropped"] > n / 2 and stats[-1]["queued"] <= 16  # the stuck one: bounded
    # publish() only formats the text and wakes the loop: far below a frame period
    # (a blocked send would wait for the 10 s timeout); 50 ms allows for scheduler stalls
    assert worst < 0.05


def test_page_shows_motion_fields_and_reasons_in_words(marker_clip):
    """Fields the pipeline may add (closing speed, time to contact, motion, mouth state)
    are shown when present and "—" when absent; a negative closing speed reads "moving
    away"; the reasons read as one plain line, the technical ones behind a tap."""
    sync_playwright = _browser()
    base = {
        "schema": "stereodist.measurement/1",
        "t_capture_s": 0.0,
        "latency_ms": 1.0,
        "targets": [],
        "skew_ms": 0.0,
        "fps": 30.0,
    }
    with DashboardPublisher("127.0.0.1", 0, marker_clip.rig) as dash, sync_playwright() as p:
        browser = launch(p)
        try:
            # the page's clock is Playwright's and stands still between our steps: the
            # 1 s no-data timer fires only when the test says (on a machine at load 36
            # it fired between frame 3 and reading its reasons, and cleared them)
            page = browser.new_page(viewport=PHONE["viewport"])
            page.clock.install()
            page.goto(dash.url)
            assert dash.wait_for_clients(1, timeout_s=10)
            page.clock.pause_at(time.time() * 1000 + 1000)
            dash.publish(
                dict(
                    base,
                    frame=1,
                    state="VALID",
                    reasons=[],
                    distance_mm=48.25,
                    sigma_mm=0.2,
                    closing_speed_mm_s=12.4,
                    closing_speed_sigma_mm_s=3.0,
                    time_to_contact_s=3.87,
                    motion="approaching",
                    time_to_contact_reason=None,
                )
            )
            page.wait_for_selector('#distance[data-frame="1"]', timeout=5000)
            assert page.inner_text("#distance") == "48.3"  # 48.25 -> one decimal (JS)
            assert page.inner_text("#pm") == "± 0.4"  # 2σ
            assert page.inner_text("#speed") == "approaching"
            assert page.inner_text("#speed-mm") == "12 mm/s"
            assert page.inner_text("#ttc") == "3.9 s"
            assert page.is_hidden("#mouth-cell")  # no mouth fields: no mouth cell
            dash.publish(
                dict(
                    base,
                    frame=2,
                    state="VALID",
                    reasons=[],
                    distance_mm=60.0,
                    sigma_mm=0.2,
                    closing_speed_mm_s=-113.0,
                    closing_speed_sigma_mm_s=9.0,
                    time_to_contact_s=None,
                    motion="leaving",
                    time_to_contact_reason="leaving: closing speed -113.0 ± 9.0 mm/s",
                    mouth_open_mm=14.2,
                    mouth_open_sigma_mm=1.0,
                    mouth_state="open",
                )
            )
            page.wait_for_selector('#distance[data-frame="2"]', timeout=5000)
            assert page.inner_text("#speed") == "moving away"
            assert page.inner_text("#speed-mm") == "113 mm/s"  # no minus sign
            assert page.inner_text("#ttc") == "—" and page.inner_text("#ttc-why") == "moving away"
            assert (
                page.inner_text("#mouth") == "open"
                and page.inner_text("#mouth-mm") == "gap 14 ± 2 mm"
            )
            dash.publish(
                dict(
                    base,
                    frame=3,
                    state="INVALID",
                    distance_mm=None,
                    sigma_mm=None,
                    reasons=[
                        "one-view:marker:7 (left only)",
                        "skew: |skew| 25.0 ms > 10.0 ms",
                        "stopped:right: video ended",
                        "something new: as sent",
                    ],
                )
            )
            page.wait_for_selector('#distance[data-frame="3"]', timeout=5000)
            assert page.inner_text("#speed") == "—" and page.inner_text("#ttc") == "—"
            assert page.inner_text("#distance") == "—"
            assert page.inner_text("#say") == (
                "Do not use: the marker:7 is seen by one camera only (+3 more)"
            )
            # the technical reasons, as sent, one tap away
            assert not page.is_visible("#reasons")
            page.click("#why summary")
            assert page.inner_text("#reasons").splitlines() == [
                "one-view:marker:7 (left only)",
                "skew: |skew| 25.0 ms > 10.0 ms",
                "stopped:right: video ended",
                "something new: as sent",
            ]
            # no message for over 1 s: the page says so itself (grey), never stays VALID,
            # and the last speed does not stay on screen
            dash.publish(
                dict(
                    base,
                    frame=4,
                    state="VALID",
                    reasons=[],
                    distance_mm=50.0,
                    sigma_mm=0.2,
                    closing_speed_mm_s=20.0,
                    motion="approaching",
                )
            )
            page.wait_for_selector('#distance[data-frame="4"]', timeout=5000)
            assert page.inner_text("#speed") == "approaching"
            page.clock.run_for(800)  # 0.8 s without a message: still the last one
            assert page.get_attribute("#banner", "data-state") == "VALID"
            page.clock.run_for(700)  # 1.5 s: no data
            page.wait_for_selector('#banner[data-state="NODATA"]', timeout=3000)
            assert "No measurement for over 1 s" in page.inner_text("#say")
            assert page.inner_text("#speed") == "—" and page.inner_text("#distance") == "—"
            assert page.inner_text("#mouth") == "—"
        finally:
            browser.close()
