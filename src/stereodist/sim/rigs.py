"""The simulated rig: the seed's two ELP 2.1 mm cameras, and rigs like it.

The seed's cameras: 640x480 sensors with 6 µm pixels behind a 2.1 mm lens, so
f = 2.1 mm / 6 µm = 350 px; the lens has strong barrel distortion (about 120°
diagonal field of view). We model it with OpenCV's 5-coefficient model
(k1, k2, p1, p2, k3) with coefficients of the size such lenses calibrate to, and
check that the radial map r -> r_d is monotonic (derivative > 0) out to and beyond
the sensor corners: a polynomial that folds back would be a physically impossible
lens and would let points far outside the field of view project into the image.

SYNOPSIS
    >>> from stereodist.sim.rigs import seed_rig, radial_monotonic_margin
    >>> rig = seed_rig()
    >>> rig.image_size, round(rig.baseline_mm, 6)
    ((640, 480), 60.0)
    >>> radial_monotonic_margin(rig.left) > 0.3   # min d r_d / d r up to the corners
    True
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.rig import Camera, StereoRig

IMAGE_SIZE = (640, 480)

# The seed rig (variant=None). Left and right differ slightly, as two cameras of the
# same model do; the right camera is rotated by ~0.2-0.35° about each axis and offset
# by ~1 mm from the ideal position (assembly tolerance).
_SEED_LEFT = {
    "fx": 349.2,
    "fy": 349.9,
    "cx": 321.4,
    "cy": 238.3,
    "dist": (-0.342, 0.121, 2.8e-4, -1.9e-4, -0.0125),
}
_SEED_RIGHT = {
    "fx": 351.7,
    "fy": 352.2,
    "cx": 317.6,
    "cy": 241.9,
    "dist": (-0.336, 0.116, -2.4e-4, 3.3e-4, -0.0118),
}
_SEED_RVEC = (0.0041, -0.0058, 0.0032)  # rad: 0.23°, -0.33°, 0.18°
_SEED_OFFSET = (0.0, 0.8, -1.1)  # mm, added to (-baseline, 0, 0) then rescaled to |T| = baseline


def radial_factor(dist: ArrayLike, r: ArrayLike) -> NDArray[np.float64]:
    """Radial distortion factor ``1 + k1 r² + k2 r⁴ + k3 r⁶`` at undistorted radii ``r``.

    ARGUMENTS
        dist: (5,) OpenCV coefficients (k1, k2, p1, p2, k3) (4 accepted: k3 = 0).
        r: (...) undistorted normalised radii.

    RETURNED VALUE
        (...) the factor, so that the distorted radius is ``r * factor``.
    """
    d = np.asarray(dist, np.float64).ravel()
    k1, k2 = d[0], d[1]
    k3 = d[4] if d.size > 4 else 0.0
    r2 = np.asarray(r, np.float64) ** 2
    return 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3


def radial_derivative(dist: ArrayLike, r: ArrayLike) -> NDArray[np.float64]:
    """``d r_d / d r = 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶`` at undistorted radii ``r`` (...)."""
    d = np.asarray(dist, np.float64).ravel()
    k1, k2 = d[0], d[1]
    k3 = d[4] if d.size > 4 else 0.0
    r2 = np.asarray(r, np.float64) ** 2
    return 1 + 3 * k1 * r2 + 5 * k2 * r2**2 + 7 * k3 * r2**3


def corner_radius(camera: Camera) -> tuple[float, float]:
    """Largest (distorted, undistorted) normalised radius over the sensor's four corners.

    The undistorted radius is found by inverting the radial polynomial on its
    increasing branch (tangential terms are ~1e-4 and ignored here).
    """
    w, h = camera.image_size
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    xn = (corners[:, 0] - camera.cx) / camera.fx
    yn = (corners[:, 1] - camera.cy) / camera.fy
    rd = float(np.hypot(xn, yn).max())
    r = np.linspace(0.0, 4.0, 40001)
    rr = r * radial_factor(camera.dist, r)
    increasing = np.cumprod(radial_derivative(camera.dist, r) > 0).astype(bool)
    above = np.nonzero(increasing & (rr >= rd))[0]
    if above.size == 0:
        return rd, float("inf")
    return rd, float(r[above[0]])


def radial_monotonic_margin(camera: Camera, *, beyond: float = 1.1) -> float:
    """Minimum of ``d r_d / d r`` from the centre to ``beyond`` x the corner radius.

    Positive means the lens model is physically possible over the whole sensor
    (and ``beyond - 1`` further out). ``-inf`` if the polynomial never reaches the
    corners.
    """
    _, ru = corner_radius(camera)
    if not np.isfinite(ru):
        return float("-inf")
    r = np.linspace(0.0, ru * beyond, 4001)
    return float(radial_derivative(camera.dist, r).min())


def _camera(p: dict) -> Camera:
    K = np.array([[p["fx"], 0.0, p["cx"]], [0.0, p["fy"], p["cy"]], [0.0, 0.0, 1.0]])
    return Camera(K=K, dist=np.array(p["dist"], np.float64), image_size=IMAGE_SIZE)


def _variant_params(variant: int) -> tuple[dict, dict, NDArray, NDArray, float]:
    rng = np.random.default_rng([20190213, int(variant)])
    fx = rng.uniform(340.0, 360.0)
    cams = []
    for side in range(2):
        f = fx * (1 + rng.uniform(-0.008, 0.008)) if side else fx
        while True:
            k1 = rng.uniform(-0.38, -0.30)
            k2 = rng.uniform(0.09, 0.14)
            k3 = rng.uniform(-0.018, -0.006)
            p1, p2 = rng.uniform(-5e-4, 5e-4, size=2)
            p = {
                "fx": f,
                "fy": f * (1 + rng.uniform(-0.003, 0.003)),
                "cx": 319.5 + rng.uniform(-6, 6),
                "cy": 239.5 + rng.uniform(-6, 6),
                "dist": (k1, k2, p1, p2, k3),
            }
            if radial_monotonic_margin(_camera(p), beyond=1.15) > 0.2:
                break
        cams.append(p)
    rvec = rng.uniform(-0.008, 0.008, size=3)  # up to ~0.46° per axis
    offset = np.array([0.0, rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2)])
    baseline = rng.uniform(55.0, 60.0)
    return cams[0], cams[1], rvec, offset, baseline


def seed_rig(*, baseline_mm: float | None = None, variant: int | None = None) -> StereoRig:
    """The true rig of the seed's cameras, or a deterministic rig like it.

    ARGUMENTS
        baseline_mm: |T| in mm. Default 60 for the seed rig, drawn in 55-60 mm for a
            variant.
        variant: None for the seed rig; an integer k for a different but similar rig
            (fx 340-360 px, right fx within ±0.8 %, principal points within ±6 px,
            k1 in [-0.38, -0.30], k2 in [0.09, 0.14], k3 in [-0.018, -0.006],
            |p1|, |p2| < 5e-4, monotonic to 1.15x the corner radius; misalignment up
            to ~0.46° per axis and ±1.2 mm in y and z), the same for the same k.

    RETURNED VALUE
        StereoRig with ``x_R = R @ x_L + T``, ``T ≈ [-baseline, 0, 0]`` mm, and
        ``meta["source"] = "stereodist.sim.seed_rig"``.
    """
    if variant is None:
        left, right = _SEED_LEFT, _SEED_RIGHT
        rvec, offset, base = np.array(_SEED_RVEC), np.array(_SEED_OFFSET), 60.0
    else:
        if int(variant) != variant or variant < 0:
            raise InputError(f"variant must be a non-negative integer, got {variant!r}")
        left, right, rvec, offset, base = _variant_params(int(variant))
    if baseline_mm is not None:
        if not (np.isfinite(baseline_mm) and baseline_mm > 0):
            raise InputError(f"baseline_mm must be positive, got {baseline_mm}")
        base = float(baseline_mm)
    T = np.array([-base, 0.0, 0.0]) + offset
    T = T * (base / np.linalg.norm(T))
    R = cv2.Rodrigues(np.asarray(rvec, np.float64))[0]
    return StereoRig(
        left=_camera(left),
        right=_camera(right),
        R=R,
        T=T,
        meta={"source": "stereodist.sim.seed_rig", "variant": variant},
    )
