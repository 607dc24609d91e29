"""Small-array helpers of ``face-mouth``'s per-pair path: the same numbers as numpy's
functions, without their per-call overhead (~12 µs for ``np.median`` of 8 values
against ~1 µs here; a pair takes a few dozen).

SYNOPSIS
    >>> import numpy as np
    >>> median(np.array([3.0, 1.0, 2.0, 10.0]))
    2.5
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def median(a: NDArray[np.float64]) -> float:
    """``float(np.median(a))`` of a 1-D array, the same number: the middle value of
    the sorted values, or the mean of the two middle ones (``(a + b) / 2``, as numpy
    computes it). An empty array or one holding a NaN or an infinity goes to numpy
    (its NaN and warnings)."""
    a = np.asarray(a, np.float64).ravel()
    n = len(a)
    if n == 0 or not math.isfinite(float(a.sum())):
        return float(np.median(a))
    s = np.sort(a)
    h = n // 2
    if n % 2:
        return float(s[h])
    return (float(s[h - 1]) + float(s[h])) / 2.0
