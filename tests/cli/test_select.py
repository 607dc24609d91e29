"""``stereodist select`` on real image files and real video files (cv2.VideoCapture).

The pairs are pinhole views of a printed board (the ``pattern`` layout rasterised and
warped by the exact plane-to-image homography of each camera), which OpenCV detects
like any photo; a few are blurred or duplicated on purpose, so the selection's truth
is known.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereodist.boards import Chessboard
from stereodist.calib.pattern import layout
from stereodist.cli.main import main
from stereodist.sim import pose_facing, seed_rig

BOARD = Chessboard(inner=(9, 6), square_mm=10.0)
PX_PER_MM = 8.0


def _board_raster() -> tuple[np.ndarray, tuple[float, float]]:
    page = layout(BOARD)
    ox, oy = page.board_origin_mm
    pad = 15.0  # white margin around the grid (mm)
    w = round((BOARD.size_mm[0] + 2 * pad) * PX_PER_MM)
    h = round((BOARD.size_mm[1] + 2 * pad) * PX_PER_MM)
    img = np.full((h, w), 255, np.uint8)
    for r in page.squares:
        x0 = round((r.x - ox + pad) * PX_PER_MM)
        y0 = round((r.y - oy + pad) * PX_PER_MM)
        img[y0 : y0 + round(r.w * PX_PER_MM), x0 : x0 + round(r.h * PX_PER_MM)] = 0
    return img, (pad, pad)


def _view(raster, pad, K, R, t, size) -> np.ndarray:
    # board mm -> raster px: u = (X + pad) * k - 0.5 (pixel centres at integers)
    A = np.array(
        [
            [PX_PER_MM, 0, pad[0] * PX_PER_MM - 0.5],
            [0, PX_PER_MM, pad[1] * PX_PER_MM - 0.5],
            [0, 0, 1],
        ]
    )
    H = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ np.linalg.inv(A)
    img = cv2.warpPerspective(raster, H, size, flags=cv2.INTER_AREA, borderValue=200)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def _poses(rig, n: int) -> list:
    """n distinct, seeded poses whose whole board is inside both (pinhole) images."""
    rng = np.random.default_rng(5)
    out = []
    w, h = rig.image_size
    while len(out) < n:
        z = rng.uniform(150, 250)
        R, t = pose_facing(
            [30 + rng.uniform(-0.25, 0.25) * z, rng.uniform(-0.2, 0.2) * z, z],
            tilt_x_deg=rng.uniform(-35, 35),
            tilt_y_deg=rng.uniform(-35, 35),
            roll_deg=rng.uniform(-20, 20),
            anchor_obj=(50, 35),
        )
        X = BOARD.object_points() @ R.T + t
        ok = True
        for K, Y in ((rig.left.K, X), (rig.right.K, X @ rig.R.T + rig.T)):
            q = (Y / Y[:, 2:]) @ K.T
            ok &= bool(
                np.all((q[:, 0] > 25) & (q[:, 0] < w - 25) & (q[:, 1] > 25) & (q[:, 1] < h - 25))
            )
        if ok:
            out.append((R, t))
    return out


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """10 distinct poses; pose 0 also twice more (duplicates); pair 3 blurred; 1 boardless."""
    rig = seed_rig()
    raster, pad = _board_raster()
    poses = _poses(rig, 10)
    seq = [*range(10), 0, 0]
    d = tmp_path_factory.mktemp("capture")
    rng = np.random.default_rng(0)
    pairs = []
    for k, p in enumerate(seq):
        R, t = poses[p]
        L = _view(raster, pad, rig.left.K, R, t, rig.image_size)
        Rr, tr = rig.R @ R, rig.R @ t + rig.T
        Rt = _view(raster, pad, rig.right.K, Rr, tr, rig.image_size)
        if k == 3:
            L, Rt = cv2.GaussianBlur(L, (0, 0), 1.5), cv2.GaussianBlur(Rt, (0, 0), 1.5)
        if k in (10, 11):  # the same pose again, slightly noisier: not new information
            L = cv2.add(L, rng.integers(0, 3, L.shape, dtype=np.uint8))
        pairs.append((L, Rt))
    pairs.append((np.full_like(pairs[0][0], 128), np.full_like(pairs[0][0], 128)))
    for k, (L, Rt) in enumerate(pairs):
        cv2.imwrite(str(d / f"left_{k:02d}.png"), L)
        cv2.imwrite(str(d / f"right_{k:02d}.png"), Rt)
    return d, pairs


def test_select_from_files(capture, tmp_path, capsys) -> None:
    d, _ = capture
    out = tmp_path / "sel"
    argv = ["select", "--left", f"{d}/left_*.png", "--right", f"{d}/right_*.png",
            "--inner", "9x6", "-n", "9", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    info = json.loads((out / "selection.json").read_text())
    picked = sorted(int(p["pair"][0][-6:-4]) for p in info["selected"])
    # 9 distinct sharp poses exist (0-2, 4-9); duplicates 10, 11 and blurred 3 lose
    assert picked == [0, 1, 2, 4, 5, 6, 7, 8, 9]
    reasons = {int(s["pair"][0][-6:-4]): s["reason"] for s in info["skipped"]}
    assert reasons[3].startswith("blurred") and "no board" in reasons[12]
    lefts = sorted(p.name for p in (out / "left").iterdir())
    rights = sorted(p.name for p in (out / "right").iterdir())
    assert len(lefts) == 9 and [n.replace("right", "left") for n in rights] == lefts
    text = capsys.readouterr().out
    assert "selected 9 pairs" in text and "calibrate with: stereodist calibrate" in text


def test_select_from_videos(capture, tmp_path, capsys) -> None:
    _, pairs = capture
    paths = []
    for side in (0, 1):
        p = tmp_path / f"{'LR'[side]}.avi"
        vw = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
        assert vw.isOpened()
        for pair in pairs:
            vw.write(pair[side])
        vw.release()
        paths.append(str(p))
    out = tmp_path / "vsel"
    argv = ["select", "--left-video", paths[0], "--right-video", paths[1], "--inner", "9x6",
            "-n", "4", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    written = sorted((out / "left").glob("*.png"))
    assert len(written) == 4
    frame = cv2.imread(str(written[0]))
    assert frame.shape == (480, 640, 3)
    assert "13 pairs read" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv",
    [
        ["select", "--left", "{tmp}/none_*.png", "--right", "{tmp}/none_*.png", "--inner", "9x6"],
        ["select", "--left", "{tmp}/x*.png", "--inner", "9x6"],
        [
            "select",
            "--left-video",
            "{tmp}/missing.avi",
            "--right-video",
            "{tmp}/m.avi",
            "--inner",
            "9x6",
        ],
        ["select", "--inner", "9x6"],
    ],
)
def test_errors_are_one_line(argv, tmp_path, capsys) -> None:
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("stereodist select: error:")
