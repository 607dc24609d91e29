"""``stereodist report``: one self-contained HTML page judging a calibration."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from stereodist.cli._paths import add_overwrite
from stereodist.cli._types import positive_float
from stereodist.outputpaths import Output, Plan

if TYPE_CHECKING:
    from numpy.typing import NDArray

HELP = "write a self-contained HTML report (verdict good/usable/redo and why) for a rig file"
DESCRIPTION = """Write DIR/report.html for a rig file: a verdict (good / usable / redo) with the
rules that decided it, per-pair errors (when the file carries them), the parameter
table with 1-sigma, the expected distance error vs depth, and a rectified pair with
guide lines when --left/--right images are given. Residual vectors and coverage maps
need the calibration's detections: use 'stereodist calibrate ... --report DIR'.
"""
EPILOG = """example:
  stereodist report rig.yaml --left left_00.png --right right_00.png --out report/
  verdict: USABLE
    [good] stereo RMS 0.21 px (<= 0.5 px)
    ...
  wrote report/report.html
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("calib", metavar="RIG.yaml", help="stereodist rig file")
    p.add_argument(
        "--out", default="report", metavar="DIR", help="output directory (default report)"
    )
    p.add_argument("--left", metavar="IMAGE", help="a left image for the rectified-pair section")
    p.add_argument("--right", metavar="IMAGE", help="the matching right image")
    p.add_argument(
        "--target-mm", type=positive_float, default=1.0, help="target 1-sigma (mm, default 1)"
    )
    p.add_argument(
        "--depth-mm", type=float, default=200.0, help="depth of the target (default 200)"
    )
    p.add_argument("--title", default="", help="title shown on the page")
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads RIG.yaml and the --left/--right images; writes --out/report.html."""
    plan = Plan(outputs=[Output("--out", args.out, kind="dir", files=("report.html",))])
    plan.add_inputs("RIG.yaml", [args.calib])
    plan.add_inputs("--left", [args.left] if args.left else [])
    plan.add_inputs("--right", [args.right] if args.right else [])
    return plan


def run(args: argparse.Namespace) -> int:
    from stereodist.calib.report import Targets, collect, rules_text, verdict, write_report
    from stereodist.errors import InputError
    from stereodist.rig import StereoRig

    rig = StereoRig.load(args.calib)
    images: tuple[NDArray, NDArray] | None = None
    if (args.left is None) != (args.right is None):
        raise InputError("--left and --right go together")
    if args.left is not None:
        import cv2

        read: list[NDArray] = []
        for side, path in (("left", args.left), ("right", args.right)):
            img = cv2.imread(path)
            if img is None:
                raise InputError(f"cannot read {side} image {path}")
            if (img.shape[1], img.shape[0]) != rig.image_size:
                raise InputError(
                    f"{side} image {path} is {img.shape[1]}x{img.shape[0]}, the rig is "
                    f"{rig.image_size[0]}x{rig.image_size[1]}"
                )
            read.append(img)
        images = (read[0], read[1])
    if not args.target_mm > 0 or not args.depth_mm > 0:
        raise InputError("--target-mm and --depth-mm must be positive")
    targets = Targets(target_sigma_mm=args.target_mm, depth_mm=args.depth_mm)
    level, rules = verdict(collect(rig, images=images), targets)
    path = write_report(rig, args.out, images=images, targets=targets, title=args.title)
    print(f"verdict: {level.upper()}")
    print(rules_text(rules))
    print(f"wrote {path}")
    return 0
