"""Capture sources behind one small contract (``docs/sources.md``).

``open_source(spec)`` turns the ``stereodist live --source`` text into a
:class:`~stereodist.sources.base.Source` (not yet opened)::

    sim                              the animated simulated scene (sources.sim)
    sim:KEY=VALUE,...                the same with options (e.g. sim:fps=30,speed_mm_s=20)
    usb:0,1                          two USB cameras (V4L2 index or /dev path), left first
    sbs:0                            one side-by-side device (or a side-by-side video file)
    video:L.avi,R.avi                two video files
    images:'L/*.png','R/*.png'       two glob patterns, or two printf patterns (f_%04d.png)
    mcap:FILE                        replay of a recording made with outputs.mcap

SYNOPSIS
    >>> src = open_source("video:left.avi,right.avi")
    >>> type(src).__name__, src.paths[1].name
    ('VideoPairSource', 'right.avi')
    >>> open_source("video:only_one.avi")
    Traceback (most recent call last):
    ...
    stereodist.errors.InputError: --source video: needs two items \
(video:LEFT,RIGHT[,fps=FLOAT>0,realtime=BOOL]), got 1
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from stereodist import specs
from stereodist.errors import InputError, StereodistError
from stereodist.sources.base import FramePair, SideLostError, Source, frame_digest
from stereodist.specs import Bool, Choice, Float, Int, PathField, SpecKind, Text

__all__ = [
    "SIM_DEFAULT_N_FRAMES",
    "SOURCE_KINDS",
    "SPEC_HELP",
    "FramePair",
    "SideLostError",
    "Source",
    "frame_digest",
    "open_source",
    "source_help",
    "split_items",
]

SPEC_HELP = (
    "sim | sim:KEY=VALUE,... | usb:L,R | sbs:DEV | video:L.avi,R.avi | "
    "images:'L/*.png','R/*.png' | mcap:FILE"
)

#: Default number of pairs of a ``sim`` spec without ``n_frames``: one simulated second
#: at 30 fps. The renderer takes ~1-2 s per pair, so an endless default would stream at
#: ~1 pair/s forever; ``n_frames=N`` (and ``prerender=true``, ``loop=true``) change it.
SIM_DEFAULT_N_FRAMES = 30


def _load_rig(path: str) -> Any:
    from stereodist.rig import StereoRig

    try:
        return StereoRig.load(path)
    except StereodistError as exc:
        raise InputError(f"not a rig file ({exc})") from None


#: Scenes a ``sim:scene=NAME`` spec can name: NAME -> ``"module:callable"`` returning the
#: scene configuration (imported only when named; a new scene joins by adding itself).
SIM_SCENES: dict[str, str] = {"animated": "stereodist.sim.animated:AnimatedScene"}


def _sim_scene(name: str) -> Any:
    import importlib

    module, _, attr = SIM_SCENES[name].partition(":")
    return getattr(importlib.import_module(module), attr)()


def _faults(text: str) -> Any:
    from stereodist.sim.animated import parse_faults

    return parse_faults(text)


def _fourcc(text: str) -> str:
    if len(text) != 4:
        raise InputError("a fourcc has exactly 4 characters (e.g. MJPG)")
    return text


_CAMERA_FIELDS = (
    Int("width", ge=1, help="requested frame width (px)"),
    Int("height", ge=1, help="requested frame height (px)"),
    Float("fps", gt=0, help="requested frame rate"),
    Text("fourcc", help="requested pixel format (default MJPG)", convert=_fourcc),
    Bool("lock_exposure", help="switch auto-exposure off (default true)"),
    Float("exposure", help="manual exposure value (driver units)"),
    Bool("lock_focus", help="switch autofocus off (default true)"),
    Bool("lock_white_balance", help="switch auto white balance off (default true)"),
    Int("buffer_size", ge=1, help="driver buffer count (default 1: latest frame)"),
)

#: Every ``--source`` kind with its typed options (``stereodist.specs``).
SOURCE_KINDS: dict[str, SpecKind] = {
    k.kind: k
    for k in (
        SpecKind(
            "sim",
            (
                Int("n_frames", ge=1, default=SIM_DEFAULT_N_FRAMES, help="pairs to deliver"),
                Float("fps", gt=0, default=30.0, help="simulated frame rate"),
                Float("speed_mm_s", gt=0, help="target speed, mm/s (default 20)"),
                Int("seed", ge=0, default=0, help="noise seed"),
                Choice("effects", ("default", "none"), default="default", help="camera effects"),
                Text("faults", help="e.g. freeze:right:30-33+skew:12:50-60", convert=_faults),
                PathField("rig", must_exist=True, help="true rig file", convert=_load_rig),
                Choice(
                    "scene",
                    tuple(SIM_SCENES),
                    help="the scene (default animated)",
                    convert=_sim_scene,
                ),
                Bool("prerender", default=False, help="render all pairs at open"),
                Bool("loop", default=False, help="replay the pre-rendered pairs forever"),
                Bool("realtime", default=False, help="deliver at fps"),
                Int("workers", ge=1, default=2, help="render processes"),
                PathField("cache_dir", help="reuse rendered pairs from this folder"),
                Bool("progress", default=False, help="progress bar while pre-rendering"),
            ),
            help="the animated simulated scene",
        ),
        SpecKind(
            "usb",
            _CAMERA_FIELDS,
            positional=("LEFT", "RIGHT"),
            min_positional=0,
            help="two USB cameras (index or /dev path), left first; default 0,1",
        ),
        SpecKind(
            "sbs",
            _CAMERA_FIELDS,
            positional=("DEVICE",),
            help="one side-by-side device (index or /dev path) or a side-by-side video",
        ),
        SpecKind(
            "video",
            (
                Float("fps", gt=0, help="frame rate when a file has no clock"),
                Bool("realtime", help="deliver at the files' frame rate (default false)"),
            ),
            positional=("LEFT", "RIGHT"),
            help="two video files",
        ),
        SpecKind(
            "images",
            (Float("fps", gt=0, help="frame rate of the index/fps timestamps (default 30)"),),
            positional=("LEFT", "RIGHT"),
            help="two quoted globs, folders, or printf patterns (f_%04d.png)",
        ),
        SpecKind(
            "mcap",
            (Bool("realtime", help="pace the replay on the recorded timestamps"),),
            positional=("FILE",),
            help="replay of a recording made with --record",
        ),
    )
}


def source_help() -> str:
    """The ``--help`` listing of every source kind and its options."""
    return specs.help_text(SOURCE_KINDS)


def split_items(text: str) -> list[str]:
    """Split ``a,b`` on commas outside single/double quotes; strip the quotes.

    >>> split_items("'L/*.png','R/*.png'")
    ['L/*.png', 'R/*.png']
    >>> split_items('"a,b.avi",c.avi')
    ['a,b.avi', 'c.avi']
    """
    return [item for item, _quoted in specs.split_items(text)]


def _device(item: str) -> int | str:
    return int(item) if item.isdigit() else item


def _build(cls: type[Source], spec: str, args: tuple, kw: dict[str, Any]) -> Source:
    params = inspect.signature(cls.__init__).parameters
    accepts_var_kw = any(p.kind is p.VAR_KEYWORD for p in params.values())
    unknown = [k for k in kw if k not in params and not accepts_var_kw]
    if unknown:
        raise InputError(
            f"--source {spec!r}: {cls.kind} source has no option {unknown[0]!r} "
            f"(options: {', '.join(p for p in params if p not in ('self',) and not p.startswith('_'))})"
        )
    return cls(*args, **kw)


def open_source(spec: str, **kw: Any) -> Source:
    """Build the source a ``--source`` spec names (closed; use ``with`` or ``.open()``).

    ARGUMENTS
        spec: (str)
            One of the forms in the module docstring (``SPEC_HELP``); options as
            ``KIND:ITEMS,KEY=VALUE,...`` are typed and range-checked by the declarations in
            :data:`SOURCE_KINDS` (``source_help()`` lists them).
        **kw
            Keyword options for the source class (e.g. ``fps=30``), taking precedence over
            options in the spec.

    RAISES
        InputError
            A malformed spec or option value (one line naming what is wrong).
    """
    spec = spec.strip()
    kind, _sep, rest = spec.partition(":")
    kind = kind.strip().lower()
    decl = SOURCE_KINDS.get(kind)
    if decl is None:
        raise InputError(f"--source {spec!r}: unknown source kind {kind!r} (use {SPEC_HELP})")
    if decl.positional and not rest.strip() and kind != "usb":
        raise InputError(f"--source {spec!r}: {kind} needs {decl.usage()}")
    parsed = decl.parse_items(rest, where=f"--source {kind}")
    pos, opts = parsed.positional, {**parsed.options, **kw}

    if kind == "sim":
        from stereodist.sources.sim import SimSource

        return _build(SimSource, spec, (), opts)
    if kind == "usb":
        from stereodist.sources.usb import UsbStereoSource

        if len(pos) == 1:
            raise InputError(f"--source usb: needs two items ({decl.usage()}), got 1")
        left, right = pos or ("0", "1")
        return _build(UsbStereoSource, spec, (_device(left), _device(right)), opts)
    if kind == "sbs":
        from stereodist.sources.sbs import SideBySideUsbSource, SideBySideVideoSource

        (dev,) = pos
        if not dev.isdigit() and not dev.startswith("/dev/"):
            if parsed.options:
                raise InputError(
                    f"--source sbs: {', '.join(parsed.options)}: camera options apply to a "
                    f"device, not to the video file {dev!r}"
                )
            return _build(SideBySideVideoSource, spec, (dev,), opts)
        return _build(SideBySideUsbSource, spec, (_device(dev),), opts)
    if kind == "video":
        from stereodist.sources.video import VideoPairSource

        return _build(VideoPairSource, spec, tuple(pos), opts)
    if kind == "images":
        from stereodist.sources.images import (
            ImageListPairSource,
            ImageSequencePairSource,
            is_printf_pattern,
        )

        left, right = pos
        if is_printf_pattern(left) != is_printf_pattern(right):
            raise InputError(
                f"--source {spec!r}: use two printf patterns (f_%04d.png) or two globs, "
                "not one of each"
            )
        cls = ImageSequencePairSource if is_printf_pattern(left) else ImageListPairSource
        return _build(cls, spec, (left, right), opts)
    from stereodist.sources.mcap import McapSource

    return _build(McapSource, spec, (Path(pos[0]),), opts)
