"""Parsing of --targets."""

from __future__ import annotations

import pytest

from stereodist.errors import InputError
from stereodist.targets.registry import build_targets, parse_targets


def test_parse_kinds():
    a, b = parse_targets("marker:7@0,-35.5,2,point:320.5,240")
    assert (a.kind, a.marker_id, a.offset_mm) == ("marker", 7, (0.0, -35.5, 2.0))
    assert (b.kind, b.pixel, b.name) == ("point", (320.5, 240.0), "point:320.5,240")
    assert [s.name for s in parse_targets("red-circles")] == ["red-circle-1", "red-circle-2"]


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("marker:7", "exactly two"),
        ("red-circles,marker:3", "exactly two"),
        ("marker:7,marker:7", "the same"),
        ("marker:x,point:1,2", "cannot parse"),
        ("cup,point:1,2", "cannot parse"),
    ],
)
def test_bad_specs_name_the_problem(spec, match):
    with pytest.raises(InputError, match=match):
        parse_targets(spec)


def test_red_circles_build_one_shared_target():
    ts = build_targets(parse_targets("red-circles"))
    assert len(ts) == 1 and ts[0].names == ("red-circle-1", "red-circle-2")
