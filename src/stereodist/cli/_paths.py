"""The files a command-line spec reads, for the output-path rule (:mod:`stereodist.outputpaths`).

``--source video:L.avi,R.avi`` reads two files, ``--targets cup-rim,fixed:mouth.json``
one; each command's ``paths(args)`` lists them as inputs so that no output of the run
can replace them. A spec that does not parse gives no files here: the command's own
parsing then reports it, as before. Not a command (``cli.main.COMMANDS`` does not list
it).
"""

from __future__ import annotations

import argparse
import os
import re

from stereodist.outputpaths import files_of_glob


def source_files(spec: str | None) -> list[str]:
    """The files (and folders) a ``--source`` spec reads: the video files, the images
    its globs match, the recording, and path options (``sim:rig=FILE``)."""
    from stereodist.errors import InputError
    from stereodist.sources import SOURCE_KINDS
    from stereodist.specs import split_items

    if not spec:
        return []
    kind, _sep, rest = spec.strip().partition(":")
    decl = SOURCE_KINDS.get(kind.strip().lower())
    if decl is None:
        return []
    try:
        items = split_items(rest) if rest.strip() else []
    except InputError:  # an unbalanced quote: open_source says so
        return []
    files: list[str] = []
    for item, quoted in items:
        key, eq, value = item.partition("=")
        if eq and not quoted:
            f = decl.field(key.strip())
            if f is not None and f.kind == "path" and value.strip():
                files.append(value.strip())
        elif item:
            files.append(item)
    if decl.kind == "usb" or (decl.kind == "sbs" and files and _is_device(files[0])):
        return []  # devices
    if decl.kind == "images":
        n = len(decl.positional)
        return [g for p in files[:n] for g in files_of_glob(p)] + files[n:]
    return files


def _is_device(item: str) -> bool:
    return item.isdigit() or item.startswith("/dev/")


def target_files(spec: str | None) -> list[str]:
    """The existing files a ``--targets`` spec names (``fixed:mouth.json``)."""
    if not spec:
        return []
    out = []
    for part in re.split(r"[,:@=]", spec):
        part = part.strip()
        if part and os.path.isfile(part):
            out.append(part)
    return out


def add_overwrite(p: argparse.ArgumentParser) -> None:
    """The ``--overwrite`` option of a command that writes files."""
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace output files that exist (never an input; without it an existing "
        "output is refused before any work, and a --record file gets a new name)",
    )


def check_pixel_targets(spec: str | None, image_size: tuple[int, int], *, option: str) -> None:
    """Refuse a ``point:X,Y`` target whose pixel is outside the ``(width, height)``
    image (InputError naming it), before any pair is read."""
    if not spec:
        return
    from stereodist.errors import InputError
    from stereodist.targets.base import split_specs
    from stereodist.targets.point import PointTarget

    w, h = image_size
    for s in split_specs(spec):
        if s.kind != "point":
            continue
        x, y = PointTarget.from_spec(s.arg).start
        if not (0 <= x <= w - 1 and 0 <= y <= h - 1):
            raise InputError(
                f"{option} {s.text}: pixel ({x:g}, {y:g}) is outside the {w}x{h} image "
                f"(x in 0..{w - 1}, y in 0..{h - 1}, raw left pixels)"
            )
