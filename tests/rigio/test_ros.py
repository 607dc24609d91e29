"""ROS camera_info export/import: field-by-field round trips, units, tarball layout, errors."""

from __future__ import annotations

import tarfile

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError, RigFileError
from stereodist.rig import Camera, StereoRig
from stereodist.rigio.ros import (
    TARBALL_NAME,
    q_from_projections,
    read_camera_info,
    read_ros,
    write_ros,
)


@pytest.fixture
def rig() -> StereoRig:
    """A rig like the seed's: different L/R intrinsics, strong barrel, small misalignment."""
    left = Camera(
        K=np.array([[351.2, 0, 322.4], [0, 350.7, 238.9], [0, 0, 1]]),
        dist=np.array([-0.31, 0.11, 4e-4, -3e-4, -0.018]),
        image_size=(640, 480),
    )
    right = Camera(
        K=np.array([[348.9, 0, 317.1], [0, 349.3, 241.6], [0, 0, 1]]),
        dist=np.array([-0.30, 0.10, -2e-4, 5e-4, -0.015]),
        image_size=(640, 480),
    )
    R = cv2.Rodrigues(np.array([0.004, -0.009, 0.003]))[0]
    return StereoRig(left=left, right=right, R=R, T=np.array([-57.3, 0.42, -0.8]))


def test_round_trip_field_by_field(rig: StereoRig, tmp_path) -> None:
    write_ros(rig, tmp_path)
    back = read_ros([tmp_path / "left.yaml", tmp_path / "right.yaml"])
    # values are written with repr(): exact up to the rectification algebra (~1e-12 relative)
    for a, b in ((rig.left, back.left), (rig.right, back.right)):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        assert a.image_size == b.image_size
    np.testing.assert_allclose(back.R, rig.R, atol=1e-12)
    np.testing.assert_allclose(back.T, rig.T, atol=1e-9)  # mm
    assert back.baseline_mm == pytest.approx(rig.baseline_mm, rel=1e-12)
    rect = back.rectification
    assert rect is not None and rect.image_size == rig.image_size
    ref = cv2.stereoRectify(
        rig.left.K, rig.left.dist, rig.right.K, rig.right.dist, rig.image_size,
        rig.R, rig.T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0,
    )  # fmt: skip
    for name, m in zip(("R1", "R2", "P1", "P2", "Q"), ref[:5], strict=True):
        np.testing.assert_allclose(getattr(rect, name), m, rtol=1e-12, atol=1e-9, err_msg=name)
    assert back.meta["camera_names"] == ["stereodist/left", "stereodist/right"]


def test_p2_translation_is_in_metres(rig: StereoRig, tmp_path) -> None:
    import yaml

    write_ros(rig, tmp_path)
    doc = yaml.safe_load((tmp_path / "right.yaml").read_text())
    P2 = np.array(doc["projection_matrix"]["data"]).reshape(3, 4)
    # ROS (REP 103): P2[0,3] = -fx' * B with B in metres; our rig's B is 57.3.. mm
    assert P2[0, 3] / P2[0, 0] == pytest.approx(-rig.baseline_mm / 1000.0, rel=1e-9)
    assert doc["distortion_model"] == "plumb_bob"
    assert doc["distortion_coefficients"]["cols"] == 5


def test_tarball_has_camera_calibration_layout(rig: StereoRig, tmp_path) -> None:
    png = cv2.imencode(".png", np.zeros((4, 4), np.uint8))[1].tobytes()
    write_ros(rig, tmp_path, images=[(png, png), (png, png)])
    with tarfile.open(tmp_path / TARBALL_NAME) as tf:
        names = set(tf.getnames())
    assert names == {
        "left.yaml", "right.yaml", "ost.txt",
        "left-0000.png", "right-0000.png", "left-0001.png", "right-0001.png",
    }  # fmt: skip
    back = read_ros(tmp_path / TARBALL_NAME)
    np.testing.assert_allclose(back.T, rig.T, atol=1e-9)
    ost = (tmp_path / "ost.txt").read_text()
    assert ost.count("# oST version 5.0 parameters") == 2
    assert "[stereodist/left]" in ost and "[stereodist/right]" in ost
    # directory form reads the same
    assert read_ros(tmp_path).baseline_mm == pytest.approx(rig.baseline_mm, rel=1e-12)


def test_q_from_projections_matches_opencv(rig: StereoRig) -> None:
    ref = cv2.stereoRectify(
        rig.left.K,
        rig.left.dist,
        rig.right.K,
        rig.right.dist,
        rig.image_size,
        rig.R,
        rig.T.reshape(3, 1),
        flags=0,
        alpha=0.0,
    )  # fmt: skip  (flags=0: cx1 != cx2, the general Q)
    np.testing.assert_allclose(q_from_projections(ref[2], ref[3]), ref[4], rtol=1e-12, atol=1e-12)


def test_rational_model_round_trips(rig: StereoRig, tmp_path) -> None:
    d8 = np.array([-0.3, 0.1, 1e-4, -1e-4, -0.01, 0.02, 0.001, -0.003])
    r8 = rig.replace(
        left=Camera(K=rig.left.K, dist=d8, image_size=(640, 480)),
        right=Camera(K=rig.right.K, dist=d8 * 0.9, image_size=(640, 480)),
    )
    write_ros(r8, tmp_path, tarball=False)
    info = read_camera_info(tmp_path / "left.yaml")
    np.testing.assert_array_equal(info.camera.dist, d8)
    assert "rational_polynomial" in (tmp_path / "left.yaml").read_text()


def test_unsupported_distortion_is_an_input_error(rig: StereoRig, tmp_path) -> None:
    d12 = np.zeros(12)
    bad = rig.replace(left=Camera(K=rig.left.K, dist=d12, image_size=(640, 480)))
    bad = bad.replace(right=Camera(K=rig.right.K, dist=d12, image_size=(640, 480)))
    with pytest.raises(InputError, match="12"):
        write_ros(bad, tmp_path)


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda s: s.replace("image_width: 640\n", ""), "image_width"),
        (
            lambda s: s.replace("distortion_model: plumb_bob", "distortion_model: equidistant"),
            "equidistant",
        ),
        (lambda s: s.replace("  cols: 4\n", "  cols: 3\n"), "projection_matrix"),
        (lambda s: s[: len(s) // 2] + "\n  data: [1, 2", "YAML"),
    ],
)
def test_malformed_file_names_file_and_problem(rig, tmp_path, edit, problem) -> None:
    write_ros(rig, tmp_path, tarball=False)
    p = tmp_path / "left.yaml"
    p.write_text(edit(p.read_text()))
    with pytest.raises(RigFileError, match=problem) as err:
        read_ros([p, tmp_path / "right.yaml"])
    assert str(p) in str(err.value)


def test_missing_file_and_tarball_without_yaml(tmp_path) -> None:
    with pytest.raises(RigFileError, match="no such file"):
        read_ros([tmp_path / "l.yaml", tmp_path / "r.yaml"])
    t = tmp_path / "x.tar.gz"
    with tarfile.open(t, "w:gz"):
        pass
    with pytest.raises(RigFileError, match=r"no left\.yaml"):
        read_ros(t)
