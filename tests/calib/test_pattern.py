"""Printable boards: true scale in the PDF's own units and the SVG's mm, valid boards, advice."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from stereodist.boards import CharucoBoard, Chessboard
from stereodist.calib.pattern import (
    MM_TO_PT,
    PageLayout,
    advise_square,
    layout,
    make_board,
    to_pdf,
    to_svg,
)
from stereodist.errors import InputError


def _pdf_rects(pdf: bytes) -> tuple[tuple[float, float], np.ndarray]:
    """MediaBox (pt) and all filled rectangles (x, y, w, h) in pt, read from the raw file."""
    text = pdf.decode("latin-1")
    box = [float(v) for v in re.search(r"/MediaBox \[([^\]]+)\]", text).group(1).split()]
    stream = re.search(r"stream\n(.*?)endstream", text, re.S).group(1)
    # no transformation operator: user space is the default 1/72 inch unit
    assert " cm" not in stream
    rects = [
        [float(v) for v in m.groups()]
        for m in re.finditer(r"([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+) re f", stream)
    ]
    return (box[2] - box[0], box[3] - box[1]), np.array(rects)


def _rasterise(page: PageLayout, px_per_mm: float) -> np.ndarray:
    """Paint the layout's black rectangles into a white image (independent of the writers)."""
    w, h = (round(v * px_per_mm) for v in page.size_mm)
    img = np.full((h, w), 255, np.uint8)
    for r in [*page.squares, *page.markers]:
        x0, y0 = round(r.x * px_per_mm), round(r.y * px_per_mm)
        x1, y1 = round((r.x + r.w) * px_per_mm), round((r.y + r.h) * px_per_mm)
        img[y0:y1, x0:x1] = 0
    return img


@pytest.mark.parametrize("paper", ["a4", "letter"])
@pytest.mark.parametrize("square_mm", [10.0, 7.5, 20.0])
def test_pdf_squares_measure_true(paper, square_mm) -> None:
    board = Chessboard(inner=(9, 6), square_mm=square_mm)
    (pw, ph), rects = _pdf_rects(to_pdf(layout(board, paper=paper)))
    expected_page = {"a4": (595.2756, 841.8898), "letter": (612.0, 792.0)}[paper]
    np.testing.assert_allclose(sorted((pw, ph)), sorted(expected_page), atol=1e-3)
    squares = rects[: board.squares[0] * board.squares[1] // 2]
    s_pt = square_mm * MM_TO_PT
    # the acceptance criterion: each square equals the request to 0.1 %
    np.testing.assert_allclose(squares[:, 2:], s_pt, rtol=1e-3)
    # and the grid pitch (what a camera measures) over the whole board, to 0.1 %
    extent_x = squares[:, 0].max() + s_pt - squares[:, 0].min()
    extent_y = squares[:, 1].max() + s_pt - squares[:, 1].min()
    assert extent_x == pytest.approx(board.squares[0] * s_pt, rel=1e-3)
    assert extent_y == pytest.approx(board.squares[1] * s_pt, rel=1e-3)
    widths = rects[:, 2]
    assert np.isclose(widths, 50 * MM_TO_PT, rtol=1e-4).sum() == 1  # the 50 mm check bar


def test_pdf_scale_error_is_far_below_the_limit() -> None:
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    _, rects = _pdf_rects(to_pdf(layout(board)))
    err = np.abs(rects[:35, 2] / MM_TO_PT - 10.0).max() / 10.0
    assert err < 1e-5  # 4 decimals of a point: 1.8e-6 relative at 10 mm


def test_svg_is_in_millimetres() -> None:
    page = layout(Chessboard(inner=(9, 6), square_mm=12.0), paper="a4")
    svg = to_svg(page)
    root = re.search(r"<svg[^>]*>", svg).group(0)
    assert 'width="210mm"' in root and 'height="297mm"' in root
    assert 'viewBox="0 0 210 297"' in root  # 1 user unit = 1 mm
    sizes = [
        (float(a), float(b))
        for a, b in re.findall(r'<rect x="[^"]+" y="[^"]+" width="([^"]+)" height="([^"]+)"/>', svg)
    ]
    assert sizes.count((12.0, 12.0)) == 35
    assert sum(1 for w, _ in sizes if w == 50.0) == 1
    assert "50 mm" in svg and "12 mm" in svg  # check bar label and parameters in the margin


def test_parameters_are_printed_in_the_margin() -> None:
    board = CharucoBoard(squares=(10, 7), square_mm=15, marker_mm=11, dictionary="4x4_50")
    pdf = to_pdf(layout(board)).decode("latin-1")
    assert "ChArUco 10x7 squares, square 15 mm, marker 11 mm, dict 4x4_50" in pdf
    assert "--board charuco --squares 10x7 --square-mm 15 --marker-mm 11 --dict 4x4_50" in pdf


def test_chessboard_print_is_detected_with_the_right_geometry() -> None:
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    page = layout(board)
    k = 4.0  # px per mm
    img = _rasterise(page, k)
    ok, corners = cv2.findChessboardCorners(img, board.inner)
    assert ok
    corners = corners.reshape(-1, 2)
    # pixel centres at integer coordinates: a page point at x mm is at pixel x*k - 0.5
    ox, oy = page.board_origin_mm
    expected = (board.object_points()[:, :2] + [ox, oy]) * k - 0.5
    # OpenCV may return the grid from either end; compare as a set
    if np.linalg.norm(corners[0] - expected[0]) > np.linalg.norm(corners[0] - expected[-1]):
        corners = corners[::-1]
    np.testing.assert_allclose(corners, expected, atol=0.6)  # unrefined corners: < 1 px


def test_charuco_print_matches_opencv_board_image() -> None:
    board = CharucoBoard(squares=(10, 7), square_mm=12.0, marker_mm=9.0)
    page = layout(board)
    k = 10.0
    img = _rasterise(page, k)
    ox, oy = (round(v * k) for v in page.board_origin_mm)
    w, h = (round(v * k) for v in board.size_mm)
    ours = img[oy : oy + h, ox : ox + w]
    ref = board.cv_board().generateImage((w, h), marginSize=0, borderBits=1)
    # marker cells are 1.5 mm = 15 px here: only rounding at cell edges may differ
    assert (np.abs(ours.astype(int) - ref) > 0).mean() < 0.01
    det = cv2.aruco.CharucoDetector(board.cv_board())
    _, ch_ids, _, _ = det.detectBoard(cv2.copyMakeBorder(ours, 40, 40, 40, 40, 0, value=255))
    assert ch_ids is not None and len(ch_ids) == board.n_corners


def test_board_that_does_not_fit_names_the_largest_square() -> None:
    with pytest.raises(InputError, match=r"largest square that fits is 23\.7 mm"):
        layout(Chessboard(inner=(9, 6), square_mm=30.0), paper="a4")
    page = layout(Chessboard(inner=(9, 6), square_mm=23.7), paper="a4")  # fits, landscape
    assert page.size_mm == (297.0, 210.0)


def test_make_board_defaults() -> None:
    b = make_board(kind="charuco", squares=(8, 6), square_mm=10)
    assert isinstance(b, CharucoBoard) and b.marker_mm == pytest.approx(7.0)
    assert make_board(squares=(10, 7)).inner == (9, 6)
    with pytest.raises(InputError):
        make_board(kind="circles")


def test_advice_reproduces_the_seed_choice() -> None:
    # the seed: 10x7 squares of 1 cm for views at ~10 cm with f ~ 350 px, 640x480
    adv = advise_square(distance_mm=100, f_px=350, image_size=(640, 480))
    assert adv.squares == (10, 7) and adv.square_mm == 10.0
    assert adv.square_px == pytest.approx(35.0)
    assert adv.board_mm == (100.0, 70.0)
    assert any("15 px" in line for line in adv.explanation)


@pytest.mark.parametrize("distance", [60, 80, 100, 150, 220, 300, 500])
def test_advice_keeps_its_own_rule(distance) -> None:
    f, (W, H), fill = 350.0, (640, 480), 0.6
    adv = advise_square(distance_mm=distance, f_px=f, image_size=(W, H))
    assert adv.square_px >= 15.0
    bw, bh = adv.board_mm
    assert bw <= fill * W * distance / f + 1e-9 and bh <= fill * H * distance / f + 1e-9
    assert bw <= W * distance / f - 60.0  # inside the strip both cameras see


def test_advice_reduces_squares_when_needed() -> None:
    adv = advise_square(distance_mm=100, squares=(30, 20))
    assert adv.square_px >= 15.0 and adv.squares[0] < 30 and adv.squares[1] < 20
    assert any("fewer squares" in line for line in adv.explanation)
    with pytest.raises(InputError, match="share no view"):
        advise_square(distance_mm=20, baseline_mm=60)
