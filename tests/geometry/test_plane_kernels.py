"""The plane basis (geometry/plane_kernels.py) against its readable numpy reference:
bit-identical (the callers' messages are pinned byte for byte), orthonormal, a × b = n."""

from __future__ import annotations

import numpy as np

from stereodist.geometry.plane_kernels import plane_basis_k


def _ref(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gram-Schmidt of x (y near the x axis) against n, then b = n × a, in numpy."""
    h = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = h - (h @ n) * n
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def test_plane_basis_is_its_reference_and_orthonormal() -> None:
    rng = np.random.default_rng(7)
    n = rng.normal(size=(20000, 3))
    n[:50] = np.array([1.0, 0.0, 0.0]) + rng.normal(0, 1e-3, (50, 3))  # near the x axis: y is used
    n[50:60] = [[0.9, 0.4358898943540674, 0.0]] * 10  # at the switch
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for v in n:
        a, b = plane_basis_k(v)
        ra, rb = _ref(v)
        np.testing.assert_array_equal(a, ra)
        np.testing.assert_allclose(b, rb, rtol=0, atol=1e-15)
        assert abs(a @ v) < 1e-15 and abs(b @ v) < 1e-15 and abs(a @ b) < 1e-15
        assert abs(np.linalg.norm(a) - 1) < 1e-15 and abs(np.linalg.norm(b) - 1) < 1e-15
        np.testing.assert_allclose(np.cross(a, b), v, rtol=0, atol=1e-15)
