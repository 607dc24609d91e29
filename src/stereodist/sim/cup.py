"""A ray-cast cup (open cylinder with wall thickness, rim, liquid, handle) and its rim truth.

The cup's frame (mm): origin at the centre of the base's underside, ``+z`` along the
axis out of the opening, ``+x`` toward the handle, ``y = z × x``. Surfaces (the
``part`` numbers of ``stereodist.sim.shapes``):

=====  ==============  ==========================================================
part   name            surface
=====  ==============  ==========================================================
0      outer wall      ``r = radius_mm``, ``0 <= z <= height_mm``
1      inner wall      ``r = radius_mm - wall_mm``, above the liquid (or the bottom)
2      rim             the top annulus ``z = height_mm``, inner to outer radius
3      liquid          the liquid surface: a plane perpendicular to ``liquid_up``
                       (the local "up": it stays level when the cup tilts) through
                       the axis point at ``bottom_mm + fill * (height_mm - bottom_mm)``
4      base            ``z = 0``, ``r <= radius_mm`` (the underside)
5      inner bottom    ``z = bottom_mm``, inside (only when empty: ``fill=None``)
6-8    handle          three boxes forming a loop on the +x side (part 6 + the
                       axis of the box face hit: its normal)
=====  ==============  ==========================================================

The **rim** that a drinker's lip touches, and that the truth reports, is the outer top
edge: the circle ``r = radius_mm`` at ``z = height_mm`` (centre ``(0, 0, height_mm)``,
unit normal ``+z``, radius ``radius_mm``) mapped into L by the pose.

SYNOPSIS
    >>> import numpy as np
    >>> from stereodist.sim import Effects, render_pair, seed_rig
    >>> from stereodist.sim.cup import Cup, cup_pose, rim_truth
    >>> rig, cup = seed_rig(), Cup()
    >>> pose = cup_pose((30.0, 60.0, 200.0), (0.0, -1.0, -0.4))   # base centre, axis (L)
    >>> scene = [(cup, pose)]
    >>> pair = render_pair(rig, scene, effects=Effects.none())
    >>> rim = rim_truth(rig, scene)
    >>> rim.radius_mm, bool(rim.visible_fraction_left > 0.9)
    (40.0, True)
    >>> np.allclose(rim.centre_L, pose[1] + 90.0 * pose[0][:, 2])
    True
"""

from __future__ import annotations

from dataclasses import KW_ONLY, asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import InputError
from stereodist.rig import StereoRig
from stereodist.sim.render import OCCLUDED, OUTSIDE, VISIBLE, point_states
from stereodist.sim.scene import Pose, check_pose
from stereodist.sim.shapes import nearest, ray_box, ray_cylinder, ray_plane_z

OUTER, INNER, RIM, LIQUID, BASE, INNER_BOTTOM, HANDLE = range(7)  # handle: 6, 7, 8
PART_NAMES = (
    "outer",
    "inner",
    "rim",
    "liquid",
    "base",
    "inner_bottom",
    "handle_x",
    "handle_y",
    "handle_z",
)
RIM_SAMPLES = 360


@dataclass(frozen=True)
class CupColours:
    """Albedo of each surface, BGR DN of a perfect exposure (0-255)."""

    outer: tuple[float, float, float] = (222.0, 226.0, 228.0)
    inner: tuple[float, float, float] = (205.0, 210.0, 212.0)
    rim: tuple[float, float, float] = (238.0, 240.0, 240.0)
    liquid: tuple[float, float, float] = (30.0, 48.0, 75.0)  # coffee
    base: tuple[float, float, float] = (180.0, 184.0, 186.0)
    handle: tuple[float, float, float] = (215.0, 220.0, 222.0)

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if len(v) != 3 or not all(0 <= float(c) <= 255 for c in v):
                raise InputError(f"CupColours.{k}: expected 3 values in 0-255, got {v}")

    @classmethod
    def ceramic(cls) -> CupColours:
        """A white ceramic cup with coffee (the default): bright against a dark scene."""
        return cls()

    @classmethod
    def low_contrast(cls) -> CupColours:
        """A grey-beige cup, close to the simulator's background (90 DN) and to skin
        tones; weak milky tea inside."""
        return cls(
            outer=(118.0, 124.0, 130.0),
            inner=(110.0, 116.0, 122.0),
            rim=(126.0, 131.0, 136.0),
            liquid=(120.0, 140.0, 160.0),
            base=(105.0, 110.0, 115.0),
            handle=(115.0, 121.0, 127.0),
        )


@dataclass(frozen=True, eq=False)
class Cup:
    """An open cylindrical cup (module docstring for its frame and surfaces).

    ARGUMENTS (keyword-only)
        radius_mm: outer radius of the rim (the lip contact circle), mm.
        height_mm: from the underside of the base to the rim.
        wall_mm: wall thickness (the rim annulus' width).
        bottom_mm: base thickness (the inner bottom's height).
        fill: liquid level as a fraction of the inner height on the axis, or None (empty).
        liquid_up: (3,) the "up" direction in the cup frame (the liquid surface's
            normal); default ``+z``. A drinking sequence passes ``R_L_cup.T @ up_L``.
        handle: draw a handle on the +x side.
        colours: CupColours.
        name: key of the truth.
    """

    _: KW_ONLY
    radius_mm: float = 40.0
    height_mm: float = 90.0
    wall_mm: float = 3.5
    bottom_mm: float = 6.0
    fill: float | None = 0.6
    liquid_up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    handle: bool = True
    colours: CupColours = field(default_factory=CupColours)
    name: str = "cup"

    channels = 3

    def __post_init__(self) -> None:
        if not (self.radius_mm > 0 and self.height_mm > 0):
            raise InputError(
                f"Cup: radius_mm and height_mm must be > 0 ({self.radius_mm}, {self.height_mm})"
            )
        if not 0 < self.wall_mm < self.radius_mm:
            raise InputError(f"Cup: need 0 < wall_mm < radius_mm, got {self.wall_mm}")
        if not 0 <= self.bottom_mm < self.height_mm:
            raise InputError(f"Cup: need 0 <= bottom_mm < height_mm, got {self.bottom_mm}")
        if self.fill is not None and not 0 <= self.fill <= 1:
            raise InputError(f"Cup: fill must be None or in [0, 1], got {self.fill}")
        up = np.asarray(self.liquid_up, np.float64).reshape(3)
        if not np.linalg.norm(up) > 0:
            raise InputError("Cup: liquid_up has zero length")
        object.__setattr__(self, "_up", up / np.linalg.norm(up))
        r, h = self.radius_mm, self.height_mm
        L, b, t = 0.3 * r + 10.0, 7.0, 9.0  # handle reach, bar width, thickness
        z0, z1 = 0.25 * h, 0.8 * h
        x0 = r - 0.5 * self.wall_mm
        boxes = [
            ((x0, -t / 2, z1 - b), (r + L, t / 2, z1)),  # top bar
            ((x0, -t / 2, z0), (r + L, t / 2, z0 + b)),  # bottom bar
            ((r + L - b, -t / 2, z0), (r + L, t / 2, z1)),  # outer bar
        ]
        object.__setattr__(self, "_boxes", [(np.array(a), np.array(c)) for a, c in boxes])

    @property
    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lo (3,), hi (3,))`` enclosing the cup and its handle (cup frame)."""
        r = self.radius_mm
        reach = r + (0.3 * r + 10.0 if self.handle else 0.0)
        return np.array([-r, -r, 0.0]) - 1e-6, np.array([reach, r, self.height_mm]) + 1e-6

    @property
    def bounding_sphere(self) -> tuple[NDArray[np.float64], float]:
        """``(centre (3,), radius)`` enclosing the cup and its handle (cup frame)."""
        reach = self.radius_mm + (0.3 * self.radius_mm + 10.0 if self.handle else 0.0)
        h = self.height_mm / 2
        return np.array([0.0, 0.0, h]), float(np.hypot(reach, h)) + 1e-6

    @property
    def inner_radius_mm(self) -> float:
        return self.radius_mm - self.wall_mm

    @property
    def liquid_point(self) -> NDArray[np.float64]:
        """(3,) the liquid surface's point on the axis (cup frame, mm)."""
        f = 0.0 if self.fill is None else self.fill
        return np.array([0.0, 0.0, self.bottom_mm + f * (self.height_mm - self.bottom_mm)])

    def intersect(
        self, origin: NDArray[np.float64], dirs: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Nearest hit of rays ``origin + s dirs`` (cup frame): (s (N,) inf = miss, part (N,))."""
        o = np.asarray(origin, np.float64)
        d = np.asarray(dirs, np.float64)
        n = len(d)
        best = np.full(n, np.inf)
        part = np.full(n, -1, np.int64)
        # the body: rays whose span inside the outer cylinder overlaps 0 <= z <= h
        s0, s1 = ray_cylinder(o, d, np.zeros(3), self.radius_mm)
        z0, z1 = o[2] + s0 * d[:, 2], o[2] + s1 * d[:, 2]
        h = self.height_mm
        body = ~((z0 < 0) & (z1 < 0)) & ~((z0 > h) & (z1 > h)) & (s1 > 0)  # NaN: False
        ids = np.nonzero(body)[0]
        if len(ids):
            best[ids], part[ids] = self._intersect_body(o, d[ids], s0[ids])
        if self.handle:
            lo = np.min([b[0] for b in self._boxes], axis=0)  # type: ignore[attr-defined]
            hi = np.max([b[1] for b in self._boxes], axis=0)  # type: ignore[attr-defined]
            s_bb, _ = ray_box(o, d, lo, hi)
            ids = np.nonzero(np.isfinite(s_bb))[0]
            if len(ids):
                s_h, p_h = best[ids], part[ids]
                for lo_, hi_ in self._boxes:  # type: ignore[attr-defined]
                    s_b, axis = ray_box(o, d[ids], lo_, hi_)
                    closer = s_b < s_h  # NaN: False
                    s_h = np.where(closer, s_b, s_h)
                    p_h = np.where(closer, HANDLE + axis, p_h)
                best[ids], part[ids] = s_h, p_h
        return best, part

    def _intersect_body(self, o: NDArray, d: NDArray, s_outer: NDArray) -> tuple[NDArray, NDArray]:
        """Nearest hit among the cylinder's own surfaces (no handle); ``s_outer``: the
        rays' entry into the outer cylinder."""
        n = len(d)
        r, ri, h, zb = self.radius_mm, self.inner_radius_mm, self.height_mm, self.bottom_mm
        zero = np.zeros(3)

        def z_at(s: NDArray) -> NDArray:
            return o[2] + s * d[:, 2]

        def r2_at(s: NDArray) -> NDArray:
            x = o[0] + s * d[:, 0]
            y = o[1] + s * d[:, 1]
            return x * x + y * y

        cands: list[tuple[NDArray, int]] = []
        z = z_at(s_outer)
        cands.append((np.where((z >= 0) & (z <= h), s_outer, np.nan), OUTER))
        _, s_in_out = ray_cylinder(o, d, zero, ri)
        z = z_at(s_in_out)
        ok = (z >= zb) & (z <= h)
        if self.fill is not None:
            up, p0 = self._up, self.liquid_point  # type: ignore[attr-defined]
            ok &= (o - p0) @ up + s_in_out * (d @ up) > 0  # above the liquid
        cands.append((np.where(ok, s_in_out, np.nan), INNER))
        s = ray_plane_z(o, d, h)
        rr = r2_at(s)
        cands.append((np.where((rr >= ri * ri) & (rr <= r * r), s, np.nan), RIM))
        s = ray_plane_z(o, d, 0.0)
        cands.append((np.where(r2_at(s) <= r * r, s, np.nan), BASE))
        if self.fill is None:
            s = ray_plane_z(o, d, zb)
            cands.append((np.where(r2_at(s) <= ri * ri, s, np.nan), INNER_BOTTOM))
        else:
            up, p0 = self._up, self.liquid_point  # type: ignore[attr-defined]
            with np.errstate(invalid="ignore", divide="ignore"):
                s = ((p0 - o) @ up) / (d @ up)
            z = z_at(s)
            ok = (r2_at(s) <= ri * ri) & (z >= zb) & (z <= h)
            cands.append((np.where(ok, s, np.nan), LIQUID))
        return nearest(cands, n)

    def shade(
        self, points: NDArray[np.float64], part: NDArray[np.int64]
    ) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        """Albedo (M, 3) BGR and unit normals (M, 3) at hit points (cup frame)."""
        p = np.asarray(points, np.float64)
        part = np.asarray(part)
        c = self.colours
        table = np.array(
            [c.outer, c.inner, c.rim, c.liquid, c.base, c.inner, c.handle, c.handle, c.handle],
            np.float32,
        )
        albedo = table[np.clip(part, 0, len(table) - 1)]
        rho = np.hypot(p[:, 0], p[:, 1])
        radial = np.zeros_like(p)
        with np.errstate(invalid="ignore", divide="ignore"):
            radial[:, 0] = p[:, 0] / rho
            radial[:, 1] = p[:, 1] / rho
        radial = np.nan_to_num(radial)
        normal = np.tile(np.array([0.0, 0.0, 1.0]), (len(p), 1))
        wall = (part == OUTER) | (part == INNER)
        normal[wall] = radial[wall]
        normal[part == LIQUID] = self._up  # type: ignore[attr-defined]
        hnd = part >= HANDLE
        if hnd.any():
            normal[hnd] = np.eye(3)[part[hnd] - HANDLE]  # the box face's axis
        return albedo, normal

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The rim centre (id 0) and the base centre (id 1), cup frame."""
        return np.array([[0.0, 0.0, self.height_mm], [0.0, 0.0, 0.0]]), np.array([0, 1])

    def rim_points(self, n: int = RIM_SAMPLES) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``n`` points of the outer top edge (cup frame, (n, 3)) and their angles (n,) from +x."""
        a = 2 * np.pi * np.arange(n) / n
        pts = np.stack(
            [self.radius_mm * np.cos(a), self.radius_mm * np.sin(a), np.full(n, self.height_mm)],
            axis=1,
        )
        return pts, a

    def rim_circle(self, pose: Pose) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """The rim (outer top edge) in L: (centre (3,), unit normal (3,), radius mm)."""
        R, t = check_pose(pose, "cup pose")
        return R[:, 2] * self.height_mm + t, R[:, 2].copy(), float(self.radius_mm)


def cup_pose(
    base_centre_L: ArrayLike, axis_L: ArrayLike, *, handle_dir_L: ArrayLike | None = None
) -> Pose:
    """The Pose of a cup standing on ``base_centre_L`` with its axis along ``axis_L``.

    ARGUMENTS
        base_centre_L: (3,) mm, the base's underside centre in L.
        axis_L: (3,) direction from the base to the opening (normalised here).
        handle_dir_L: (3,) roughly where the handle points (projected perpendicular to
            the axis); default: L's +x (or +z if the axis is along x).

    RETURNED VALUE
        ``(R_L_cup (3, 3), t_L_cup (3,))``: columns of R are the cup's x (handle), y, z
        (axis) in L.
    """
    z = np.asarray(axis_L, np.float64).reshape(3)
    nz = np.linalg.norm(z)
    if not nz > 0:
        raise InputError("cup_pose: axis_L has zero length")
    z = z / nz
    if handle_dir_L is None:
        x = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    else:
        x = np.asarray(handle_dir_L, np.float64).reshape(3)
    x = x - (x @ z) * z
    if not np.linalg.norm(x) > 1e-9:
        raise InputError("cup_pose: handle_dir_L is parallel to the axis")
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1), np.asarray(base_centre_L, np.float64).reshape(3).copy()


STATE_NAMES = {VISIBLE: "visible", OCCLUDED: "occluded", OUTSIDE: "outside"}


@dataclass(frozen=True)
class RimTruth:
    """Exact truth of a cup's rim (outer top edge) in one stereo render.

    centre_L (3,), normal_L (3,) unit (out of the opening), radius_mm: the circle in L.
    angles (n,): sample angles (rad, from the cup's +x, the handle side);
    points_L (n, 3): the samples in L; px_left, px_right (n, 2): their exact distorted
    pixels (NaN behind a camera); state_left, state_right (n,) int8: VISIBLE (0),
    OCCLUDED (1) or OUTSIDE (2, outside the image or behind the camera).
    """

    centre_L: NDArray[np.float64]
    normal_L: NDArray[np.float64]
    radius_mm: float
    angles: NDArray[np.float64]
    points_L: NDArray[np.float64]
    px_left: NDArray[np.float64]
    px_right: NDArray[np.float64]
    state_left: NDArray[np.int8]
    state_right: NDArray[np.int8]

    @property
    def visible_fraction_left(self) -> float:
        return float(np.mean(self.state_left == VISIBLE))

    @property
    def visible_fraction_right(self) -> float:
        return float(np.mean(self.state_right == VISIBLE))

    def fractions(self, side: str) -> dict[str, float]:
        """``{"visible", "occluded", "outside"}`` shares of the samples in one view."""
        st = self.state_left if side == "left" else self.state_right
        return {name: float(np.mean(st == k)) for k, name in STATE_NAMES.items()}

    def to_dict(self, *, samples: bool = False) -> dict[str, Any]:
        """JSON-ready: ``centre_mm``, ``normal``, ``radius_mm``, ``left``/``right``
        fractions (visible/occluded/outside); with ``samples``, also the per-sample
        ``angles_rad``, ``points_L_mm``, ``px_left``/``px_right`` and ``state_left``/
        ``state_right`` (0 visible, 1 occluded, 2 outside)."""
        d: dict[str, Any] = {
            "centre_mm": [float(v) for v in self.centre_L],
            "normal": [float(v) for v in self.normal_L],
            "radius_mm": float(self.radius_mm),
            "n_samples": len(self.angles),
            "left": self.fractions("left"),
            "right": self.fractions("right"),
        }
        if samples:

            def rows(a: NDArray) -> list:
                return [[None if not np.isfinite(v) else float(v) for v in r] for r in a]

            d["angles_rad"] = self.angles.tolist()
            d["points_L_mm"] = rows(self.points_L)
            d["px_left"] = rows(self.px_left)
            d["px_right"] = rows(self.px_right)
            d["state_left"] = self.state_left.tolist()
            d["state_right"] = self.state_right.tolist()
        return d


def find_object(scene, name: str) -> tuple[Any, Pose]:
    """The ``(object, Pose)`` of the scene item named ``name`` (InputError if absent)."""
    for obj, pose in scene:
        if getattr(obj, "name", None) == name:
            return obj, pose
    raise InputError(f"scene has no object named {name!r}")


def rim_truth(rig: StereoRig, scene, cup_name: str = "cup", *, n: int = RIM_SAMPLES) -> RimTruth:
    """The exact rim circle of cup ``cup_name`` and where its samples are seen.

    ARGUMENTS
        rig: the true rig; scene: the rendered scene (any objects may occlude the rim,
            the cup itself included); cup_name: the Cup's name; n: rim samples.

    RETURNED VALUE
        RimTruth (class docstring).
    """
    from stereodist.geometry.projection import project

    cup, pose = find_object(scene, cup_name)
    if not isinstance(cup, Cup):
        raise InputError(f"{cup_name!r} is a {type(cup).__name__}, not a Cup")
    R, t = check_pose(pose, "cup pose")
    centre, normal, radius = cup.rim_circle((R, t))
    local, angles = cup.rim_points(n)
    X = local @ R.T + t
    sl, sr = point_states(rig, scene, X)
    XR = X @ rig.R.T + rig.T
    out = [X, project(X, rig.left.K, rig.left.dist), project(XR, rig.right.K, rig.right.dist)]
    for a in (*out, sl, sr, centre, normal, angles):
        a.setflags(write=False)
    return RimTruth(
        centre_L=centre,
        normal_L=normal,
        radius_mm=radius,
        angles=angles,
        points_L=out[0],
        px_left=out[1],
        px_right=out[2],
        state_left=sl,
        state_right=sr,
    )
