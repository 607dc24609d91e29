"""face_small.median against numpy's median: the same float, bit for bit, on the
sizes and values the per-pair path sees (8 lip points, 37 references, ties), and
numpy's own answer where a NaN or an infinity is in the data."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.targets.face_small import median


@pytest.mark.parametrize("n", [1, 2, 3, 7, 8, 9, 17, 37, 128, 129])
def test_median_is_numpys(n):
    rng = np.random.default_rng(n)
    for _ in range(50):
        a = rng.normal(30.0, 5.0, n) * 10.0 ** rng.integers(-3, 4)
        assert median(a) == float(np.median(a))  # exact: the same float
        ties = np.round(a[: max(n // 2, 1)], 0).repeat(2)
        assert median(ties) == float(np.median(ties))


def test_median_non_finite_goes_to_numpy():
    assert np.isnan(median(np.array([1.0, np.nan, 3.0])))
    assert median(np.array([1.0, np.inf, 3.0])) == 3.0
    with pytest.warns(RuntimeWarning):
        assert np.isnan(median(np.array([])))
