"""Image-formation effects applied after the ideal render: exposure, lens, sensor, codec.

Order (as in a camera): scene radiance (with the scene's slightly non-uniform
illumination, applied by the renderer) x per-camera gain (exposure difference) x
vignetting, then the optical blur (Gaussian PSF), then sensor noise (Gaussian, σ
in DN, seeded), quantisation to uint8, and optionally JPEG compression at a quality
(an MJPG USB camera's frames).

SYNOPSIS
    >>> from stereodist.sim.effects import Effects
    >>> Effects().noise_sigma_dn, Effects.none().noise_sigma_dn
    (2.0, 0.0)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError


@dataclass(frozen=True)
class Effects:
    """Image effects of a render (all keyword arguments; validated when built).

    noise_sigma_dn: σ of additive Gaussian sensor noise, DN (0-255 scale).
    blur_sigma_px: σ of the Gaussian optical PSF, px (0: none).
    vignetting: relative brightness loss at the sensor corners, following a
        cos⁴ law of the field angle, scaled so the corner loses exactly this
        fraction (0.25: corners at 75 %).
    gain_left, gain_right: exposure of each camera (relative; 1.0 = reference).
    jpeg_quality: None, or the JPEG quality 1-100 each image goes through.
    illumination: non-uniformity of the scene's lighting (a point light above the
        rig; 0.15 means the darkest lit point gets 85 % of the brightest's light).
    """

    noise_sigma_dn: float = 2.0
    blur_sigma_px: float = 0.7
    vignetting: float = 0.25
    gain_left: float = 1.0
    gain_right: float = 0.92
    jpeg_quality: int | None = None
    illumination: float = 0.15

    def __post_init__(self) -> None:
        for name in ("noise_sigma_dn", "blur_sigma_px"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"Effects.{name} must be >= 0, got {v}")
        for name in ("vignetting", "illumination"):
            v = getattr(self, name)
            if not (0 <= v < 1):
                raise InputError(f"Effects.{name} must be in [0, 1), got {v}")
        for name in ("gain_left", "gain_right"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"Effects.{name} must be positive, got {v}")
        q = self.jpeg_quality
        if q is not None and (int(q) != q or not 1 <= q <= 100):
            raise InputError(f"Effects.jpeg_quality must be None or an integer 1-100, got {q}")

    @classmethod
    def none(cls) -> Effects:
        """Perfect images: no noise, blur, vignetting, gain difference, JPEG or uneven light."""
        return cls(
            noise_sigma_dn=0.0,
            blur_sigma_px=0.0,
            vignetting=0.0,
            gain_left=1.0,
            gain_right=1.0,
            jpeg_quality=None,
            illumination=0.0,
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def vignetting_factor(cos4: NDArray, strength: float) -> NDArray[np.float32]:
    """(H, W) brightness factor from the per-pixel cos⁴ of the field angle.

    Scaled so the pixel with the smallest cos⁴ (a corner) gets ``1 - strength``.
    """
    c4min = float(cos4.min())
    if strength == 0 or c4min >= 1:
        return np.ones_like(cos4, dtype=np.float32)
    return (1 - strength * (1 - cos4) / (1 - c4min)).astype(np.float32)


def apply_effects(
    radiance: NDArray,
    *,
    effects: Effects,
    gain: float,
    vignette: NDArray | None,
    rng: np.random.Generator,
) -> NDArray[np.uint8]:
    """Turn a (H, W, 3) float radiance image (DN) into the camera's uint8 BGR image.

    ARGUMENTS
        radiance: (H, W, 3) float32/64, DN of a reference exposure.
        effects: the Effects; gain: this camera's gain; vignette: (H, W) factor or
            None; rng: the noise generator (seeded by the caller).

    RETURNED VALUE
        (H, W, 3) uint8 BGR.
    """
    img = np.asarray(radiance, np.float32)
    if gain != 1.0:
        img = img * np.float32(gain)
    if vignette is not None and effects.vignetting > 0:
        img = img * vignette[:, :, None]
    if effects.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), effects.blur_sigma_px, borderType=cv2.BORDER_REFLECT)
    if effects.noise_sigma_dn > 0:
        noise = rng.standard_normal(size=img.shape, dtype=np.float32)
        img = img + np.float32(effects.noise_sigma_dn) * noise
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if effects.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(effects.jpeg_quality)])
        if not ok:  # pragma: no cover - OpenCV always encodes uint8 BGR
            raise InputError("JPEG encoding failed")
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out
