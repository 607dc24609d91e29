"""Middlebury stereo ``calib.txt`` (import) and PFM disparity maps.

A MiddEval3 / Middlebury 2014 ``calib.txt`` describes an already *rectified* pair::

    cam0=[1038.018 0 322.037; 0 1038.018 243.393; 0 0 1]
    cam1=[1038.018 0 375.308; 0 1038.018 243.393; 0 0 1]
    doffs=53.271          # cx1 - cx0 (px)
    baseline=176.252      # mm
    width=718
    height=496
    ndisp=73 ...          # isint, vmin, vmax, dyavg, dymax: matcher hints

Depth from a disparity ``d`` of the left image: ``Z = baseline * f / (d + doffs)`` (mm).
Whitespace around ``=``, ``[``, ``]`` and ``;`` is accepted (copies of these files with
extra spaces are in circulation).

The rig built from it has no distortion, ``R = I``, ``T = [-baseline, 0, 0]`` and an
attached rectification with ``R1 = R2 = I``, ``P1 = [K0 | 0]``,
``P2 = [K1 | (-f*baseline, 0, 0)]`` and the ``Q`` that reproduces the depth formula.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError, RigFileError
from stereodist.rig import Camera, Rectification, StereoRig

_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")
_REQUIRED = ("cam0", "cam1", "baseline", "width", "height")
_NUMERIC = (
    "doffs",
    "baseline",
    "width",
    "height",
    "ndisp",
    "isint",
    "vmin",
    "vmax",
    "dyavg",
    "dymax",
)


@dataclass(frozen=True)
class MiddleburyCalib:
    """The contents of a ``calib.txt``: K0, K1 (3, 3) px, doffs px, baseline mm, size, extras."""

    cam0: NDArray[np.float64]
    cam1: NDArray[np.float64]
    doffs: float
    baseline_mm: float
    width: int
    height: int
    extras: dict[str, float] = field(default_factory=dict)

    @property
    def f_px(self) -> float:
        return float(self.cam0[0, 0])

    def depth_mm(self, disparity: NDArray[np.float64]) -> NDArray[np.float64]:
        """Depth (mm) of left-image disparities (px): ``baseline * f / (d + doffs)``."""
        return self.baseline_mm * self.f_px / (np.asarray(disparity, np.float64) + self.doffs)


def _matrix(text: str, key: str, src: str) -> NDArray[np.float64]:
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise RigFileError(src, f"{key}: expected [a b c; d e f; g h i], got {text!r}")
    rows = [r.split() for r in body[1:-1].split(";")]
    try:
        m = np.array([[float(v) for v in r] for r in rows], dtype=np.float64)
    except ValueError:
        raise RigFileError(src, f"{key}: non-numeric entry in {text!r}") from None
    if m.shape != (3, 3):
        raise RigFileError(
            src, f"{key}: expected a 3x3 matrix, got rows of {[len(r) for r in rows]}"
        )
    return m


def parse_calib_txt(text: str, src: str = "calib.txt") -> MiddleburyCalib:
    """Parse the text of a Middlebury ``calib.txt``; ``src`` names the file in errors."""
    values: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _LINE.match(line)
        if not m:
            raise RigFileError(src, f"line {n}: expected key=value, got {line.strip()!r}")
        values[m.group(1)] = m.group(2)
    missing = [k for k in _REQUIRED if k not in values]
    if missing:
        raise RigFileError(src, f"missing {', '.join(missing)}")
    K0 = _matrix(values["cam0"], "cam0", src)
    K1 = _matrix(values["cam1"], "cam1", src)
    nums: dict[str, float] = {}
    for key in _NUMERIC:
        if key in values:
            try:
                nums[key] = float(values[key])
            except ValueError:
                raise RigFileError(src, f"{key}: not a number: {values[key]!r}") from None
    doffs = nums.pop("doffs", float(K1[0, 2] - K0[0, 2]))
    if abs(doffs - (K1[0, 2] - K0[0, 2])) > 1e-3:
        raise RigFileError(
            src, f"doffs={doffs} disagrees with cam1.cx - cam0.cx = {K1[0, 2] - K0[0, 2]:.3f}"
        )
    if abs(K0[0, 0] - K1[0, 0]) > 1e-9 or abs(K0[1, 2] - K1[1, 2]) > 1e-9:
        raise RigFileError(src, "cam0 and cam1 differ in f or cy: not a rectified pair")
    baseline = nums.pop("baseline")
    if not baseline > 0:
        raise RigFileError(src, f"baseline must be positive, got {baseline}")
    width, height = nums.pop("width"), nums.pop("height")
    if width != int(width) or height != int(height) or width <= 0 or height <= 0:
        raise RigFileError(src, f"width/height must be positive integers, got {width}, {height}")
    return MiddleburyCalib(
        cam0=K0,
        cam1=K1,
        doffs=doffs,
        baseline_mm=baseline,
        width=int(width),
        height=int(height),
        extras=nums,
    )


def read_calib_txt(path: str | Path) -> MiddleburyCalib:
    """Read a ``calib.txt`` file (RigFileError names the file and the problem)."""
    path = Path(path)
    if not path.is_file():
        raise RigFileError(path, "no such file")
    return parse_calib_txt(path.read_text(encoding="utf-8", errors="replace"), str(path))


def rig_from_calib(calib: MiddleburyCalib, *, src: str = "calib.txt") -> StereoRig:
    """The rectified rig of a Middlebury calibration (see the module docstring)."""
    f, b = calib.f_px, calib.baseline_mm
    size = (calib.width, calib.height)
    P1 = np.hstack([calib.cam0, np.zeros((3, 1))])
    P2 = np.hstack([calib.cam1, np.array([[-f * b], [0.0], [0.0]])])
    cx0, cy = calib.cam0[0, 2], calib.cam0[1, 2]
    Q = np.array(
        [
            [1.0, 0.0, 0.0, -cx0],
            [0.0, 1.0, 0.0, -cy],
            [0.0, 0.0, 0.0, f],
            [0.0, 0.0, 1.0 / b, calib.doffs / b],
        ]
    )
    try:
        rect = Rectification(R1=np.eye(3), R2=np.eye(3), P1=P1, P2=P2, Q=Q, image_size=size)
        return StereoRig(
            left=Camera(K=calib.cam0, dist=np.zeros(5), image_size=size),
            right=Camera(K=calib.cam1, dist=np.zeros(5), image_size=size),
            R=np.eye(3),
            T=np.array([-b, 0.0, 0.0]),
            rectification=rect,
            meta={"source": "middlebury calib.txt", "doffs_px": calib.doffs, **calib.extras},
        )
    except InputError as exc:
        raise RigFileError(src, str(exc)) from None


def read_middlebury(path: str | Path) -> StereoRig:
    """Read a Middlebury ``calib.txt`` (or a scene directory holding one) into a rig."""
    path = Path(path)
    if path.is_dir():
        path = path / "calib.txt"
    return rig_from_calib(read_calib_txt(path), src=str(path))


def read_pfm(path: str | Path) -> NDArray[np.float32]:
    """Read a PFM image (Middlebury disparities) as (H, W) or (H, W, 3) float32, top row first.

    PFM stores rows bottom-to-top and the sign of the scale gives the byte order
    (negative = little-endian); unknown disparities are ``inf``.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with path.open("rb") as fh:
        header = fh.readline().strip()
        if header not in (b"Pf", b"PF"):
            raise InputError(f"{path}: not a PFM file (header {header[:8]!r})")
        dims = fh.readline().split()
        scale_line = fh.readline().strip()
        try:
            w, h = int(dims[0]), int(dims[1])
            scale = float(scale_line)
        except (IndexError, ValueError):
            raise InputError(f"{path}: malformed PFM header") from None
        channels = 3 if header == b"PF" else 1
        dtype = np.dtype("<f4" if scale < 0 else ">f4")
        data = np.frombuffer(fh.read(), dtype=dtype)
    if data.size != w * h * channels:
        raise InputError(
            f"{path}: expected {w * h * channels} values, found {data.size} (truncated?)"
        )
    img = data.reshape((h, w, channels) if channels == 3 else (h, w))
    return np.ascontiguousarray(img[::-1]).astype(np.float32)
