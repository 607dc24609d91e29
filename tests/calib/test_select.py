"""Diverse subset selection: one pick per distinct pose, blurred/incomplete pairs skipped."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stereodist.boards import Chessboard
from stereodist.calib.quality import PairQuality, view_quality
from stereodist.calib.select import select_diverse
from stereodist.errors import InputError
from stereodist.sim import calibration_poses, seed_rig

BOARD = Chessboard(inner=(9, 6), square_mm=10.0)


def _pair(rig, R, t, sharpness=0.4):
    X = BOARD.object_points() @ R.T + t
    qL, qR = rig.left.project(X), rig.right.project(X @ rig.R.T + rig.T)
    ids = np.arange(BOARD.n_corners)
    return PairQuality(
        view_quality(qL, ids, BOARD, rig.image_size, sharpness=sharpness),
        view_quality(qR, ids, BOARD, rig.image_size, sharpness=sharpness),
    )


@pytest.fixture(scope="module")
def clustered():
    """12 distinct poses, each captured 4 times with sub-mm jitter (a slow hand)."""
    rig = seed_rig()
    rng = np.random.default_rng(7)
    poses = calibration_poses(rig, BOARD, n=12, seed=11)
    pairs, cluster = [], []
    for c, (R, t) in enumerate(poses):
        for _ in range(4):
            pairs.append(_pair(rig, R, t + rng.normal(0, 0.3, 3), sharpness=rng.uniform(0.3, 0.5)))
            cluster.append(c)
    order = rng.permutation(len(pairs))
    return [pairs[i] for i in order], [cluster[i] for i in order]


def test_one_pick_per_distinct_pose(clustered) -> None:
    pairs, cluster = clustered
    chosen, skipped = select_diverse(pairs, 12)
    assert skipped == []
    assert sorted(cluster[i] for i in chosen) == list(range(12))


def test_sharpest_of_near_duplicates_is_kept(clustered) -> None:
    pairs, cluster = clustered
    chosen, _ = select_diverse(pairs, 12)
    for i in chosen:
        mates = [k for k in range(len(pairs)) if cluster[k] == cluster[i]]
        assert pairs[i].sharpness == max(pairs[k].sharpness for k in mates)


def test_blurred_incomplete_and_missing_are_skipped(clustered) -> None:
    pairs, _ = clustered
    p = list(pairs[:10])
    blurred = dataclasses.replace(p[2], left=dataclasses.replace(p[2].left, sharpness=0.05))
    soft = dataclasses.replace(p[3], right=dataclasses.replace(p[3].right, sharpness=0.2))
    partial = dataclasses.replace(p[4], right=dataclasses.replace(p[4].right, complete=False))
    p[2], p[3], p[4], p[5] = blurred, soft, partial, None
    chosen, skipped = select_diverse(p, 10)
    reasons = dict(skipped)
    assert set(reasons) == {2, 3, 4, 5}
    assert reasons[2].startswith("blurred") and reasons[3].startswith("blurred")
    assert reasons[4] == "board incomplete in the right image"
    assert reasons[5] == "board not found in both images"
    assert sorted(chosen) == [0, 1, 6, 7, 8, 9]
    chosen, skipped = select_diverse(p, 10, require_complete=False)
    assert 4 in chosen


def test_n_larger_than_candidates_and_bad_n(clustered) -> None:
    pairs, _ = clustered
    assert len(select_diverse(pairs[:5], 40)[0]) == 5
    with pytest.raises(InputError):
        select_diverse(pairs, 0)
