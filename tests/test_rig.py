"""The rig model: validation, derived matrices (E, F) against their definitions."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.rig import Camera, StereoRig

K = np.array([[350.0, 0, 319.5], [0, 351.0, 239.5], [0, 0, 1]])


def make_rig() -> StereoRig:
    cam = Camera(K=K, dist=np.array([-0.3, 0.1, 0.001, -0.0005, -0.02]), image_size=(640, 480))
    R = cv2.Rodrigues(np.array([0.004, -0.006, 0.002]))[0]
    return StereoRig(left=cam, right=cam, R=R, T=np.array([-55.0, 0.4, -0.8]), rms_px=0.2)


def test_baseline_and_epipolar_constraint() -> None:
    rig = make_rig()
    assert rig.baseline_mm == pytest.approx(np.linalg.norm([-55.0, 0.4, -0.8]))
    rng = np.random.default_rng(0)
    X_L = rng.uniform([-40, -30, 80], [40, 30, 250], size=(20, 3))
    X_R = X_L @ rig.R.T + rig.T
    qL = X_L[:, :2] / X_L[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2]
    qR = X_R[:, :2] / X_R[:, 2:] * [K[0, 0], K[1, 1]] + K[:2, 2]
    hL = np.c_[qL, np.ones(20)]
    hR = np.c_[qR, np.ones(20)]
    res = np.einsum("ni,ij,nj->n", hR, rig.F, hL)
    assert np.abs(res).max() < 1e-9


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"K": np.eye(2)}, "K: expected shape"),
        ({"dist": np.zeros(3)}, "dist: expected"),
        ({"image_size": (0, 480)}, "image_size"),
        ({"K": np.array([[-1.0, 0, 1], [0, 1, 1], [0, 0, 1]])}, "positive"),
    ],
)
def test_camera_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    args = {"K": K, "dist": np.zeros(5), "image_size": (640, 480)} | kwargs
    with pytest.raises(InputError, match=match):
        Camera(**args)


def test_rig_rejects_non_rotation_and_zero_baseline() -> None:
    rig = make_rig()
    with pytest.raises(InputError, match="rotation"):
        rig.replace(R=np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(InputError, match="baseline is zero"):
        rig.replace(T=np.zeros(3))
