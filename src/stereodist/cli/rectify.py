"""``stereodist rectify``: Bouguet rectification of a calibrated rig, crop, guide lines."""

from __future__ import annotations

import argparse
import sys

HELP = "rectify a calibrated rig (Bouguet), optionally crop/resize, write guide-line pairs"
DESCRIPTION = """\
Compute Bouguet's rectification (R1, R2, P1, P2, Q) of a rig file and write it into
the rig file (or --out-calib). --crop keeps only the common valid rectangle of both
images (the seed's "distortion removal"), --scale resizes; P1, P2 and Q follow. With
--left/--right/--out the rectified images are written too (with --guides,
side-by-side pairs with horizontal guide lines for a person to check).
"""
EPILOG = """\
examples:
  stereodist rectify --calib rig.yaml --crop
  stereodist rectify --calib rig.yaml --crop --scale 0.5 \\
      --left 'cap/left*.png' --right 'cap/right*.png' --out rectified --guides
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calib", required=True, help="rig file (.yaml/.xml) from calibrate")
    p.add_argument("--crop", action="store_true", help="crop to the common valid rectangle")
    p.add_argument("--scale", type=float, default=1.0, help="resize factor after the crop")
    p.add_argument("--alpha", type=float, default=0.0, help="stereoRectify alpha in [0, 1]")
    p.add_argument("--out-calib", help="write the rectified rig here instead of --calib")
    p.add_argument("--left", help="glob of left images to rectify")
    p.add_argument("--right", help="glob of right images to rectify")
    p.add_argument("--out", help="directory for the rectified images")
    p.add_argument("--guides", action="store_true", help="also write side-by-side guide images")
    p.add_argument("--every-px", type=int, default=24, help="guide line spacing (px)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    import glob
    import json
    from pathlib import Path

    import cv2

    from stereodist.errors import InputError
    from stereodist.geometry.rectification import (
        bouguet,
        draw_guides,
        rectify_images,
        rectify_maps,
    )
    from stereodist.rig import StereoRig

    if (args.left is None) != (args.right is None):
        raise InputError("give both --left and --right, or neither")
    if args.left is not None and not args.out:
        raise InputError("--left/--right need --out DIR for the rectified images")
    if not args.scale > 0:
        raise InputError(f"--scale must be positive, got {args.scale}")
    rig = StereoRig.load(args.calib)
    rect = bouguet(rig, alpha=args.alpha, crop=args.crop, scale=args.scale)
    rig = rig.with_rectification(rect)
    pairs: list[tuple[str, str]] = []
    if args.left is not None:
        lefts, rights = sorted(glob.glob(args.left)), sorted(glob.glob(args.right))
        if not lefts:
            raise InputError(f"no left images match {args.left!r}")
        if not rights:
            raise InputError(f"no right images match {args.right!r}")
        if len(lefts) != len(rights):
            raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
        pairs = list(zip(lefts, rights, strict=True))
        images = []
        for lp, rp in pairs:
            pair = []
            for p in (lp, rp):
                img = cv2.imread(p, cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise InputError(f"cannot read image {p}")
                if (img.shape[1], img.shape[0]) != rig.image_size:
                    raise InputError(
                        f"{p} is {img.shape[1]}x{img.shape[0]} but {args.calib} was calibrated "
                        f"at {rig.image_size[0]}x{rig.image_size[1]}"
                    )
                pair.append(img)
            images.append(pair)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        maps = rectify_maps(rig, rect, m1type=cv2.CV_16SC2)
        for (lp, rp), (li, ri) in zip(pairs, images, strict=True):
            lr, rr = rectify_images(rig, li, ri, maps=maps)
            cv2.imwrite(str(out / f"rect_{Path(lp).stem}.png"), lr)
            cv2.imwrite(str(out / f"rect_{Path(rp).stem}.png"), rr)
            if args.guides:
                cv2.imwrite(
                    str(out / f"guides_{Path(lp).stem}.png"),
                    draw_guides(lr, rr, every_px=args.every_px),
                )
    target = args.out_calib or args.calib
    rig.save(target)
    if args.json:
        sys.stdout.write(
            json.dumps(
                {
                    "calib": target,
                    "image_size": list(rect.image_size),
                    "crop": list(rect.crop) if rect.crop else None,
                    "scale": rect.scale,
                    "f_px": rect.f_px,
                    "baseline_mm": rect.baseline_mm,
                    "P1": rect.P1.tolist(),
                    "P2": rect.P2.tolist(),
                    "Q": rect.Q.tolist(),
                    "pairs_written": len(pairs),
                }
            )
            + "\n"
        )
    else:
        crop = f", crop {rect.crop}" if rect.crop else ""
        sys.stdout.write(
            f"rectified: {rect.image_size[0]}x{rect.image_size[1]}{crop}, scale {rect.scale:g}, "
            f"f {rect.f_px:.2f} px, baseline {rect.baseline_mm:.3f} mm -> {target}\n"
        )
        if pairs:
            sys.stdout.write(f"wrote {len(pairs)} rectified pairs to {args.out}\n")
    return 0
