"""OpenCV FileStorage rig files: round trips both ways, and a specific error per defect."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereodist.errors import RigFileError
from stereodist.rig import Rectification, StereoRig
from tests.test_rig import make_rig


def with_rect(rig: StereoRig) -> StereoRig:
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        rig.left.K,
        rig.left.dist,
        rig.right.K,
        rig.right.dist,
        rig.image_size,
        rig.R,
        rig.T.reshape(3, 1),
        alpha=0,
    )
    rect = Rectification(
        R1=R1, R2=R2, P1=P1, P2=P2, Q=Q, image_size=(600, 440), crop=(10, 12, 600, 440), scale=1.0
    )
    return rig.replace(
        rectification=rect, sigma={"fx_left": 0.4, "baseline_mm": 0.05}, meta={"pairs_used": 40}
    )


@pytest.mark.parametrize("ext", [".yaml", ".xml", ".yml"])
def test_round_trip_field_by_field(tmp_path: Path, ext: str) -> None:
    rig = with_rect(make_rig())
    path = tmp_path / f"rig{ext}"
    rig.save(path)
    back = StereoRig.load(path)
    for a, b in ((rig.left, back.left), (rig.right, back.right)):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        assert a.image_size == b.image_size
    np.testing.assert_array_equal(rig.R, back.R)
    np.testing.assert_array_equal(rig.T, back.T)
    assert back.rms_px == rig.rms_px
    assert back.sigma == rig.sigma and back.meta == rig.meta
    for name in ("R1", "R2", "P1", "P2", "Q"):
        np.testing.assert_array_equal(
            getattr(rig.rectification, name), getattr(back.rectification, name)
        )
    assert back.rectification.crop == (10, 12, 600, 440)
    assert back.rectification.image_size == (600, 440)


def test_our_file_reads_in_plain_filestorage(tmp_path: Path) -> None:
    rig = make_rig()
    path = tmp_path / "rig.yaml"
    rig.save(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    np.testing.assert_array_equal(fs.getNode("M1").mat(), rig.left.K)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), rig.T)
    assert fs.getNode("units").string() == "mm"
    assert int(fs.getNode("image_width").real()) == 640
    fs.release()


def test_file_written_by_plain_filestorage_loads(tmp_path: Path) -> None:
    """A file as OpenCV's stereo sample writes it (plus an image size) loads."""
    rig = make_rig()
    path = tmp_path / "foreign.xml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("imageSize", np.array([[640, 480]], dtype=np.int32))
    for k, v in (
        ("M1", rig.left.K),
        ("D1", rig.left.dist.reshape(1, -1)),
        ("M2", rig.right.K),
        ("D2", rig.right.dist.reshape(1, -1)),
        ("R", rig.R),
        ("T", rig.T.reshape(3, 1)),
    ):
        fs.write(k, v)
    fs.release()
    back = StereoRig.load(path)
    np.testing.assert_array_equal(back.T, rig.T)
    assert back.image_size == (640, 480)


def _write_text(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "mutate, match",
    [
        (
            lambda t: t.replace("image_width: 640\n", "").replace("image_height: 480\n", ""),
            "no image size",
        ),
        (
            lambda t: t.replace("stereodist_format_version: 1", "stereodist_format_version: 9"),
            "unknown format version 9",
        ),
        (lambda t: t[: len(t) // 2], "truncated|missing node|malformed"),
        (
            lambda t: t.replace(
                "M2: !!opencv-matrix\n   rows: 3\n   cols: 3",
                "M2: !!opencv-matrix\n   rows: 1\n   cols: 9",
            ),
            "M2.*shape",
        ),
        (lambda t: t.replace("units: mm", "units: furlong"), "unknown units"),
    ],
)
def test_defective_files_name_file_and_problem(tmp_path: Path, mutate, match: str) -> None:
    good = tmp_path / "good.yaml"
    make_rig().save(good)
    bad = _write_text(tmp_path, mutate(good.read_text()))
    with pytest.raises(RigFileError, match=match) as info:
        StereoRig.load(bad)
    assert str(bad) in str(info.value)


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(RigFileError, match="no such file"):
        StereoRig.load(tmp_path / "nope.yaml")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(RigFileError, match="empty"):
        StereoRig.load(tmp_path / "empty.yaml")


def test_inconsistent_E_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "rig.yaml"
    rig = make_rig()
    rig.save(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    nodes = {k: fs.getNode(k) for k in ("M1", "D1", "M2", "D2", "R", "T")}
    mats = {k: v.mat() for k, v in nodes.items()}
    fs.release()
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    for k, v in mats.items():
        fs.write(k, v)
    fs.write("E", np.eye(3))
    fs.release()
    with pytest.raises(RigFileError, match="'E' is inconsistent"):
        StereoRig.load(path)


def _cov(n: int = 4, seed: int = 3) -> tuple[list[str], np.ndarray]:
    A = np.random.default_rng(seed).normal(size=(n, n))
    return ["fx_left", "cx_left", "tx_mm", "rz"][:n], A @ A.T + n * np.eye(n)


@pytest.mark.parametrize("ext", [".yaml", ".xml"])
def test_covariance_field_round_trip(tmp_path: Path, ext: str) -> None:
    from stereodist.rig import ParameterCovariance

    names, C = _cov()
    cov = ParameterCovariance(tuple(names), C).inflated([1.0, 2.5, 3.0, 1.5])
    rig = make_rig().replace(covariance=cov)
    rig.save(tmp_path / f"rig{ext}")
    back = StereoRig.load(tmp_path / f"rig{ext}").covariance
    assert back is not None and back.names == tuple(names) and back.basis == "cross_validated"
    np.testing.assert_allclose(back.matrix, cov.matrix, rtol=1e-12)
    # the pixel-noise part is recovered exactly: matrix = F C F with F = diag(factors)
    np.testing.assert_allclose(back.pixel_noise().matrix, C, rtol=1e-12)
    assert back.sigma()["tx_mm"] == pytest.approx(3.0 * np.sqrt(C[2, 2]))


@pytest.mark.parametrize("layout", ["calib", "dict"])
def test_old_files_with_covariance_in_meta_json_still_read(tmp_path: Path, layout: str) -> None:
    """Files written before the typed field kept the covariance as JSON in meta_json."""
    names, C = _cov()
    meta = (
        {"covariance": C.tolist(), "covariance_names": names, "pairs_used": 9}
        if layout == "calib"
        else {"covariance": {"names": names, "matrix": C.tolist()}, "pairs_used": 9}
    )
    make_rig().save(tmp_path / "old.yaml")
    fs = cv2.FileStorage(str(tmp_path / "old.yaml"), cv2.FILE_STORAGE_APPEND)
    fs.write("meta_json", json.dumps(meta))  # the old layout, written as the old writer did
    fs.release()
    back = StereoRig.load(tmp_path / "old.yaml")
    assert back.covariance is not None and back.covariance.names == tuple(names)
    np.testing.assert_allclose(back.covariance.matrix, C)
    assert back.meta == {"pairs_used": 9}  # moved out of the free-form field
