"""What the rim tests check on an approach's rows: ``bench.rim_matrix.approach_rows``
gives per pair ``(message, the rim's primitive, the frame's truth)``.

Issue 17's bound on a VALID reading: within 0.5 mm and 4σ of the true distance; the
matrix's "right circle": its centre within 1 mm of the true rim's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

OFF_MM, OFF_SIGMA = 0.5, 4.0  # issue 17's bound on a VALID reading
CENTRE_MM = 1.0  # the matrix's "right circle": centre within 1 mm

Row = tuple[dict[str, Any], dict[str, Any], dict[str, Any]]


def states(rows: Sequence[Row]) -> str:
    """The rows' states, a letter a pair ("VVDI..."): the message of a failed count."""
    return "".join(m["state"][0] for m, _, _ in rows)


def valid_right(rows: Sequence[Row], *, centre: bool = True) -> int:
    """Assert every VALID reading of ``rows`` within OFF_MM and OFF_SIGMA x its σ of the
    true distance (and, with ``centre``, its circle's centre within CENTRE_MM of the
    true rim's); return how many were VALID."""
    valid = 0
    for m, prim, fr in rows:
        if m["state"] != "VALID":
            continue
        valid += 1
        err = abs(m["distance_mm"] - fr["distance_mm"])
        assert err <= OFF_MM and err <= OFF_SIGMA * m["sigma_mm"], (fr["index"], err)
        if centre:
            dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], fr["rim"]["centre_mm"])))
            assert dc <= CENTRE_MM, (fr["index"], dc)
    return valid


def rim_extra(m: dict[str, Any]) -> dict[str, Any]:
    """The cup rim's ``extra`` in a message ({} without a cup-rim target)."""
    for t in m.get("targets", []):
        if t.get("kind") == "cup-rim":
            return t.get("extra") or {}
    return {}
