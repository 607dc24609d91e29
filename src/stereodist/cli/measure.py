"""``stereodist measure``: the distance between two targets in one raw image pair."""

from __future__ import annotations

import argparse

HELP = "measure the distance between two red circles in a raw image pair"
DESCRIPTION = """Find the red circles in both raw images (subpixel ellipse fit of the disc
edges), take each disc's true centre (perspective and lens distortion corrected from
both views), match left/right along the epipolar lines, triangulate only those points
(no image is remapped) and report the distance of the two discs with its 1-σ
(pixel noise of the fits + the calibration's σ stored in the rig file).

Exactly two matched circles give a distance; anything else is a normal outcome
("valid": false with the reason, exit code 0). Bad input (missing file, images of the
wrong size for the rig) exits with code 2 and a one-line message.
"""
EPILOG = """examples:
  stereodist measure --calib rig.yaml --left L.png --right R.png --target red-circles
  stereodist measure --calib rig.yaml --left L.png --right R.png --json

--json prints exactly one JSON object:
  {"valid": true, "reason": null,
   "points": [{"xyz_mm": [x, y, z], "left_px": [x, y], "right_px": [x, y],
               "disparity_px": d}, ...],
   "distance_mm": 50.012, "distance_sigma_mm": 0.031}
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--calib", required=True, metavar="RIG.yaml", help="rig file (calibrate's output)"
    )
    p.add_argument("--left", required=True, metavar="IMAGE", help="raw left image")
    p.add_argument("--right", required=True, metavar="IMAGE", help="raw right image")
    p.add_argument(
        "--target",
        choices=("red-circles",),
        default="red-circles",
        help="what to measure (default: red-circles, the two red discs)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--no-perspective-correction",
        action="store_true",
        help="use the ellipse centres instead of the discs' true centres (for comparison)",
    )


def _read(path: str, side: str):
    from pathlib import Path

    import cv2

    from stereodist.errors import InputError

    if not Path(path).is_file():
        raise InputError(f"{side} image not found: {path}")
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{side} image cannot be read as an image: {path}")
    return img


def run(args: argparse.Namespace) -> int:
    import json

    from stereodist.rig import StereoRig
    from stereodist.targets.circles import measure_red_circles

    rig = StereoRig.load(args.calib)
    left = _read(args.left, "left")
    right = _read(args.right, "right")
    m = measure_red_circles(
        rig, left, right, correct_perspective=not args.no_perspective_correction
    )
    out = m.to_json()
    if args.json:
        print(json.dumps(out))
        return 0
    if not m.valid:
        print(f"no distance: {m.reason}")
        return 0
    for k, p in enumerate(out["points"]):
        x, y, z = p["xyz_mm"]
        print(
            f"circle {k + 1}: ({x:.2f}, {y:.2f}, {z:.2f}) mm  left px ({p['left_px'][0]:.2f}, "
            f"{p['left_px'][1]:.2f})  disparity {p['disparity_px']:.2f} px"
        )
    print(f"distance: {m.distance_mm:.3f} mm ± {m.distance_sigma_mm:.3f} mm (1σ)")
    return 0
