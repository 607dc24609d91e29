"""Cross-validation: calibrate on two disjoint halves and compare with the predicted spread.

RMS alone does not tell a good calibration from a lucky one (mrcal's point). If the
σ are right, the difference between two independent calibrations of the same rig,
divided by ``sqrt(σ_a² + σ_b²)``, is a standard normal variable per parameter; values
well beyond ±3 mean the σ are too small (model error, systematic detection error,
or a rig that changed during the capture).

SYNOPSIS
    cv = cross_validate(result)          # from calibrate_images / calibrate_files
    cv["z"]["baseline_mm"], cv["worst"]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stereodist.calib.solve import (
    DEFAULT_OPTIONS,
    CalibrationResult,
    SolveOptions,
    StereoSolution,
    solve_pairs,
)
from stereodist.errors import CalibrationError

KEYS = ("fx_left", "fy_left", "cx_left", "cy_left", "fx_right", "fy_right", "cx_right", "cy_right")


def _values(st: StereoSolution) -> dict[str, float]:
    import cv2

    v = {}
    for side, K in (("left", st.K1), ("right", st.K2)):
        v[f"fx_{side}"], v[f"fy_{side}"] = float(K[0, 0]), float(K[1, 1])
        v[f"cx_{side}"], v[f"cy_{side}"] = float(K[0, 2]), float(K[1, 2])
    om = cv2.Rodrigues(np.asarray(st.R))[0].ravel()
    v["rx"], v["ry"], v["rz"] = (float(x) for x in om)
    v["tx_mm"], v["ty_mm"], v["tz_mm"] = (float(x) for x in st.T)
    v["baseline_mm"] = float(np.linalg.norm(st.T))
    return v


def cross_validate(
    result: CalibrationResult, *, options: SolveOptions = DEFAULT_OPTIONS
) -> dict[str, Any]:
    """Split the used pairs into two interleaved halves, calibrate each, compare.

    RETURNED VALUE
        dict with ``halves`` (pair counts), ``a`` / ``b`` (parameter values),
        ``difference``, ``predicted_sigma`` (``sqrt(σ_a² + σ_b²)``), ``z`` (difference
        / predicted σ) per parameter, and ``worst`` (the parameter with the largest
        ``|z|`` and its value).
    """
    used = list(result.used)
    if len(used) < 2 * 4:
        raise CalibrationError(f"cross-validation needs at least 8 used pairs, have {len(used)}")
    dets = {d.index: d for d in result.detections}
    half_a = [dets[i] for i in used[0::2]]
    half_b = [dets[i] for i in used[1::2]]
    out: dict[str, Any] = {"halves": [len(half_a), len(half_b)]}
    vals, sig = [], []
    for half in (half_a, half_b):
        st, _, _ = solve_pairs(half, result.board, options=options)
        vals.append(_values(st))
        sig.append(st.cov.sigma)
    keys = [k for k in vals[0] if k in sig[0] and k in sig[1]]
    out["a"], out["b"] = vals
    out["difference"] = {k: vals[0][k] - vals[1][k] for k in keys}
    out["predicted_sigma"] = {k: float(np.hypot(sig[0][k], sig[1][k])) for k in keys}
    out["z"] = {
        k: out["difference"][k] / out["predicted_sigma"][k]
        for k in keys
        if out["predicted_sigma"][k] > 0
    }
    worst = max(out["z"], key=lambda k: abs(out["z"][k]))
    out["worst"] = {"parameter": worst, "z": out["z"][worst]}
    return out
