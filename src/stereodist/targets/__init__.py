"""Measurement targets: one module per kind, each joining the registry of
:mod:`stereodist.targets.base` by itself when imported (``@register``).

Kinds (``--targets``, comma separated, exactly two primitives):
    ``red-circles``            the two red discs (:mod:`~stereodist.targets.red_circles`)
    ``marker:ID[@DX,DY,DZ]``   an ArUco marker's centre or offset point
                               (:mod:`~stereodist.targets.markers`)
    ``point:X,Y``              a tracked scene point (:mod:`~stereodist.targets.point`)
    ``cup-rim[:R]``            a cup's rim without a marker, R its radius in mm if
                               known (:mod:`~stereodist.targets.cup_rim`)
    ``fixed:X,Y,Z`` / ``fixed:FILE.json[,check=face]``
                               a taught fixed point, image free
                               (:mod:`~stereodist.targets.fixed`, docs/mouth.md)
    ``face-mouth``             the mouth centre from face landmarks
                               (:mod:`~stereodist.targets.face_mouth`, docs/mouth.md)

A new kind is one new module and one import line below. The pure image and conic
functions the kinds share are :mod:`stereodist.targets.circles` (red disc detection)
and :mod:`stereodist.geometry.conic`.
"""

from stereodist.targets import (  # noqa: F401  (register kinds)
    cup_rim,
    face_mouth,
    fixed,
    markers,
    point,
    red_circles,
)
