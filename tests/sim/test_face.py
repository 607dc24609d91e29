"""The textured curved face against analytic truth: silhouette, texture registration, lips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.geometry.projection import project
from stereodist.sim import Effects, render_pair
from stereodist.sim.face import (
    KEYPOINT_NAMES,
    LIP_BOX_TEXEL,
    FaceSurface,
    astronaut_bgr,
    face_pose,
    lip_box_face,
)
from stereodist.sim.render import BACKGROUND_DN

from .test_cup import _row_crossings


def _side(rig, side):
    if side == "left":
        return rig.left, np.eye(3), np.zeros(3)
    return rig.right, rig.R, rig.T


def _px(rig, side, X_L):
    cam, R, T = _side(rig, side)
    return project(X_L @ R.T + T, cam.K, cam.dist)


@pytest.fixture(scope="module")
def white_face(rig):
    face = FaceSurface(texture=np.full((64, 64, 3), 230, np.uint8))
    # the uniform texture: the lip points are meaningless but the surface is the same
    pose = face_pose((30.0, -10.0, 160.0), face=face)
    return face, pose, render_pair(rig, [(face, pose)], effects=Effects.none())


@pytest.mark.parametrize("side", ["left", "right"])
def test_face_silhouette_is_the_ellipsoid_contour(rig, white_face, side):
    # A uniformly white face (so its image is two-level) head-on at 160 mm. The exact
    # silhouette of an ellipsoid seen from a point: in coordinates scaled to the unit
    # sphere it is the circle of tangent points {x : |x| = 1, x . c = 1} (c: the
    # camera centre), here sampled at 7200 points, mapped back, projected through the
    # seed lens. Rows through the sides of the face: the area method as in
    # test_cup (normalised intensity summed across the edge = the edge's mean x over
    # the row's height). Tolerance as there: 0.05 px max, 0.02 px RMS.
    face, pose, pair = white_face
    R, t = pose
    axes = np.asarray(face.semi_axes_mm)
    centre = np.array([0.0, 0.0, axes[2]])
    cam_centre_L = np.zeros(3) if side == "left" else -rig.R.T @ rig.T
    c = (R.T @ (cam_centre_L - t) - centre) / axes  # camera in scaled face coordinates
    nc = np.linalg.norm(c)
    u = c / nc
    e1 = np.cross(u, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    a = np.linspace(0, 2 * np.pi, 7200, endpoint=False)[:, None]
    rad = np.sqrt(1 - 1 / nc**2)
    x = u / nc + rad * (np.cos(a) * e1 + np.sin(a) * e2)
    assert np.all(x[:, 2] < 0)  # the contour lies on the rendered front half
    X = (x * axes + centre) @ R.T + t
    px = _px(rig, side, X)
    img = (pair.left if side == "left" else pair.right)[:, :, 1].astype(float)
    cov = (img - BACKGROUND_DN) / (230.0 - BACKGROUND_DN)
    ymid = px[np.argmin(px[:, 0]), 1]
    errors = []
    for y in np.arange(int(ymid) - 60, int(ymid) + 61, 10):
        sub = np.array([_row_crossings(px, y + dy) for dy in np.linspace(-0.5, 0.5, 41)])
        assert sub.shape == (41, 2)
        for k, x_true in enumerate(sub.mean(axis=0)):
            a0, b0 = int(np.floor(x_true)) - 4, int(np.floor(x_true)) + 5
            s = cov[y, a0 : b0 + 1].sum()
            x_est = b0 + 0.5 - s if k == 0 else a0 - 0.5 + s
            errors.append(x_est - x_true)
    errors = np.asarray(errors)
    assert np.abs(errors).max() < 0.05, errors
    assert np.sqrt(np.mean(errors**2)) < 0.02, errors


@pytest.mark.parametrize(("depth", "tilt_x", "tilt_y"), [(150, 0, 0), (110, 35, 0), (220, 20, -45)])
def test_photo_is_registered_where_the_truth_puts_it(rig, depth, tilt_x, tilt_y):
    # Forward check of the texture mapping, independent of the renderer's ray casting:
    # every texel of the lip region -> its 3D point on the surface (texel_to_face) ->
    # L -> exact pixel in the left image; the rendered image resampled there must be
    # the photo itself, not shifted. The shift between the two (phase correlation, in
    # texels) stays < 0.15 texel (0.2 mm); one texel of misregistration would be 1.0.
    # Effects.none(): no noise, light or blur.
    face = FaceSurface()
    pose = face_pose((30.0, 0.0, depth), tilt_x_deg=tilt_x, tilt_y_deg=tilt_y)
    pair = render_pair(rig, [(face, pose)], effects=Effects.none())
    u0, v0, u1, v1 = (int(v) for v in LIP_BOX_TEXEL)
    uu, vv = np.meshgrid(np.arange(u0 - 8, u1 + 9), np.arange(v0 - 8, v1 + 9))
    X = face.texel_to_face(np.stack([uu, vv], -1).reshape(-1, 2)) @ pose[0].T + pose[1]
    px = _px(rig, "left", X).astype(np.float32).reshape(*uu.shape, 2)
    gray = cv2.cvtColor(pair.left, cv2.COLOR_BGR2GRAY).astype(np.float32)
    warped = cv2.remap(gray, px[..., 0], px[..., 1], cv2.INTER_LINEAR)
    photo = cv2.cvtColor(np.ascontiguousarray(astronaut_bgr()), cv2.COLOR_BGR2GRAY)
    photo = photo[vv[:, 0][0] : vv[-1, 0] + 1, uu[0, 0] : uu[0, -1] + 1].astype(np.float32)
    win = cv2.createHanningWindow(photo.shape[::-1], cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(photo, warped, win)
    assert np.hypot(dx, dy) < 0.15, (dx, dy)
    # same content: the two bilinear resamplings (render, remap) blur fine detail where
    # a texel spans only ~1.4 px (220 mm, 45° tilt): correlation 0.947 there
    assert np.corrcoef(photo.ravel(), warped.ravel())[0, 1] > 0.9


@pytest.mark.parametrize(("depth", "tilt_x"), [(100, 0), (150, 30), (250, 50)])
def test_mouth_truth_lies_in_the_lip_region_in_both_views(rig, depth, tilt_x):
    face = FaceSurface()
    mouth_L = np.array([30.0, 10.0, depth])
    pose = face_pose(mouth_L, tilt_x_deg=tilt_x)
    pair = render_pair(rig, [(face, pose)], effects=Effects.none())
    truth = pair.truth["face"]
    # the mouth keypoint is exactly where face_pose put it, and on the surface
    np.testing.assert_allclose(truth.points_L[0], mouth_L, atol=1e-9)
    local = (truth.points_L - pose[1]) @ pose[0]
    np.testing.assert_allclose(local[:, 2], face.surface_z(local[:, :2]), atol=1e-9)
    assert KEYPOINT_NAMES[0] == "mouth" and len(KEYPOINT_NAMES) == len(truth.ids)
    box = lip_box_face(face) @ pose[0].T + pose[1]
    for side, px, seen in (
        ("left", truth.px_left, truth.in_left),
        ("right", truth.px_right, truth.in_right),
    ):
        assert seen.all()
        poly = _px(rig, side, box).astype(np.float32)
        for k in range(len(px)):
            # every lip point is inside (or on) the projected lip box
            assert cv2.pointPolygonTest(poly, tuple(map(float, px[k])), True) > -0.5
        # the upper lip is above the lower one in the image, the corners left/right
        names = dict(zip(KEYPOINT_NAMES, px, strict=True))
        assert names["upper_lip"][1] < names["mouth"][1] < names["lower_lip"][1]
        assert names["corner_left"][0] < names["mouth"][0] < names["corner_right"][0]


def test_face_lips_hidden_behind_a_card_are_not_visible(rig):
    from stereodist.sim import TexturedPlane, pose_facing

    face = FaceSurface()
    pose = face_pose((30.0, 0.0, 160.0))
    card = TexturedPlane(np.full((4, 4, 3), 40, np.uint8), size_mm=(30.0, 20.0), name="card")
    # in front of the left camera on its line of sight to the mouth, 60 mm away: the
    # right camera (60 mm to the side) sees past it
    scene = [
        (face, pose),
        (card, pose_facing(np.array([30.0, 0.0, 160.0]) * 60 / 160, anchor_obj=(15.0, 10.0))),
    ]
    truth = render_pair(rig, scene, effects=Effects.none()).truth["face"]
    assert not truth.in_left.any()
    assert truth.in_right.all()
