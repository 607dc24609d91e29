"""``stereodist teach mouth``'s second step: the lips record (docs/mouth.md).

After the held target is recorded and the taught point computed (cli/teach.py), the
wearer takes the target away, the head unmoved, and the lips are in view for
``--lips-seconds``: face-mouth (:mod:`stereodist.targets.face_mouth`) reads the lips
point on every pair where the held target is no longer seen and its own reading is
trusted; :func:`stereodist.targets.lips_record.record_lips` turns the readings into
the offset from the taught point that ``check=face`` then checks in 3D. The step
never refuses the taught point: without the face models, without such pairs (a
video that ends with the disc) or with readings that do not hold together, the file
is written without the record (``check=face`` then checks along the lips' normal
only) and one line says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from stereodist.targets.lips_record import LipsRecord

# how long the wearer has to take the held target away before the lips are read (s,
# the source's clock)
LIPS_WAIT_S = 5.0
# the held target is still at the lips while it is measured (seen in both views) this
# near the taught point (mm); a red blob seen in one view only is not it (the drinking
# scene's face has one in the left view)
HELD_NEAR_MM = 10.0


def face_models_missing() -> str | None:
    """Why face-mouth cannot run here (the models not installed), or None."""
    from stereodist.models import MODELS, check_file, models_dir

    for m in MODELS.values():
        bad = check_file(models_dir() / m.name, m)
        if bad is not None:
            return f"the face models are not installed ({bad}): run 'stereodist models install'"
    return None


def _held_target_at_lips(
    targets: Sequence[Any], left: Any, right: Any, stereo: Any, taught_xyz_mm: Any
) -> bool:
    import numpy as np

    from stereodist.targets.teach import measure_pair

    pos = measure_pair(targets, left, right, stereo)
    if pos.xyz_mm is None:
        return "teaching needs one" in pos.why  # several seen: not sure it is gone
    return bool(np.linalg.norm(pos.xyz_mm - taught_xyz_mm) <= HELD_NEAR_MM)


def record_lips_from_source(
    source: Any,
    targets: Sequence[Any],
    stereo: Any,
    taught_xyz_mm: NDArray[Any],
    *,
    seconds: float,
    wait_s: float = LIPS_WAIT_S,
) -> tuple[LipsRecord | None, str]:
    """Read the source on until ``seconds`` of pairs (source clock) with the lips in view
    and the held target gone were read, ``wait_s + seconds`` passed, or it ended.

    RETURNED VALUE
        ``(record, "")`` or ``(None, why there is none)``.
    """
    import numpy as np

    from stereodist.errors import EndOfStreamError
    from stereodist.sources.base import SideLostError
    from stereodist.targets.lips_record import MIN_LIPS_PAIRS, record_lips
    from stereodist.targets.teach import TeachRefused

    missing = face_models_missing()
    if missing:
        return None, missing
    from stereodist.targets.face_mouth import FaceMouthTarget

    face = FaceMouthTarget()
    lips: list[NDArray[Any]] = []
    whys: dict[str, int] = {}
    t0 = t_first = None
    while True:
        try:
            pair = source.read()
        except (EndOfStreamError, SideLostError):
            break
        t = pair.t_s
        t0 = t if t0 is None else t0
        if t - t0 > wait_s + seconds:
            break
        if _held_target_at_lips(targets, pair.left, pair.right, stereo, taught_xyz_mm):
            whys["the held target still in view"] = whys.get("the held target still in view", 0) + 1
            continue
        o = face.locate(pair.left, pair.right, stereo)[0]
        if o.xyz_mm is None or o.flags:
            why = o.flags[0][1] if o.flags else (o.note or "no face")
            whys[why] = whys.get(why, 0) + 1
            continue
        lips.append(np.asarray(o.xyz_mm, np.float64))
        t_first = t if t_first is None else t_first
        if t - t_first >= seconds:
            break
    if len(lips) < MIN_LIPS_PAIRS:
        worst = max(whys, key=lambda w: whys[w]) if whys else "the source ended"
        return None, (
            f"{len(lips)} trusted face-mouth reading(s) of the lips without the held target,"
            f" need {MIN_LIPS_PAIRS} ({worst})"
        )
    try:
        return record_lips(np.array(lips), taught_xyz_mm), ""
    except TeachRefused as exc:
        return None, str(exc)
