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
    stereodist.errors.InputError: --source 'video:only_one.avi': video needs two items \
(video:LEFT,RIGHT), got 1
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from stereodist.errors import InputError
from stereodist.sources.base import FramePair, SideLostError, Source, frame_digest

__all__ = [
    "SPEC_HELP",
    "FramePair",
    "SideLostError",
    "Source",
    "frame_digest",
    "open_source",
    "split_items",
]

SPEC_HELP = (
    "sim | sim:KEY=VALUE,... | usb:L,R | sbs:DEV | video:L.avi,R.avi | "
    "images:'L/*.png','R/*.png' | mcap:FILE"
)


def split_items(text: str) -> list[str]:
    """Split ``a,b`` on commas outside single/double quotes; strip the quotes.

    >>> split_items("'L/*.png','R/*.png'")
    ['L/*.png', 'R/*.png']
    >>> split_items('"a,b.avi",c.avi')
    ['a,b.avi', 'c.avi']
    """
    items: list[str] = []
    cur: list[str] = []
    quote: str | None = None
    for ch in text:
        if quote:
            if ch == quote:
                quote = None
            else:
                cur.append(ch)
        elif ch in "'\"":
            quote = ch
        elif ch == ",":
            items.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    if quote:
        raise InputError(f"unbalanced quote {quote} in {text!r}")
    items.append("".join(cur).strip())
    return items


def _device(item: str) -> int | str:
    return int(item) if item.isdigit() else item


def _parse_value(v: str) -> Any:
    low = v.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(v)
        except ValueError:
            pass
    return v


def _build(cls: type, spec: str, args: tuple, kw: dict[str, Any]) -> Source:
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

    Parameters
    ----------
    spec : str
        One of the forms in the module docstring (``SPEC_HELP``).
    **kw
        Keyword options for the source class (e.g. ``fps=30``); for ``sim`` also given
        as ``sim:KEY=VALUE,...``.

    Raises
    ------
    InputError
        A malformed spec (one line naming what is wrong).
    """
    spec = spec.strip()
    kind, sep, rest = spec.partition(":")
    kind = kind.strip().lower()

    def items(n: int, form: str) -> list[str]:
        if not sep or not rest.strip():
            if kind == "usb" and n == 2:
                return ["0", "1"]
            raise InputError(f"--source {spec!r}: {kind} needs {form}")
        got = split_items(rest)
        if len(got) != n or any(not g for g in got):
            raise InputError(
                f"--source {spec!r}: {kind} needs {'two items' if n == 2 else 'one item'} "
                f"({form}), got {len([g for g in got if g])}"
            )
        return got

    if kind == "sim":
        opts: dict[str, Any] = {}
        if sep and rest.strip():
            for item in split_items(rest):
                key, eq, value = item.partition("=")
                if not eq or not key.strip():
                    raise InputError(f"--source {spec!r}: sim options are KEY=VALUE, got {item!r}")
                opts[key.strip()] = _parse_value(value.strip())
        from stereodist.sources.sim import SimSource

        return _build(SimSource, spec, (), {**opts, **kw})
    if kind == "usb":
        from stereodist.sources.usb import UsbStereoSource

        left, right = items(2, "usb:LEFT,RIGHT, e.g. usb:0,1")
        return _build(UsbStereoSource, spec, (_device(left), _device(right)), kw)
    if kind == "sbs":
        from stereodist.sources.sbs import SideBySideUsbSource, SideBySideVideoSource

        (dev,) = items(1, "sbs:DEVICE, e.g. sbs:0")
        if not dev.isdigit() and not dev.startswith("/dev/"):
            return _build(SideBySideVideoSource, spec, (dev,), kw)
        return _build(SideBySideUsbSource, spec, (_device(dev),), kw)
    if kind == "video":
        from stereodist.sources.video import VideoPairSource

        left, right = items(2, "video:LEFT,RIGHT")
        return _build(VideoPairSource, spec, (left, right), kw)
    if kind == "images":
        from stereodist.sources.images import (
            ImageListPairSource,
            ImageSequencePairSource,
            is_printf_pattern,
        )

        left, right = items(2, "images:'L/*.png','R/*.png'")
        if is_printf_pattern(left) != is_printf_pattern(right):
            raise InputError(
                f"--source {spec!r}: use two printf patterns (f_%04d.png) or two globs, "
                "not one of each"
            )
        cls = ImageSequencePairSource if is_printf_pattern(left) else ImageListPairSource
        return _build(cls, spec, (left, right), kw)
    if kind == "mcap":
        (path,) = items(1, "mcap:FILE.mcap")
        from stereodist.sources.mcap import McapSource

        return _build(McapSource, spec, (Path(path),), kw)
    raise InputError(f"--source {spec!r}: unknown source kind {kind!r} (use {SPEC_HELP})")
