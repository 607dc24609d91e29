"""Fixtures for the target tests: an independent 2D disc renderer, simulator scenes and
the rim tests' shared approaches."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

PAPER = np.array([230.0, 230.0, 230.0])
RED = np.array([35.0, 35.0, 200.0])


def _render_disc(
    cx: float,
    cy: float,
    r: float,
    *,
    size: tuple[int, int] = (160, 120),
    ss: int = 8,
    blur: float = 0.7,
    noise: float = 2.0,
    gain: float = 1.0,
    vignetting: float = 0.0,
    jpeg: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """A red disc (true centre (cx, cy), radius r px) on white paper, area-sampled with
    ss x ss samples per pixel (pixel centres at integers), Gaussian blur, gain, a
    linear vignetting ramp, Gaussian noise and optional JPEG. Independent of
    stereodist.sim so the refinement is checked against a second renderer."""
    W, H = size
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(W)[:, None] + off[None, :]).ravel()
    ys = (np.arange(H)[:, None] + off[None, :]).ravel()
    inside = ((xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2) < r * r
    cov = inside.reshape(H, ss, W, ss).mean(axis=(1, 3))
    img = PAPER * (1 - cov[..., None]) + RED * cov[..., None]
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    ramp = 1.0 - vignetting * (np.arange(W) / W)[None, :, None]
    img = img * gain * ramp
    img = img + np.random.default_rng(seed).normal(0, noise, img.shape)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if jpeg is not None:
        _ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, jpeg])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out


@pytest.fixture(scope="session")
def approaches(tmp_path_factory):
    """The looks' approaches rendered and measured once per session, for every xdist
    worker (tests/targets/approaches.py): ``approaches.rows(look, pairs, specs)``,
    ``approaches.pairs(look, pairs)``."""
    from tests.targets.approaches import Approaches, shared_folder

    return Approaches(shared_folder(tmp_path_factory))


@pytest.fixture(scope="session")
def render_disc():
    """The 2D disc renderer (a function; see ``_render_disc``)."""
    return _render_disc


@pytest.fixture(scope="session")
def true_rig():
    """A seed-like simulated rig (variant 1: f≈360, strong barrel, ~55 mm baseline)."""
    from stereodist.sim import seed_rig

    return seed_rig(variant=1)


def _scene(rig, depth_mm, sep_mm, tilt_deg, *, x_mm=27.0, y_mm=0.0, seed=0, effects=None):
    from stereodist.sim import DiscSheet, Effects, pose_facing, render_pair

    sheet = DiscSheet(np.array([[0.0, 0.0], [sep_mm, 0.0]]), radius_mm=4.0)
    pose = pose_facing([x_mm, y_mm, depth_mm], tilt_y_deg=tilt_deg, anchor_obj=(sep_mm / 2, 0.0))
    return render_pair(rig, [(sheet, pose)], effects=effects or Effects(), seed=seed)


@pytest.fixture(scope="session")
def disc_scene():
    """Render a two-disc scene: ``disc_scene(rig, depth_mm, sep_mm, tilt_deg, ...)``."""
    return _scene
