"""The message's number rounding: ``fast_round`` must be Python's ``round`` bit for bit."""

from __future__ import annotations

import math

import numpy as np

from stereodist.live.measurement import fast_round


def _same(a: float, b: float) -> bool:
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)


def test_fast_round_is_round_on_random_values_and_ties():
    """The reference is Python's exact ``round(x, nd)``: every result must be the same
    double, sign of zero included (``-0.0`` is a different JSON text). Values: wide
    random magnitudes (1e-7 to 1e6), exact decimal ties ``(k + 0.5) / 10^nd`` and their
    neighbouring doubles (where one rounding error of ``x * 10^nd`` could cross the
    tie), plain decimals, zeros and huge values (the fallbacks)."""
    rng = np.random.default_rng(3)
    for nd in (0, 1, 2, 3, 4, 5, 6):
        k = rng.integers(-(10**7), 10**7, 8000)
        ties = (k + 0.5) / 10.0**nd
        xs = np.concatenate(
            [
                rng.normal(0.0, 1.0, 8000) * 10.0 ** rng.integers(-7, 7, 8000),
                ties,
                np.nextafter(ties, np.inf),
                np.nextafter(ties, -np.inf),
                k / 10.0**nd,
                [0.0, -0.0, 1e-300, -1e-300, 1e17, -3.3e20, 4e15 / 10.0**nd],
            ]
        )
        bad = [x for x in xs.tolist() if not _same(fast_round(x, nd), round(x, nd))]
        assert not bad, (nd, bad[:5])


def test_target_entry_rounds_a_points_position_once():
    """A point target's ``xyz_mm`` and its primitive's position are the same numbers:
    rounded once, the entry equals the one with the primitive rounded on its own
    (``primitive_entry``), and the two lists are separate objects (a reader that
    edits one does not edit the other). Non-finite positions give null for both."""
    from stereodist.geometry.primitives import Point3D
    from stereodist.live.measurement import primitive_entry, target_entry

    rng = np.random.default_rng(1)
    for k in range(50):
        x = rng.normal(0, 100, 3)
        if k == 0:
            x[1] = np.nan
        p = Point3D(x, np.diag(rng.uniform(0, 0.01, 3)))
        e = target_entry("a", kind="point", xyz_mm=p.xyz, primitive=p)
        assert e["primitive"] == primitive_entry(p)
        if k == 0:
            assert e["xyz_mm"] is None and e["primitive"] is None
        else:
            assert e["xyz_mm"] == [round(v, 4) for v in x.tolist()]
            assert e["primitive"]["xyz_mm"] == e["xyz_mm"]
            assert e["primitive"]["xyz_mm"] is not e["xyz_mm"]
