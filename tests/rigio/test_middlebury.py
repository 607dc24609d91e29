"""Middlebury calib.txt import, checked against the real files and their PROVENANCE values."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.errors import RigFileError
from stereodist.rigio.middlebury import (
    parse_calib_txt,
    read_calib_txt,
    read_middlebury,
    read_pfm,
)

# PROVENANCE.md of ../shared/data/middlebury: f px, baseline mm, doffs px, ndisp, size
PROVENANCE = {
    "Adirondack_MiddEval3_Q": (1038.018, 176.252, 53.271, 73, (718, 496)),
    "Motorcycle_MiddEval3_Q": (999.421, 193.001, 32.778, 70, (741, 497)),
}
OFFICIAL = """cam0=[1038.018 0 322.037; 0 1038.018 243.393; 0 0 1]
cam1=[1038.018 0 375.308; 0 1038.018 243.393; 0 0 1]
doffs=53.271
baseline=176.252
width=718
height=496
ndisp=73
isint=0
vmin=8
vmax=65
dyavg=0.184
dymax=0.423
"""


@pytest.mark.shared_data
@pytest.mark.parametrize("scene", sorted(PROVENANCE))
def test_shared_files_parse_to_provenance_values(shared_data, scene) -> None:
    f, b, doffs, ndisp, size = PROVENANCE[scene]
    rig = read_middlebury(shared_data / "middlebury" / scene / "calib.txt")
    assert rig.left.fx == f and rig.right.fy == f
    assert rig.baseline_mm == b
    np.testing.assert_array_equal(rig.R, np.eye(3))
    np.testing.assert_array_equal(rig.T, [-b, 0, 0])
    assert rig.image_size == size
    assert rig.meta["doffs_px"] == doffs and rig.meta["ndisp"] == ndisp
    assert rig.right.cx - rig.left.cx == pytest.approx(doffs, abs=1e-9)
    assert rig.rectification.baseline_mm == pytest.approx(b, rel=1e-12)


@pytest.mark.shared_data
def test_whitespace_variant_equals_official_text(shared_data) -> None:
    spaced = read_calib_txt(shared_data / "middlebury" / "Adirondack_MiddEval3_Q" / "calib.txt")
    official = parse_calib_txt(OFFICIAL)
    np.testing.assert_array_equal(spaced.cam0, official.cam0)
    np.testing.assert_array_equal(spaced.cam1, official.cam1)
    assert (spaced.doffs, spaced.baseline_mm, spaced.width, spaced.height) == (
        official.doffs, official.baseline_mm, official.width, official.height,
    )  # fmt: skip
    assert spaced.extras == official.extras


@pytest.mark.shared_data
@pytest.mark.parametrize("scene", sorted(PROVENANCE))
def test_q_turns_gt_disparity_into_middlebury_depth(shared_data, scene) -> None:
    import cv2

    d = shared_data / "middlebury" / scene
    calib = read_calib_txt(d / "calib.txt")
    rig = read_middlebury(d)
    disp = read_pfm(d / "disp0GT.pfm")
    assert disp.shape == (calib.height, calib.width)
    ok = np.isfinite(disp)
    assert ok.mean() > 0.95  # PROVENANCE: 99.7 % / 97.9 % finite
    # GT disparities lie in [vmin, vmax] (PROVENANCE: 9.46-63.05 / 9.18-62.88)
    assert calib.extras["vmin"] - 1 <= disp[ok].min() and disp[ok].max() <= calib.extras["vmax"]
    # row order: the invalid pixels (mask 0, a top-to-bottom PNG) are exactly the unknown ones
    mask = cv2.imread(str(d / "mask0nocc.png"), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(mask == 0, ~ok)
    xyz = cv2.reprojectImageTo3D(np.where(ok, disp, 0).astype(np.float32), rig.rectification.Q)
    Z_q = xyz[..., 2][ok]
    Z_ref = calib.baseline_mm * calib.f_px / (disp[ok].astype(np.float64) + calib.doffs)
    # float32 arithmetic in reprojectImageTo3D: ~1e-6 relative
    np.testing.assert_allclose(Z_q, Z_ref, rtol=2e-6)
    assert 1400 < Z_ref.min() and Z_ref.max() < 4700  # PROVENANCE: ~1.57-4.60 m
    np.testing.assert_allclose(calib.depth_mm(disp[ok]), Z_ref, rtol=1e-12)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (OFFICIAL.replace("baseline=176.252\n", ""), "missing baseline"),
        (OFFICIAL.replace("0 0 1]\ncam1", "0 0]\ncam1"), "cam0"),
        (OFFICIAL.replace("doffs=53.271", "doffs=12"), "doffs"),
        (OFFICIAL.replace("width=718", "width=abc"), "width"),
        (OFFICIAL + "garbage line\n", "line 13"),
    ],
)
def test_malformed_calib_names_file_and_problem(tmp_path, text, problem) -> None:
    p = tmp_path / "calib.txt"
    p.write_text(text)
    with pytest.raises(RigFileError, match=problem) as err:
        read_middlebury(p)
    assert str(p) in str(err.value)
