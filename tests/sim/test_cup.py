"""The ray-cast cup against analytic truth: rim edge position, rim circle, visibility."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stereodist.geometry.primitives import point_circle_distance
from stereodist.geometry.projection import project
from stereodist.sim import Effects, render_pair
from stereodist.sim.cup import OCCLUDED, VISIBLE, Cup, CupColours, cup_pose, rim_truth
from stereodist.sim.render import BACKGROUND_DN, render_image
from stereodist.sim.scene import TexturedPlane, pose_facing

WHITE = (230.0, 230.0, 230.0)


@pytest.fixture(scope="module")
def white_cup_scene():
    """A uniformly white cup (every surface one albedo, no handle) seen from above, so
    its image is a two-level silhouette: white on the 90 DN background."""
    colours = CupColours(
        outer=WHITE, inner=WHITE, rim=WHITE, liquid=WHITE, base=WHITE, handle=WHITE
    )
    cup = Cup(colours=colours, handle=False)
    # base 120 mm below the camera's optical axis, 230 mm ahead; axis up (-y) and
    # tilted 25° toward the camera: the camera looks down into the cup
    tilt = np.deg2rad(25.0)
    pose = cup_pose((15.0, 150.0, 230.0), (0.0, -np.cos(tilt), -np.sin(tilt)))
    return [(cup, pose)]


@pytest.fixture(scope="module")
def white_cup_pair(rig, white_cup_scene):
    return render_pair(rig, white_cup_scene, effects=Effects.none())


def _row_crossings(px: np.ndarray, y: float) -> list[float]:
    """x where the closed polyline px (N, 2) crosses the row y (linear interpolation)."""
    p, q = px, np.roll(px, -1, axis=0)
    k = (p[:, 1] - y) * (q[:, 1] - y) < 0
    p, q = p[k], q[k]
    return sorted((p[:, 0] + (y - p[:, 1]) / (q[:, 1] - p[:, 1]) * (q[:, 0] - p[:, 0])).tolist())


@pytest.mark.parametrize("side", ["left", "right"])
def test_rim_silhouette_lies_on_the_projected_true_rim(rig, white_cup_scene, white_cup_pair, side):
    # On the far arc of the rim (between the ellipse's top and its leftmost/rightmost
    # points) the silhouette of the cup is the rim's outer edge. Along an image row the
    # normalised intensity (I - bg) / (white - bg) is each pixel's coverage, so
    # summing it across the edge from pure background to pure white gives the edge's
    # mean x over the row's height [y - 0.5, y + 0.5] (area method). The truth: the
    # exact projection (seed lens, strong distortion) of 7200 rim points, its
    # crossings of 41 sub-rows averaged (so the edge's curvature is accounted
    # for exactly, not approximated by its value at the row centre). Tolerances: the
    # 64-sample antialiasing gets a slanted edge pixel's coverage right to ~1/90
    # (the planar test measures 2.2 DN of 205), and 2-4 pixels of a row are partly
    # covered here (edge slopes up to ~3 px per row), plus uint8 rounding (0.5 / 140
    # per pixel): max 0.05 px; the errors are zero-mean (RMS 0.02, mean 0.01 px).
    # A half-pixel convention slip would be 0.5 px, a wrong lens model several px.
    cup, pose = white_cup_scene[0]
    R, t = pose
    local, _ = cup.rim_points(7200)
    X = local @ R.T + t
    cam = rig.left if side == "left" else rig.right
    Xc = X if side == "left" else X @ rig.R.T + rig.T
    px = project(Xc, cam.K, cam.dist)
    img = (white_cup_pair.left if side == "left" else white_cup_pair.right)[:, :, 1].astype(float)
    cov = (img - BACKGROUND_DN) / (WHITE[1] - BACKGROUND_DN)
    top = px[:, 1].min()
    y_side = px[np.argmin(px[:, 0]), 1], px[np.argmax(px[:, 0]), 1]
    rows = np.arange(int(np.ceil(top)) + 8, int(min(y_side)) - 3, 3)
    assert len(rows) >= 5
    errors = []
    for y in rows:
        sub = np.array([_row_crossings(px, y + dy) for dy in np.linspace(-0.5, 0.5, 41)])
        assert sub.shape == (41, 2)
        for k, x_true in enumerate(sub.mean(axis=0)):
            # the window: 4 px of background outside, 4 px of white inside
            if k == 0:
                a, b = int(np.floor(x_true)) - 4, int(np.floor(x_true)) + 5
                x_est = b + 0.5 - cov[y, a : b + 1].sum()  # white from x_est to b + 0.5
            else:
                a, b = int(np.floor(x_true)) - 4, int(np.floor(x_true)) + 5
                x_est = a - 0.5 + cov[y, a : b + 1].sum()  # white from a - 0.5 to x_est
            assert cov[y, a] < 1e-3 or k == 1
            errors.append(x_est - x_true)
    errors = np.asarray(errors)
    assert np.abs(errors).max() < 0.05, errors
    assert np.sqrt(np.mean(errors**2)) < 0.02 and abs(errors.mean()) < 0.01, errors


def test_rim_circle_truth_is_the_outer_top_edge(rig, white_cup_scene):
    cup, pose = white_cup_scene[0]
    R, t = pose
    rim = rim_truth(rig, white_cup_scene)
    # the rim is the outer top edge: centre on the axis at the cup's height
    np.testing.assert_allclose(rim.centre_L, t + cup.height_mm * R[:, 2], atol=1e-12)
    np.testing.assert_allclose(rim.normal_L, R[:, 2], atol=1e-12)
    assert rim.radius_mm == cup.radius_mm
    d = rim.points_L - rim.centre_L
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), cup.radius_mm, atol=1e-9)
    np.testing.assert_allclose(d @ rim.normal_L, 0.0, atol=1e-9)
    # seen from above, with nothing in front: the whole rim is visible in both views
    assert rim.visible_fraction_left == 1.0 and rim.visible_fraction_right == 1.0
    # distance from a point to the rim's nearest point vs the dense samples
    p = rim.centre_L + np.array([13.0, -25.0, 31.0])
    dist, _ = point_circle_distance(p, rim.centre_L, rim.normal_L, rim.radius_mm)
    dense, _ = cup.rim_points(36000)
    brute = np.linalg.norm(dense @ R.T + t - p, axis=1).min()
    # samples 0.01° apart: the brute minimum exceeds the true one by
    # ~ R rho dphi² / (2 d) < 1e-6 mm here (R 40, rho < 45, dphi 8.7e-5, d 9.6 mm)
    assert dist <= brute + 1e-12 and brute < dist + 1e-5


def test_rim_seen_from_below_is_visible_on_the_near_arc_only(rig):
    # A camera below the rim plane sees a rim point only where the outer wall there
    # faces it: |angle from the camera's direction| < arccos(R / rho) (rho: the
    # camera's distance from the cup's axis), so the visible share is arccos(R/rho)/pi.
    # The far arc is hidden by the cup's own near wall (OCCLUDED, not outside).
    cup = Cup(handle=False)
    pose = cup_pose((20.0, -30.0, 190.0), (0.0, -1.0, 0.0))  # upright, rim 120 mm up
    scene = [(cup, pose)]
    rim = rim_truth(rig, scene)
    for side, origin, state in (
        ("left", np.zeros(3), rim.state_left),
        ("right", -rig.R.T @ rig.T, rim.state_right),
    ):
        v = origin - rim.centre_L
        rho = np.linalg.norm(v - (v @ rim.normal_L) * rim.normal_L)
        expected = np.arccos(cup.radius_mm / rho) / np.pi
        got = np.mean(state == VISIBLE)
        # 360 samples: each end of the arc is off by < 1 sample
        assert abs(got - expected) <= 2.0 / 360, (side, got, expected)
        assert np.all((state == VISIBLE) | (state == OCCLUDED))


def test_an_occluder_hides_the_rim_samples_behind_it(rig, white_cup_scene):
    # A dark card 60 mm in front of the left camera, covering the left half of the
    # rim's image: exactly the rim samples whose ray meets the card are OCCLUDED, and
    # the right camera (60 mm to the side) still sees the whole rim.
    rim0 = rim_truth(rig, white_cup_scene)
    c = rim0.centre_L
    card_z = 60.0
    centre = c * card_z / c[2]
    w = 40.0
    card = TexturedPlane(np.full((4, 4, 3), 30, np.uint8), size_mm=(w, w), name="card")
    card_pose = pose_facing(centre, anchor_obj=(w, w / 2))  # its right edge on the centre ray
    scene = [*white_cup_scene, (card, card_pose)]
    rim = rim_truth(rig, scene)
    # a sample is behind the card iff its ray crosses z = card_z inside the card
    hit = rim.points_L * (card_z / rim.points_L[:, 2:3])
    inside = (np.abs(hit[:, 1] - centre[1]) < w / 2) & (hit[:, 0] < centre[0])
    inside &= hit[:, 0] > centre[0] - w
    np.testing.assert_array_equal(rim.state_left == OCCLUDED, inside)
    assert 0.3 < inside.mean() < 0.7
    assert rim.visible_fraction_right == 1.0
    # and the render shows the card there: the left image is dark along the hidden arc
    # (samples > 1 mm inside the card's edges: > 5 px at 60 mm)
    img = render_image(rig, scene, "left", effects=Effects.none())
    deep = (np.abs(hit[:, 1] - centre[1]) < w / 2 - 1) & (hit[:, 0] < centre[0] - 1)
    deep &= hit[:, 0] > centre[0] - w + 1
    assert deep.sum() > 100
    q = np.rint(rim.px_left[deep]).astype(int)
    assert np.all(img[q[:, 1], q[:, 0], 1] == 30)


def test_cup_renders_are_deterministic_and_colours_configurable(rig, white_cup_scene):
    pose = white_cup_scene[0][1]
    scene = [(Cup(), pose)]
    a = render_pair(rig, scene, effects=Effects(), seed=4)
    b = render_pair(rig, scene, effects=Effects(), seed=4)
    assert a.left.tobytes() == b.left.tobytes() and a.right.tobytes() == b.right.tobytes()
    low = render_image(
        rig,
        [(dataclasses.replace(Cup(), colours=CupColours.low_contrast()), pose)],
        "left",
        effects=Effects.none(),
    )
    hi = render_image(rig, scene, "left", effects=Effects.none())
    # the rim centre's pixel sees the liquid: coffee (dark) vs milky tea
    q = np.rint(a.truth["cup"].px_left[0]).astype(int)
    assert hi[q[1], q[0]].tolist() == [30, 48, 75]
    assert low[q[1], q[0]].tolist() == [120, 140, 160]


class _NoBounds:
    """The same shape without its bounding box/sphere: the renderer casts every ray."""

    def __init__(self, shape):
        self._s = shape
        self.name, self.channels = shape.name, shape.channels

    def intersect(self, origin, dirs):
        return self._s.intersect(origin, dirs)

    def shade(self, points, part):
        return self._s.shade(points, part)

    def keypoints(self):
        return self._s.keypoints()


def test_ray_culling_changes_no_pixel(rig):
    # the fast path (rays culled by the projected bounding box) against the slow one
    # (every ray cast at every shape): identical images, a cup and a face together
    from stereodist.sim.face import FaceSurface, face_pose

    scene = [
        (FaceSurface(), face_pose((30.0, 0.0, 170.0), tilt_x_deg=30.0)),
        (Cup(), cup_pose((30.0, 110.0, 140.0), (0.0, -1.0, -0.5))),
    ]
    slow = [(_NoBounds(o), p) for o, p in scene]
    for side in ("left", "right"):
        a = render_image(rig, scene, side, effects=Effects.none())
        b = render_image(rig, slow, side, effects=Effects.none())
        assert np.array_equal(a, b), side
