"""Kalibr camchain export/import: field-by-field round trip, metres, lossy guard, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError, RigFileError
from stereodist.rig import Camera, StereoRig
from stereodist.rigio.kalibr import read_kalibr, write_kalibr


@pytest.fixture
def rig() -> StereoRig:
    """Seed-like rig in Kalibr's pinhole-radtan model (k3 = 0, no skew)."""
    left = Camera(
        K=np.array([[351.2, 0, 322.4], [0, 350.7, 238.9], [0, 0, 1]]),
        dist=np.array([-0.31, 0.11, 4e-4, -3e-4, 0.0]),
        image_size=(640, 480),
    )
    right = Camera(
        K=np.array([[348.9, 0, 317.1], [0, 349.3, 241.6], [0, 0, 1]]),
        dist=np.array([-0.30, 0.10, -2e-4, 5e-4, 0.0]),
        image_size=(640, 480),
    )
    R = cv2.Rodrigues(np.array([0.004, -0.009, 0.003]))[0]
    return StereoRig(left=left, right=right, R=R, T=np.array([-57.3, 0.42, -0.8]))


def test_round_trip_field_by_field(rig: StereoRig, tmp_path) -> None:
    p = write_kalibr(rig, tmp_path / "camchain.yaml")
    back = read_kalibr(p)
    for a, b in ((rig.left, back.left), (rig.right, back.right)):
        np.testing.assert_array_equal(a.K, b.K)  # repr() floats: exact
        np.testing.assert_array_equal(a.dist, b.dist)
        assert a.image_size == b.image_size
    np.testing.assert_array_equal(back.R, rig.R)
    # mm -> m -> mm: one multiply and one divide, exact to a few ulp
    np.testing.assert_allclose(back.T, rig.T, rtol=1e-14)
    assert back.meta["rostopics"] == ["/cam0/image_raw", "/cam1/image_raw"]


def test_file_layout_and_metres(rig: StereoRig, tmp_path) -> None:
    import yaml

    doc = yaml.safe_load(write_kalibr(rig, tmp_path / "c.yaml").read_text())
    assert doc["cam0"]["camera_model"] == "pinhole"
    assert doc["cam0"]["distortion_model"] == "radtan"
    assert doc["cam0"]["intrinsics"] == [351.2, 350.7, 322.4, 238.9]  # fu fv pu pv
    assert len(doc["cam1"]["distortion_coeffs"]) == 4
    assert doc["cam1"]["resolution"] == [640, 480]
    T = np.array(doc["cam1"]["T_cn_cnm1"])
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[:3, 3], rig.T / 1000.0, rtol=1e-15)  # metres
    assert "T_cn_cnm1" not in doc["cam0"]


def test_k3_is_not_dropped_silently(rig: StereoRig, tmp_path) -> None:
    d = rig.left.dist.copy()
    d[4] = -0.02
    r = rig.replace(left=Camera(K=rig.left.K, dist=d, image_size=(640, 480)))
    with pytest.raises(InputError, match="k3"):
        write_kalibr(r, tmp_path / "c.yaml")
    back = read_kalibr(write_kalibr(r, tmp_path / "c.yaml", lossy=True))
    assert back.left.dist[4] == 0.0 and back.left.dist[0] == d[0]


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda s: s.replace("radtan", "equidistant", 1), "equidistant"),
        (lambda s: s.replace("T_cn_cnm1", "T_other"), "T_cn_cnm1"),
        (lambda s: s.replace("cam1:", "camX:"), "cam1"),
        (lambda s: s.replace("intrinsics: [351.2, 350.7, ", "intrinsics: ["), "intrinsics"),
        (lambda s: s + "\n  : : [\n", "YAML"),
    ],
)
def test_malformed_file_names_file_and_problem(rig, tmp_path, edit, problem) -> None:
    p = write_kalibr(rig, tmp_path / "c.yaml")
    p.write_text(edit(p.read_text()))
    with pytest.raises(RigFileError, match=problem) as err:
        read_kalibr(p)
    assert str(p) in str(err.value)
