"""Corner detection against the simulator's exact truth, canonical order, ChArUco."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from stereodist.boards import CharucoBoard, Chessboard
from stereodist.calib.detect import (
    _grid_neighbour_distance,
    canonical_order,
    detect_board,
    grid_consistency,
    refine_corners,
)
from stereodist.errors import BoardNotFoundError
from stereodist.sim import CharucoTarget, render_pair


def _errors(seed_set, **kw):
    errs = []
    for p in seed_set.pairs[:20]:
        tr = p.truth["board"]
        for img, px in ((p.left, tr.px_left), (p.right, tr.px_right)):
            d = detect_board(img, seed_set.board, **kw)
            errs.append(np.linalg.norm(d.corners - px[d.ids], axis=1))
    return np.concatenate(errs)


class TestChessboard:
    def test_corners_match_truth(self, seed_set):
        e = _errors(seed_set)
        # noise 2 DN + blur at 15-35 px squares: measured RMS 0.04 px, max 0.18 px
        # (docs/calibration.md); 0.06 / 0.3 px leave margin for other renders
        assert np.sqrt(np.mean(e**2)) < 0.06
        assert e.max() < 0.3

    def test_textbook_window_is_worse(self, seed_set):
        # OpenCV's (11, 11) window reaches the neighbouring corners on 15-px squares:
        # the same initial corners refined both ways, no checks afterwards
        b = seed_set.board
        ids = np.arange(b.n_corners)
        err = {"adaptive": [], "textbook": []}
        for p in seed_set.pairs[:20]:
            g = cv2.cvtColor(p.left, cv2.COLOR_BGR2GRAY)
            found, c = cv2.findChessboardCorners(g, b.inner)
            if not found:
                continue
            c = canonical_order(g, np.asarray(c, float).reshape(-1, 2), b.inner)
            nd = _grid_neighbour_distance(c, ids, b.inner[0])
            px = p.truth["board"].px_left
            for key, fixed in (("adaptive", None), ("textbook", 11)):
                r, _, _ = refine_corners(g, c, nd, fixed_half_window=fixed)
                err[key].append(np.linalg.norm(r - px, axis=1))
        rms = {k: float(np.sqrt(np.mean(np.concatenate(v) ** 2))) for k, v in err.items()}
        # measured: adaptive ~0.04 px, textbook > 1 px (corners pulled onto neighbours)
        assert rms["adaptive"] < 0.08
        assert rms["textbook"] > 5 * rms["adaptive"]

    def test_window_adapts_to_square_size(self, seed_set):
        p = seed_set.pairs[0]
        d = detect_board(p.left, seed_set.board)
        spacing = np.linalg.norm(np.diff(d.corners.reshape(6, 9, 2), axis=1), axis=2).min()
        # half-window 0.35 x neighbour distance: the window never reaches a neighbour
        assert (2 * d.half_window + 1).max() < 2 * max(spacing, 2 / 0.35) + 1
        assert d.half_window.min() >= 2

    @pytest.mark.parametrize("k", [0, 7, 21])
    def test_order_is_canonical_under_180_degree_rotation(self, seed_set, k):
        p = seed_set.pairs[k]
        tr = p.truth["board"]
        for img, px in ((p.left, tr.px_left), (p.right, tr.px_right)):
            rot = np.ascontiguousarray(img[::-1, ::-1])
            h, w = img.shape[:2]
            px_rot = np.stack([w - 1 - px[:, 0], h - 1 - px[:, 1]], axis=1)
            d = detect_board(rot, seed_set.board)
            # corner k is still board corner k (not the 180°-rotated labelling)
            assert np.abs(d.corners - px_rot[d.ids]).max() < 0.5

    def test_canonical_order_undoes_opencv_reversal(self, seed_set):
        p = seed_set.pairs[3]
        g = cv2.cvtColor(p.left, cv2.COLOR_BGR2GRAY)
        px = p.truth["board"].px_left
        fixed = canonical_order(g, px[::-1].copy(), seed_set.board.inner)
        np.testing.assert_allclose(fixed, px)

    def test_left_right_same_order(self, seed_result, seed_set):
        # with the canonical order both sides match the truth of the same corners
        for d in seed_result.detections[:10]:
            tr = seed_set.pairs[d.index].truth["board"]
            assert np.abs(d.left.corners - tr.px_left[d.left.ids]).max() < 0.5
            assert np.abs(d.right.corners - tr.px_right[d.right.ids]).max() < 0.5

    def test_boardless_frame_fails_fast(self):
        rng = np.random.default_rng(0)
        img = np.clip(128 + rng.normal(0, 8, (480, 640)), 0, 255).astype(np.uint8)
        t0 = time.perf_counter()
        with pytest.raises(BoardNotFoundError, match="no board"):
            detect_board(img, Chessboard((9, 6), 10.0))
        ours = time.perf_counter() - t0
        # Baseline in the same run (a ratio, not an absolute time: the machine is
        # shared): the plain detector without FAST_CHECK spends ~0.9 s on such a frame
        # (FACTS.md), ours ~0.02-0.2 s. Failing fast means at most half the baseline.
        t0 = time.perf_counter()
        found, _ = cv2.findChessboardCorners(img, (9, 6))
        plain = time.perf_counter() - t0
        assert not found
        assert ours < 0.5 * plain, (ours, plain)

    def test_grid_consistency_flags_a_moved_corner(self, seed_set):
        px = seed_set.pairs[0].truth["board"].px_left.copy()
        ids = np.arange(54)
        # exact corners: a 5x5-neighbourhood homography follows the distortion to
        # ~0.3 px at the image edge (the drop threshold is 0.1 x spacing, >= 1 px)
        assert np.nanmax(grid_consistency(px, ids, 9)) < 0.5
        px[20] += (2.0, 0.0)
        off = grid_consistency(px, ids, 9)
        assert np.nanargmax(off) == 20 and off[20] > 1.5

    def test_blur_lowers_sharpness(self, seed_set):
        img = seed_set.pairs[0].left
        sharp = detect_board(img, seed_set.board)
        blurred = detect_board(cv2.GaussianBlur(img, (0, 0), 2.0), seed_set.board)
        assert blurred.edge_width_px > 1.8 * sharp.edge_width_px
        assert blurred.sharpness < sharp.sharpness


class TestCharuco:
    def test_partly_out_of_view(self, true_rig):
        from stereodist.sim import pose_facing

        board = CharucoBoard((10, 7), 10.0, 7.0, "4x4_50")
        # board centre near the left image edge at 12 cm: part of it is outside
        pose = pose_facing((-70.0, 0.0, 120.0), anchor_obj=(50.0, 35.0), tilt_y_deg=15)
        pair = render_pair(true_rig, [(CharucoTarget(board), pose)], seed=3)
        tr = pair.truth["board"]
        d = detect_board(pair.left, board)
        assert not d.complete and d.n >= 12
        truth = dict(zip(tr.ids.tolist(), tr.px_left, strict=True))
        err = np.array(
            [np.linalg.norm(c - truth[i]) for c, i in zip(d.corners, d.ids, strict=True)]
        )
        assert np.all(tr.in_left[np.searchsorted(tr.ids, d.ids)])
        # same budget as the chessboard (ChArUco corners refine the same way)
        assert np.sqrt(np.mean(err**2)) < 0.08 and err.max() < 0.3


class TestRealImages:
    def test_bouguet_all_corners(self, shared_data):
        b = Chessboard((9, 6), 30.0)
        files = sorted((shared_data / "opencv_stereo_chessboard").glob("*.jpg"))
        assert len(files) == 26
        for f in files:
            d = detect_board(cv2.imread(str(f)), b)
            assert d.n >= 52, f.name
