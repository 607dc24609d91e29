"""``--dashboard 0.0.0.0:PORT`` prints URLs a phone can open and a QR code of the first
(``stereodist.outputs.dashboard.urls``), and the printed URL with its token opens the
page in a phone browser with no cookie (real CLI process, real Chromium)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time

import cv2
import numpy as np

from stereodist.outputs.dashboard.headless import launch
from stereodist.outputs.dashboard.urls import qr_text, reachable_hosts
from tests.outputs.test_dashboard import _browser


def qr_image(text: str, scale: int = 8) -> np.ndarray:
    """The terminal QR code back to pixels: each character is two modules (top,
    bottom); its blocks are the light modules (segno's compact form); a white quiet
    zone of 4 modules around."""
    light = {"█": (1, 1), "▀": (1, 0), "▄": (0, 1), " ": (0, 0)}
    rows: list[list[int]] = [[], []]
    grid = []
    for line in text.splitlines():
        top, bottom = zip(*(light[ch] for ch in line), strict=True)
        grid += [list(top), list(bottom)]
    m = np.array(grid, np.uint8) * 255
    m = np.pad(m, 4, constant_values=255)
    del rows
    return cv2.resize(m, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)


def decode_qr(image: np.ndarray) -> str:
    """The QR code's text, by OpenCV's classic detector or, where that misses a valid code
    (OpenCV 5.1 reads ``http://192.0.2.2:34573/?token=1Pc83EjJ...`` as '' at every
    scale: a decoder miss, not a bad code; CI saw it once), by its ArUco-based one."""
    for detector in (cv2.QRCodeDetector(), cv2.QRCodeDetectorAruco()):
        got, _, _ = detector.detectAndDecode(image)
        if got:
            return got
    return ""


def test_wildcard_bind_lists_this_machines_addresses_not_0_0_0_0():
    hosts = reachable_hosts("0.0.0.0")
    assert "0.0.0.0" not in hosts and not any(h.startswith("127.") for h in hosts)
    assert reachable_hosts("192.168.1.20") == ["192.168.1.20"]
    assert reachable_hosts("[fe80::1]") == ["fe80::1"]


def test_qr_code_decodes_to_the_url():
    url = "http://192.168.1.20:8080/?token=Jx2abcdefghijklmnopqrstuvwxyz0123"
    assert decode_qr(qr_image(qr_text(url))) == url


def test_a_code_the_classic_detector_misses_still_decodes():
    url = "http://192.0.2.2:34573/?token=1Pc83EjJIFaP6h5evGDfv-eqQ-h9f1uf"
    assert decode_qr(qr_image(qr_text(url))) == url


def test_cli_prints_reachable_urls_and_a_qr_and_the_token_works_from_a_phone(tmp_path):
    """The real ``stereodist live`` on the simulator, ``--dashboard 0.0.0.0:0``: stderr
    has one URL per address of this machine (never ``0.0.0.0``), each with the token,
    and a QR code that decodes to the first; a fresh phone browser context (no cookie)
    opening that URL gets the page, its script and its WebSocket, and shows
    measurements. (The test opens it on 127.0.0.1: test traffic stays on loopback;
    host and port come from the printed URL otherwise, the server listens on all.)"""
    sync_playwright = _browser()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "stereodist",
            "live",
            "--source",
            "sim:n_frames=8,realtime=true,fps=15,loop=true",  # renders its 8 pairs at open
            "--targets",
            "red-circles",
            "--dashboard",
            "0.0.0.0:0",
            "--quiet",
        ],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    lines: list[str] = []
    reader = threading.Thread(
        target=lambda: [lines.append(x.rstrip("\n")) for x in proc.stderr], daemon=True
    )
    reader.start()
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(
            x.startswith("stereodist live: scan to open") for x in lines
        ):
            time.sleep(0.1)
        # the QR block follows that line at once; under load its last rows may take a
        # moment to reach the reader thread: decode until it reads (at most 20 s)
        got = ""
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not got:
            time.sleep(0.5)
            qr = "\n".join(line for line in list(lines) if line and set(line) <= set("█▀▄ "))
            if qr:
                got = decode_qr(qr_image(qr))
        text = "\n".join(lines)
        urls = re.findall(r"stereodist live: dashboard: (http://\S+)", text)
        assert urls, text
        hosts = reachable_hosts("0.0.0.0")
        for u in urls:
            m = re.fullmatch(r"http://([^/:]+):(\d+)/\?token=([\w-]{16,})", u)
            assert m, u
            assert m.group(1) in hosts and m.group(1) != "0.0.0.0"
        assert got == urls[0]
        host, port = re.match(r"http://([^/:]+):(\d+)/", urls[0]).groups()
        local = urls[0].replace(f"http://{host}:", "http://127.0.0.1:", 1)
        with sync_playwright() as p:
            browser = launch(p)
            try:
                ctx = browser.new_context(
                    viewport={"width": 390, "height": 844}, is_mobile=True, has_touch=True
                )
                page = ctx.new_page()
                errors: list[str] = []
                page.on("console", lambda m: m.type == "error" and errors.append(m.text))
                resp = page.goto(local)
                assert resp is not None and resp.status == 200
                # the live process renders and measures on a shared machine: up to 60 s
                page.wait_for_selector("#distance[data-frame]", timeout=60000)
                assert page.inner_text("#pair") == "red disc 1 → red disc 2"
                assert errors == []
                # without the token: refused
                bare = browser.new_context().new_page()
                assert bare.goto(f"http://127.0.0.1:{port}/").status == 401
            finally:
                browser.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
