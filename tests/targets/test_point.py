"""Tracked point target: NCC along the rectified epipolar line, against exact truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.geometry.image_kernels import bilinear
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.targets.point import PointTarget, quadratic_peak


def test_quadratic_peak_is_exact_on_a_quadratic():
    yy, xx = np.mgrid[0:3, 0:3]
    for dy, dx in ((0.3, -0.4), (-0.1, 0.45), (0.0, 0.0)):
        v = 5.0 - (yy - 1 - dy) ** 2 - 2 * (xx - 1 - dx) ** 2 + 0.3 * (yy - 1 - dy) * (xx - 1 - dx)
        assert quadratic_peak(v) == pytest.approx((dy, dx), abs=1e-9)


def test_bilinear_matches_opencv_getrectsubpix():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 255, (40, 50)).astype(np.float32)
    xy = np.array([[10.25, 7.5], [30.75, 20.125]])
    v, ok = bilinear(g, xy)
    ref = [cv2.getRectSubPix(g, (1, 1), tuple(p))[0, 0] for p in xy]
    assert ok.all() and np.allclose(v, ref, atol=1e-3)
    assert not bilinear(g, np.array([[-1.0, 3.0]]))[1][0]


def _texture(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.integers(0, 255, (400, 400)).astype(np.uint8), (0, 0), 3)
    return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX)


@pytest.fixture(scope="module")
def scene():
    """A textured card tilted 15°, keypoints at its centre and near a corner; rendered twice."""
    from stereodist.sim import TexturedPlane, pose_facing, render_pair, seed_rig

    rig = seed_rig()
    card = TexturedPlane(
        _texture(0),
        size_mm=(40.0, 40.0),
        keypoints_mm=np.array([[20.0, 20.0], [8.0, 30.0]]),
        name="card",
    )
    renders = []
    for k in range(2):
        pose = pose_facing((1.0 * k, -30.0, 160.0), anchor_obj=(20.0, 20.0), tilt_y_deg=15)
        renders.append(render_pair(rig, [(card, pose)], seed=10 + k))
    return rig, renders


def test_match_and_track_against_truth(scene):
    rig, renders = scene
    st = SparseStereo(rig)
    for kp in (0, 1):
        p0 = renders[0].truth["card"].px_left[kp]
        t = PointTarget(*p0)
        for k, rp in enumerate(renders):
            o = t.locate(rp.left, rp.right, st)[0]
            assert o.in_both, o.note
            # tracked in the left view (the card moved 1 mm = ~2 px) to ~0.05 px
            assert np.linalg.norm(o.left_px - rp.truth["card"].px_left[kp]) < 0.1, k
            X = st.triangulate(o.rect_left[None], o.rect_right[None])[0]
            # 0.15 mm: sub-0.1 px matching at 160 mm depth (1.2 mm per px of disparity)
            assert np.linalg.norm(X - rp.truth["card"].points_L[kp]) < 0.15
            assert abs(o.rect_left[1] - o.rect_right[1]) < 0.1  # epipolar mismatch ~0


def test_occluded_in_right_view_is_one_view(scene):
    rig, renders = scene
    st = SparseStereo(rig)
    rp = renders[0]
    t = PointTarget(*rp.truth["card"].px_left[0])
    right = np.full_like(rp.right, 90)  # a flat grey: nothing to match
    o = t.locate(rp.left, right, st)[0]
    assert o.left_px is not None and o.right_px is None and not o.ambiguous


def test_repetitive_texture_is_ambiguous():
    from stereodist.sim import TexturedPlane, pose_facing, render_pair, seed_rig

    rig = seed_rig()
    x = np.arange(800)
    stripes = (127 + 100 * np.sin(2 * np.pi * x / 40.0)).astype(np.uint8)  # 2 mm period
    tex = np.tile(stripes, (200, 1))
    plane = TexturedPlane(tex, size_mm=(80.0, 20.0), name="stripes")
    rp = render_pair(
        rig, [(plane, pose_facing((0.0, 0.0, 150.0), anchor_obj=(40.0, 10.0)))], seed=3
    )
    o = PointTarget(320.0, 240.0).locate(rp.left, rp.right, SparseStereo(rig))[0]
    assert o.ambiguous and o.right_px is None, o.note
