"""Simulated rig knocks: one camera turned about its own centre, suddenly or slowly.

A helmet rig gets knocked and cheap mounts creep. These faults change the rig the
images are *rendered* with; whoever measures keeps the original calibration, which is
exactly what happens to a real rig.

Model (docs/conventions.md: ``x_R = R x_L + T``, mm). A knock of the right camera by a
small rotation ``dR`` about its own centre (rotation vector ``w = (pitch, yaw, roll)``
in the right camera's frame: pitch about its x axis (right), yaw about its y axis
(down, i.e. the vertical axis), roll about its optical axis z; right-hand rule) gives
the true rig ``R' = dR R``, ``T' = dR T``: the camera centre ``-R^T T`` is unchanged.
Only the right camera is modelled (the left camera *is* the rig frame; a left-camera
knock would move the whole measurement frame).

Fault kinds (``+``-separated in a fault list, together with those of
:mod:`stereodist.sim.animated`):

- ``knock:right:yaw=0.3[:pitch=DEG][:roll=DEG]:frame=N`` a step at frame N (degrees);
- ``creep:right:yaw_deg_s=0.05[:pitch_deg_s=..][:roll_deg_s=..][:frame=N]`` a slow
  rotation growing linearly with time from frame N (default 0);
- ``jaw:mm=4[:frame=N][:frames=K]`` the fixed "mouth" goal of the animated scene (and
  everything placed relative to it) moves down (+y in L) by ``mm``, ramped over K
  frames (default 5): a *reference that really moves*, which a rig check must not take
  for a knock.

SYNOPSIS
    >>> k = parse_knock("knock:right:yaw=0.3:frame=20")
    >>> k.kind, k.side, k.yaw, k.start, k.active(19), k.active(20)
    ('knock', 'right', 0.3, 20, False, True)
    >>> from stereodist.sim import seed_rig
    >>> rig = seed_rig()
    >>> bent = knocked_rig(rig, [k], index=25, fps=30.0)
    >>> import numpy as np
    >>> bool(np.allclose(-bent.R.T @ bent.T, -rig.R.T @ rig.T))   # same camera centre
    True
    >>> [round(float(v), 6) for v in knock_angles_deg([k], index=25, fps=30.0)]
    [0.0, 0.3, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.errors import InputError
from stereodist.rig import StereoRig

KNOCK_KINDS = ("knock", "creep", "jaw")


@dataclass(frozen=True)
class Knock:
    """One rig fault (module docstring). Angles in degrees (``knock``) or degrees per
    second (``creep``); ``jaw_mm`` for ``jaw``. ``start``: first frame; ``stop`` is
    always None (a knock stays)."""

    kind: str
    start: int = 0
    side: str | None = "right"
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    jaw_mm: float = 0.0
    ramp_frames: int = 5
    stop: None = None

    def __post_init__(self) -> None:
        if self.kind not in KNOCK_KINDS:
            raise InputError(f"knock kind must be one of {KNOCK_KINDS}, got {self.kind!r}")
        if self.kind != "jaw" and self.side != "right":
            raise InputError(
                f"{self.kind}: only the right camera can be knocked (the left camera is the "
                f"rig frame), got {self.side!r}"
            )
        if self.start < 0 or self.ramp_frames < 1:
            raise InputError(f"{self.kind}: bad frame {self.start} / frames {self.ramp_frames}")
        vals = (self.yaw, self.pitch, self.roll, self.jaw_mm)
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{self.kind}: values must be finite, got {vals}")

    def active(self, index: int) -> bool:
        return index >= self.start

    def angles_deg(self, index: int, fps: float) -> NDArray[np.float64]:
        """(pitch, yaw, roll) of this fault at frame ``index`` (degrees)."""
        if self.kind == "jaw" or index < self.start:
            return np.zeros(3)
        w = np.array([self.pitch, self.yaw, self.roll], np.float64)
        if self.kind == "creep":
            return w * (index - self.start) / float(fps)
        return w

    def jaw_offset_mm(self, index: int) -> float:
        if self.kind != "jaw" or index < self.start:
            return 0.0
        return self.jaw_mm * min(1.0, (index - self.start + 1) / self.ramp_frames)


def parse_knock(text: str) -> Knock:
    """Parse one ``knock:``/``creep:``/``jaw:`` item (module docstring)."""
    from stereodist.specs import Float, Int

    where = f"fault {text.strip()!r}"
    parts = [p.strip() for p in text.strip().split(":")]
    kind = parts[0].lower()
    if kind not in KNOCK_KINDS:
        raise InputError(f"{where}: not a knock, creep or jaw fault")
    side = "right"
    items = parts[1:]
    if kind != "jaw":
        if not items or "=" in items[0]:
            raise InputError(f"{where}: expected {kind}:right:KEY=VALUE...")
        side = items[0].lower()
        items = items[1:]
    keys: dict[str, Any] = {}
    rate = kind == "creep"
    fields = {
        "frame": Int("frame", ge=0),
        "frames": Int("frames", ge=1),
        "mm": Float("mm"),
        ("yaw_deg_s" if rate else "yaw"): Float("yaw"),
        ("pitch_deg_s" if rate else "pitch"): Float("pitch"),
        ("roll_deg_s" if rate else "roll"): Float("roll"),
    }
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        if not eq or key not in fields:
            raise InputError(f"{where}: unknown item {item!r} (keys: {', '.join(fields)})")
        keys[key.removesuffix("_deg_s")] = fields[key].parse(value, where=where)
    if kind == "knock" and "frame" not in keys:
        raise InputError(f"{where}: a knock needs frame=N")
    if kind == "jaw" and "mm" not in keys:
        raise InputError(f"{where}: a jaw fault needs mm=MM")
    return Knock(
        kind,
        start=int(keys.get("frame", 0)),
        side=side if kind != "jaw" else None,
        yaw=float(keys.get("yaw", 0.0)),
        pitch=float(keys.get("pitch", 0.0)),
        roll=float(keys.get("roll", 0.0)),
        jaw_mm=float(keys.get("mm", 0.0)),
        ramp_frames=int(keys.get("frames", 5)),
    )


def is_knock_item(text: str) -> bool:
    """Whether a fault-list item is one of this module's kinds."""
    return text.strip().split(":", 1)[0].strip().lower() in KNOCK_KINDS


def knock_angles_deg(faults: Iterable[Any], *, index: int, fps: float) -> NDArray[np.float64]:
    """(3,) total (pitch, yaw, roll) of the right camera at frame ``index`` (degrees),
    summed over the knock/creep faults in ``faults`` (others are ignored)."""
    w = np.zeros(3)
    for f in faults:
        if isinstance(f, Knock):
            w = w + f.angles_deg(index, fps)
    return w


def jaw_offset_mm(faults: Iterable[Any], *, index: int) -> float:
    """Total downward offset (mm) of the scene's goal at frame ``index`` (jaw faults)."""
    return float(sum(f.jaw_offset_mm(index) for f in faults if isinstance(f, Knock)))


def rotate_right_camera(rig: StereoRig, w_rad: Iterable[float]) -> StereoRig:
    """The rig after the right camera turns by rotation vector ``w_rad`` (3,) (pitch,
    yaw, roll in rad, right camera frame) about its centre: ``R' = dR R``,
    ``T' = dR T``. The rectification and the σ of the calibration are dropped (they
    belong to the old geometry)."""
    dR = cv2.Rodrigues(np.asarray(list(w_rad), np.float64).reshape(3, 1))[0]
    return rig.replace(R=dR @ rig.R, T=dR @ rig.T, rectification=None, sigma={})


def knocked_rig(rig: StereoRig, faults: Iterable[Any], *, index: int, fps: float) -> StereoRig:
    """The true rig at frame ``index``: ``rig`` after the knock/creep faults so far
    (``rig`` itself when there are none)."""
    w = knock_angles_deg(faults, index=index, fps=fps)
    if not np.any(w):
        return rig
    return rotate_right_camera(rig, np.radians(w))
