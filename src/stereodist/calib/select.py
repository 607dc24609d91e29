"""Pick a diverse, sharp subset of calibration pairs from a large capture.

Calibration cost grows about quadratically with the number of views (a joint solve of
240 views takes ~11 s with OpenCV 5.1, ~8 min with 4.x) while views that repeat the
same pose add little. :func:`select_diverse` keeps N pairs that spread over the
(x, y, size, skew) space of both cameras (ROS camera_calibration's view parameters,
:mod:`stereodist.calib.quality`):

1. skip pairs whose board is incomplete in either image (chessboards; ChArUco views
   may be partial) or blurred (sharpness below ``min_sharpness`` or below
   ``relative_sharpness`` x the capture's median);
2. farthest-point sampling on the 8 features (x, y, size, skew of left and right):
   start with the sharpest pair nearest the feature-space mean, then repeatedly add
   the pair farthest from everything chosen, its distance weighted by its sharpness
   relative to the median (capped at 1); of near-duplicates of the pick (feature
   distance below ``duplicate_radius``) the sharpest is taken instead.

SYNOPSIS
    picked, skipped = select_diverse(qualities, 40)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stereodist.calib.quality import BLUR_SHARPNESS, PairQuality
from stereodist.calib.rejection import Rejection, RejectKind
from stereodist.errors import InputError

# Weight of the skew feature: ROS's skew spans [0, 1] like the others, but a tilt is
# worth more to the focal length than a shift of the same size.
FEATURE_WEIGHTS = np.array([1.0, 1.0, 1.0, 1.5] * 2)


def select_diverse(
    pairs: Sequence[PairQuality | None],
    n: int,
    *,
    require_complete: bool = True,
    min_sharpness: float = BLUR_SHARPNESS,
    relative_sharpness: float = 0.6,
    duplicate_radius: float = 0.03,
) -> tuple[list[int], list[tuple[int, Rejection]]]:
    """Indices of up to ``n`` diverse, sharp pairs, and the (index, reason) of skipped ones.

    ARGUMENTS
        pairs: one :class:`PairQuality` per input pair, or None where the board was
            not found in both images.
        n: how many to keep.
        require_complete: skip pairs where either image misses corners.
        min_sharpness, relative_sharpness: blur limits (absolute px^-1, fraction of
            the median sharpness of the usable pairs).
        duplicate_radius: feature distance below which two views count as the same
            pose; of such near-duplicates the sharpest is kept.

    RETURNED VALUE
        (chosen indices in selection order, [(index, :class:`Rejection`)] of pairs not
        eligible; each reason's ``kind`` is NO_BOARD, INCOMPLETE or BLURRED).
    """
    if n < 1:
        raise InputError(f"number of pairs to select must be positive, got {n}")
    skipped: list[tuple[int, Rejection]] = []
    cand: list[int] = []
    for i, p in enumerate(pairs):
        if p is None:
            skipped.append((i, Rejection(RejectKind.NO_BOARD, "board not found in both images")))
        elif require_complete and not p.complete:
            side = "left" if not p.left.complete else "right"
            skipped.append(
                (i, Rejection(RejectKind.INCOMPLETE, f"board incomplete in the {side} image"))
            )
        else:
            cand.append(i)
    if not cand:
        return [], skipped
    sharp = np.array([pairs[i].sharpness for i in cand], dtype=np.float64)  # type: ignore[union-attr]
    med = float(np.nanmedian(sharp)) if np.any(np.isfinite(sharp)) else float("nan")
    keep = []
    for i, s in zip(cand, sharp, strict=True):
        if np.isfinite(s) and (
            s < min_sharpness or (np.isfinite(med) and s < relative_sharpness * med)
        ):
            skipped.append(
                (
                    i,
                    Rejection(
                        RejectKind.BLURRED,
                        f"blurred: sharpness {s:.2f} (median {med:.2f}, limit "
                        f"{max(min_sharpness, relative_sharpness * med):.2f})",
                    ),
                )
            )
        else:
            keep.append(i)
    if not keep:
        return [], sorted(skipped)
    F = np.array([pairs[i].features() for i in keep]) * FEATURE_WEIGHTS  # type: ignore[union-attr]
    s = np.array([pairs[i].sharpness for i in keep], dtype=np.float64)  # type: ignore[union-attr]
    w = (
        np.ones(len(keep))
        if not np.isfinite(med)
        else np.clip(np.nan_to_num(s / med, nan=1.0), 0.0, 1.0)
    )
    sharp_keep = np.nan_to_num(s, nan=0.0)

    def sharpest_near(k: int) -> int:
        # of near-duplicates of view k (the same pose, a slow hand), keep the sharpest
        close = np.flatnonzero(np.linalg.norm(F - F[k], axis=1) <= duplicate_radius)
        near = [j for j in close if j not in chosen_set]
        return int(max(near, key=lambda j: sharp_keep[j])) if near else k

    centre = np.linalg.norm(F - F.mean(axis=0), axis=1)
    chosen: list[int] = []
    chosen_set: set[int] = set()
    k = sharpest_near(int(np.argmin(centre)))
    chosen.append(k)
    chosen_set.add(k)
    dmin = np.linalg.norm(F - F[k], axis=1)
    while len(chosen) < min(n, len(keep)):
        score = dmin * w
        score[chosen] = -1.0
        k = sharpest_near(int(np.argmax(score)))
        chosen.append(k)
        chosen_set.add(k)
        dmin = np.minimum(dmin, np.linalg.norm(F - F[k], axis=1))
    return [keep[k] for k in chosen], sorted(skipped)
