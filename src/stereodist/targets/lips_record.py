"""The lips record of a taught mouth: where face-mouth put the lips, against the taught point.

The taught point (a red disc held at the lips, :mod:`stereodist.targets.teach`) and
face-mouth's lips point (:mod:`stereodist.targets.face_mouth`) differ by a static offset
that is not known in advance: the teaching card's relief, the lips' bulge in front of
where they meet, the landmark model's bias for this face at this view. ``stereodist
teach mouth`` measures it once, right after the disc is taken away (the head unmoved,
the lips in view for a second): :func:`record_lips` turns those face-mouth readings
into a :class:`LipsRecord`, the mean offset ``lips - taught`` (frame L, mm) with the
covariance of that mean, stored in the taught-point file (key ``lips_record``,
docs/mouth.md).

With it, ``fixed:mouth.json,check=face`` compares each live lips reading with
``taught + offset`` in 3D (:func:`record_check`): the taught point's own error and
every static bias cancel, so a slip in any direction shows fully, not only its part
along the face's normal. Its covariance is the live reading's plus the record's (the
live reading's ± is that of an absolute position, long along the face: conservative
for the difference of two readings of the same face at the same view).

SYNOPSIS
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> lips = np.array([30.6, -50.2, 159.9]) + rng.normal(0, 0.05, (15, 3))
    >>> r = record_lips(lips, [30.0, -52.0, 157.0])
    >>> np.round(r.offset_mm, 1).tolist(), r.pairs_used
    ([0.6, 1.8, 2.9], 15)
    >>> sorted(r.to_json())[:3]
    ['cov_mm2', 'drift_mm', 'method']
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.targets.teach import TeachRefused, teach_point

# the fewest trusted face-mouth readings a record is made of
MIN_LIPS_PAIRS = 5
# the readings of a still face must hold together (mm): 95 % within MAX_SPREAD_MM of
# their median, the first and last third's medians within MAX_DRIFT_MM
MAX_SPREAD_MM = 1.5
MAX_DRIFT_MM = 1.0


@dataclass(frozen=True)
class LipsRecord:
    """The face-mouth lips point against the taught point at teaching time.

    offset_mm: (3,) the mean of ``lips - taught`` (frame L, mm). cov_mm: (3, 3) the
    covariance of that mean (mm²). pairs_used, pairs_rejected, spread_mm, drift_mm,
    sd_mm (the readings' per-axis standard deviation): how it was measured. info:
    free-form facts (JSON-ready).
    """

    offset_mm: NDArray[np.float64]
    cov_mm: NDArray[np.float64]
    pairs_used: int
    pairs_rejected: int = 0
    spread_mm: float = 0.0
    drift_mm: float = 0.0
    sd_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    info: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``lips_record`` object of a taught-point file."""
        return {
            "method": "face-mouth",
            "offset_mm": [float(v) for v in self.offset_mm],
            "cov_mm2": [[float(v) for v in row] for row in self.cov_mm],
            "pairs_used": int(self.pairs_used),
            "pairs_rejected": int(self.pairs_rejected),
            "spread_mm": round(float(self.spread_mm), 4),
            "drift_mm": round(float(self.drift_mm), 4),
            "sd_mm": [round(float(v), 4) for v in self.sd_mm],
            **self.info,
        }


def record_lips(
    lips_xyz_mm: ArrayLike,
    taught_xyz_mm: ArrayLike,
    *,
    min_pairs: int = MIN_LIPS_PAIRS,
    max_spread_mm: float = MAX_SPREAD_MM,
    max_drift_mm: float = MAX_DRIFT_MM,
) -> LipsRecord:
    """The lips record from trusted face-mouth readings (N, 3) of a still face, in time
    order, against the taught point (3,): the offsets ``lips - taught`` through
    :func:`~stereodist.targets.teach.teach_point` (median, outliers, the spread and
    drift limits, the covariance of the mean with the effective count of correlated
    readings; no per-pair pixel part: the live reading's own covariance carries it in
    :func:`record_check`). Raises :class:`~stereodist.targets.teach.TeachRefused`."""
    X = np.asarray(lips_xyz_mm, np.float64).reshape(-1, 3)
    off = X - np.asarray(taught_xyz_mm, np.float64).reshape(3)
    try:
        res = teach_point(
            off,
            np.zeros((len(off), 3, 3)),
            max_spread_mm=max_spread_mm,
            max_drift_mm=max_drift_mm,
            min_pairs=min_pairs,
        )
    except TeachRefused as exc:
        raise TeachRefused(f"the lips record: {exc}".replace("the target", "the lips")) from None
    sd = off.std(axis=0, ddof=1) if len(off) > 1 else np.zeros(3)
    return LipsRecord(
        res.xyz_mm,
        res.cov_mm,
        pairs_used=res.pairs_used,
        pairs_rejected=res.pairs_rejected,
        spread_mm=res.spread_mm,
        drift_mm=res.drift_mm,
        sd_mm=(float(sd[0]), float(sd[1]), float(sd[2])),
    )


def record_check(
    taught_xyz: ArrayLike,
    record: LipsRecord,
    lips_xyz: ArrayLike,
    lips_cov: ArrayLike,
) -> dict[str, float]:
    """The live lips reading against where the record expects it, ``taught + offset``.

    RETURNED VALUE
        ``{"distance_mm": |d|, "sigma_mm": σ along d, "mahalanobis": sqrt(dᵀ C⁻¹ d)}``
        with ``d`` the live reading less the expected point and ``C`` the live
        reading's covariance plus the record's (the taught point's own error cancels:
        the offset was measured from it).
    """
    expected = np.asarray(taught_xyz, np.float64) + record.offset_mm
    diff = np.asarray(lips_xyz, np.float64) - expected
    d, s, m = separation(diff, np.asarray(lips_cov, np.float64) + record.cov_mm)
    return {"distance_mm": d, "sigma_mm": s, "mahalanobis": m}


def separation(diff: ArrayLike, cov: ArrayLike) -> tuple[float, float, float]:
    """A 3D difference ``diff`` (3,) (mm) under its covariance ``cov`` (3, 3) (mm²):
    ``(|diff|, σ along diff, Mahalanobis sqrt(diffᵀ cov⁻¹ diff))``; along +z when
    ``diff`` is zero; Mahalanobis 0 when ``cov`` is singular (no ellipsoid test).

    >>> tuple(round(v, 3) for v in separation([3.0, 0.0, 4.0], np.diag([1.0, 1.0, 4.0])))
    (5.0, 1.709, 3.606)
    """
    diff = np.asarray(diff, np.float64)
    C = np.asarray(cov, np.float64)
    d = float(np.linalg.norm(diff))
    u = diff / d if d > 0 else np.array([0.0, 0.0, 1.0])
    s = float(np.sqrt(max(u @ C @ u, 1e-12)))
    try:
        m = float(np.sqrt(max(float(diff @ np.linalg.solve(C, diff)), 0.0)))
    except np.linalg.LinAlgError:  # a singular covariance: no ellipsoid test
        m = 0.0
    return d, s, m
