"""Live targets: the common observation type, and parsing of ``--targets``.

A live target finds one or more named points in a raw (distorted) frame pair, near
where it saw them last (a small region of interest) and in the whole image
otherwise. It returns one :class:`PointObservation` per name; the live pipeline
rectifies the points, triangulates them and checks them.

Target specs (``--targets``, comma separated; ``red-circles`` alone names two):
    ``red-circles``            the two red circles (``red-circle-1``, ``red-circle-2``,
                               numbered left to right when first seen)
    ``marker:ID``              the centre of ArUco marker ID
    ``marker:ID@DX,DY,DZ``     the point at offset (DX, DY, DZ) mm from the centre in the
                               marker frame (x along the top edge, y down the left edge,
                               z = x × y into the marker), e.g. a cup's rim
    ``point:X,Y``              the scene point at raw left pixel (X, Y), matched into
                               the right view by NCC and tracked

SYNOPSIS
    >>> [s.name for s in parse_targets("marker:7,point:320,240")]
    ['marker:7', 'point:320,240']
    >>> [s.name for s in parse_targets("red-circles")]
    ['red-circle-1', 'red-circle-2']
    >>> parse_targets("marker:3@0,-30,0,marker:4")[0].offset_mm
    (0.0, -30.0, 0.0)
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError


@dataclass
class PointObservation:
    """One named point as found in one frame pair.

    name: the target name. left_px, right_px: (2,) raw (distorted) pixel, or None
    when not found in that view. rect_left, rect_right: (2,) rectified pixels when the
    target computed them itself (e.g. a marker centre), else None (the pipeline
    rectifies ``left_px``/``right_px``). xyz_mm: (3,) point in frame L when the
    target computed it (a marker offset point), else None. sigma_px: 1-σ of the raw
    pixel positions (px). ambiguous: the left/right match was ambiguous.
    note: why it was not found (free text, for logs).
    """

    name: str
    left_px: NDArray[np.float64] | None = None
    right_px: NDArray[np.float64] | None = None
    rect_left: NDArray[np.float64] | None = None
    rect_right: NDArray[np.float64] | None = None
    xyz_mm: NDArray[np.float64] | None = None
    sigma_px: float = 0.1
    ambiguous: bool = False
    note: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def in_both(self) -> bool:
        return self.left_px is not None and self.right_px is not None and not self.ambiguous


class LiveTarget(Protocol):
    """What the live pipeline needs of a target."""

    names: tuple[str, ...]

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: Any
    ) -> list[PointObservation]:
        """One observation per name, on raw (H, W, 3) BGR images."""
        ...

    def reset(self) -> None:
        """Forget the last positions (next search is over the whole image)."""
        ...


@dataclass(frozen=True)
class TargetSpec:
    """A parsed ``--targets`` item: ``kind`` in ('red-circle', 'marker', 'point'),
    ``name`` (the measurement's target name), and the kind's parameters."""

    kind: str
    name: str
    marker_id: int | None = None
    offset_mm: tuple[float, float, float] | None = None
    pixel: tuple[float, float] | None = None
    index: int | None = None


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"
_MARKER = re.compile(rf"^marker:(\d+)(?:@({_NUM}),({_NUM}),({_NUM}))?$")
_POINT = re.compile(rf"^point:({_NUM}),({_NUM})$")


def _split(spec: str) -> list[str]:
    """Split on commas that start a new item (numbers inside items have commas too)."""
    items: list[str] = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if items and re.fullmatch(_NUM, part) and not items[-1] == "red-circles":
            items[-1] += "," + part
        else:
            items.append(part)
    return items


def parse_targets(spec: str) -> list[TargetSpec]:
    """Parse ``--targets`` into exactly two point specs (see the module docstring).

    Raises InputError naming the offending item.
    """
    out: list[TargetSpec] = []
    for item in _split(spec):
        if item in ("red-circles", "red-circle"):
            out += [TargetSpec("red-circle", f"red-circle-{i + 1}", index=i) for i in range(2)]
            continue
        m = _MARKER.match(item)
        if m:
            mid = int(m.group(1))
            off = None
            if m.group(2) is not None:
                off = (float(m.group(2)), float(m.group(3)), float(m.group(4)))
            out.append(TargetSpec("marker", item, marker_id=mid, offset_mm=off))
            continue
        m = _POINT.match(item)
        if m:
            out.append(TargetSpec("point", item, pixel=(float(m.group(1)), float(m.group(2)))))
            continue
        raise InputError(
            f"--targets: cannot parse {item!r} (expected red-circles, marker:ID, "
            "marker:ID@DX,DY,DZ or point:X,Y)"
        )
    if len(out) != 2:
        raise InputError(
            f"--targets {spec!r}: names {len(out)} point(s); a distance needs exactly two"
        )
    if out[0].name == out[1].name:
        raise InputError(f"--targets {spec!r}: the two targets are the same ({out[0].name})")
    return out


def build_targets(specs: list[TargetSpec], **options: Any) -> list[LiveTarget]:
    """Instantiate live targets for parsed specs (the two red circles share one target).

    ``options`` go to the target classes that accept them (``dictionary`` for
    markers, ``image_size``).
    """
    targets: list[LiveTarget] = []
    circles_done = False
    for s in specs:
        if s.kind == "red-circle":
            if not circles_done:
                from stereodist.live.circles import RedCirclePair

                targets.append(RedCirclePair())
                circles_done = True
        elif s.kind == "marker":
            from stereodist.targets.markers import MarkerTarget

            kw = {k: v for k, v in options.items() if k in ("dictionary",)}
            targets.append(MarkerTarget(s.marker_id, offset_mm=s.offset_mm, name=s.name, **kw))
        elif s.kind == "point":
            from stereodist.targets.point import PointTarget

            targets.append(PointTarget(*s.pixel, name=s.name))
    return targets
