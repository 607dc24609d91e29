"""A JPEG frame as its Y, Cb, Cr planes: luma everywhere, colour where asked.

An MJPG frame is stored as a full-resolution luma plane and two subsampled chroma
planes (4:2:0 or 4:2:2). A BGR decode upsamples the chroma and converts every pixel
to BGR; a target that measures on luma and looks at colour only near a few discs
(``red-circles``) does not need that. ``decode="ycbcr"`` of the capture sources
(:mod:`stereodist.sources.capture`) decodes each packet to its planes
(:func:`stereodist.sources.jpeg.decode_planes`: libjpeg-turbo's
``tjDecompressToYUVPlanes``, no upsampling, no colour conversion; 3.1 M instead of
4.6 M x86 instructions for a 640x480 frame; docs/live.md, "Red circles: what was cut").

The frame is a :class:`YCbCrImage`: an (H, W, 3) uint8 read-only view whose three
channels all show the luma plane, so code that expects a BGR image sees a valid grey
one (size checks, the frozen-frame rule), carrying the planes as ``.planes``. Code
that knows it (``targets.circles``) reads the luma directly and converts to BGR only
the windows it needs (:func:`bgr_window`, the JFIF conversion libjpeg uses).

This module is the frame type only (the bottom layer: the sources make such frames,
the targets read them); the decoder is :mod:`stereodist.sources.jpeg`.

Without the planes decoder (the default install: no system ``libturbojpeg``) the frame
is a :class:`LumaImage` (a :class:`YCbCrImage` without planes): the luma plane decoded
alone (``sources.jpeg``: simplejpeg's GRAY, the same pixels as the planes' Y), the
JPEG packet kept, and BGR decoded from it only when a target asks for colour
(:meth:`LumaImage.bgr`, once per frame: the chroma replicated, as :func:`bgr_window`
does with planes). :func:`luma_plane`, :func:`bgr_window` and :func:`bgr_pixel` take
either kind; :func:`colour_is_cheap` says whether asking for colour costs a decode.

A :class:`GreyFrame` is what ``decode="grey"`` delivers from MJPG packets: the (H, W)
luma as a plain 2D array that keeps its packet, so a target measuring on luma can ask
for the frame's chroma on the pairs that need it (:func:`chroma_full`: the cup rim on a
cup whose rim has no luma contrast); a :class:`ColourDemand` shared with the source
lets it ask for luma and chroma decoded together while it needs colour on every frame.

SYNOPSIS
    >>> import numpy as np
    >>> y = np.full((4, 4), 76, np.uint8)
    >>> cb, cr = np.full((2, 2), 85, np.uint8), np.full((2, 2), 255, np.uint8)  # red
    >>> img = ycbcr_image(y, cb, cr)
    >>> img.shape, img.planes[1].shape, img.subsampling
    ((4, 4, 3), (2, 2), (2, 2))
    >>> bgr_window(img, 0, 0, 4, 4)[2, 2]
    array([  0,   0, 254], dtype=uint8)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ColourDemand",
    "GreyFrame",
    "LumaImage",
    "YCbCrImage",
    "bgr_pixel",
    "bgr_window",
    "chroma_full",
    "colour_is_cheap",
    "grey_frame",
    "luma_image",
    "luma_plane",
    "ycbcr_image",
]


class YCbCrImage(np.ndarray):
    """(H, W, 3) uint8, read-only: the luma plane seen as a grey BGR image (all three
    channels are the same memory), with ``planes = (Y (H, W), Cb, Cr)`` (chroma
    (H/sy, W/sx), sy, sx the subsampling factors) and ``subsampling = (sy, sx)``."""

    planes: tuple[NDArray[np.uint8], NDArray[np.uint8], NDArray[np.uint8]] | None
    subsampling: tuple[int, int]

    def __array_finalize__(self, obj: Any) -> None:
        # a slice or any other array made from this one is a plain grey-as-BGR view:
        # the planes belong to the whole frame only
        self.planes = None
        self.subsampling = (1, 1)

    def copy(self, order: Any = "C") -> NDArray[np.uint8]:  # type: ignore[override]
        """A contiguous (.., .., 3) uint8 ndarray (not a YCbCrImage) of the grey-as-BGR
        view: the luma rows copied once and spread to three channels by OpenCV
        (numpy's general strided copy of the zero-stride channel axis costs ~20x
        more)."""
        a = np.asarray(self)
        if a.ndim == 3 and a.shape[2] == 3 and a.strides[2] == 0 and a.size:
            return cv2.cvtColor(np.ascontiguousarray(a[:, :, 0]), cv2.COLOR_GRAY2BGR)
        return np.array(a, order=order, copy=True)


class LumaImage(YCbCrImage):
    """A :class:`YCbCrImage` without chroma planes: (H, W, 3) uint8, read-only, the
    luma plane ``luma`` (H, W) seen as grey BGR, and the JPEG it came from, decoded to
    BGR on the first :meth:`bgr` call (then kept). ``planes`` is None."""

    luma: NDArray[np.uint8] | None
    packet: Any
    _decode: Callable[[Any], NDArray[np.uint8] | None] | None
    _bgr: NDArray[np.uint8] | None

    def __array_finalize__(self, obj: Any) -> None:
        super().__array_finalize__(obj)
        # a slice is a plain grey-as-BGR view: no luma, no packet (as YCbCrImage)
        self.luma = None
        self.packet = None
        self._decode = None
        self._bgr = None

    @property
    def colour_decoded(self) -> bool:
        """Has :meth:`bgr` decoded this frame's colour already?"""
        return self._bgr is not None

    def bgr(self) -> NDArray[np.uint8] | None:
        """(H, W, 3) uint8 BGR of the whole frame (the packet decoded once, then kept),
        or None (a slice, or the colour decode failed)."""
        if self._bgr is None and self._decode is not None and self.packet is not None:
            img = self._decode(self.packet)
            if img is not None and img.shape[:2] == self.shape[:2]:
                self._bgr = img
        return self._bgr


def luma_image(
    y: NDArray[np.uint8], packet: Any, decode: Callable[[Any], NDArray[np.uint8] | None]
) -> LumaImage:
    """Wrap a decoded luma plane (H, W) and its JPEG ``packet`` as a :class:`LumaImage`;
    ``decode(packet)`` gives (H, W, 3) BGR (or None) when colour is asked for."""
    y = np.ascontiguousarray(y)
    H, W = y.shape
    view = np.lib.stride_tricks.as_strided(
        y, shape=(H, W, 3), strides=(y.strides[0], y.strides[1], 0), writeable=False
    ).view(LumaImage)
    view.luma = y
    view.packet = packet
    view._decode = decode
    return view


def luma_plane(image: Any) -> NDArray[np.uint8] | None:
    """The stored (H, W) luma plane of a whole :class:`YCbCrImage` (planes) or
    :class:`LumaImage`; None for any other image (a BGR array: convert it yourself)."""
    if isinstance(image, LumaImage):
        return image.luma
    if isinstance(image, YCbCrImage) and image.planes is not None:
        return image.planes[0]
    return None


def colour_is_cheap(image: Any) -> bool:
    """False only for a :class:`LumaImage` whose colour is not decoded yet (asking for
    it costs a whole-frame decode); True for BGR arrays and JPEG planes."""
    return not (
        isinstance(image, LumaImage) and image.luma is not None and not image.colour_decoded
    )


def ycbcr_image(y: NDArray[np.uint8], cb: NDArray[np.uint8], cr: NDArray[np.uint8]) -> YCbCrImage:
    """Wrap the three planes of one frame as a :class:`YCbCrImage`.

    y: (H, W) uint8; cb, cr: (ceil(H / sy), ceil(W / sx)) uint8 with sy, sx in (1, 2).
    """
    y = np.ascontiguousarray(y)
    H, W = y.shape
    sy = -(-H // cb.shape[0])
    sx = -(-W // cb.shape[1])
    view = np.lib.stride_tricks.as_strided(
        y, shape=(H, W, 3), strides=(y.strides[0], y.strides[1], 0), writeable=False
    ).view(YCbCrImage)
    view.planes = (y, cb, cr)
    view.subsampling = (int(sy), int(sx))
    return view


def bgr_window(image: YCbCrImage, x0: int, y0: int, x1: int, y1: int) -> NDArray[np.uint8]:
    """(y1 - y0, x1 - x0, 3) uint8 BGR of the window [y0:y1, x0:x1] (clipped by the
    caller to the image) of a :class:`YCbCrImage`: the chroma upsampled by pixel
    replication and converted with the JFIF (full-range BT.601) equations, as libjpeg
    does. libjpeg's own BGR decode interpolates the chroma ("fancy upsampling"), so
    colours differ from it at colour edges by some levels (within 0.5 px of an edge;
    tests/sources/test_decode_ycbcr.py). A :class:`LumaImage`: the window of its BGR
    decode (:meth:`LumaImage.bgr`; the grey view if that decode fails: never red)."""
    if isinstance(image, LumaImage):
        full = image.bgr()
        src = full if full is not None else np.asarray(image)
        return src[y0:y1, x0:x1]
    assert image.planes is not None  # a YCbCrImage other than a LumaImage has its planes
    y, cb, cr = image.planes
    sy, sx = image.subsampling
    cy0, cx0 = y0 // sy, x0 // sx
    cy1, cx1 = -(-y1 // sy), -(-x1 // sx)
    c = np.stack([cr[cy0:cy1, cx0:cx1], cb[cy0:cy1, cx0:cx1]], axis=2)
    if sy > 1 or sx > 1:
        c = np.repeat(np.repeat(c, sy, axis=0), sx, axis=1)
    oy, ox = y0 - cy0 * sy, x0 - cx0 * sx
    c = c[oy : oy + (y1 - y0), ox : ox + (x1 - x0)]
    ycc = np.concatenate([y[y0:y1, x0:x1, None], c], axis=2)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR)


def bgr_pixel(image: YCbCrImage, x: int, y: int) -> tuple[int, int, int]:
    """(b, g, r) of one pixel of a :class:`YCbCrImage` or :class:`LumaImage` (as
    :func:`bgr_window`)."""
    if isinstance(image, LumaImage):
        full = image.bgr()
        src = full if full is not None else np.asarray(image)
        b, g, r = (int(v) for v in src[y, x])
        return b, g, r
    assert image.planes is not None  # a YCbCrImage other than a LumaImage has its planes
    Y, cb, cr = image.planes
    sy, sx = image.subsampling
    ycc = np.array([[[Y[y, x], cr[y // sy, x // sx], cb[y // sy, x // sx]]]], np.uint8)
    b, g, r = cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR)[0, 0].tolist()
    return b, g, r


class ColourDemand:
    """Shared by a capture source and the :class:`GreyFrame` s it makes: a target that
    will read colour on the coming frames sets ``colour`` (the source then decodes each
    packet once, luma and chroma together, instead of the luma now and the chroma again
    on demand); it clears it when luma suffices again."""

    __slots__ = ("colour",)

    def __init__(self) -> None:
        self.colour = False


class GreyFrame(np.ndarray):
    """(H, W) uint8 luma of one JPEG frame (what ``decode="grey"`` delivers from raw
    MJPG packets), with the ``packet`` it came from so that a target that needs colour
    on some frames can have it (:func:`chroma_full`) without every frame paying for it.
    ``chroma``: the (Cb, Cr) planes (h, w) uint8 when decoded (by the source when its
    ``demand`` asked for colour, else on the first :func:`chroma_full`). A slice or any
    array made from it is a plain grey array (the class defaults below: None)."""

    packet: Any = None
    demand: ColourDemand | None = None
    chroma: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None
    decode_chroma: Callable[[Any], tuple[NDArray[np.uint8], NDArray[np.uint8]] | None] | None = None


def grey_frame(
    y: NDArray[np.uint8],
    packet: Any,
    decode_chroma: Callable[[Any], tuple[NDArray[np.uint8], NDArray[np.uint8]] | None],
    *,
    demand: ColourDemand | None = None,
    chroma: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None,
) -> GreyFrame:
    """Wrap a decoded (H, W) luma plane and its JPEG ``packet`` as a :class:`GreyFrame`;
    ``decode_chroma(packet)`` gives its (Cb, Cr) planes (or None) when asked for;
    ``chroma``: those planes already decoded (one decode gave all three)."""
    g = y.view(GreyFrame)
    g.packet = packet
    g.decode_chroma = decode_chroma
    g.demand = demand
    g.chroma = chroma
    return g


def _upsample(c: NDArray[np.uint8], H: int, W: int) -> NDArray[np.float32]:
    """A chroma plane (h, w) at the luma's (H, W), bilinear with JFIF's centred siting
    (chroma sample j covers luma pixels sj .. sj + s - 1: OpenCV's resize maps the same
    way), float32."""
    f = c.astype(np.float32)
    if f.shape == (H, W):
        return f
    return cv2.resize(f, (W, H), interpolation=cv2.INTER_LINEAR)


def chroma_full(
    image: Any,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]] | None:
    """(Y, Cb, Cr) of a whole frame at the luma's resolution, float32 (H, W) each (Cb,
    Cr upsampled bilinearly from their planes), or None when the frame has no colour (a
    plain grey array, a grey JPEG). Takes a :class:`GreyFrame` (its chroma decoded once
    from the packet when not yet), a :class:`YCbCrImage` with planes, a
    :class:`LumaImage` (its BGR decode) or a BGR array (converted)."""
    if isinstance(image, GreyFrame):
        if image.chroma is None and image.decode_chroma is not None and image.packet is not None:
            image.chroma = image.decode_chroma(image.packet)
        if image.chroma is None:
            return None
        H, W = image.shape
        cb, cr = image.chroma
        return np.asarray(image, np.float32), _upsample(cb, H, W), _upsample(cr, H, W)
    if isinstance(image, YCbCrImage) and not isinstance(image, LumaImage):
        if image.planes is None:
            return None
        y, cb, cr = image.planes
        H, W = y.shape
        return y.astype(np.float32), _upsample(cb, H, W), _upsample(cr, H, W)
    if isinstance(image, LumaImage):
        bgr = image.bgr()
        if bgr is None:
            return None
        image = bgr
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        return None
    ycc = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_BGR2YCrCb).astype(np.float32)
    return ycc[:, :, 0], ycc[:, :, 2], ycc[:, :, 1]
