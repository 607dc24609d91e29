"""The measurement message, schema ``stereodist.measurement/1`` (docs/live.md).

One JSON object per measured pair (and per watchdog alarm). Required fields:

``schema``, ``frame`` (pair index from 0; for a watchdog alarm the index of the last
pair seen, or -1), ``t_capture_s`` (the pair's capture time on the source's clock, or
null), ``latency_ms`` (now minus capture time for live cameras, now minus arrival of
the pair for file/simulated sources), ``distance_mm`` (filtered; null unless the state
is VALID or DEGRADED), ``sigma_mm`` (its 1-σ, null with it), ``state``, ``reasons``
(list of text), ``targets`` (list of {``name``, ``xyz_mm``, ``left_px``, ``right_px``,
``disparity_px``}), ``skew_ms``, ``fps``.

Extra fields (the schema allows readers to ignore them): ``distance_raw_mm`` (the
unfiltered distance of this pair, null if it could not be computed; present even
when INVALID, for diagnostics only), ``dy_px`` per target (rectified vertical
mismatch), ``drops`` (pairs dropped so far by the latest-frame queue).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from stereodist.errors import InputError
from stereodist.live.safety import STATES
from stereodist.outputs.schema import SCHEMA_NAME as SCHEMA


def _num(v: Any, nd: int = 4) -> float | None:
    if v is None:
        return None
    f = float(v)
    return round(f, nd) if math.isfinite(f) else None


def _vec(v: Any, nd: int = 4) -> list[float] | None:
    if v is None:
        return None
    a = np.asarray(v, np.float64).ravel()
    if not np.all(np.isfinite(a)):
        return None
    return [round(float(x), nd) for x in a]


def target_entry(
    name: str,
    *,
    xyz_mm: Any = None,
    left_px: Any = None,
    right_px: Any = None,
    disparity_px: Any = None,
    dy_px: Any = None,
) -> dict[str, Any]:
    """One ``targets`` item (numbers rounded to 1e-4, non-finite -> null)."""
    return {
        "name": name,
        "xyz_mm": _vec(xyz_mm),
        "left_px": _vec(left_px),
        "right_px": _vec(right_px),
        "disparity_px": _num(disparity_px),
        "dy_px": _num(dy_px),
    }


def measurement(
    *,
    frame: int,
    t_capture_s: float | None,
    latency_ms: float | None,
    distance_mm: float | None,
    sigma_mm: float | None,
    state: str,
    reasons: Sequence[str],
    targets: Sequence[dict[str, Any]],
    skew_ms: float | None,
    fps: float | None,
    **extra: Any,
) -> dict[str, Any]:
    """Build a measurement dict (see the module docstring); INVALID forces a null distance."""
    if state not in STATES:
        raise InputError(f"measurement state must be one of {STATES}, got {state!r}")
    if state == "INVALID":
        distance_mm = sigma_mm = None
    msg: dict[str, Any] = {
        "schema": SCHEMA,
        "frame": int(frame),
        "t_capture_s": _num(t_capture_s, 6),
        "latency_ms": _num(latency_ms, 3),
        "distance_mm": _num(distance_mm),
        "sigma_mm": _num(sigma_mm),
        "state": state,
        "reasons": [str(r) for r in reasons],
        "targets": list(targets),
        "skew_ms": _num(skew_ms, 3),
        "fps": _num(fps, 2),
    }
    for k, v in extra.items():
        msg[k] = _num(v) if isinstance(v, float) else v
    return msg
