"""The premises of the rim tests' shared approaches (tests/targets/approaches.py): a short
approach is the prefix of a long one, pixel for pixel, and so are its readings."""

from __future__ import annotations

import numpy as np

from stereodist.bench.rim_matrix import approach_rows, rendered_pairs

SHORT = 3


def test_a_short_approach_is_the_long_ones_prefix(approaches, tmp_path):
    """grey over 3 pairs, rendered on its own, against the first 3 of the shared 36:
    the same pixels in both views and the same truth; the pipeline's readings (state,
    distance, σ, reasons, the rim's circle) the same on both specs."""
    alone, truth, _ = rendered_pairs("grey", tmp_path, pairs=SHORT)
    shared, shared_truth, _ = approaches.pairs("grey", SHORT)
    assert len(shared) == SHORT and shared_truth["frames"] == truth["frames"]
    for a, b in zip(alone, shared, strict=True):
        assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    fresh = approach_rows("grey", tmp_path, pairs=SHORT)
    for spec, rows in approaches.rows("grey", SHORT).items():
        for (m, prim, fr), (m2, prim2, fr2) in zip(rows, fresh[spec], strict=True):
            keys = ("state", "distance_mm", "sigma_mm", "reasons")
            assert [m.get(k) for k in keys] == [m2.get(k) for k in keys], spec
            assert prim == prim2 and fr == fr2
