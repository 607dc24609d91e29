"""Red circles: subpixel centres, perspective-correct true centres, matching, distance."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.targets.circles import (
    Circle,
    disc_conic,
    disc_normals,
    find_red_circles,
    fit_ellipse,
    match_circles,
    measure_red_circles,
    track_red_circle,
    true_centre_pixels,
)


class TestFindRedCircles:
    @pytest.mark.parametrize("r", [4.0, 7.0, 12.0, 25.0])
    def test_subpixel_centre_on_sharp_discs(self, render_disc, r) -> None:
        rng = np.random.default_rng(int(r))
        errs = []
        for s in range(6):
            cx, cy = 80 + rng.uniform(-1, 1), 60 + rng.uniform(-1, 1)
            found = find_red_circles(render_disc(cx, cy, r, seed=s))
            assert len(found) == 1
            errs.append([found[0].x - cx, found[0].y - cy])
            assert found[0].radius == pytest.approx(r, abs=0.15)
        # "a few hundredths of a pixel": measured rms 0.004-0.007 px with 2 DN noise
        assert np.sqrt(np.mean(np.square(errs))) < 0.02

    def test_robust_to_gain_vignetting_and_jpeg(self, render_disc) -> None:
        cx, cy = 79.37, 61.81
        for kw in ({"gain": 0.55}, {"vignetting": 0.4}, {"jpeg": 80}, {"noise": 6.0}):
            found = find_red_circles(render_disc(cx, cy, 9.0, seed=3, **kw))
            assert len(found) == 1, kw
            # JPEG q80 and 6 DN noise are the hardest: measured 0.01-0.02 px
            assert np.hypot(found[0].x - cx, found[0].y - cy) < 0.05, kw

    def test_sigma_reflects_noise(self, render_disc) -> None:
        s_lo = find_red_circles(render_disc(80.2, 60.1, 9.0, noise=1.0))[0].sigma_px
        s_hi = find_red_circles(render_disc(80.2, 60.1, 9.0, noise=12.0))[0].sigma_px
        assert s_hi > 2 * s_lo

    def test_roi_gives_full_image_result_and_blobs_agree(self, render_disc) -> None:
        img = render_disc(70.4, 50.9, 8.0, seed=5)
        full = find_red_circles(img)[0]
        roi = find_red_circles(img, roi=(40, 20, 70, 60))[0]
        # same pixels, same fit; only float32 sampling coordinates differ (1e-6 px)
        assert (roi.x, roi.y) == pytest.approx((full.x, full.y), abs=1e-5)
        blob = find_red_circles(img, initial="blobs")[0]
        assert (blob.x, blob.y) == pytest.approx((full.x, full.y), abs=0.01)
        assert find_red_circles(img, roi=(120, 90, 30, 25)) == []

    def test_no_red_and_bad_input(self, render_disc) -> None:
        gray_paper = np.full((60, 80, 3), 200, np.uint8)
        assert find_red_circles(gray_paper) == []
        # a dark (not red) disc is not a red circle
        dark = render_disc(80, 60, 10)
        dark[..., 2] = dark[..., 1]
        assert find_red_circles(dark) == []
        with pytest.raises(InputError, match="BGR"):
            find_red_circles(np.zeros((10, 10), np.uint8))


class TestTrackRedCircle:
    @pytest.mark.parametrize("r", [5.0, 9.0, 15.0])
    def test_from_a_shifted_guess_same_centre_as_the_search(self, render_disc, r) -> None:
        """Refined from last frame's ellipse moved by up to 0.3 radius (a disc that
        moved between two pairs): the truth to a few hundredths of a pixel, and the
        blob-guess search's centre to 0.01 px (measured: rms 0.008 px at r = 5 px,
        0.006 px at r >= 9 px, after two passes)."""
        rng = np.random.default_rng(int(r) + 100)
        errs, diffs = [], []
        for s in range(6):
            cx, cy = 80 + rng.uniform(-1, 1), 60 + rng.uniform(-1, 1)
            img = render_disc(cx, cy, r, seed=s)
            a = rng.uniform(0, 2 * np.pi)
            off = 0.3 * r if r < 9 else 1.5
            guess = (cx + off * np.cos(a), cy + off * np.sin(a), 1.05 * r, 0.95 * r, 0.4)
            h = int(1.6 * r + 10)
            roi = (round(guess[0]) - h, round(guess[1]) - h, 2 * h + 1, 2 * h + 1)
            c = track_red_circle(img, guess, roi=roi)
            assert c is not None
            ref = find_red_circles(img)[0]
            errs.append([c.x - cx, c.y - cy])
            diffs.append(np.hypot(c.x - ref.x, c.y - ref.y))
            assert c.radius == pytest.approx(r, abs=0.15)
            # edge points in full-image pixels, on the fitted ellipse
            assert np.abs(np.hypot(*(c.edge_px - [c.x, c.y]).T) - c.radius).max() < 0.5
        assert np.sqrt(np.mean(np.square(errs))) < 0.02
        assert max(diffs) < 0.01

    def test_refuses_what_the_search_refuses(self, render_disc) -> None:
        img = render_disc(80.3, 60.2, 9.0)
        guess = (80.0, 60.0, 9.0, 9.0, 0.0)
        dark = img.copy()
        dark[..., 2] = dark[..., 1]  # a dark, not red, disc
        assert track_red_circle(dark, guess, roi=(50, 30, 60, 60)) is None
        # window elsewhere (no disc) and a window outside the image
        assert track_red_circle(img, (20.0, 20.0, 9.0, 9.0, 0.0), roi=(0, 0, 40, 40)) is None
        assert track_red_circle(img, guess, roi=(500, 500, 40, 40)) is None


def _circle_outline(rig, centre, normal_rot, radius=4.0, n=180):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    P = np.asarray(centre, float) + (radius * np.c_[np.cos(th), np.sin(th), 0 * th]) @ normal_rot.T
    return rig.left.project(P), rig.right.project(P @ rig.R.T + rig.T)


class TestTrueCentre:
    @pytest.mark.parametrize(
        "centre, tilt_deg",
        [((0, 0, 100), 30), ((45, 32, 80), 30), ((-55, -25, 120), 45), ((10, 5, 200), 0)],
    )
    def test_exact_on_projected_outlines(self, true_rig, centre, tilt_deg) -> None:
        """Exact outline points (3D circle through the distorted cameras): the corrected
        centre is the projection of the 3D centre to < 1e-4 px (undistortion and conic
        fit are exact), while the ellipse centre is off by up to ~0.3 px."""
        a = np.radians(tilt_deg)
        Rn = cv2.Rodrigues(np.array([a, 0.3 * a, 0.0]))[0]
        qL, qR = _circle_outline(true_rig, centre, Rn)
        X = np.asarray(centre, float)
        tL = true_rig.left.project(X)
        tR = true_rig.right.project(X @ true_rig.R.T + true_rig.T)
        out = true_centre_pixels(true_rig, qL, qR)
        assert out is not None
        np.testing.assert_allclose(out[0], tL, atol=1e-4)
        np.testing.assert_allclose(out[1], tR, atol=1e-4)
        np.testing.assert_allclose(out[2], -Rn[:, 2], atol=1e-6)
        A, B, C, D, E, _F = fit_ellipse(qL)
        den = B * B - 4 * A * C
        ell = np.array([(2 * C * D - B * E) / den, (2 * A * E - B * D) / den])
        if tilt_deg >= 30:
            assert np.linalg.norm(ell - tL) > 0.1  # the bias being corrected is real

    def test_two_normal_candidates_contain_the_truth(self, true_rig) -> None:
        Rn = cv2.Rodrigues(np.array([0.0, np.radians(30), 0.0]))[0]
        qL, _ = _circle_outline(true_rig, (20, 0, 100), Rn)
        cand = disc_normals(disc_conic(qL, true_rig.left))
        err = np.min(np.linalg.norm(cand - (-Rn[:, 2]), axis=1))
        assert err < 1e-6
        assert np.all(cand[:, 2] < 0)


class TestMatching:
    def _circle(self, x, y, r=8.0) -> Circle:
        return Circle(x=x, y=y, radius=r, score=1.0, sigma_px=0.01)

    def test_two_discs_same_row_matched_by_order(self, true_rig, disc_scene) -> None:
        rp = disc_scene(true_rig, 100.0, 50.0, 0.0)
        cl, cr = find_red_circles(rp.left), find_red_circles(rp.right)
        matches, notes = match_circles(true_rig, cl, cr)
        assert notes == [] and len(matches) == 2
        truth = rp.truth["discs"]
        for m in matches:
            k = int(np.argmin(np.linalg.norm(truth.px_left - cl[m.left].centre, axis=1)))
            assert np.linalg.norm(truth.px_right[k] - cr[m.right].centre) < 0.5

    def test_one_image_only_and_ambiguous(self, true_rig, disc_scene) -> None:
        rp = disc_scene(true_rig, 100.0, 50.0, 0.0)
        cl, cr = find_red_circles(rp.left), find_red_circles(rp.right)
        matches, notes = match_circles(true_rig, cl, cr[:1])
        assert len(matches) == 1
        assert len(notes) == 1 and "seen in one image only" in notes[0]
        # one left circle, two right circles both on its epipolar line, plausible
        # disparities, equal radii: no way to tell -> not matched, reason given
        m0 = match_circles(true_rig, cl, cr)[0][0]
        c0, r0 = cl[m0.left], cr[m0.right]
        fake = Circle(x=r0.x + 30.0, y=r0.y, radius=r0.radius, score=1.0, sigma_px=0.01)
        matches, notes = match_circles(true_rig, [c0], [r0, fake], max_vertical_px=3.0)
        assert matches == []
        assert any("ambiguous" in n for n in notes)


class TestMeasure:
    @pytest.mark.parametrize(
        "depth, sep, tilt",
        [(80.0, 50.0, 30.0), (130.0, 110.0, 0.0), (200.0, 50.0, 30.0), (105.0, 20.0, 0.0)],
    )
    def test_distance_with_true_rig(self, true_rig, disc_scene, depth, sep, tilt) -> None:
        rp = disc_scene(true_rig, depth, sep, tilt, seed=int(depth + sep))
        t = rp.truth["discs"].points_L
        m = measure_red_circles(true_rig, rp.left, rp.right)
        assert m.valid, m.reason
        # with the exact rig only pixel errors remain: measured <= 0.035 mm (at 20 cm)
        assert abs(m.distance_mm - np.linalg.norm(t[0] - t[1])) < 0.08
        np.testing.assert_allclose(np.sort(m.points_L[:, 0]), np.sort(t[:, 0]), atol=0.1)
        assert 0 < m.distance_sigma_mm < 0.1
        js = m.to_json()
        assert js["valid"] and js["reason"] is None and len(js["points"]) == 2

    def test_not_two_discs_is_a_reason_not_an_error(self, true_rig, disc_scene) -> None:
        rp = disc_scene(true_rig, 100.0, 50.0, 0.0)
        blank = np.full_like(rp.left, 200)
        m = measure_red_circles(true_rig, blank, blank)
        assert not m.valid and "no red circles" in m.reason and m.distance_mm is None
        right = rp.right.copy()
        x_hide = int(rp.truth["discs"].px_right[:, 0].min()) + 20
        right[:, :x_hide] = 200  # hide one disc from the right camera
        m = measure_red_circles(true_rig, rp.left, right)
        assert not m.valid and "matched 1" in m.reason and "one image only" in m.reason

    def test_wrong_image_size(self, true_rig, disc_scene) -> None:
        rp = disc_scene(true_rig, 100.0, 50.0, 0.0)
        with pytest.raises(InputError, match="calibrated for 640x480"):
            measure_red_circles(true_rig, rp.left[:240, :320], rp.right[:240, :320])


def test_sigma_coverage_over_random_scenes(disc_scene) -> None:
    """The stated σ is honest: over N = 100 independently rendered scenes (random depth
    80-200 mm, separation 10-110 mm, tilt 0-35°, position; 2 DN noise, blur,
    vignetting, gain difference) measured with the exact rig (so only pixel noise
    and model error count), the error |d - d_true| is within 1σ in ~68 % and within
    2σ in ~95 % of the scenes. Band: with N = 100 a binomial coverage has a standard
    error of ~4.7 %, so we accept 1σ coverage in [0.55, 0.85] and 2σ in [0.88, 1.0]
    (measured: 0.78 and 1.00 for 120 scenes, rms error 0.011 mm)."""
    from stereodist.sim import seed_rig

    rig = seed_rig(variant=2)
    rng = np.random.default_rng(7)
    ratios = []
    attempts = 0
    while len(ratios) < 100:
        attempts += 1
        depth = rng.uniform(80, 200)
        sep = rng.uniform(10, min(110, 0.6 * depth))
        tilt = rng.uniform(0, 35)
        x, y = rng.uniform(-10, 60), rng.uniform(-30, 30)
        rp = disc_scene(rig, depth, sep, tilt, x_mm=x, y_mm=y, seed=attempts)
        t = rp.truth["discs"]
        if not (t.in_left.all() and t.in_right.all()):
            continue
        m = measure_red_circles(rig, rp.left, rp.right)
        assert m.valid, m.reason  # both discs fully visible: must measure
        err = m.distance_mm - np.linalg.norm(t.points_L[0] - t.points_L[1])
        ratios.append(abs(err) / m.distance_sigma_mm)
    r = np.array(ratios)
    assert 0.55 <= (r < 1).mean() <= 0.85
    assert 0.88 <= (r < 2).mean() <= 1.0
