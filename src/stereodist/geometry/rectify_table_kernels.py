"""Compiled kernels of :mod:`stereodist.geometry.rectify_table`: the bilinear lookup of
a per-pixel table (raw -> rectified pixels) with its Jacobian.

The table is flat, ``(H W, 2)`` float64 in row-major order; its cell ``(j, i)`` holds
the value at raw pixel ``(x0 + i, y0 + j)``; the sampler itself,
:func:`~stereodist.geometry.image_kernels.table_bilinear_k`, lives with the other
bilinear samplers (imported here for its callers). Checked against a numpy reference in
tests/targets/test_cup_rim_jit.py (``test_run_trimming_and_table_lookup``).
"""

from __future__ import annotations

import numpy as np

from stereodist.geometry.image_kernels import table_bilinear_k
from stereodist.jit import kernel

__all__ = ["table_bilinear_k", "table_lookup_k"]


@kernel
def table_lookup_k(flat, width, x0, y0, p):
    """:func:`table_bilinear_k` of raw pixels ``p`` (N, 2): ((N, 2), (N, 2, 2))."""
    u = np.empty((p.shape[0], 2))
    J = np.empty((p.shape[0], 2, 2))
    for i in range(p.shape[0]):
        table_bilinear_k(flat, width, x0, y0, p[i, 0], p[i, 1], u[i], J[i])
    return u, J
