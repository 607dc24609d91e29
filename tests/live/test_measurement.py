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


def _ref_extra_entry(extra, depth=0):
    """extra_entry's rules as written before its fast paths (Python's round)."""
    out = {}
    for k, v in (extra or {}).items():
        if type(v) is np.ndarray and v.ndim != 1:
            continue
        if isinstance(v, str | bool | np.bool_):
            out[str(k)] = v if isinstance(v, str) else bool(v)
        elif isinstance(v, int | float | np.integer | np.floating):
            f = float(v)
            if math.isfinite(f):
                out[str(k)] = int(v) if isinstance(v, int | np.integer) else round(f, 4)
        elif isinstance(v, dict):
            if depth < 3:
                sub = _ref_extra_entry(v, depth + 1)
                if sub:
                    out[str(k)] = sub
        elif isinstance(v, list | tuple | np.ndarray):
            if len(v) > 8:
                continue
            if all(isinstance(x, str) for x in v) and len(v):
                out[str(k)] = [str(x) for x in v]
                continue
            a = np.asarray(v)
            if a.ndim == 1 and a.dtype.kind in "iuf":
                vals = a.astype(np.float64).tolist()
                if all(math.isfinite(x) for x in vals):
                    out[str(k)] = [round(x, 4) for x in vals]
    return out


def test_extra_entry_is_its_rules_bit_for_bit():
    """The ``extra`` of a target entry with its fast paths for plain floats, strings
    and ints: the same JSON-safe dict (values, their types, the sign of zero, the key
    order) as the general rules, on random extras of every kind of value."""
    from stereodist.live.measurement import extra_entry

    rng = np.random.default_rng(5)
    kinds = [
        lambda: float(rng.normal() * 10.0 ** rng.integers(-6, 5)),
        lambda: float(rng.choice([np.nan, np.inf, -0.0, 0.0, -0.00004, 0.00125])),
        lambda: int(rng.integers(-1000, 1000)),
        lambda: bool(rng.random() < 0.5),
        lambda: "track",
        lambda: None,
        lambda: np.float64(rng.normal()),
        lambda: np.float32(rng.normal()),
        lambda: np.int64(rng.integers(0, 99)),
        lambda: np.bool_(True),
        lambda: rng.normal(size=int(rng.integers(1, 10))),
        lambda: np.zeros((3, 2)),
        lambda: [0.1234567, 2],
        lambda: ("a", "b"),
        lambda: {"d": float(rng.normal()), "n": None, "s": "x"},
        lambda: 10**400,
    ]
    for _ in range(400):
        ex = {f"k{i}": kinds[int(rng.integers(len(kinds)))]() for i in range(12)}
        try:
            ref = _ref_extra_entry(ex)
        except OverflowError:  # (an int too large for a float: both raise)
            with np.testing.assert_raises(OverflowError):
                extra_entry(ex)
            continue
        new = extra_entry(ex)
        assert list(new) == list(ref)
        for k in ref:
            a, b = new[k], ref[k]
            assert type(a) is type(b), k
            if isinstance(b, float):
                assert _same(a, b), (k, a, b)
            else:
                assert a == b, k
