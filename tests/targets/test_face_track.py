"""face_track: the still-face test (synthetic images: a shift recovered, every other
change refused) and, with the face models, a still face reusing the model's run while
a face that moves, comes closer or is covered runs the model again and reads where it
is now (the simulator's curved face against its exact mouth)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.targets.face_track import STILL_SHIFT_PX, still_shift, still_view


def _texture(h: int = 240, w: int = 320, seed: int = 0) -> np.ndarray:
    """A face-like grey image: smooth blobs and a few sharp edges, 8-bit."""
    rng = np.random.default_rng(seed)
    g = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 4.0)
    g = (g - g.mean()) * 3.0 + 128.0
    g[150:166, 120:200] -= 40.0  # a mouth's dark line
    return np.clip(g, 0, 255).astype(np.uint8)


def _noisy(g: np.ndarray, seed: int, dn: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(g + rng.normal(0.0, dn, g.shape), 0, 255).astype(np.uint8)


def _moved(g: np.ndarray, dx: float, dy: float) -> np.ndarray:
    h, w = g.shape
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(g, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


FACE = np.array([[60.0, 40.0], [260.0, 40.0], [280.0, 200.0], [160.0, 230.0], [40.0, 200.0]])


@pytest.fixture(scope="module")
def view():
    g = _texture()
    return g, still_view(_noisy(g, 1), FACE)


def test_noise_alone_is_still(view):
    g, v = view
    s = still_shift(v, _noisy(g, 2))
    assert s is not None and np.hypot(*s) < 0.03


@pytest.mark.parametrize("d", [(0.2, 0.0), (0.0, -0.3), (0.25, 0.15)])
def test_a_small_shift_is_measured(view, d):
    g, v = view
    s = still_shift(v, _noisy(_moved(g, *d), 3))
    assert s is not None
    assert s.tolist() == pytest.approx(list(d), abs=0.05)


@pytest.mark.parametrize(
    "change",
    ["shift 1.5 px", "scale 1 %", "turn 0.5 deg", "a cup at the mouth", "light +6 DN"],
)
def test_any_other_change_runs_the_model(view, change):
    g, v = view
    h, w = g.shape
    if change == "shift 1.5 px":
        img = _moved(g, 1.5, 0.0)
        assert 1.5 > STILL_SHIFT_PX
    elif change == "scale 1 %":
        M = cv2.getRotationMatrix2D((w / 2, h / 2), 0.0, 1.01)
        img = cv2.warpAffine(g, M, (w, h), borderMode=cv2.BORDER_REFLECT)
    elif change == "turn 0.5 deg":
        M = cv2.getRotationMatrix2D((w / 2, h / 2), 0.5, 1.0)
        img = cv2.warpAffine(g, M, (w, h), borderMode=cv2.BORDER_REFLECT)
    elif change == "a cup at the mouth":
        img = g.copy()
        cv2.circle(img, (160, 175), 22, 230, -1)
    else:
        img = cv2.add(g, 6)
    assert still_shift(v, _noisy(img, 4)) is None, change


def test_a_change_outside_the_face_does_not_count(view):
    g, v = view
    img = g.copy()
    img[215:, :30] = 255  # below and beside the face's hull
    s = still_shift(v, _noisy(img, 5))
    assert s is not None and np.hypot(*s) < 0.03


# ------------------------------------------------------------------ with the face models
def _models_missing() -> bool:
    from stereodist.models import MODELS, check_file, models_dir

    return any(check_file(models_dir() / m.name, m) is not None for m in MODELS.values())


needs_models = pytest.mark.skipif(_models_missing(), reason="face models not installed")


@pytest.fixture(scope="module")
def scene():
    pytest.importorskip("skimage", reason="scikit-image (the astronaut face photo)")
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import seed_rig

    rig = seed_rig()
    return rig, SparseStereo(rig)


def _render(rig, m, *, occluder=None, seed=0):
    from stereodist.bench.face_mouth import curved_scene
    from stereodist.sim import Effects, render_pair

    pair = render_pair(rig, curved_scene(m, occluder=occluder), effects=Effects(), seed=seed)
    return pair.left, pair.right, pair.truth["face"].points_L[0]


def _within_3_sigma(o, m) -> bool:
    e = o.xyz_mm - m
    u = e / np.linalg.norm(e)
    return bool(np.linalg.norm(e) <= 3 * np.sqrt(u @ o.cov_mm @ u))


@needs_models
@pytest.mark.parametrize("move_mm", [(3.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, -4.0)])
def test_a_face_that_moves_is_read_again(scene, move_mm):
    """A still face (a new noise draw of the same pose) reuses the model's run in both
    views; moved by a few mm (across, up, toward the rig) the model runs in both views
    and the reading follows the face to within 3σ of its new mouth."""
    from stereodist.targets.face_mouth import FaceMouthTarget

    rig, st = scene
    t = FaceMouthTarget()
    m0 = np.array([25.0, 20.0, 150.0])
    for seed in (0, 1):
        left, right, m = _render(rig, m0, seed=seed)
        o = t.locate(left, right, st)[0]
    assert t.stats["still"] == 2, t.stats  # the second pair: both views reused
    assert not o.flags and _within_3_sigma(o, m)
    carried, first = t.stats["carried"], o.xyz_mm
    left, right, m1 = _render(rig, m0 + np.array(move_mm), seed=2)
    o = t.locate(left, right, st)[0]
    assert t.stats["still"] == 2 and t.stats["carried"] == carried + 2, t.stats
    assert not o.flags and _within_3_sigma(o, m1)
    # (and it moved with the face: within 1 mm of the true move on the move's axis)
    k = int(np.argmax(np.abs(move_mm)))
    assert abs((o.xyz_mm - first)[k] - move_mm[k]) < 1.0, (o.xyz_mm - first, move_mm)


@needs_models
def test_a_cup_in_front_of_a_still_face_runs_the_model(scene):
    """After three still pairs a cup 20 mm in front of the lips enters the face: the
    model runs (the reused run would have kept the clean lips) and the lips are not
    seen."""
    from stereodist.bench.face_mouth import curved_occluder
    from stereodist.targets.base import DEGRADED
    from stereodist.targets.face_mouth import FaceMouthTarget

    rig, st = scene
    t = FaceMouthTarget()
    m0 = np.array([25.0, 20.0, 150.0])
    for seed in range(3):
        left, right, m = _render(rig, m0, seed=seed)
        t.locate(left, right, st)
    assert t.stats["still"] == 4, t.stats
    carried = t.stats["carried"]
    occ = curved_occluder(m, gap_mm=20.0, size_mm=40.0, textured=True)
    left, right, _ = _render(rig, m0, occluder=occ, seed=5)
    o = t.locate(left, right, st)[0]
    assert t.stats["carried"] == carried + 2, t.stats
    assert o.flags and o.flags[0][0] == DEGRADED
