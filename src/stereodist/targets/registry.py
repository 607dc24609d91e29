"""Compatibility names for the target registry (the contract is :mod:`stereodist.targets.base`).

``PointObservation`` is :class:`~stereodist.targets.base.Observation`, ``LiveTarget`` is
:class:`~stereodist.targets.base.Target`; :func:`parse_targets` checks a ``--targets``
string without building the targets' detectors.

SYNOPSIS
    >>> [s.text for s in parse_targets("marker:3@0,-30,0,marker:4")]
    ['marker:3@0,-30,0', 'marker:4']
"""

from __future__ import annotations

from stereodist.errors import InputError
from stereodist.targets.base import (
    Observation,
    Target,
    TargetSpec,
    build_targets,
    kinds,
    split_specs,
)

PointObservation = Observation
LiveTarget = Target

__all__ = [
    "LiveTarget",
    "Observation",
    "PointObservation",
    "Target",
    "TargetSpec",
    "build_targets",
    "parse_targets",
    "split_specs",
]


def parse_targets(spec: str) -> list[TargetSpec]:
    """Split ``spec`` (:func:`~stereodist.targets.base.split_specs`) and check that it
    names exactly two primitives (each kind's ``points``); raises InputError otherwise.
    Each kind checks its own argument when built (:func:`build_targets`)."""
    items = split_specs(spec)
    reg = kinds()
    n = sum(reg[s.kind].points for s in items)
    if n != 2:
        raise InputError(
            f"--targets {spec!r}: names {n} primitive(s); a distance needs exactly two"
        )
    texts = [s.text for s in items]
    if len(set(texts)) != len(texts):
        raise InputError(f"--targets {spec!r}: the two targets are the same ({texts[0]})")
    return items
