"""The compiled checks of ``MarkerDetector.track`` (``cell_sums_k``, ``marker_checks_k``)
against OpenCV's own sampling and against the plain Python/OpenCV implementation they
replaced (a reference copy below), on the benchmark's simulated moving markers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from stereodist.targets.markers import (
    CORNER_WINDOW_REL,
    MAX_CORNER_DEVIATION_PX,
    MarkerDetector,
)
from stereodist.targets.markers_kernels import cell_sums_k, marker_checks_k


@pytest.fixture(scope="module")
def frames():
    """3 consecutive grey pairs of ``bench.live``'s moving markers 3 and 7 (16 mm,
    15-17 cm) with the simulator's truth."""
    from stereodist.bench.live import _scene
    from stereodist.sim import render_pair, seed_rig

    rig = seed_rig()
    out = []
    for k in range(3):
        rp = render_pair(rig, _scene("markers", k, 16), seed=k)
        grey = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in (rp.left, rp.right)]
        out.append((grey, rp))
    return out


def _opencv_cell_sums(patch: np.ndarray, corners: np.ndarray, n: int) -> np.ndarray:
    """The sampling the kernel replaced: homography, perspectiveTransform, remap."""
    m = 2 * n
    sq = np.array([[-0.5, -0.5], [m - 0.5, -0.5], [m - 0.5, m - 0.5], [-0.5, m - 0.5]])
    yy, xx = np.mgrid[0:m, 0:m]
    grid = np.stack([xx, yy], axis=-1).reshape(1, -1, 2).astype(np.float32)
    H = cv2.getPerspectiveTransform(sq.astype(np.float32), corners.astype(np.float32))
    xy = cv2.perspectiveTransform(grid, H).reshape(m, m, 2)
    smp = cv2.remap(patch, xy, None, cv2.INTER_LINEAR)
    return smp.reshape(n, 2, n, 2).astype(np.int64).sum(axis=(1, 3))


def _reference_track(det: MarkerDetector, image, marker_id, predicted, last):
    """``MarkerDetector.track`` as it was before the kernel (plain Python + OpenCV)."""
    n = int(det._dict.markerSize) + 2
    img = cv2.aruco.generateImageMarker(det._dict, marker_id, n).ravel().tolist()
    white = [i for i, v in enumerate(img) if v > 127]
    black = [i for i, v in enumerate(img) if v <= 127]
    H, W = image.shape[:2]
    l0, l1, l2, l3 = last.tolist()
    dist = math.dist
    side_last = (dist(l0, l1), dist(l1, l2), dist(l2, l3), dist(l3, l0))
    module = sum(side_last) / (4 * n)
    if not module >= 3.0:
        return None
    win = min(det._win_max, max(1, round(CORNER_WINDOW_REL * module)))
    (ax, ay), (bx, by), (cx_, cy_), (dx_, dy_) = predicted.tolist()
    pad = win + 3
    x0, y0 = math.floor(min(ax, bx, cx_, dx_)) - pad, math.floor(min(ay, by, cy_, dy_)) - pad
    x1 = math.ceil(max(ax, bx, cx_, dx_)) + pad + 1
    y1 = math.ceil(max(ay, by, cy_, dy_)) + pad + 1
    if x0 < 0 or y0 < 0 or x1 > W or y1 > H:
        return None
    patch = image[y0:y1, x0:x1]
    start = np.array(
        [[ax - x0, ay - y0], [bx - x0, by - y0], [cx_ - x0, cy_ - y0], [dx_ - x0, dy_ - y0]],
        np.float32,
    )
    ref = cv2.cornerSubPix(patch, start.copy(), (win, win), (-1, -1), det._criteria)
    ref = ref.reshape(4, 2)
    c = ref.tolist()
    moves = [(cx - sx, cy - sy) for (cx, cy), (sx, sy) in zip(c, start.tolist(), strict=True)]
    for dx, dy in moves:
        if not (abs(dx) <= win and abs(dy) <= win):
            return None
    mx = 0.25 * (moves[0][0] + moves[1][0] + moves[2][0] + moves[3][0])
    my = 0.25 * (moves[0][1] + moves[1][1] + moves[2][1] + moves[3][1])
    lim2 = MAX_CORNER_DEVIATION_PX * MAX_CORNER_DEVIATION_PX
    for dx, dy in moves:
        if (dx - mx) * (dx - mx) + (dy - my) * (dy - my) > lim2:
            return None
    nxt = [1, 2, 3, 0]
    for k in range(4):
        a, b, e = c[k], c[nxt[k]], c[nxt[nxt[k]]]
        cross = (b[0] - a[0]) * (e[1] - b[1]) - (b[1] - a[1]) * (e[0] - b[0])
        if not cross > 0:
            return None
        if abs(math.dist(a, b) - side_last[k]) > 0.15 * side_last[k]:
            return None
    v = _opencv_cell_sums(patch, ref, n).ravel().tolist()
    wv = [v[i] for i in white]
    bv = [v[i] for i in black]
    w_mean = sum(wv) / (4.0 * len(wv))
    b_mean = sum(bv) / (4.0 * len(bv))
    contrast = w_mean - b_mean
    if not contrast >= 20.0:
        return None
    thr = 0.5 * (w_mean + b_mean)
    if min(wv) / 4.0 - thr < 0.3 * contrast or thr - max(bv) / 4.0 < 0.3 * contrast:
        return None
    return ref.astype(np.float64) + np.array([x0, y0], np.float64)


def test_cell_sums_are_opencv_samples(frames):
    """Exact equality (the same integer samples) with OpenCV's homography +
    perspectiveTransform + remap: on the markers of the renders with their corners
    moved by up to 2 px (quads of every shape the tracking meets), and on random
    textures with random quads, some reaching outside the patch (remap's constant
    border of 0)."""
    rng = np.random.default_rng(7)
    det = MarkerDetector()
    n = det._n
    checked = 0
    for grey, _ in frames:
        for img in grey:
            for mid in (3, 7):
                c = det.detect(img, mid)
                assert c is not None
                x0, y0 = (np.floor(c.min(axis=0)) - 8).astype(int)
                x1, y1 = (np.ceil(c.max(axis=0)) + 9).astype(int)
                patch = img[y0:y1, x0:x1]
                for _ in range(40):
                    q = (c - [x0, y0] + rng.uniform(-2, 2, (4, 2))).astype(np.float32)
                    got = cell_sums_k(img, int(x0), int(y0), int(x1), int(y1), q, n)
                    np.testing.assert_array_equal(got, _opencv_cell_sums(patch, q, n))
                    checked += 1
    for _ in range(300):
        h, w = rng.integers(24, 70, 2)
        tex = cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (0, 0), 1.2)
        centre = rng.uniform([0.3 * w, 0.3 * h], [0.7 * w, 0.7 * h])
        half = rng.uniform(6, 0.6 * min(h, w))
        sq = np.array([[-1.0, -1], [1, -1], [1, 1], [-1, 1]]) * half
        q = (centre + sq + rng.uniform(-3, 3, (4, 2))).astype(np.float32)
        got = cell_sums_k(tex, 0, 0, int(w), int(h), q, n)
        np.testing.assert_array_equal(got, _opencv_cell_sums(tex, q, n))
        checked += 1
    assert checked == 3 * 2 * 2 * 40 + 300


def test_track_agrees_with_the_reference(frames):
    """``track`` (cornerSubPix + the compiled checks) returns exactly what the plain
    implementation returned (the same corners, bit for bit, or None in the same
    cases) for predictions around the true motion: the right ones, ones off by a
    shift or a corner moved alone (the moves-as-one and window checks), a previous
    quad of another size (the side check), the other marker's id (identity) and a
    blank image (contrast). Accepted and refused cases both occur."""
    rng = np.random.default_rng(3)
    det = MarkerDetector()
    accepted = refused = 0
    (g0, _), (g1, _), (g2, _) = frames
    for side in (0, 1):
        for mid in (3, 7):
            c0, c1 = det.detect(g0[side], mid), det.detect(g1[side], mid)
            pred = 2.0 * c1 - c0
            img = g2[side]
            cases = [(pred, c1), (pred, c1 * 1.0), (pred + 1.0, c1), (pred, 1.2 * c1 - 0.2 * c0)]
            for k in range(24):
                p = pred + rng.normal(0, 0.7, 2) + rng.normal(0, 0.12, (4, 2))
                if k % 3 == 0:
                    p[rng.integers(4)] += rng.normal(0, 1.5, 2)
                cases.append((p, c1))
            scale = c1.mean(axis=0) + 1.25 * (c1 - c1.mean(axis=0))
            cases.append((pred, scale))
            for p, last in cases:
                for m, im in ((mid, img), (10 - mid, img), (mid, np.full_like(img, 128))):
                    got = det.track(im, m, p, last)
                    ref = _reference_track(det, im, m, p, last)
                    assert (got is None) == (ref is None)
                    if got is not None:
                        np.testing.assert_array_equal(got, ref)
                        accepted += 1
                    else:
                        refused += 1
    assert accepted >= 50 and refused >= 150, (accepted, refused)


def test_marker_checks_failure_codes():
    """Each check of ``marker_checks_k`` on hand-made corners: a true 6 x 6-cell marker
    image (module 6 px) passes; the failures return their documented codes."""
    det = MarkerDetector()
    cells = det._cell_classes(3)
    img = np.full((60, 60), 255, np.uint8)
    img[6:42, 6:42] = cv2.aruco.generateImageMarker(det._dict, 3, 36)
    # corners of the 36 px marker (pixel centres at integers: its edges at 5.5, 41.5)
    ref = np.array([[5.5, 5.5], [41.5, 5.5], [41.5, 41.5], [5.5, 41.5]], np.float32)
    sides = np.full(4, 36.0)

    def code(r, start=None, s=sides, c=cells, image=img):
        st = r if start is None else start
        return marker_checks_k(image, 0, 0, 60, 60, st, r, 4, s, c, MAX_CORNER_DEVIATION_PX)

    assert code(ref) == 0
    assert code(ref, start=ref + 5.0) == 1  # beyond the window
    nan = ref.copy()
    nan[0, 0] = np.nan
    assert code(nan, start=ref) == 1
    moved = ref.copy()
    moved[2] += 1.0
    assert code(moved, start=ref) == 2  # one corner moved alone
    assert code(ref[[0, 3, 2, 1]]) == 3  # counter-clockwise
    assert code(ref, s=sides * 1.3) == 4
    assert code(ref, image=np.full_like(img, 128)) == 6
    assert code(ref, c=det._cell_classes(7)) == 7  # another marker's pattern


def test_diagonal_crossings_match_numpy():
    """The compiled crossings of the diagonals (many quads, four quads per call) and
    the one-quad Python path give the numpy formula's numbers bit for bit (the same
    IEEE operations in the same order), NaN for parallel diagonals; and the exact
    centre of a square seen in perspective (truth: the projected centre, 1e-9 px)."""
    from stereodist.targets.markers import diagonal_intersection
    from stereodist.targets.markers_kernels import four_crossings_k

    rng = np.random.default_rng(11)
    q = rng.uniform(0, 640, (200, 4, 2))
    c0, c1, c2, c3 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    d1, d2, e = c2 - c0, c3 - c1, c1 - c0
    den = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    ref = c0 + ((e[:, 0] * d2[:, 1] - e[:, 1] * d2[:, 0]) / den)[:, None] * d1
    np.testing.assert_array_equal(diagonal_intersection(q), ref)
    np.testing.assert_array_equal(
        diagonal_intersection(q.reshape(4, 50, 4, 2)), ref.reshape(4, 50, 2)
    )
    for k in range(0, 200, 4):
        np.testing.assert_array_equal(four_crossings_k(*q[k : k + 4]), ref[k : k + 4])
        np.testing.assert_array_equal(diagonal_intersection(q[k]), ref[k])
    flat = np.array([[0.0, 0], [1, 0], [2, 0], [3, 0]])  # parallel (collinear) diagonals
    assert np.isnan(diagonal_intersection(flat)).all()
    assert np.isnan(diagonal_intersection(flat[None])).all()
    K = np.array([[350.0, 0, 320], [0, 350, 240], [0, 0, 1]])
    a = 0.7
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    sq = np.array([[-8.0, -8, 0], [8, -8, 0], [8, 8, 0], [-8, 8, 0], [0, 0, 0]]) @ R.T + [3, 2, 90]
    p = sq @ K.T
    p = p[:, :2] / p[:, 2:]
    assert np.abs(four_crossings_k(p[:4], p[:4], p[:4], p[:4]) - p[4]).max() < 1e-9
