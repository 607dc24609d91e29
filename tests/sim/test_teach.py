"""The teaching sequence: a red disc at the lips with tremor, its truth and its video."""

from __future__ import annotations

import json

import cv2
import numpy as np

from stereodist.sim import Effects
from stereodist.sim.teach import TeachJob, TeachScene, render_teach_frame, write_teach


def test_disc_is_held_at_the_mouth_with_the_stated_tremor():
    scene = TeachScene(tremor_mm=0.3, offset_mm=1.0)
    c = np.array([scene.disc_centre_H(t) for t in np.arange(0, 10, 1 / 30)])
    m = scene.drinking.face.lip_points()["mouth"]
    # the mean is the mouth moved 1 mm out along the surface normal (the sinusoids
    # average out over 10 s to < 0.02 mm)
    assert abs(np.linalg.norm(c.mean(axis=0) - m) - 1.0) < 0.02
    # tremor RMS per axis: 0.3 mm (sampled at 30 fps over 10 s: within 10 %)
    np.testing.assert_allclose(c.std(axis=0), 0.3, rtol=0.1)
    moving = TeachScene(drift_mm_s=(0.0, 0.0, -20.0))
    assert moving.moving and not scene.moving
    assert np.linalg.norm(moving.disc_centre_H(1.0) - scene.disc_centre_H(1.0)) == 20.0


def test_rendered_disc_is_where_the_truth_projects_it(rig):
    # Perfect images: the red region's centroid against the exact projection of the
    # disc's centre. They differ only by the perspective bias of an ellipse's centroid
    # (a 4 mm disc, ~9 px radius, at 160 mm: a few hundredths of a px) and the
    # antialiasing's coverage error (1/90 per edge pixel, averaging out): 0.1 px.
    left, right, truth = render_teach_frame(TeachJob(TeachScene(), rig, 3, 30.0, Effects.none(), 0))
    assert truth["disc"]["in_left"] and truth["disc"]["in_right"]
    assert not truth["mouth"]["in_left"]  # the card hides the mouth
    for img, key in ((left, "left_px"), (right, "right_px")):
        # a window on the white card around the disc (the card is seen ~60° from its
        # normal: ~40 x 18 px): green is 230 on the paper and 35 on the disc, so
        # (230 - G) / 195 is each pixel's disc coverage
        x, y = (round(v) for v in truth["disc"][key])
        g = img[y - 7 : y + 8, x - 12 : x + 13, 1].astype(float)
        cov = (230 - g) / 195
        edges = np.concatenate([cov[0], cov[-1], cov[:, 0], cov[:, -1]])
        assert edges.max() < 0.01  # the window holds the disc and only paper around it
        ys, xs = np.mgrid[y - 7 : y + 8, x - 12 : x + 13]
        centroid = np.array([(xs * cov).sum(), (ys * cov).sum()]) / cov.sum()
        assert np.linalg.norm(centroid - truth["disc"][key]) < 0.1, (centroid, truth["disc"][key])


def test_write_teach(tmp_path, rig):
    left, right, truth_path = write_teach(tmp_path, 3, rig=rig, effects=Effects(), workers=1)
    doc = json.loads(truth_path.read_text())
    assert doc["schema"] == "stereodist.sim_teach/1" and not doc["moving"]
    np.testing.assert_allclose(
        doc["disc_mean_mm"], np.mean([f["disc"]["xyz_mm"] for f in doc["frames"]], axis=0)
    )
    for p in (left, right):
        cap = cv2.VideoCapture(str(p))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert n == 3
    assert (tmp_path / "rig_truth.yaml").exists()


def test_the_disc_is_taken_away_at_removed_s():
    """From ``removed_s`` on the card is not in the scene (the lips in view, the head
    unmoved: teach mouth's lips record) and the frame's truth has no disc."""
    scene = TeachScene(removed_s=1.0)
    held, _, mouth_a = scene.scene_at(0.5)
    gone, _, mouth_b = scene.scene_at(1.0)
    assert len(held) == 2 and len(gone) == 1 and gone[0][0] is scene.drinking.face
    np.testing.assert_allclose(mouth_a, mouth_b)  # the head did not move
    assert scene.disc_in_view(0.99) and not scene.disc_in_view(1.0)
    assert TeachScene().disc_in_view(1e6)
