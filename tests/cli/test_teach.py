"""``stereodist teach mouth`` on rendered MJPG videos of a red disc held at the lips."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main
from stereodist.rigio.opencv import write_rig
from stereodist.sim import DiscSheet, Effects, pose_facing, render_pair, seed_rig
from stereodist.targets.fixed import load_taught_point

LIPS_MM = np.array([4.0, 45.0, 135.0])  # where the disc is held, frame L
FPS = 30.0


def _tremor(n: int, seed: int) -> np.ndarray:
    """(n, 3) smooth hand tremor (mm): sums of a few 4-10 Hz sinusoids, ~0.15 mm rms."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FPS
    out = np.zeros((n, 3))
    for _ in range(4):
        f = rng.uniform(4, 10)
        out += rng.normal(0, 0.1, 3) * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 6, 3))
    return out


def _write(path, rig, centres, seed):
    """Render the disc at each (3,) centre (tilted a little, as a hand holds it) and
    write left/right MJPG videos (quality 95)."""
    sheet = DiscSheet(np.array([[15.0, 15.0]]), radius_mm=5.0, size_mm=(30.0, 30.0))
    w, h = rig.left.image_size
    writers = [
        cv2.VideoWriter(str(path / f"{s}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (w, h))
        for s in ("left", "right")
    ]
    for vw in writers:
        vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 95.0)
    truth = []
    for i, c in enumerate(centres):
        pose = pose_facing(c, tilt_x_deg=10.0, tilt_y_deg=-8.0, anchor_obj=(15.0, 15.0))
        rp = render_pair(rig, [(sheet, pose)], effects=Effects(), seed=seed + i)
        writers[0].write(rp.left)
        writers[1].write(rp.right)
        truth.append(rp.truth["discs"].points_L[0])
    for vw in writers:
        vw.release()
    return np.array(truth)


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    rig = seed_rig()
    root = tmp_path_factory.mktemp("teach")
    write_rig(rig, root / "rig.yaml")
    still = root / "still"
    still.mkdir()
    n = 45
    truth_still = _write(still, rig, LIPS_MM + _tremor(n, 1), seed=100)
    moving = root / "moving"
    moving.mkdir()
    m = 30  # the hand brings the disc 6 mm closer to the lips during the recording
    path = LIPS_MM + np.linspace(0, 1, m)[:, None] * np.array([0.0, 1.0, -6.0])
    _write(moving, rig, path + _tremor(m, 2), seed=200)
    return root, truth_still


def _teach(root, sub, out, *extra):
    return main(
        [
            "teach",
            "mouth",
            "--calib",
            str(root / "rig.yaml"),
            "--source",
            f"video:{root / sub / 'left.avi'},{root / sub / 'right.avi'}",
            "--targets",
            "red-circles",
            "--out",
            str(out),
            "--seconds",
            "10",
            *extra,
        ]
    )


def test_teach_writes_the_held_point_with_its_sigma(videos, tmp_path, capsys):
    root, truth = videos
    out = tmp_path / "mouth.json"
    assert _teach(root, "still", out) == 0
    p = load_taught_point(out)
    err = p.xyz_mm - truth.mean(axis=0)  # the tremor's own mean is the point held
    # the bound: within 0.2 mm of the truth
    assert np.linalg.norm(err) < 0.2, err
    # and its σ covers the error (3σ per axis), while staying meaningful (< 0.5 mm)
    assert np.all(np.abs(err) <= 3 * p.sigma_mm + 0.01), (err, p.sigma_mm)
    assert p.sigma_mm.max() < 0.5
    doc = json.loads(out.read_text())
    assert doc["taught"]["pairs_used"] >= 40 and doc["rig"]["sha256"]
    assert "-> " in capsys.readouterr().err


def test_a_moving_target_is_refused_and_nothing_written(videos, tmp_path, capsys):
    root, _ = videos
    out = tmp_path / "mouth.json"
    assert _teach(root, "moving", out) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("moved" in err[0] or "drifted" in err[0]), err
    assert "nothing written" in err[0]
    assert not out.exists()


@pytest.mark.slow
def test_teach_on_the_simulators_teaching_sequence(tmp_path, capsys):
    """sim-drinking's own sequence (stereodist.sim.teach: the curved face, a red disc on
    a card held 1 mm in front of the mouth, 0.3 mm RMS tremor, the drinking rig's
    effects): within 0.2 mm of the disc's mean centre; with a 4 mm/s drift: refused.
    ~60 s of rendering (single process), hence slow."""
    from stereodist.sim.teach import TeachScene, write_teach

    left, right, truth_path = write_teach(tmp_path / "still", 40, workers=1)
    truth = json.loads(truth_path.read_text())
    rig = tmp_path / "still" / "rig_truth.yaml"
    out = tmp_path / "mouth.json"
    args = ["teach", "mouth", "--calib", str(rig), "--targets", "red-circles", "--seconds", "10"]
    assert main([*args, "--source", f"video:{left},{right}", "--out", str(out)]) == 0
    p = load_taught_point(out)
    err = p.xyz_mm - np.array(truth["disc_mean_mm"])
    assert np.linalg.norm(err) < 0.2, err
    assert np.all(np.abs(err) <= 3 * p.sigma_mm + 0.01), (err, p.sigma_mm)
    moving = TeachScene(drift_mm_s=(0.0, 0.0, -4.0))
    left, right, _ = write_teach(tmp_path / "moving", 30, scene=moving, workers=1)
    rig = tmp_path / "moving" / "rig_truth.yaml"
    out2 = tmp_path / "moving.json"
    args = ["teach", "mouth", "--calib", str(rig), "--targets", "red-circles", "--seconds", "10"]
    assert main([*args, "--source", f"video:{left},{right}", "--out", str(out2)]) == 1
    assert "nothing written" in capsys.readouterr().err
    assert not out2.exists()


@pytest.mark.slow
def test_teach_records_the_lips_after_the_disc_is_taken_away(tmp_path, capsys):
    """The teaching sequence with the disc taken away after 20 pairs (the head still):
    teach mouth writes the lips record, face-mouth's lips point against the taught
    point. The disc sits 1 mm in front of the mouth along the face's normal, so along
    that normal the record is -1 mm plus the lips' depth error (0.0-0.4 mm at this
    view), and the readings of the still face repeat to a few tenths. ~50 s of
    rendering; needs the face models."""
    from stereodist.cli.teach_lips import face_models_missing
    from stereodist.sim.teach import TeachScene, write_teach

    if face_models_missing():
        pytest.skip(face_models_missing() or "")
    fps = 15.0
    left, right, truth_path = write_teach(
        tmp_path, 28, scene=TeachScene(removed_s=20 / fps), fps=fps, workers=1
    )
    truth = json.loads(truth_path.read_text())
    assert truth["lips_frames"] == 8
    out = tmp_path / "mouth.json"
    args = ["teach", "mouth", "--calib", str(tmp_path / "rig_truth.yaml"), "--seconds", "1.3"]
    args += ["--targets", "red-circles", "--source", f"video:{left},{right}", "--out", str(out)]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "lips record: face-mouth's lips at" in err, err
    p = load_taught_point(out)
    assert p.lips is not None and p.lips.pairs_used >= 6
    assert np.linalg.norm(p.xyz_mm - truth["disc_mean_mm"]) < 0.2
    n = np.subtract(truth["disc_mean_mm"], truth["mouth_rest_mm"])
    n /= np.linalg.norm(n)  # the face's outward normal at the mouth
    assert abs(float(n @ p.lips.offset_mm) + 1.0) < 0.6, p.lips.offset_mm
    assert p.lips.spread_mm < 0.6
    # the same sequence with --lips-seconds 0: no record, said so
    assert main([*args, "--lips-seconds", "0", "--overwrite"]) == 0
    assert "no lips record (--lips-seconds 0)" in capsys.readouterr().err
    assert load_taught_point(out).lips is None
