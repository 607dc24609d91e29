"""Parsing of --targets: every kind joins the registry by itself; old spellings keep working."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.targets.base import Observation, build_targets, kinds, split_specs
from stereodist.targets.markers import MarkerTarget
from stereodist.targets.point import PointTarget
from stereodist.targets.red_circles import RedCirclePair
from stereodist.targets.registry import PointObservation, parse_targets


def test_builtin_kinds_are_registered_by_their_modules():
    reg = kinds()
    assert {"red-circles", "marker", "point"} <= set(reg)
    assert reg["red-circles"].points == 2 and reg["marker"].points == 1


def test_every_existing_spelling_builds_the_same_targets():
    (rc,) = build_targets("red-circles")
    assert isinstance(rc, RedCirclePair) and rc.names == ("red-circle-1", "red-circle-2")
    (alias,) = build_targets("red-circle")  # the old alias
    assert isinstance(alias, RedCirclePair)
    m, p = build_targets("marker:7,point:320,200")
    assert isinstance(m, MarkerTarget) and m.marker_id == 7 and m.offset_mm is None
    assert isinstance(p, PointTarget) and p.names == ("point:320,200",)
    assert np.array_equal(p.start, [320.0, 200.0])
    a, b = build_targets("marker:3@0,-30,0,marker:4")
    assert a.names == ("marker:3@0,-30,0",) and np.array_equal(a.offset_mm, [0.0, -30.0, 0.0])
    assert b.names == ("marker:4",) and b.offset_mm is None
    a, b = build_targets("marker:7@0,-35.5,2,point:320.5,240")
    assert np.array_equal(a.offset_mm, [0.0, -35.5, 2.0]) and b.names == ("point:320.5,240",)


def test_split_is_by_registered_kind_not_by_number_shape():
    items = split_specs("marker:3@0, -30, 0, point:1e2,5")
    assert [(s.kind, s.arg) for s in items] == [("marker", "3@0,-30,0"), ("point", "1e2,5")]


def test_options_reach_the_kinds_that_take_them():
    (m, _p) = build_targets("marker:7,point:1,2", dictionary="DICT_5X5_50", image_size=(640, 480))
    with pytest.raises(InputError, match="unknown ArUco dictionary"):
        build_targets("marker:7,point:1,2", dictionary="DICT_NOPE")
    assert m.marker_id == 7


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("marker:7", "exactly two"),
        ("red-circles,marker:3", "exactly two"),
        ("marker:7,marker:7", "the same"),
        ("marker:x,point:1,2", "cannot parse 'marker:x'"),
        ("marker:7,point:1", "cannot parse 'point:1'"),
        ("red-circles:3", "takes no argument"),
        ("cup,point:1,2", "unknown target 'cup'"),
    ],
)
def test_bad_specs_name_the_problem(spec, match):
    with pytest.raises(InputError, match=match):
        build_targets(spec)


def test_compatibility_shim():
    assert PointObservation is Observation
    assert [s.text for s in parse_targets("marker:3@0,-30,0,marker:4")] == [
        "marker:3@0,-30,0",
        "marker:4",
    ]
    with pytest.raises(InputError, match="exactly two"):
        parse_targets("red-circles,point:1,2")


def test_targets_does_not_import_live():
    import subprocess
    import sys

    code = (
        "import sys, stereodist.targets; "
        "sys.exit(any(m.startswith('stereodist.live') for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
