"""The calibration report: verdict rules, the error curve against the analytic formula,
the page's sections, and the page in a real headless browser (Chromium via Playwright).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from stereodist.boards import Chessboard
from stereodist.calib.report import (
    ReportData,
    Targets,
    collect,
    distance_error_curve,
    epipolar_error_px,
    verdict,
    write_report,
)
from stereodist.outputs.dashboard.headless import CHROMIUM, launch
from stereodist.rig import Camera, StereoRig

BOARD = Chessboard(inner=(9, 6), square_mm=10.0)


@pytest.fixture(scope="module")
def calibrated():
    """A real calibration of 8 simulated pairs of a seed-like rig (renders in a few s)."""
    from stereodist.calib.solve import calibrate_images
    from stereodist.sim import render_calibration_set, seed_rig

    cs = render_calibration_set(seed_rig(variant=1), BOARD, n=8, seed=4, workers=2)
    res = calibrate_images([(p.left, p.right) for p in cs.pairs], BOARD, workers=2)
    return res, cs


def _pinhole_rig(**kw) -> StereoRig:
    K = np.array([[350.0, 0, 319.5], [0, 350.0, 239.5], [0, 0, 1]])
    cam = Camera(K=K, dist=np.zeros(5), image_size=(640, 480))
    return StereoRig(left=cam, right=cam, R=np.eye(3), T=np.array([-60.0, 0, 0]), **kw)


def test_verdict_rules() -> None:
    good = _pinhole_rig(rms_px=0.2, sigma={"baseline_mm": 0.02, "tx_mm": 0.02})
    data = ReportData(
        rig=good, source="x", per_pair=[{"name": str(i), "rms": 0.2} for i in range(20)]
    )
    level, rules = verdict(data)
    assert level == "good", rules
    bad = ReportData(rig=_pinhole_rig(rms_px=1.7, sigma={"baseline_mm": 0.02}), source="x")
    level, rules = verdict(bad)
    assert level == "redo" and any("1.70 px" in r for _, r in rules)
    unknown = ReportData(rig=_pinhole_rig(rms_px=0.2), source="x")
    level, rules = verdict(unknown)
    assert level == "usable" and any("unknown" in r for _, r in rules)
    wobbly = ReportData(rig=_pinhole_rig(rms_px=0.2, sigma={"baseline_mm": 0.6}), source="x")
    assert verdict(wobbly)[0] == "redo"  # 1 % baseline sigma
    # the calibration part against the target accuracy decides too
    strict = Targets(target_sigma_mm=0.001)
    assert verdict(data, strict)[0] == "redo"


def test_error_curve_matches_the_stereo_formula() -> None:
    rig = _pinhole_rig()
    f, B, s = 350.0, 60.0, 0.1
    z = np.array([100.0, 200.0, 300.0])
    c = distance_error_curve(rig, z, distance_mm=50.0, pixel_sigma_px=s, direction="depth")
    # points at Z -/+ 25 mm on the midline: sigma_Z = Z^2/(f B) * sigma_d, sigma_d = sqrt(2) s
    # (x_left and x_right independent); the two points add in quadrature. Their x, y
    # noise barely changes a distance along the axis: the formula holds to ~1 %.
    expected = np.hypot((z - 25) ** 2, (z + 25) ** 2) / (f * B) * np.sqrt(2) * s
    np.testing.assert_allclose(c["pixel_mm"], expected, rtol=0.02)
    assert np.all(c["calibration_mm"] == 0)  # no sigma in the rig
    lat = distance_error_curve(rig, z, distance_mm=50.0, pixel_sigma_px=s)
    assert np.all(lat["pixel_mm"] < c["pixel_mm"] / 3)  # across the view is far better
    near = distance_error_curve(rig, np.array([20.0]), distance_mm=50.0)
    assert np.isnan(near["total_mm"][0])  # a point outside an image: no value


def test_full_report_from_a_calibration(calibrated, tmp_path) -> None:
    res, cs = calibrated
    path = write_report(res, tmp_path, images=(cs.pairs[0].left, cs.pairs[0].right), title="sim")
    text = path.read_text()
    assert path == tmp_path / "report.html"
    level, _ = verdict(collect(res), Targets())
    assert f"<b>{level}</b>" in text
    for section in ("Per-pair error", "Residual vectors over the image", "Coverage", "Rectified pair",
                    "Parameters (1-σ)", "Expected distance error vs depth"):  # fmt: skip
        assert f"<h2>{section}</h2>" in text
    imgs = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,', text)
    assert imgs == ["per-pair RMS", "residual vectors", "residuals by region", "coverage heat map",
                    "rectified pair with guide lines", "distance error vs depth"]  # fmt: skip
    # an exact simulated rig with the right lens model leaves no pattern by region
    assert "a systematic pattern" not in text
    assert 'src="http' not in text and "<script" not in text  # self-contained, static
    # the page reports the calibration's own numbers
    assert f"{res.rig.baseline_mm:.3f}" in text
    data = collect(res)
    assert len(data.per_pair) == res.pairs_used
    # residuals are detected minus reprojected corners: their RMS over both cameras is the
    # solve's RMS (OpenCV: sqrt(sum |e|^2 / number of image points)), to the 1e-3 of
    # float32 image points
    # rectified with the calibration, a corner's rows agree in both images to the
    # detection noise (the simulated rig is exact; noise ~0.03 px here)
    assert epipolar_error_px(data) < 0.1
    v = np.concatenate([data.residuals["left"][1], data.residuals["right"][1]])
    assert np.sqrt(np.mean(np.sum(v**2, axis=1))) == pytest.approx(res.rig.rms_px, rel=1e-3)


def test_report_from_rig_file_only(calibrated, tmp_path) -> None:
    res, _ = calibrated
    res.rig.save(tmp_path / "rig.yaml")
    rig = StereoRig.load(tmp_path / "rig.yaml")
    text = write_report(rig, tmp_path / "r").read_text()
    assert "made from a rig file only" in text
    assert "No images: the rig file stores none" in text
    assert 'alt="residual vectors"' not in text and 'alt="distance error vs depth"' in text
    assert "id='verdict'" in text


def _browser():
    if not Path(CHROMIUM).exists() or shutil.which("chromium") is None:
        pytest.skip(f"no headless Chromium at {CHROMIUM} (apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    return sync_playwright


@pytest.mark.browser
def test_report_renders_in_headless_chromium(calibrated, tmp_path) -> None:
    sync_playwright = _browser()
    res, cs = calibrated
    path = write_report(res, tmp_path, images=(cs.pairs[0].left, cs.pairs[0].right))
    with sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page(viewport={"width": 1100, "height": 900})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(path.as_uri())
            page.wait_for_load_state("load")
            sizes = page.evaluate(
                "Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])"
            )
            verdict_text = page.inner_text("#verdict")
            height = page.evaluate("document.body.scrollHeight")
        finally:
            browser.close()
    assert len(sizes) == 6  # per-pair, residuals, residuals by region, coverage, rectified, error
    assert all(ok and w > 0 and h > 0 for ok, w, h in sizes), sizes
    assert re.match(r"(GOOD|USABLE|REDO)\b", verdict_text.strip()), verdict_text
    assert height > 1500 and not errors


def test_html_is_escaped_by_the_template(tmp_path):
    """Text from the input (a title, a board description, a rejection reason) is
    escaped by the template engine; only our own figures are inserted as markup."""
    from stereodist.calib.report import ReportData, render_html
    from tests.test_rig import make_rig

    rig = make_rig().replace(meta={"board": "<script>alert(1)</script>"})
    data = ReportData(rig=rig, source="rig file", rejected=[("a<b>.png | c.png", "x & y")])
    page = render_html(data, title="<i>t</i>")
    assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&lt;i&gt;t&lt;/i&gt;" in page and "a&lt;b&gt;.png" in page and "x &amp; y" in page
    assert page.count("<img ") >= 1 and "data:image/png;base64," in page


def test_residual_cells_noise_vs_a_systematic_pattern() -> None:
    """Residuals by region (issue 9: a systematic pattern means the model is wrong).

    Pure noise: each cell's |mean| / standard error is Rayleigh(1) distributed, so over
    48 cells the largest exceeds 4.5 with probability 48·exp(-4.5²/2) ≈ 0.2 %: the bound
    holds for these fixed seeds with margin. A radial pattern as a too-simple lens model
    leaves (0.2 px at the image corners, cubic in the radius, under 0.1 px noise; the
    issue's plumb-bob misfit of a wide lens left 0.86 px RMS) must stand out: the
    corner cells' mean is ~0.1 px over a standard error of ~0.01 px, > 8 of them.
    """
    from stereodist.calib.report import residual_cells

    size = (640, 480)
    for seed in range(5):
        rng = np.random.default_rng(seed)
        q = rng.uniform(0, 1, (5000, 2)) * [639, 479]
        noise = rng.normal(0, 0.1, (5000, 2))
        rc = residual_cells(q, noise, size)
        assert rc.z_max < 4.5, (seed, rc.z_max)
        assert rc.count.sum() == 5000 and rc.count.shape == (6, 8)
        d = q - [319.5, 239.5]
        r = np.linalg.norm(d, axis=1, keepdims=True) / 400.0
        pattern = 0.2 * r**3 * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        rc2 = residual_cells(q, noise + pattern, size)
        assert rc2.z_max > 8, (seed, rc2.z_max)
        # the pattern points outwards in the corner cells, as injected
        assert rc2.mean_px[0, 0, 0] < 0 and rc2.mean_px[0, 0, 1] < 0
        assert rc2.mean_px[-1, -1, 0] > 0 and rc2.mean_px[-1, -1, 1] > 0
