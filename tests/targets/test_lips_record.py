"""The lips record of a taught mouth (stereodist.targets.lips_record): made from face-mouth
readings, kept in the taught-point file, and checked in 3D by check=face."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from stereodist.targets.base import Observation
from stereodist.targets.face_mouth import lip_plane, mouth_covariance
from stereodist.targets.fixed import (
    FixedTarget,
    TaughtPoint,
    TaughtPointFileError,
    cross_check,
    load_taught_point,
    write_taught_point,
)
from stereodist.targets.lips_record import LipsRecord, record_lips
from stereodist.targets.teach import TeachRefused

TAUGHT = np.array([30.0, -49.6, 158.3])
# the drinking scene's view of the mouth: the face's normal ~73° from the camera's axis
# (toward the rig and up), the lips ~160 mm out; a stereo of f 600 px, baseline 60 mm
N = np.array([0.0, -np.sin(np.radians(73.0)), -np.cos(np.radians(73.0))])
STEREO = SimpleNamespace(f_px=600.0, baseline_mm=60.0)


def _face(lips: np.ndarray) -> Observation:
    """A trusted face-mouth reading at ``lips``: the landmarks' ± 2.2 px along the face,
    the lips' depth 0.9 px along the line of sight (~1.1 mm here), as face-mouth gives."""
    cov = mouth_covariance(STEREO, lips, N, 2.2, 0.9)
    return Observation("face-mouth", xyz_mm=lips, cov_mm=cov, extra=lip_plane(STEREO, lips, N, 0.9))


def _record(offset: np.ndarray, n: int = 15, sd: float = 0.05, seed: int = 0) -> LipsRecord:
    rng = np.random.default_rng(seed)
    return record_lips(TAUGHT + offset + rng.normal(0, sd, (n, 3)), TAUGHT)


def test_the_record_is_the_mean_offset_with_the_means_covariance():
    off = np.array([0.6, -0.55, 1.6])
    r = _record(off, n=30, sd=0.1)
    assert np.linalg.norm(r.offset_mm - off) < 0.1
    assert r.pairs_used == 30 and 0.1 < r.spread_mm < 0.4
    np.testing.assert_allclose(r.sd_mm, 0.1, rtol=0.35)
    s = np.sqrt(np.diag(r.cov_mm))
    assert np.all((s > 0.01) & (s < 0.05))  # ~0.1 / sqrt(30)
    # lips that move while they are read are no record
    moving = TAUGHT + off + np.linspace(0, 5, 20)[:, None] * np.array([0, 0, 1.0])
    with pytest.raises(TeachRefused, match="the lips record"):
        record_lips(moving, TAUGHT)
    with pytest.raises(TeachRefused, match="need at least 5"):
        record_lips(TAUGHT + off + np.zeros((3, 3)), TAUGHT)


def test_the_record_goes_into_the_file_and_back(tmp_path):
    r = _record(np.array([0.6, -0.55, 1.6]))
    p = TaughtPoint(TAUGHT, np.eye(3) * 0.01, taught={"method": "test"}, lips=r)
    path = write_taught_point(p, tmp_path / "mouth.json")
    back = load_taught_point(path)
    assert back.lips is not None
    np.testing.assert_allclose(back.lips.offset_mm, r.offset_mm)
    np.testing.assert_allclose(back.lips.cov_mm, r.cov_mm, atol=1e-15)
    assert back.lips.pairs_used == r.pairs_used
    # the name option keeps the record
    t = FixedTarget.from_spec(f"{path},name=lips")
    assert t.point.lips is not None and t.names == ("lips",)
    # a file without the record (taught before it existed) reads as before
    doc = json.loads(path.read_text())
    del doc["lips_record"]
    (tmp_path / "old.json").write_text(json.dumps(doc))
    assert load_taught_point(tmp_path / "old.json").lips is None
    for change, words in (
        ({"offset_mm": [1, 2]}, "'lips_record.offset_mm' must have shape 3"),
        ({"cov_mm2": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "not positive semi-definite"),
        ({"pairs_used": 0}, "'lips_record.pairs_used' must be >= 1"),
    ):
        bad = {**doc, "lips_record": {**r.to_json(), **change}}
        (tmp_path / "bad.json").write_text(json.dumps(bad))
        with pytest.raises(TaughtPointFileError, match=words):
            load_taught_point(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text(json.dumps({**doc, "lips_record": [1]}))
    with pytest.raises(TaughtPointFileError, match="'lips_record' must be a JSON object"):
        load_taught_point(tmp_path / "bad.json")


def test_with_the_record_a_slip_toward_the_rig_shows_in_full():
    """(0, 0, -10) at the drinking scene's steep view moves the taught point only ~3 mm
    along the face's normal (~9.5 mm along the face, where the landmarks' ± is long;
    the along-normal check misses it on the drinking scene: test_face_check_drinking);
    with the record (the lips 1 mm behind the disc along the normal and 1.5 mm along
    the face, as taught) the lips are 10 mm from where they were, in 3D."""
    t_face = np.cross(N, [1.0, 0.0, 0.0])
    lips = TAUGHT - 1.0 * N + 1.5 * t_face  # the taught disc 1 mm in front of the lips
    rec = _record(lips - TAUGHT)
    face = _face(lips)
    cov_t = 0.09 * np.eye(3)
    for dv in ((0.0, 0.0, -10.0), (0.0, 0.0, 10.0), (10.0, 0.0, 0.0), (0.0, -10.0, 0.0)):
        slipped = TAUGHT + np.array(dv)
        v = cross_check(slipped, cov_t, face, record=rec)
        assert v.summary["state"] == "disagree" and v.summary["test"] == "lips record", dv
        assert v.flag is not None and "from where they were when the mouth was taught" in v.flag
    assert cross_check(TAUGHT, cov_t, face).summary["test"] == "along the normal"
    # the un-slipped point, and the live reading's own noise, are not flagged
    rng = np.random.default_rng(3)
    for _ in range(200):
        noisy = _face(lips + rng.multivariate_normal(np.zeros(3), face.cov_mm))
        assert cross_check(TAUGHT, cov_t, noisy, record=rec).summary["mahalanobis"] < 4.5
    assert cross_check(TAUGHT, cov_t, face, record=rec).summary["state"] == "agree"
    # an occluded or missing face: unavailable, as without the record
    hidden = _face(lips)
    hidden.flag("DEGRADED", "mouth:face-mouth: lips not visible")
    assert cross_check(TAUGHT, cov_t, hidden, record=rec).summary["state"] == "unavailable"


def test_the_fixed_target_says_which_check_ran(tmp_path):
    lips = TAUGHT - 1.0 * N
    rec = _record(lips - TAUGHT)

    class Face:
        names = ("face-mouth",)

        def locate(self, left, right, stereo):
            return [_face(lips)]

        def reset(self):
            pass

    for point, test in (
        (TaughtPoint(TAUGHT, 0.01 * np.eye(3), lips=rec), "lips record"),
        (TaughtPoint(TAUGHT, 0.01 * np.eye(3)), "along the normal"),
    ):
        t = FixedTarget(point, check=Face())  # type: ignore[arg-type]
        t.observe_time(0.0)
        o = t.locate(None, None, None)[0]  # type: ignore[arg-type]
        assert o.extra["check"]["test"] == test and o.extra["check"]["state"] == "agree"
        slipped = FixedTarget(
            TaughtPoint(TAUGHT + np.array([0.0, 0.0, -10.0]), 0.01 * np.eye(3), lips=point.lips),
            check=Face(),  # type: ignore[arg-type]
        )
        slipped.observe_time(0.0)
        o = slipped.locate(None, None, None)[0]  # type: ignore[arg-type]
        assert o.extra["check"]["test"] == test
        if test == "lips record":
            assert o.extra["check"]["state"] == "disagree"
            assert any("when the mouth was taught" in r for _, r in o.flags)
