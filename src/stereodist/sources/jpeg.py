"""One MJPG packet (a JPEG) decoded to what the targets need, and which decoder did it.

The capture sources (:mod:`stereodist.sources.capture`) can take the raw JPEG packets of
an MJPG stream and decode each one here, in one of three forms:

- **grey** (``decode_grey``): the luma plane, (H, W) uint8, for targets that measure on
  grey only (markers, the cup rim). ``simplejpeg`` (a default dependency: its wheels
  bundle libjpeg-turbo, MIT + the IJG/BSD licences of libjpeg-turbo; x86-64 and aarch64
  wheels) decodes the Y component only (no chroma IDCT, no colour conversion); without
  it, OpenCV's ``imdecode(IMREAD_GRAYSCALE)``. Both give libjpeg-turbo's accurate
  integer IDCT: the same pixels (tests/sources/test_jpeg.py).
- **planes** (``decode_planes``): the Y, Cb, Cr planes as stored, no upsampling, no colour
  conversion, for targets that measure on luma and need colour only near what they
  track (red circles): libjpeg-turbo's ``tjDecompressToYUVPlanes`` through the optional
  PyTurboJPEG 1.x and a system ``libturbojpeg`` (``pip install '.[jpeg]'`` and Debian's
  ``libturbojpeg0``): the cheapest colour decode there is (docs/live.md).
- **luma now, colour on demand** (``decode_luma``): when the planes decoder is not
  installed (the default install), the same targets get a
  :class:`~stereodist.ycbcr.LumaImage`: simplejpeg's GRAY decode (the luma,
  the same pixels as the planes' Y) and the packet, decoded to colour only when a
  target asks for it (``decode_bgr_replicated``, once per frame). libjpeg has no cheap
  partial colour decode: any second decode of a frame pays its entropy decoding again
  (GRAY 2.23 M x86 instructions per 640x480 frame of the bench video, BGR with
  replicated chroma 3.82 M, BGR at 1/2 scale 2.77 M, at 1/8 scale 1.68 M), so colour
  is cheap only when it is asked for rarely (red circles: docs/live.md).
- **BGR with replicated chroma** (``decode_bgr_replicated``): simplejpeg with *fast
  upsampling* (the chroma replicated, as :func:`stereodist.ycbcr.bgr_window`
  does with planes, instead of libjpeg's interpolating "fancy" upsampling), ~20 %
  fewer instructions than a full BGR decode; without simplejpeg, OpenCV's
  ``imdecode``.

:func:`decoder` says, for a decode mode, which of these runs on this install (the
sources report it in ``properties["decoder"]``, ``stereodist bench`` prints it).

SYNOPSIS
    >>> import cv2, numpy as np
    >>> ok, buf = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))
    >>> decode_grey(buf).shape
    (16, 16)
    >>> decoder("grey") in ("simplejpeg grey", "OpenCV grey")
    True
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.ycbcr import (
    ColourDemand,
    GreyFrame,
    LumaImage,
    YCbCrImage,
    grey_frame,
    luma_image,
    ycbcr_image,
)

__all__ = [
    "decode_bgr_replicated",
    "decode_chroma",
    "decode_grey",
    "decode_grey_frame",
    "decode_luma",
    "decode_planes",
    "decoder",
    "is_jpeg",
    "planes_available",
    "simplejpeg_available",
]

_TJ: Any = None
_TJ_ERROR: str | None = None


def _turbojpeg() -> Any:
    """The PyTurboJPEG decoder (created once), or None when the package or the
    ``libturbojpeg`` shared library is missing."""
    global _TJ, _TJ_ERROR
    if _TJ is None and _TJ_ERROR is None:
        try:
            import turbojpeg

            _TJ = turbojpeg.TurboJPEG()
        except (ImportError, OSError, RuntimeError) as exc:  # no package / no library
            _TJ_ERROR = f"{type(exc).__name__}: {exc}"
    return _TJ


def planes_available() -> bool:
    """True when planes can be decoded (PyTurboJPEG and libturbojpeg are installed)."""
    return _turbojpeg() is not None


_SJ: Any = None
_SJ_TRIED = False


def _simplejpeg() -> Any:
    """The simplejpeg module, or None when it is not installed (imported once)."""
    global _SJ, _SJ_TRIED
    if not _SJ_TRIED:
        _SJ_TRIED = True
        try:
            import simplejpeg

            _SJ = simplejpeg
        except ImportError:
            _SJ = None
    return _SJ


def simplejpeg_available() -> bool:
    return _simplejpeg() is not None


def is_jpeg(b: NDArray[np.uint8]) -> bool:
    """True when the (flat uint8) packet starts like a JPEG (SOI marker)."""
    return b.size >= 4 and b[0] == 0xFF and b[1] == 0xD8


def _flat(buf: NDArray[np.uint8] | bytes) -> NDArray[np.uint8]:
    if isinstance(buf, bytes | bytearray | memoryview):
        return np.frombuffer(buf, np.uint8)
    return np.ascontiguousarray(buf, np.uint8).reshape(-1)


def decode_grey(buf: NDArray[np.uint8] | bytes) -> NDArray[np.uint8] | None:
    """(H, W) uint8 luma of one JPEG (raw MJPG packet bytes), or None if it is not a
    JPEG or cannot be decoded (a corrupt packet)."""
    b = _flat(buf)
    if not is_jpeg(b):
        return None
    sj = _simplejpeg()
    if sj is not None:
        try:
            img = sj.decode_jpeg(b, "GRAY")
        except ValueError:  # corrupt or truncated
            return None
        return img[:, :, 0] if img.ndim == 3 else img
    img = cv2.imdecode(b, cv2.IMREAD_GRAYSCALE)
    return img if img is not None and img.size else None


def decode_chroma(
    buf: NDArray[np.uint8] | bytes,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]] | None:
    """The (Cb, Cr) planes of one colour JPEG at their stored resolution, (h, w) uint8
    each, or None (a grey JPEG, not decodable). With the planes decoder
    (:func:`decode_planes`) they are the stored planes; without it, simplejpeg's BGR
    decode with replicated chroma converted back and taken at one pixel per chroma
    sample (within ~1 DN of the stored planes; saturated colours clipped by the BGR
    round trip)."""
    ycc = decode_planes(buf)
    if ycc is not None and ycc.planes is not None:
        return ycc.planes[1], ycc.planes[2]
    b = _flat(buf)
    sj = _simplejpeg()
    if sj is None or not is_jpeg(b):
        return None
    try:
        _, _, colourspace, sub = sj.decode_jpeg_header(b)
        if colourspace == "Gray":
            return None
        bgr = sj.decode_jpeg(b, "BGR", fastupsample=True)
    except ValueError:
        return None
    sy, sx = {"420": (2, 2), "422": (1, 2), "440": (2, 1), "411": (1, 4)}.get(str(sub), (1, 1))
    ycc = cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
    return (
        np.ascontiguousarray(ycc[::sy, ::sx, 2]),
        np.ascontiguousarray(ycc[::sy, ::sx, 1]),
    )


def decode_grey_frame(
    buf: NDArray[np.uint8] | bytes, demand: ColourDemand | None = None
) -> GreyFrame | None:
    """:func:`decode_grey` as a :class:`~stereodist.ycbcr.GreyFrame` (the packet kept,
    colour decoded from it when a target asks, :func:`decode_chroma`); when ``demand``
    asks for colour and the planes decoder is installed, one decode gives the luma and
    the chroma together (the same luma pixels). None as :func:`decode_grey`."""
    b = _flat(buf)
    if demand is not None and demand.colour:
        ycc = decode_planes(b)
        if ycc is not None and ycc.planes is not None:
            y0, cb, cr = ycc.planes
            return grey_frame(y0, b, decode_chroma, demand=demand, chroma=(cb, cr))
    y = decode_grey(b)
    if y is None:
        return None
    return grey_frame(y, b, decode_chroma, demand=demand)


def decode_planes(buf: NDArray[np.uint8] | bytes) -> YCbCrImage | None:
    """The planes of one JPEG (raw MJPG packet bytes) as a
    :class:`~stereodist.ycbcr.YCbCrImage` (the optional PyTurboJPEG + libturbojpeg), or
    None (planes not available, not a colour JPEG, corrupt)."""
    tj = _turbojpeg()
    b = np.asarray(buf, np.uint8).reshape(-1) if not isinstance(buf, bytes) else buf
    if tj is None or len(b) < 4 or b[0] != 0xFF or b[1] != 0xD8:
        return None
    try:
        planes = tj.decode_to_yuv_planes(b if isinstance(b, bytes) else b.tobytes())
    except OSError:  # a corrupt packet (PyTurboJPEG raises OSError on decoder errors)
        return None
    if len(planes) != 3:  # a grey JPEG: no chroma
        return None
    y, cb, cr = planes
    if y.size == 0 or cb.size == 0:
        return None
    return ycbcr_image(y, cb, cr)


def decode_bgr_replicated(buf: NDArray[np.uint8] | bytes) -> NDArray[np.uint8] | None:
    """(H, W, 3) uint8 BGR of one JPEG with the chroma replicated (simplejpeg's fast
    upsampling), or OpenCV's BGR without simplejpeg; None if not a decodable JPEG."""
    b = _flat(buf)
    if not is_jpeg(b):
        return None
    sj = _simplejpeg()
    if sj is not None:
        try:
            return sj.decode_jpeg(b, "BGR", fastupsample=True)
        except ValueError:
            return None
    img = cv2.imdecode(b, cv2.IMREAD_COLOR)
    return img if img is not None and img.size else None


def decode_luma(buf: NDArray[np.uint8] | bytes) -> LumaImage | None:
    """A :class:`~stereodist.ycbcr.LumaImage` of one colour JPEG: its luma
    decoded now (simplejpeg's GRAY, as :func:`decode_grey`), its BGR with replicated
    chroma (:func:`decode_bgr_replicated`) when first asked for (a grey JPEG: grey).
    None without simplejpeg, or for a packet that is not a decodable JPEG."""
    sj = _simplejpeg()
    b = _flat(buf)
    if sj is None or not is_jpeg(b):
        return None
    try:
        img = sj.decode_jpeg(b, "GRAY")
    except ValueError:  # corrupt or truncated
        return None
    y = img[:, :, 0] if img.ndim == 3 else img
    return luma_image(y, b, decode_bgr_replicated)


def decoder(mode: str, *, raw: bool = True) -> str:
    """Which decoder runs for a decode mode (``"bgr"``, ``"grey"``, ``"ycbcr"``) on this
    install, in words; ``raw``: the capture gives the JPEG packets (else OpenCV's
    backend decodes BGR itself and the frame is converted)."""
    if not raw:
        return "OpenCV backend BGR" + (" -> grey" if mode == "grey" else "")
    if mode == "grey":
        return "simplejpeg grey" if simplejpeg_available() else "OpenCV grey"
    if mode == "ycbcr":
        if planes_available():
            return "libjpeg-turbo planes (PyTurboJPEG)"
        if simplejpeg_available():
            return "simplejpeg grey, BGR on demand (no planes decoder)"
        return "OpenCV BGR (no planes decoder)"
    return "OpenCV backend BGR"
