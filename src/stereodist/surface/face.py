"""The taught face surface and its file format ``stereodist.face_surface/1``.

A :class:`TaughtFace` is the wearer's lower face as the helmet cameras see it, in the
rig frame L (mm; the cameras ride on the helmet, so the face is nearly fixed in L):

- ``points_mm`` (N, 3): surface points, one per node of a regular grid of the
  rectified left image (``grid``: its step and each point's row and column);
- ``sigma_mm`` (N,): each point's 1-σ **along the left camera's viewing ray** (a
  stereo point's error is almost all depth);
- ``normals`` (N, 3): unit outward normals (toward the cameras);
- ``spacing_mm`` (N,): the distance between neighbouring points there;
- ``trusted`` (N,): the point was seen at a moderate angle (a point seen at a
  grazing angle, near the face's outline, is kept, with a larger σ, but not trusted);
- ``edge_mm`` (N,): the distance to the nearest edge of the trusted part of the
  surface (its outline or a hole): how far the surface is known around the point (0
  for a point not trusted);
- ``part`` (N,): index into ``part_names`` (``lips``, ``chin``, ``nose``,
  ``cheek``: :func:`label_parts`);
- ``outline_mm`` (M, 3): the surface's outer boundary, a closed polygon;
  ``holes``: per hole its boundary polygon, its area (mm²) and centre;
- ``mouth``: the taught mouth point (``taught_mm``), the surface point nearest to it
  (``surface_mm``, ``index``) and their distance (``offset_mm``);
- ``axes``: the face frame the parts are defined in (``right``, ``down``, ``into``
  the head; unit vectors in L);
- ``rectification``: ``R1``, ``P1``, ``P2`` of the rectified images it was taught in;
- ``taught``: how it was taught; ``rig``: the calibration's identity (file, sha256).

**Face parts** (:func:`label_parts`): with ``(u, v)`` a point's offset from the taught
mouth point along the face frame's ``right`` and ``down`` axes (mm), ``lips`` is the
box ``|u| <= lip_half_width, |v| <= lip_half_height``; above it ``nose`` (``|u| <=
nose_half_width``), below it ``chin`` (``|u| <= chin_half_width``), everything else
``cheek``. The defaults (:class:`PartBoxes`) fit the simulator's face (the lip box
hand-marked on its photo, ``sim.face.LIP_BOX_TEXEL``: 59 x 18 mm); ``teach face
--parts`` changes them. The face frame (:func:`face_axes`): ``into`` is minus the mean
normal of the surface within 40 mm of the mouth, ``right`` the rig's x axis (its
baseline) made perpendicular to it, ``down = into x right``: it assumes the helmet is
worn straight (a roll of the rig by θ turns the part boxes by θ).

The file (JSON, UTF-8, mm, frame L) is the object of :meth:`TaughtFace.to_json`; the
keys and their meaning are in docs/clearance.md. Reading a defective file raises
:class:`FaceSurfaceFileError` naming the file and the defect.

SYNOPSIS
    >>> import numpy as np
    >>> boxes = PartBoxes()
    >>> axes = {"right": np.array([1.0, 0, 0]), "down": np.array([0.0, 1, 0]),
    ...         "into": np.array([0.0, 0, 1])}
    >>> pts = np.array([[0.0, 0, 150], [0, -20, 150], [0, 25, 150], [45, 0, 150]])
    >>> [PART_NAMES[k] for k in label_parts(pts, np.array([0.0, 0, 150]), axes, boxes)]
    ['lips', 'nose', 'chin', 'cheek']
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import DataFileError, InputError
from stereodist.fileio import check_header, read_json_object, write_text

SCHEMA_NAME = "stereodist.face_surface"
SCHEMA = f"{SCHEMA_NAME}/1"
PART_NAMES = ("lips", "chin", "nose", "cheek")
LIPS, CHIN, NOSE, CHEEK = range(4)
AXES_RADIUS_MM = 40.0


class FaceSurfaceFileError(DataFileError):
    """A face-surface file is missing, not JSON, of another schema or malformed."""


@dataclass(frozen=True)
class PartBoxes:
    """The face parts' boxes (mm, module docstring), keyword-only, validated."""

    lip_half_width_mm: float = 29.5
    lip_half_height_mm: float = 9.1
    nose_half_width_mm: float = 25.0
    chin_half_width_mm: float = 37.0

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"part boxes: {k} must be > 0, got {v}")

    @classmethod
    def parse(cls, text: str) -> PartBoxes:
        """``LIP_W,LIP_H,NOSE_W,CHIN_W`` (half widths / heights, mm)."""
        try:
            vals = [float(v) for v in text.split(",")]
        except ValueError:
            vals = []
        if len(vals) != 4:
            raise InputError(f"--parts {text!r}: expected LIP_W,LIP_H,NOSE_W,CHIN_W in mm")
        return cls(*vals)


def face_axes(
    points: ArrayLike, normals: ArrayLike, mouth: ArrayLike, *, radius_mm: float = AXES_RADIUS_MM
) -> dict[str, NDArray[np.float64]]:
    """The face frame (module docstring): ``{"right", "down", "into"}`` unit (3,)
    vectors in L from the surface's normals within ``radius_mm`` of ``mouth``."""
    P = np.asarray(points, np.float64).reshape(-1, 3)
    Nn = np.asarray(normals, np.float64).reshape(-1, 3)
    m = np.asarray(mouth, np.float64).reshape(3)
    near = np.linalg.norm(P - m, axis=1) <= radius_mm
    if not near.any():
        raise InputError(f"no surface point within {radius_mm:g} mm of the mouth")
    out = Nn[near].mean(axis=0)
    into = -out / np.linalg.norm(out)
    x = np.array([1.0, 0.0, 0.0])
    right = x - (x @ into) * into
    right /= np.linalg.norm(right)
    return {"right": right, "down": np.cross(into, right), "into": into}


def label_parts(
    points: ArrayLike,
    mouth: ArrayLike,
    axes: dict[str, NDArray[np.float64]],
    boxes: PartBoxes,
) -> NDArray[np.int64]:
    """(N,) part index (``PART_NAMES``) of (N, 3) points (module docstring)."""
    P = np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(mouth, np.float64)
    u = P @ axes["right"]
    v = P @ axes["down"]
    out = np.full(len(P), CHEEK, np.int64)
    au = np.abs(u)
    lips = (au <= boxes.lip_half_width_mm) & (np.abs(v) <= boxes.lip_half_height_mm)
    out[(v < -boxes.lip_half_height_mm) & (au <= boxes.nose_half_width_mm)] = NOSE
    out[(v > boxes.lip_half_height_mm) & (au <= boxes.chin_half_width_mm)] = CHIN
    out[lips] = LIPS
    return out


@dataclass(frozen=True)
class Hole:
    """A hole of the surface: its boundary (K, 3) mm, area mm², centre (3,) mm."""

    outline_mm: NDArray[np.float64]
    area_mm2: float
    centre_mm: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TaughtFace:
    """A taught face surface (module docstring for every field)."""

    points_mm: NDArray[np.float64]
    sigma_mm: NDArray[np.float64]
    normals: NDArray[np.float64]
    spacing_mm: NDArray[np.float64]
    edge_mm: NDArray[np.float64]
    trusted: NDArray[np.bool_]
    part: NDArray[np.int64]
    grid_rows: NDArray[np.int64]
    grid_cols: NDArray[np.int64]
    grid_step_px: int
    grid_origin_px: tuple[float, float]
    outline_mm: NDArray[np.float64]
    holes: tuple[Hole, ...]
    mouth_taught_mm: NDArray[np.float64]
    mouth_index: int
    axes: dict[str, NDArray[np.float64]]
    boxes: PartBoxes
    rectification: dict[str, NDArray[np.float64]]
    taught: dict[str, Any] = field(default_factory=dict)
    rig: dict[str, Any] | None = None
    part_names: tuple[str, ...] = PART_NAMES

    def __post_init__(self) -> None:
        n = len(self.points_mm)
        for k in ("sigma_mm", "spacing_mm", "edge_mm", "trusted", "part", "grid_rows", "grid_cols"):
            if len(getattr(self, k)) != n:
                raise InputError(f"face surface: {k} has {len(getattr(self, k))} values, not {n}")
        if self.normals.shape != (n, 3) or self.points_mm.shape != (n, 3):
            raise InputError("face surface: points and normals must be (N, 3)")
        if not 0 <= self.mouth_index < n:
            raise InputError("face surface: mouth index out of range")

    @property
    def n_points(self) -> int:
        return len(self.points_mm)

    @property
    def mouth_surface_mm(self) -> NDArray[np.float64]:
        return self.points_mm[self.mouth_index]

    @property
    def mouth_offset_mm(self) -> float:
        return float(np.linalg.norm(self.mouth_surface_mm - self.mouth_taught_mm))

    def to_json(self) -> dict[str, Any]:
        """The file's content (schema ``stereodist.face_surface/1``)."""

        def rows(a: NDArray, nd: int) -> list:
            return np.round(np.asarray(a, np.float64), nd).tolist()

        return {
            "schema": SCHEMA,
            "units": "mm",
            "frame": "L",
            "n_points": self.n_points,
            "points_mm": rows(self.points_mm, 3),
            "sigma_mm": rows(self.sigma_mm, 4),
            "normals": rows(self.normals, 4),
            "spacing_mm": rows(self.spacing_mm, 3),
            "edge_mm": rows(self.edge_mm, 2),
            "trusted": [int(bool(v)) for v in self.trusted],
            "part_names": list(self.part_names),
            "part": [int(v) for v in self.part],
            "grid": {
                "step_px": int(self.grid_step_px),
                "origin_px": [float(v) for v in self.grid_origin_px],
                "rows": [int(v) for v in self.grid_rows],
                "cols": [int(v) for v in self.grid_cols],
            },
            "outline_mm": rows(self.outline_mm, 3),
            "holes": [
                {
                    "outline_mm": rows(h.outline_mm, 3),
                    "area_mm2": round(float(h.area_mm2), 2),
                    "centre_mm": rows(h.centre_mm, 3),
                }
                for h in self.holes
            ],
            "mouth": {
                "taught_mm": rows(self.mouth_taught_mm, 4),
                "surface_mm": rows(self.mouth_surface_mm, 4),
                "index": int(self.mouth_index),
                "offset_mm": round(self.mouth_offset_mm, 4),
            },
            "axes": {k: rows(v, 6) for k, v in self.axes.items()},
            "part_boxes_mm": asdict(self.boxes),
            "rectification": {k: rows(v, 12) for k, v in self.rectification.items()},
            "taught": self.taught,
            "rig": self.rig,
        }


def write_face_surface(face: TaughtFace, path: str | Path) -> Path:
    """Write ``face`` as a face-surface file (atomically)."""
    p = Path(path)
    write_text(p, json.dumps(face.to_json(), separators=(",", ":")) + "\n")
    return p


def _arr(doc: dict, key: str, shape: tuple, path: object, dtype: Any = np.float64) -> NDArray:
    if key not in doc:
        raise FaceSurfaceFileError(path, f"missing {key!r}")
    try:
        a = np.array(doc[key], dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise FaceSurfaceFileError(path, f"{key!r} must be numbers") from exc
    if a.ndim != len(shape) or any(s not in (-1, t) for s, t in zip(shape, a.shape, strict=True)):
        raise FaceSurfaceFileError(path, f"{key!r} must have shape {shape}, got {list(a.shape)}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise FaceSurfaceFileError(path, f"{key!r} contains NaN or infinity")
    return a


def read_face_surface(path: str | Path) -> TaughtFace:
    """Read a face-surface file (docs/clearance.md). Raises FaceSurfaceFileError naming
    the file and the defect."""
    p = Path(path)
    doc = read_json_object(p, FaceSurfaceFileError, hint="teach one with 'stereodist teach face'")
    check_header(doc, p, FaceSurfaceFileError, schema=SCHEMA)
    P = _arr(doc, "points_mm", (-1, 3), p)
    n = len(P)
    if n < 10:
        raise FaceSurfaceFileError(p, f"only {n} points")

    def vec(key: str, dtype: Any = np.float64) -> NDArray:
        a = _arr(doc, key, (-1,), p, dtype)
        if len(a) != n:
            raise FaceSurfaceFileError(p, f"{key!r} has {len(a)} values for {n} points")
        return a

    sigma, spacing, edge = vec("sigma_mm"), vec("spacing_mm"), vec("edge_mm")
    if np.any(sigma < 0) or np.any(spacing <= 0) or np.any(edge < 0):
        raise FaceSurfaceFileError(p, "sigma_mm/edge_mm must be >= 0 and spacing_mm > 0")
    trusted = vec("trusted", np.int64)
    if np.any((trusted != 0) & (trusted != 1)):
        raise FaceSurfaceFileError(p, "'trusted' must be 0 or 1 per point")
    normals = _arr(doc, "normals", (n, 3), p)
    if np.any(np.abs(np.linalg.norm(normals, axis=1) - 1) > 1e-3):
        raise FaceSurfaceFileError(p, "'normals' must be unit vectors")
    names = doc.get("part_names")
    if not (isinstance(names, list) and names and all(isinstance(s, str) for s in names)):
        raise FaceSurfaceFileError(p, "'part_names' must be a list of names")
    part = vec("part", np.int64)
    if np.any(part < 0) or np.any(part >= len(names)):
        raise FaceSurfaceFileError(p, "'part' indices out of range of 'part_names'")
    grid = doc.get("grid")
    if not isinstance(grid, dict):
        raise FaceSurfaceFileError(p, "missing 'grid'")
    rows_, cols_ = _arr(grid, "rows", (n,), p, np.int64), _arr(grid, "cols", (n,), p, np.int64)
    step = grid.get("step_px")
    if not isinstance(step, int) or step < 1:
        raise FaceSurfaceFileError(p, "'grid.step_px' must be a positive integer")
    origin = _arr(grid, "origin_px", (2,), p)
    outline = _arr(doc, "outline_mm", (-1, 3), p)
    holes = []
    for h in doc.get("holes") or []:
        if not isinstance(h, dict):
            raise FaceSurfaceFileError(p, "'holes' must be a list of objects")
        holes.append(
            Hole(
                _arr(h, "outline_mm", (-1, 3), p),
                float(_arr(h, "area_mm2", (), p)),
                _arr(h, "centre_mm", (3,), p),
            )
        )
    mouth = doc.get("mouth")
    if not isinstance(mouth, dict):
        raise FaceSurfaceFileError(p, "missing 'mouth'")
    taught_mm = _arr(mouth, "taught_mm", (3,), p)
    idx = mouth.get("index")
    if not isinstance(idx, int) or not 0 <= idx < n:
        raise FaceSurfaceFileError(p, "'mouth.index' must be a point index")
    axes_doc = doc.get("axes")
    if not isinstance(axes_doc, dict):
        raise FaceSurfaceFileError(p, "missing 'axes'")
    axes = {k: _arr(axes_doc, k, (3,), p) for k in ("right", "down", "into")}
    try:
        boxes = PartBoxes(**(doc.get("part_boxes_mm") or {}))
    except TypeError as exc:
        raise FaceSurfaceFileError(p, f"'part_boxes_mm': {exc}") from exc
    except InputError as exc:
        raise FaceSurfaceFileError(p, str(exc)) from exc
    rect_doc = doc.get("rectification")
    if not isinstance(rect_doc, dict):
        raise FaceSurfaceFileError(p, "missing 'rectification'")
    rect = {
        "R1": _arr(rect_doc, "R1", (3, 3), p),
        "P1": _arr(rect_doc, "P1", (3, 4), p),
        "P2": _arr(rect_doc, "P2", (3, 4), p),
    }
    taught = doc.get("taught") or {}
    rig = doc.get("rig")
    if not isinstance(taught, dict) or not (rig is None or isinstance(rig, dict)):
        raise FaceSurfaceFileError(p, "'taught' and 'rig' must be JSON objects (or null)")
    return TaughtFace(
        points_mm=P,
        sigma_mm=sigma,
        normals=normals,
        spacing_mm=spacing,
        edge_mm=edge,
        trusted=trusted.astype(bool),
        part=part,
        grid_rows=rows_,
        grid_cols=cols_,
        grid_step_px=step,
        grid_origin_px=(float(origin[0]), float(origin[1])),
        outline_mm=outline,
        holes=tuple(holes),
        mouth_taught_mm=taught_mm,
        mouth_index=idx,
        axes=axes,
        boxes=boxes,
        rectification=rect,
        taught=taught,
        rig=rig,
        part_names=tuple(names),
    )
