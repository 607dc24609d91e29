"""The cup model: what the rim target knows about the cup (its outer radius, its wall)
and how it learns and holds it.

Where it comes from (:attr:`CupModel.source`):

- ``cup-rim:R`` (``spec``): the user's outer rim radius R mm. Read as "a ruler's
  measurement": the cup seen must have a radius within :data:`SPEC_GATE_MM` of R
  (or 3 σ of its fit, if larger) to be this cup; inside that, R enters the final fit
  as a prior of ±:data:`SPEC_SIGMA_MM`. A circle outside the gate is refused (INVALID
  ``rim:`` with both radii), never pulled to R: a 38 mm cup with ``cup-rim:30`` or
  ``cup-rim:45`` is not measured.
- ``cup-rim:FILE.json`` (``file``): a taught cup (``stereodist teach cup``, schema
  ``stereodist.cup/1``): radius with its σ, the wall, the rim top's look.
- learnt (``learnt``): without either, the first :data:`LEARN_PAIRS` pairs of a
  confident track (the lip's two edges seen, :mod:`.ring`, a tight fit) give the
  radius (their median; σ from their spread) and the wall; from then on the cup is
  held like a taught one. A circle of another radius while tracking is not this cup
  (INVALID); after the track was lost, a lip of another radius is a new cup: the
  model is dropped and learnt again (never a slow drift of R).

Plausibility: without R, a cup's rim is :data:`PLAUSIBLE_RADIUS_MM` (25-50 mm) in
radius; anything else (a 4 mm red disc, a plate) is not a cup. With R given, the
gate replaces it (any R in 2-200 mm).

SYNOPSIS
    >>> m = CupModel.from_radius(38.0)
    >>> m.accepts(38.4, 0.05), m.accepts(34.5, 0.05)
    (True, False)
    >>> round(m.gate_mm(0.05), 2)     # 3 √(0.05² + σ_model²), at least 1.5 mm
    1.51
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stereodist.errors import DataFileError, InputError
from stereodist.fileio import write_text

__all__ = [
    "LEARN_PAIRS",
    "PLAUSIBLE_RADIUS_MM",
    "SCHEMA",
    "SPEC_GATE_MM",
    "SPEC_SIGMA_MM",
    "CupFileError",
    "CupLearner",
    "CupModel",
    "implausible",
    "learnt_radius",
    "load_cup_model",
    "median_spread",
    "write_cup_model",
]

SCHEMA = "stereodist.cup/1"
PLAUSIBLE_RADIUS_MM = (25.0, 50.0)  # a cup's rim radius unless told
SPEC_GATE_MM = 1.5  # a user's R: the cup seen is within this (or 3 σ) of it
SPEC_SIGMA_MM = 0.5  # ... and R is a prior of this σ in the fit
LEARN_PAIRS = 8  # confident pairs that teach the cup on a track
LEARN_MAX_SPREAD_MM = 0.4  # their radii within this (robust σ) or nothing is learnt
LEARNT_GATE_MM = 1.0  # a learnt or taught cup: the gate's floor
WALL_GATE_MM = 1.0  # the wall of the lip seen within this of the model's


class CupFileError(DataFileError):
    """A cup file is missing, not JSON, of another schema or malformed."""


@dataclass(frozen=True)
class CupModel:
    """A cup's rim as the target knows it (module docstring).

    radius_mm, radius_sigma_mm: the outer rim radius and how well it is known;
    wall_mm, wall_sigma_mm: the lip's width (outer minus inner edge) or None;
    rim_dn: (left, right) the rim top's grey level when taught/learnt, or None;
    source: ``spec``, ``file`` or ``learnt``; gate_floor_mm: the gate (see
    :meth:`gate_mm`); info: how it was obtained (JSON-ready).
    """

    radius_mm: float
    radius_sigma_mm: float
    wall_mm: float | None = None
    wall_sigma_mm: float | None = None
    rim_dn: tuple[float, float] | None = None
    source: str = "spec"
    gate_floor_mm: float = SPEC_GATE_MM
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        r, s = float(self.radius_mm), float(self.radius_sigma_mm)
        if not (math.isfinite(r) and 2.0 <= r <= 200.0):
            raise InputError(f"cup model: radius must be 2-200 mm, got {self.radius_mm}")
        if not (math.isfinite(s) and s > 0):
            raise InputError(f"cup model: radius σ must be positive, got {self.radius_sigma_mm}")
        if self.wall_mm is not None and not (0 < float(self.wall_mm) < r):
            raise InputError(f"cup model: wall must be in (0, radius), got {self.wall_mm}")

    @classmethod
    def from_radius(cls, radius_mm: float, *, sigma_mm: float = SPEC_SIGMA_MM) -> CupModel:
        """The model of ``cup-rim:R``."""
        return cls(float(radius_mm), float(sigma_mm), source="spec", gate_floor_mm=SPEC_GATE_MM)

    def gate_mm(self, sigma_fit_mm: float) -> float:
        """How far a fitted radius (its σ ``sigma_fit_mm``) may be from the model's and
        still be this cup: max(floor, 3 √(σ_fit² + σ_model²))."""
        s = math.hypot(float(sigma_fit_mm), self.radius_sigma_mm)
        return max(self.gate_floor_mm, 3.0 * s)

    def accepts(self, radius_mm: float, sigma_fit_mm: float) -> bool:
        """Whether a fitted outer radius is this cup's."""
        return abs(float(radius_mm) - self.radius_mm) <= self.gate_mm(sigma_fit_mm)

    def is_inner_edge(self, radius_mm: float, sigma_fit_mm: float) -> bool:
        """Whether a fitted radius is this cup's *inner* lip edge (radius - wall), and
        not its outer one (a wall thinner than the gate cannot be told apart)."""
        if self.wall_mm is None or self.accepts(radius_mm, sigma_fit_mm):
            return False
        return abs(float(radius_mm) - (self.radius_mm - self.wall_mm)) <= self.gate_mm(sigma_fit_mm)

    def describe(self) -> str:
        """``R ± σ mm (source)`` for messages."""
        what = {"spec": "cup-rim:R", "file": "taught", "learnt": "learnt"}.get(
            self.source, self.source
        )
        return f"{self.radius_mm:.1f} mm ({what})"

    def to_json(self) -> dict[str, Any]:
        """The file's content (schema :data:`SCHEMA`)."""
        return {
            "schema": SCHEMA,
            "units": "mm",
            "radius_mm": round(float(self.radius_mm), 4),
            "radius_sigma_mm": round(float(self.radius_sigma_mm), 4),
            "wall_mm": None if self.wall_mm is None else round(float(self.wall_mm), 3),
            "wall_sigma_mm": None
            if self.wall_sigma_mm is None
            else round(float(self.wall_sigma_mm), 3),
            "rim_dn": None if self.rim_dn is None else [round(float(v), 1) for v in self.rim_dn],
            "taught": self.info,
        }


def implausible(model: CupModel | None, r: float, sigma_r: float) -> str | None:
    """Why a circle of radius ``r`` (σ ``sigma_r``, mm) is not the cup: outside the
    model's gate (a given, taught or learnt cup), or with no cup known outside the
    plausible radii (:data:`PLAUSIBLE_RADIUS_MM`); None when it may be the cup."""
    m = model
    if m is None:
        lo, hi = PLAUSIBLE_RADIUS_MM
        if not lo <= r <= hi:
            return (
                f"rim: a {r:.1f} mm circle is not a cup ({lo:g}-{hi:g} mm unless"
                " cup-rim:R says otherwise)"
            )
        return None
    if m.accepts(r, sigma_r):
        return None
    gate = m.gate_mm(sigma_r)
    if m.source == "spec":
        return (
            f"rim: the cup seen has a {r:.1f} mm rim, not cup-rim:{m.radius_mm:g}"
            f" (±{gate:.1f} mm): refused"
        )
    if m.source == "file":
        return (
            f"rim: the cup seen has a {r:.1f} mm rim, not the taught cup's"
            f" {m.radius_mm:.1f} mm (±{gate:.1f}): refused"
        )
    return (
        f"rim: radius {r:.1f} mm, the cup's is {m.radius_mm:.1f} mm (learnt, ±{gate:.1f}):"
        " not this cup's rim"
    )


def median_spread(values: Sequence[float]) -> tuple[float, float]:
    """(median, robust σ: 1.4826 x the median absolute deviation) of ``values`` (N,),
    N >= 1: the radii or lip widths of a cup's pairs (mm).

    >>> med, spread = median_spread([40.0, 40.1, 39.9, 40.0, 45.0])  # (45: an outlier)
    >>> med, round(spread, 5)
    (40.0, 0.14826)
    """
    v = np.asarray(values, np.float64)
    med = float(np.median(v))
    return med, 1.4826 * float(np.median(np.abs(v - med)))


def learnt_radius(radii: Sequence[float], sigmas: Sequence[float]) -> tuple[float, float, float]:
    """A learnt cup's radius from its pairs' ``radii`` and their ``sigmas`` (mm):
    ``(median, its σ, the radii's robust spread)``, the σ the larger of that spread, the
    pairs' median σ and 0.05 mm (:class:`CupLearner`, :func:`.stack.with_wall`)."""
    med, spread = median_spread(radii)
    return med, max(spread, float(np.median(sigmas)), 0.05), spread


def wall_estimate(walls: list[float]) -> tuple[float | None, float | None]:
    """(median, robust σ) of the lip widths seen (mm): σ from the median absolute
    deviation, at least 0.1 mm; (None, None) when none was seen."""
    if not walls:
        return None, None
    med, spread = median_spread(walls)
    return med, max(spread, 0.1)


def _number(d: dict, key: str, path: object, *, optional: bool = False) -> float | None:
    v = d.get(key)
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise CupFileError(path, f"{key!r} must be a finite number, got {v!r:.60}")
    return float(v)


def load_cup_model(path: str | Path) -> CupModel:
    """A taught cup (``stereodist.cup/1``). Raises :class:`CupFileError` (one line
    naming the file and the problem)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise CupFileError(p, f"cannot read the cup file ({exc.strerror or exc})") from exc
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CupFileError(p, f"not JSON (line {exc.lineno}: {exc.msg})") from exc
    if not isinstance(d, dict) or d.get("schema") != SCHEMA:
        got = d.get("schema") if isinstance(d, dict) else type(d).__name__
        raise CupFileError(p, f"not a cup file (schema {got!r}, expected {SCHEMA!r})")
    if d.get("units", "mm") != "mm":
        raise CupFileError(p, f"units must be 'mm', got {d.get('units')!r}")
    r = _number(d, "radius_mm", p)
    s = _number(d, "radius_sigma_mm", p)
    w = _number(d, "wall_mm", p, optional=True)
    ws = _number(d, "wall_sigma_mm", p, optional=True)
    dn = d.get("rim_dn")
    if dn is not None:
        if not (isinstance(dn, list) and len(dn) == 2):
            raise CupFileError(p, f"'rim_dn' must be [left, right], got {dn!r:.60}")
        dn = (float(dn[0]), float(dn[1]))
    try:
        return CupModel(
            r,  # type: ignore[arg-type]
            s,  # type: ignore[arg-type]
            wall_mm=w,
            wall_sigma_mm=ws,
            rim_dn=dn,
            source="file",
            gate_floor_mm=LEARNT_GATE_MM,
            info={"file": str(p), **(d.get("taught") or {})},
        )
    except InputError as exc:
        raise CupFileError(p, str(exc)) from exc


def write_cup_model(model: CupModel, path: str | Path) -> None:
    """Write ``model`` as a cup file (a temporary file renamed: never half written)."""
    p = Path(path)
    text = json.dumps(model.to_json(), indent=1) + "\n"
    try:
        write_text(p, text)
    except OSError as exc:
        raise CupFileError(p, f"cannot write the cup file ({exc.strerror or exc})") from exc


class CupLearner:
    """Learns a cup from confident pairs (module docstring): :meth:`add` each pair's
    outer radius, its σ and the lip's width; :meth:`model` once :data:`LEARN_PAIRS`
    agree (None before, or when their radii spread more than
    :data:`LEARN_MAX_SPREAD_MM`: then the oldest are dropped and learning goes on)."""

    def __init__(self, pairs: int = LEARN_PAIRS) -> None:
        self.pairs = int(pairs)
        self.radii: list[float] = []
        self.sigmas: list[float] = []
        self.walls: list[float] = []
        self.rim_dn: list[tuple[float, float]] = []

    def add(
        self,
        radius_mm: float,
        sigma_mm: float,
        wall_mm: float | None,
        rim_dn: tuple[float, float] | None = None,
    ) -> None:
        self.radii.append(float(radius_mm))
        self.sigmas.append(float(sigma_mm))
        if wall_mm is not None:
            self.walls.append(float(wall_mm))
        if rim_dn is not None and all(math.isfinite(v) for v in rim_dn):
            self.rim_dn.append((float(rim_dn[0]), float(rim_dn[1])))

    def model(self) -> CupModel | None:
        """The learnt cup, or None (not enough agreeing pairs yet)."""
        if len(self.radii) < self.pairs:
            return None
        med, sig, spread = learnt_radius(self.radii[-self.pairs :], self.sigmas[-self.pairs :])
        if spread > LEARN_MAX_SPREAD_MM:
            del self.radii[0], self.sigmas[0]
            return None
        wall, wall_sigma = wall_estimate(self.walls[-self.pairs :])
        dn = np.median(np.array(self.rim_dn), axis=0) if self.rim_dn else None
        return CupModel(
            med,
            sig,
            wall_mm=wall,
            wall_sigma_mm=wall_sigma,
            rim_dn=None if dn is None else (float(dn[0]), float(dn[1])),
            source="learnt",
            gate_floor_mm=LEARNT_GATE_MM,
            info={"pairs": self.pairs, "spread_mm": round(spread, 4)},
        )
