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

Added in the same version (optional, backwards compatible): per target ``kind`` (the
registered target kind) and ``primitive`` (what the distance was measured on, null
when not measured): ``{"type": "point", "xyz_mm", "sigma_mm"}`` or ``{"type":
"circle", "centre_mm", "normal", "radius_mm", "centre_sigma_mm", "normal_sigma",
"radius_sigma_mm"}`` (σ: square roots of the covariance's diagonal, per axis); top
level ``closing_speed_mm_s`` / ``closing_speed_sigma_mm_s`` (``-d distance / dt`` from
the Kalman filter, positive when approaching) and ``time_to_contact_s`` /
``time_to_contact_sigma_s`` (null when unknown, moving apart or not significantly
approaching; see :func:`stereodist.live.filter.closing`). All four are null when the
state is INVALID. ``motion`` (``"approaching"``, ``"leaving"``, ``"still"`` or null) and
``time_to_contact_reason`` (null when there is a time to contact, else why not:
``leaving:``, ``still:``, ``unknown:``, ``invalid:``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from stereodist.errors import InputError
from stereodist.geometry.primitives import Circle3D, Point3D, Primitive
from stereodist.live.filter import INVALID_CLOSING, Closing
from stereodist.state import STATES, State

#: The schema (name and version) of every message built here; ``outputs.schema`` holds
#: its JSON Schema, ``docs/stream-schema.md`` its description and versioning policy.
SCHEMA_NAME = "stereodist.measurement/1"

_SCALE = [10.0**k for k in range(16)]


def fast_round(x: float, nd: int) -> float:
    """``round(x, nd)`` for a finite float and ``0 <= nd <= 15``, bit for bit, ~5x cheaper.

    Python's ``round(x, nd)`` is exact (half-even on x's exact decimal value, via a
    decimal string) and costs ~3 k instructions; a message rounds ~40 numbers. Here:
    ``y = x * 10^nd`` (one rounding error, at most half an ulp of y), ``r`` = y
    rounded half-even to an integer, result ``r / 10^nd`` (exact integer over an exact
    power of ten, correctly rounded: the double nearest the decimal, as ``round``
    gives). ``r`` is the correctly rounded integer unless y lies within that rounding
    error of a half-integer; there (and for |y| >= 2^52, or a zero result from a
    negative x, where the sign of zero matters) it falls back to ``round``.
    tests/live/test_measurement.py checks it against ``round`` on random values and
    on ties.

    >>> fast_round(150.04912, 4), fast_round(-0.00004, 4), fast_round(0.00125, 4)
    (150.0491, -0.0, 0.0013)
    """
    p = _SCALE[nd]
    y = x * p
    if not -4.0e15 < y < 4.0e15:
        return round(x, nd)
    r = round(y)
    if abs(abs(y - r) - 0.5) <= 1e-9 * (abs(y) + 1.0) or r == 0:
        return round(x, nd)
    return r / p


def _num(v: Any, nd: int = 4) -> float | None:
    if v is None:
        return None
    f = float(v)
    return fast_round(f, nd) if math.isfinite(f) else None


_F64 = np.dtype(np.float64)


def _floats(v: Any) -> list[float]:
    """The values of ``v`` (array-like) as a flat list of Python floats."""
    if isinstance(v, np.ndarray) and v.dtype is _F64:
        return v.ravel().tolist()
    return np.asarray(v, np.float64).ravel().tolist()


def _vec(v: Any, nd: int = 4) -> list[float] | None:
    if v is None:
        return None
    a = _floats(v)
    for x in a:
        if not math.isfinite(x):
            return None
    return [fast_round(x, nd) for x in a]


def _diag_sigma(cov: Any, idx: slice, nd: int = 5) -> list[float] | None:
    d = np.asarray(cov, np.float64).diagonal()[idx].tolist()
    out = []
    for x in d:
        if not math.isfinite(x):  # NaN or infinite variance: the whole vector is null
            return None
        out.append(fast_round(math.sqrt(x), nd) if x > 0.0 else 0.0)
    return out


def primitive_entry(prim: Primitive | None) -> dict[str, Any] | None:
    """The ``primitive`` of a ``targets`` item (see the module docstring), or None.

    >>> from stereodist.geometry.primitives import Point3D
    >>> primitive_entry(Point3D(np.array([1.0, 2, 3]), np.eye(3) * 0.04))
    {'type': 'point', 'xyz_mm': [1.0, 2.0, 3.0], 'sigma_mm': [0.2, 0.2, 0.2]}
    """
    return _primitive_entry(prim)


def _primitive_entry(
    prim: Primitive | None, xyz: list[float] | None = None
) -> dict[str, Any] | None:
    """:func:`primitive_entry`; ``xyz``: a point's position already rounded (the
    target entry's ``xyz_mm``, the same numbers)."""
    if prim is None:
        return None
    if isinstance(prim, Circle3D):
        centre, normal = _vec(prim.centre), _vec(prim.normal, 6)
        if centre is None or normal is None or _num(prim.radius) is None:
            return None
        return {
            "type": "circle",
            "centre_mm": centre,
            "normal": normal,
            "radius_mm": _num(prim.radius),
            "centre_sigma_mm": _diag_sigma(prim.cov, slice(0, 3)),
            "normal_sigma": _diag_sigma(prim.cov, slice(3, 6), 6),
            "radius_sigma_mm": _num(np.sqrt(max(float(prim.cov[6, 6]), 0.0)), 5),
        }
    xyz = _vec(prim.xyz) if xyz is None else list(xyz)
    if xyz is None:
        return None
    return {"type": "point", "xyz_mm": xyz, "sigma_mm": _diag_sigma(prim.cov, slice(0, 3))}


# --- the targets' extra ----------------------------------------------------------------------

#: A list in a target's ``extra`` longer than this is left out of the message (corner
#: arrays, edge points): the message carries summaries, not detections.
EXTRA_MAX_ITEMS = 8
#: Objects nested deeper than this in ``extra`` are left out.
EXTRA_MAX_DEPTH = 3


def extra_entry(extra: dict[str, Any] | None, *, _depth: int = 0) -> dict[str, Any]:
    """The JSON-safe part of a target's ``extra`` (the ``extra`` of a ``targets`` item,
    the same on every output): strings, booleans, finite numbers (rounded to 1e-4),
    flat lists of at most :data:`EXTRA_MAX_ITEMS` numbers (or strings), and objects of
    these (nested up to :data:`EXTRA_MAX_DEPTH` deep; an empty one is left out);
    anything else (arrays of points, None, NaN) is left out.

    >>> extra_entry({"visible_arc": 0.8123456, "corners": np.zeros((4, 2)), "side": "left",
    ...              "check": {"state": "agree", "distance_mm": 1.23456, "bad": None}})
    {'visible_arc': 0.8123, 'side': 'left', 'check': {'state': 'agree', 'distance_mm': 1.2346}}
    """
    out: dict[str, Any] = {}
    for k, v in (extra or {}).items():
        t = type(v)
        # the common exact types first (the same results as the general rules below;
        # fast_round is round bit for bit)
        if t is float:
            if math.isfinite(v):
                out[str(k)] = fast_round(v, 4)
            continue
        if t is str:
            out[str(k)] = v
            continue
        if t is int:
            if math.isfinite(float(v)):
                out[str(k)] = v
            continue
        if t is np.ndarray and v.ndim != 1:
            continue  # corner arrays, edge points
        if isinstance(v, str | bool | np.bool_):
            out[str(k)] = v if isinstance(v, str) else bool(v)
        elif isinstance(v, int | float | np.integer | np.floating):
            f = float(v)
            if math.isfinite(f):
                out[str(k)] = int(v) if isinstance(v, int | np.integer) else round(f, 4)
        elif isinstance(v, dict):
            if _depth < EXTRA_MAX_DEPTH:
                sub = extra_entry(v, _depth=_depth + 1)
                if sub:
                    out[str(k)] = sub
        elif isinstance(v, list | tuple | np.ndarray):
            if len(v) > EXTRA_MAX_ITEMS:
                continue
            if all(isinstance(x, str) for x in v) and len(v):
                out[str(k)] = [str(x) for x in v]
                continue
            a = np.asarray(v)
            if a.ndim == 1 and a.dtype.kind in "iuf":
                vals = a.astype(np.float64).tolist()
                if all(math.isfinite(x) for x in vals):
                    out[str(k)] = [round(x, 4) for x in vals]
    return out


def target_entry(
    name: str,
    *,
    kind: str | None = None,
    xyz_mm: Any = None,
    left_px: Any = None,
    right_px: Any = None,
    disparity_px: Any = None,
    dy_px: Any = None,
    primitive: Primitive | None = None,
    note: str = "",
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One ``targets`` item (numbers rounded to 1e-4, non-finite -> null).

    ``kind`` and ``primitive`` are added when given (``primitive`` then as
    :func:`primitive_entry`, null when not measured); ``note`` (why not found) when
    not empty; ``extra`` (the observation's kind-specific details) as
    :func:`extra_entry`, when anything of it is kept.
    """
    xyz = _vec(xyz_mm)
    out: dict[str, Any] = {
        "name": name,
        "xyz_mm": xyz,
        "left_px": _vec(left_px),
        "right_px": _vec(right_px),
        "disparity_px": _num(disparity_px),
        "dy_px": _num(dy_px),
    }
    if kind is not None:
        out["kind"] = kind
        # a point's position is the entry's xyz_mm: rounded once
        same = xyz is not None and isinstance(primitive, Point3D) and primitive.xyz is xyz_mm
        out["primitive"] = _primitive_entry(primitive, xyz if same else None)
    if note:
        out["note"] = str(note)
    ex = extra_entry(extra)
    if ex:
        out["extra"] = ex
    return out


def measurement(
    *,
    frame: int,
    t_capture_s: float | None,
    latency_ms: float | None,
    distance_mm: float | None,
    sigma_mm: float | None,
    state: State | str,
    reasons: Sequence[str],
    targets: Sequence[dict[str, Any]],
    skew_ms: float | None,
    fps: float | None,
    closing: Closing | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """Build a measurement dict (see the module docstring); INVALID forces a null
    distance, σ, closing speed and time to contact. ``closing``: the filter's
    :class:`~stereodist.live.filter.Closing` (None: all four fields null)."""
    try:
        state = State(state)
    except ValueError:
        raise InputError(f"measurement state must be one of {STATES}, got {state!r}") from None
    if state is State.INVALID:
        closing = INVALID_CLOSING
        distance_mm = sigma_mm = None
    elif closing is None:
        closing = Closing()
    msg: dict[str, Any] = {
        "schema": SCHEMA_NAME,
        "frame": int(frame),
        "t_capture_s": _num(t_capture_s, 6),
        "latency_ms": _num(latency_ms, 3),
        "distance_mm": _num(distance_mm),
        "sigma_mm": _num(sigma_mm),
        "state": str(state),
        "reasons": [str(r) for r in reasons],
        "targets": list(targets),
        "skew_ms": _num(skew_ms, 3),
        "fps": _num(fps, 2),
        "closing_speed_mm_s": _num(closing.closing_speed_mm_s, 3),
        "closing_speed_sigma_mm_s": _num(closing.closing_speed_sigma_mm_s, 3),
        "time_to_contact_s": _num(closing.time_to_contact_s, 4),
        "time_to_contact_sigma_s": _num(closing.time_to_contact_sigma_s, 4),
        "motion": closing.motion,
        "time_to_contact_reason": closing.time_to_contact_reason,
    }
    for k, v in extra.items():
        msg[k] = _num(v) if isinstance(v, float) else v
    return msg
