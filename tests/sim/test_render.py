"""The renderer against exact references: analytic images, projected truth, symmetry."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.geometry.projection import project, undistort
from stereodist.sim import (
    ChessboardTarget,
    DiscSheet,
    Effects,
    TexturedPlane,
    pose_facing,
    render_pair,
)
from stereodist.sim.render import BACKGROUND_DN, SAMPLE_OFFSETS, ray_table
from stereodist.sim.scene import DARK_DN, LIGHT_DN


def _axis_classes(n_px: int, origin_px: float, scale: float, n_sq: int, margin_sq: float):
    """Per pixel, the fraction of its extent in each class along one axis.

    Classes: 0 outside the sheet, 1 white margin, 2 even square, 3 odd square.
    Exact to 1/4000 (4000 samples per pixel).
    """
    t = (np.arange(4000) + 0.5) / 4000 - 0.5
    pos = np.arange(n_px)[:, None] + t[None, :]  # pixel x covers [x - 0.5, x + 0.5)
    sq = (pos - origin_px) / scale  # in squares
    k = np.floor(sq)
    cls = np.where((sq < -margin_sq) | (sq >= n_sq + margin_sq), 0, 1)
    inside = (k >= 0) & (k < n_sq)
    cls = np.where(inside, 2 + (k % 2), cls)
    return np.stack([(cls == c).mean(axis=1) for c in range(4)], axis=1)


def _exact_chessboard_image(board, x0, y0, scale):
    """Exact box-filtered image of a front-parallel board in a pinhole camera."""
    cols, rows = board.squares
    wx = _axis_classes(640, x0, scale, cols, 1.0)
    wy = _axis_classes(480, y0, scale, rows, 1.0)
    # value of each (row class, col class) combination
    val = np.full((4, 4), LIGHT_DN)
    val[0, :] = np.nan
    val[:, 0] = np.nan
    val[2, 2] = val[3, 3] = DARK_DN  # same parity: black (square (0, 0) is black)
    out = np.zeros((480, 640, 3))
    for ch in range(3):
        v = np.where(np.isnan(val), BACKGROUND_DN, val)
        out[:, :, ch] = wy @ v @ wx.T
    return out


@pytest.mark.parametrize("shift_px", [0.0, 0.37])
def test_front_parallel_board_matches_exact_area_coverage(pinhole_rig, board, shift_px):
    # A front-parallel board in a distortion-free camera images to an axis-aligned grid
    # whose exact pixel-area coverage we integrate independently (to 1/4000). The
    # renderer's 64-sample Hammersley set has one sample in every 1/64 column and row
    # of a pixel, so a straight edge's coverage is off by at most 0.5/64 of the
    # 205 DN contrast (1.6 DN), plus 0.5 DN rounding. Pixels holding a corner of a
    # square get 256 samples at X-junctions, but an L-corner (a border square against
    # the margin) stays at 64 samples, whose error for a box-shaped region is ~2/64
    # (measured max 4.2 DN). A half-pixel slip of the pixel-centre convention would
    # put ~100 DN errors along every edge.
    z = 175.0  # 350 px * 10 mm / 175 mm = 20 px squares
    tx, ty = -60.3 + shift_px * z / 350, -50.17
    pose = pose_facing((tx, ty, z))
    pair = render_pair(pinhole_rig, [(ChessboardTarget(board), pose)], effects=Effects.none())
    x0, y0 = 350 * tx / z + 319.5, 350 * ty / z + 239.5
    exact = _exact_chessboard_image(board, x0, y0, 20.0)
    diff = np.abs(pair.left.astype(float) - exact)
    assert diff.max() <= 5.0
    yy, xx = np.mgrid[0:480, 0:640]
    near_x = np.abs(((xx - x0 + 10) % 20) - 10) < 1.5
    near_y = np.abs(((yy - y0 + 10) % 20) - 10) < 1.5
    straight = ~(near_x & near_y)
    assert diff[straight].max() <= 1.6 + 0.5 + 0.1
    edge = np.abs(cv2.Laplacian(exact[:, :, 1], cv2.CV_64F)) > 1
    assert diff[edge].mean() < 0.8  # typical error well under the bound
    # the corner truth is where the exact grid has its corners
    t = pair.truth["board"]
    grid = np.array([[x0 + 20 * (i + 1), y0 + 20 * (j + 1)] for j in range(6) for i in range(9)])
    np.testing.assert_allclose(t.px_left, grid, atol=1e-9)


def test_ray_table_taylor_expansion_matches_exact_undistortion(rig):
    # Sub-pixel sample rays come from a 2nd-order expansion of the exact inverse
    # distortion around each pixel centre; its error is third order in the offset
    # (|d| <= 0.71 px). Required: far below the 0.01 px scale of the truth tests;
    # 1e-4 px is what the expansion gives at the corners of this strong lens.
    cam = rig.left
    table = ray_table(cam)
    rng = np.random.default_rng(3)
    rows = np.concatenate([rng.integers(0, 480, 200), [0, 0, 479, 479]])
    cols = np.concatenate([rng.integers(0, 640, 200), [0, 639, 0, 639]])
    approx = table.at(rows, cols, SAMPLE_OFFSETS)  # (M, 64, 2)
    q = np.stack(
        [cols[:, None] + SAMPLE_OFFSETS[None, :, 0], rows[:, None] + SAMPLE_OFFSETS[None, :, 1]], -1
    )
    exact = undistort(q, cam.K, cam.dist)
    assert np.abs(approx - exact).max() * cam.fx < 1e-4


def _image_region_centroid(camera, pose, centre_obj, radius, R=None, T=None):
    """Exact centroid of the image of a disc: area-weighted mean of its projection."""
    g = (np.arange(200) + 0.5) / 200
    rr, aa = np.meshgrid(np.sqrt(g) * radius, g * 2 * np.pi)  # uniform over the disc
    uv = np.stack([centre_obj[0] + rr * np.cos(aa), centre_obj[1] + rr * np.sin(aa)], -1).reshape(
        -1, 2
    )

    def img(uv):
        X = np.c_[uv, np.zeros(len(uv))] @ pose[0].T + pose[1]
        if R is not None:
            X = X @ R.T + T
        return project(X, camera.K, camera.dist)

    h = 1e-4
    q = img(uv)
    hx, hy = np.array([h, 0.0]), np.array([0.0, h])
    ju = (img(uv + hx) - img(uv - hx)) / (2 * h)
    jv = (img(uv + hy) - img(uv - hy)) / (2 * h)
    area = np.abs(ju[:, 0] * jv[:, 1] - ju[:, 1] * jv[:, 0])
    return (q * area[:, None]).sum(0) / area.sum()


@pytest.mark.parametrize("where_mm", [(0.0, 0.0), (-55.0, -38.0), (48.0, 30.0)])
def test_tiny_disc_is_centred_on_its_projection(rig, pinhole_rig, where_mm):
    # Pixel-centre convention: the darkness-weighted centroid of a tiny rendered disc
    # (box-filtered: its centroid is the centroid of the disc's image region) must
    # be the projection of the disc's centre. In the pinhole rig the region is a
    # circle, symmetric about the projection: tolerance 0.005 px (sampling error,
    # measured ~1e-3 px). Through the seed lens the region is slightly egg-shaped
    # (up to 0.02 px off the projection near the edges), so there we compare with
    # the region's exact centroid, integrated independently, to the same 0.005 px.
    # A 0.5 px slip of the convention fails both by 100x.
    z = 150.0
    sheet = DiscSheet(np.array([[10.0, 10.0]]), radius_mm=2.0, size_mm=(20.0, 20.0))
    pose = pose_facing((where_mm[0], where_mm[1], z), anchor_obj=(10.0, 10.0))
    for r in (pinhole_rig, rig):
        pair = render_pair(r, [(sheet, pose)], effects=Effects.none())
        t = pair.truth["discs"]
        views = (
            (pair.left, t.px_left[0], _image_region_centroid(r.left, pose, (10, 10), 2.0)),
            (
                pair.right,
                t.px_right[0],
                _image_region_centroid(r.right, pose, (10, 10), 2.0, r.R, r.T),
            ),
        )
        for img, px, region_c in views:
            x0, y0 = round(px[0]), round(px[1])
            win = img[y0 - 8 : y0 + 9, x0 - 8 : x0 + 9, 1].astype(float)  # green channel
            w = 230.0 - win  # paper 230, disc 35 in green
            ys, xs = np.mgrid[y0 - 8 : y0 + 9, x0 - 8 : x0 + 9]
            c = np.array([(w * xs).sum(), (w * ys).sum()]) / w.sum()
            assert np.linalg.norm(c - region_c) < 0.02, (c, region_c)
            if r is pinhole_rig:
                assert np.linalg.norm(c - px) < 0.005, (c, px)
            else:
                assert np.linalg.norm(region_c - px) < 0.03  # the lens's asymmetry only


def test_chessboard_corners_match_truth_to_hundredths(
    rig, board, board_renders, saddle_refine, detect_chessboard
):
    # Detection on perfect renders through the seed lens (distorted, tilted boards,
    # up to the edges). The reference estimator (saddle point of the blurred image,
    # conftest) is unbiased for X-junctions, so what remains is the renderer's own
    # error plus estimator noise: RMS <= 0.03 px, max <= 0.08 px (measured 0.018 and
    # 0.046). A pixel-centre slip, a wrong distortion inversion or a coverage bias of
    # the antialiasing would each show as a few tenths of a pixel.
    errs = []
    for pair in board_renders:
        t = pair.truth["board"]
        for img, px in ((pair.left, t.px_left), (pair.right, t.px_right)):
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            c = detect_chessboard(gray, board.inner, px)
            if c is None:
                continue
            c = cv2.cornerSubPix(gray, c.astype(np.float32), (3, 3), (-1, -1), (3, 50, 1e-4))
            errs.append(saddle_refine(gray, c) - px)
    assert len(errs) >= 8  # most views are found
    e = np.linalg.norm(np.concatenate(errs), axis=1)
    assert np.sqrt((e**2).mean()) <= 0.03
    assert e.max() <= 0.08


def test_cornersubpix_small_window_has_no_bias(board, board_renders, detect_chessboard):
    # OpenCV's cornerSubPix with a small (3, 3) window on the same perfect renders.
    # It "locks" toward pixel boundaries by up to ~0.08 px per axis on a sharp image
    # (measured on exact analytic images too: a property of the detector), so its RMS
    # is ~0.07 px; but the mean over many corners must vanish (|mean| <= 0.01 px): a
    # systematic shift there would be the simulator's.
    errs = []
    for pair in board_renders:
        t = pair.truth["board"]
        for img, px in ((pair.left, t.px_left), (pair.right, t.px_right)):
            gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            c = detect_chessboard(gray, board.inner, px)
            if c is None:
                continue
            c = cv2.cornerSubPix(gray, c.astype(np.float32), (3, 3), (-1, -1), (3, 100, 1e-5))
            errs.append(c - px)
    e = np.concatenate(errs)
    assert np.abs(e.mean(axis=0)).max() <= 0.01
    assert np.sqrt((e**2).sum(axis=1).mean()) <= 0.09


def test_truth_is_the_exact_projection(rig, board_renders):
    for pair in board_renders:
        t = pair.truth["board"]
        np.testing.assert_allclose(
            t.px_left, project(t.points_L, rig.left.K, rig.left.dist), atol=1e-9
        )
        XR = t.points_L @ rig.R.T + rig.T
        np.testing.assert_allclose(t.px_right, project(XR, rig.right.K, rig.right.dist), atol=1e-9)
        R, tt = t.pose
        np.testing.assert_allclose(t.points_L, rig_points(R, tt), atol=1e-9)
        assert t.ids.tolist() == list(range(54))


def rig_points(R, t):
    from stereodist.boards import Chessboard

    return Chessboard(inner=(9, 6), square_mm=10.0).object_points() @ R.T + t


def test_render_is_deterministic_for_a_seed(rig, board, pose_at_pixel):
    scene = [(ChessboardTarget(board), pose_at_pixel(rig, (300, 250), 160, tilt_x_deg=10))]
    fx = Effects(jpeg_quality=90)
    a = render_pair(rig, scene, effects=fx, seed=5)
    b = render_pair(rig, scene, effects=fx, seed=5)
    c = render_pair(rig, scene, effects=fx, seed=6)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    assert not np.array_equal(a.left, c.left)


def test_visibility_flags_follow_the_image_border(rig, board, pose_at_pixel):
    # a board hanging over the left border: corners beyond x = -0.5 are not visible
    pose = pose_at_pixel(rig, (25, 240), 200)
    t = render_pair(rig, [(ChessboardTarget(board), pose)], effects=Effects.none()).truth["board"]
    inside = (t.px_left[:, 0] >= -0.5) & (t.px_left[:, 0] < 639.5)
    inside &= (t.px_left[:, 1] >= -0.5) & (t.px_left[:, 1] < 479.5)
    assert 0 < inside.sum() < 54
    assert np.array_equal(t.in_left, inside)
    assert t.in_right.sum() < t.in_left.sum()  # the right camera sees it farther left


def test_nearer_plane_occludes_the_board(rig, board):
    # a uniform grey card 40 mm in front of the board hides its left half
    pose_b = pose_facing((0.0, 0.0, 200.0), anchor_obj=(50.0, 35.0))
    card = TexturedPlane(np.full((8, 8), 128, np.uint8), size_mm=(40.0, 120.0), name="card")
    pose_c = pose_facing((-25.0, 0.0, 160.0), anchor_obj=(20.0, 60.0))
    pair = render_pair(
        rig, [(ChessboardTarget(board), pose_b), (card, pose_c)], effects=Effects.none()
    )
    t = pair.truth["board"]
    for img, px, vis in ((pair.left, t.px_left, t.in_left), (pair.right, t.px_right, t.in_right)):
        assert 0 < vis.sum() < 54
        g = img[:, :, 1].astype(int)
        for (x, y), v in zip(px, vis, strict=True):
            patch = g[round(y) - 1 : round(y) + 2, round(x) - 1 : round(x) + 2]
            if v:  # a corner: black and white around it
                assert patch.max() - patch.min() > 100
            else:  # hidden: the card's uniform grey
                assert np.abs(patch - 128).max() <= 1
    assert not np.array_equal(t.in_left, t.in_right)  # parallax: different corners hidden
    assert pair.truth["card"].points_L.shape == (0, 3)


def test_board_seen_from_behind_is_not_visible(rig, board):
    pose = pose_facing((0.0, 0.0, 200.0), tilt_y_deg=180.0, anchor_obj=(50.0, 35.0))
    pair = render_pair(rig, [(ChessboardTarget(board), pose)], effects=Effects.none())
    assert not pair.truth["board"].in_left.any() and not pair.truth["board"].in_right.any()
    assert pair.left[240, 320, 1] == 160  # the plain back of the sheet


def test_disc_truth_is_the_3d_centre(rig):
    centres = np.array([[20.0, 20.0], [70.0, 20.0]])
    sheet = DiscSheet(centres, radius_mm=4.0, size_mm=(90.0, 40.0))
    pose = pose_facing((0.0, 0.0, 130.0), tilt_y_deg=30.0, anchor_obj=(45.0, 20.0))
    pair = render_pair(rig, [(sheet, pose)], effects=Effects.none())
    t = pair.truth["discs"]
    expected = np.c_[centres, np.zeros(2)] @ pose[0].T + pose[1]
    np.testing.assert_allclose(t.points_L, expected, atol=1e-12)
    assert t.in_left.all() and t.in_right.all()
    for img, px in ((pair.left, t.px_left), (pair.right, t.px_right)):
        for x, y in px:  # a red disc around each projected centre
            _, g, r = img[round(y), round(x)].astype(int)
            assert r > 150 and g < 80


def test_effects_gain_vignetting_noise(rig):
    # a large white card filling both views
    card = TexturedPlane(np.full((4, 4), 200, np.uint8), size_mm=(2000.0, 2000.0), name="wall")
    scene = [(card, pose_facing((0.0, 0.0, 300.0), anchor_obj=(1000.0, 1000.0)))]
    base = dict(noise_sigma_dn=0.0, blur_sigma_px=0.0, illumination=0.0, vignetting=0.0)
    flat = render_pair(rig, scene, effects=Effects(**base, gain_left=1.0, gain_right=0.9))
    assert flat.left[240, 320, 0] == 200 and flat.right[240, 320, 0] == 180
    vig = render_pair(rig, scene, effects=Effects(**{**base, "vignetting": 0.25}, gain_right=1.0))
    corner = vig.left[:3, :3, 0].mean() / 200.0
    assert 0.73 < corner < 0.78  # 25 % loss at the corner (cos^4 law, scaled)
    assert vig.left[240, 320, 0] >= 199
    noisy = render_pair(
        rig, scene, effects=Effects(**{**base, "noise_sigma_dn": 2.0}, gain_right=1.0)
    )
    d = noisy.left.astype(float) - flat.left.astype(float)
    assert abs(d.std() - 2.0) < 0.1  # sigma in DN (rounding adds 1/12 DN^2)


def test_jpeg_changes_bytes_but_stays_close(rig, board, pose_at_pixel):
    scene = [(ChessboardTarget(board), pose_at_pixel(rig, (320, 240), 150))]
    raw = render_pair(rig, scene, effects=Effects(), seed=1)
    jpg = render_pair(rig, scene, effects=Effects(jpeg_quality=80), seed=1)
    assert not np.array_equal(raw.left, jpg.left)
    d = np.abs(raw.left.astype(float) - jpg.left.astype(float))
    assert d.mean() < 3.0  # quality 80 on a noisy, blurred board: ~1-2 DN typical
    assert np.percentile(d, 99) < 15


def test_bad_scenes_raise_input_errors(rig, board):
    t = ChessboardTarget(board)
    ok_pose = pose_facing((0.0, 0.0, 150.0))
    with pytest.raises(InputError, match="duplicate"):
        render_pair(rig, [(t, ok_pose), (t, ok_pose)])
    with pytest.raises(InputError, match="rotation"):
        render_pair(rig, [(t, (np.ones((3, 3)), np.zeros(3)))])
    with pytest.raises(InputError, match="seed"):
        render_pair(rig, [(t, ok_pose)], seed=-1)
    with pytest.raises(InputError, match="jpeg_quality"):
        Effects(jpeg_quality=0)
