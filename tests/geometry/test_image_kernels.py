"""The bilinear samplers of ``geometry/image_kernels.py`` against readable numpy
references (the formula each docstring states) and against OpenCV's ``cv2.remap``."""

from __future__ import annotations

import cv2
import numpy as np

from stereodist.geometry.image_kernels import (
    bilinear,
    sample_inside_k,
    sample_replicate_k,
    sample_u8_cv_k,
    table_bilinear_k,
)


def _ref_replicate(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The readable reference: clamp the four neighbours into the image, then the
    float64 bilinear formula of the docstring."""
    h, w = img.shape
    fx, fy = np.floor(x), np.floor(y)
    ax, ay = x - fx, y - fy
    x0, y0 = fx.astype(int), fy.astype(int)
    x1, y1 = np.clip(x0 + 1, 0, w - 1), np.clip(y0 + 1, 0, h - 1)
    x0, y0 = np.clip(x0, 0, w - 1), np.clip(y0, 0, h - 1)
    f = img.astype(np.float64)
    p00, p01, p10, p11 = f[y0, x0], f[y0, x1], f[y1, x0], f[y1, x1]
    return (1.0 - ay) * ((1.0 - ax) * p00 + ax * p01) + ay * ((1.0 - ax) * p10 + ax * p11)


def test_sample_replicate_is_its_formula_and_opencv_replicate() -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (40, 50)).astype(np.uint8)
    wx0, wy0, w, h = 7, 5, 30, 20
    win = img[wy0 : wy0 + h, wx0 : wx0 + w]
    # inside, on the border and beyond it (replicated)
    x = rng.uniform(-3, w + 2, 500)
    y = rng.uniform(-3, h + 2, 500)
    ours = np.array(
        [sample_replicate_k(img, wx0, wy0, w, h, a, b) for a, b in zip(x, y, strict=True)]
    )
    # the same IEEE operations in the same order: bit-identical
    np.testing.assert_array_equal(ours, _ref_replicate(win, x, y))
    # OpenCV quantises the fraction to 1/32 px: on that grid it is the same sample
    # (float32 arithmetic: 255-level values to ~1e-4)
    xq, yq = np.round(x * 32) / 32, np.round(y * 32) / 32
    ours_q = np.array(
        [sample_replicate_k(img, wx0, wy0, w, h, a, b) for a, b in zip(xq, yq, strict=True)]
    )
    cv = cv2.remap(
        win.astype(np.float32),
        xq.astype(np.float32).reshape(1, -1),
        yq.astype(np.float32).reshape(1, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).ravel()
    assert np.abs(ours_q - cv).max() < 1e-3


def test_sample_inside_equals_replicate_inside() -> None:
    rng = np.random.default_rng(2)
    img = rng.uniform(0, 255, (30, 30))
    x = rng.uniform(0, 18.999, 300)
    y = rng.uniform(0, 13.999, 300)
    for a, b in zip(x, y, strict=True):
        assert sample_inside_k(img, 4, 3, a, b) == sample_replicate_k(img, 4, 3, 20, 15, a, b)


def test_sample_u8_is_opencv_remap_to_the_integer() -> None:
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (60, 70)).astype(np.uint8)
    x0, y0, w, h = 10, 8, 40, 30
    patch = np.ascontiguousarray(img[y0 : y0 + h, x0 : x0 + w])
    # points inside, across the edges (pixels outside the patch count 0)
    px = rng.uniform(-2, w + 1, 2000).astype(np.float32)
    py = rng.uniform(-2, h + 1, 2000).astype(np.float32)
    cv = cv2.remap(patch, px.reshape(1, -1), py.reshape(1, -1), cv2.INTER_LINEAR).ravel()
    ours = np.array([sample_u8_cv_k(img, x0, y0, w, h, a, b) for a, b in zip(px, py, strict=True)])
    np.testing.assert_array_equal(ours, cv.astype(np.int64))


def test_numpy_bilinear_is_replicate_inside_the_image() -> None:
    """Inside the image the numpy sampler is the float64 formula up to its float32
    weights (255-level values: < 1e-3); outside it is 0 and flagged."""
    rng = np.random.default_rng(4)
    g = rng.uniform(0, 255, (20, 25)).astype(np.float32)
    xy = np.stack([rng.uniform(0, 23.9, 400), rng.uniform(0, 18.9, 400)], 1)
    v, ok = bilinear(g, xy)
    assert ok.all()
    assert np.abs(v - _ref_replicate(g, xy[:, 0], xy[:, 1])).max() < 1e-3
    v, ok = bilinear(g, np.array([[-0.5, 3.0], [3.0, 19.5], [np.nan, 2.0]]))
    assert not ok.any() and (v == 0).all()


def test_table_bilinear_of_an_affine_table_is_exact() -> None:
    """A table holding an affine function of the pixel: bilinear interpolation is exact,
    and so is its Jacobian (the affine map's matrix)."""
    h, w, x0, y0 = 12, 15, 100, 50
    A = np.array([[1.25, -0.5], [0.25, 0.75]])
    b = np.array([3.0, -2.0])
    jj, ii = np.mgrid[0:h, 0:w]
    pix = np.stack([x0 + ii, y0 + jj], -1).reshape(-1, 2).astype(np.float64)
    flat = pix @ A.T + b
    rng = np.random.default_rng(5)
    for _ in range(100):
        p = np.array([x0 + rng.uniform(0, w - 1.001), y0 + rng.uniform(0, h - 1.001)])
        out, J = np.empty(2), np.empty((2, 2))
        table_bilinear_k(flat, w, x0, y0, p[0], p[1], out, J)
        np.testing.assert_allclose(out, A @ p + b, rtol=0, atol=1e-10)
        np.testing.assert_allclose(J, A, rtol=0, atol=1e-10)
