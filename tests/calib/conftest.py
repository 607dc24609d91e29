"""Fixtures of the calibration tests: rendered calibration sets made once per session.

The "seed-like" set is rendered with an independent rig variant (``seed_rig(variant=3)``:
f ≈ 350 px, strong barrel distortion, ~55 mm baseline, slightly different L/R
intrinsics) and the default effects (noise σ = 2 DN, blur, vignetting, exposure
difference): 40 pairs of the 10x7-square, 10 mm board at 10-22 cm, as in issue 2's
"Done when".
"""

from __future__ import annotations

import pytest

from stereodist.boards import Chessboard
from stereodist.rig import StereoRig
from stereodist.sim import render_calibration_set, seed_rig

SEED_VARIANT = 3


@pytest.fixture(scope="session")
def seed_board() -> Chessboard:
    return Chessboard(inner=(9, 6), square_mm=10.0)


@pytest.fixture(scope="session")
def true_rig() -> StereoRig:
    return seed_rig(variant=SEED_VARIANT)


@pytest.fixture(scope="session")
def seed_set(true_rig, seed_board):
    """40 rendered pairs (``CalibrationSet``) of the seed-like rig."""
    return render_calibration_set(true_rig, seed_board, n=40, seed=1, workers=2)


@pytest.fixture(scope="session")
def seed_pairs(seed_set) -> list:
    return [(p.left, p.right) for p in seed_set.pairs]


@pytest.fixture(scope="session")
def seed_result(seed_pairs, seed_board):
    """The default calibration of the 40 seed-like pairs."""
    from stereodist.calib.solve import calibrate_images

    return calibrate_images(seed_pairs, seed_board, workers=2)
