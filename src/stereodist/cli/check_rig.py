"""``stereodist check-rig``: has the rig been knocked since it was calibrated?"""

from __future__ import annotations

import argparse

from stereodist.cli._paths import add_overwrite, check_pixel_targets, source_files, target_files
from stereodist.outputpaths import RIG_SUFFIXES, Output, Plan

HELP = "check a calibrated rig for a knock or creep from a short capture (no board)"
DESCRIPTION = """Estimate how much the right camera has turned (pitch, yaw, roll, with σ) since the
calibration, from a short capture of any scene, without a board (docs/rig-health.md):

- matched ORB features give pitch and roll (their vertical mismatch); yaw only weakly
  (through the corners of a wide-angle lens);
- a reference fixed to the rig (--rig-reference, e.g. a fiducial on the helmet brim)
  whose pixels were taught while the rig was good (--teach FILE, then --taught FILE)
  gives yaw and pitch.

It reports the implied bias of a 100 mm distance at 150 mm depth, the largest vertical
mismatch the change adds anywhere in the image, and a verdict: fine (bias below
--tolerance-mm and that mismatch below 0.5 px; exit 0), corrected (the rotation is fixed by the evidence and --out was given:
the corrected rig is written; exit 0) or re-calibrate (exit 3).
"""
EPILOG = """examples:
  stereodist check-rig --calib rig.yaml --source usb:0,1 --rig-reference marker:9 --teach brim.json
  stereodist check-rig --calib rig.yaml --source usb:0,1 --rig-reference marker:9 --taught brim.json \\
      --out rig-corrected.yaml
  stereodist check-rig --calib rig.yaml --source video:L.avi,R.avi --json

output (one line, or --json):
  check-rig: yaw +0.301±0.006° pitch -0.004±0.010° roll +0.010±0.080° (reference+features);
  bias of 100 mm at 150 mm depth: +1.68±0.03 mm; verdict: corrected (written rig-corrected.yaml)
"""

EXIT_RECALIBRATE = 3
EXIT_EXTRA = "check-rig: 3 the verdict is re-calibrate (give --out to write a corrected rig)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    from stereodist.cli._types import positive_float, positive_int

    p.add_argument("--calib", required=True, metavar="RIG.yaml", help="the calibrated rig")
    p.add_argument("--source", required=True, help="capture source spec (as for live)")
    p.add_argument(
        "--rig-reference", metavar="TARGET", help="a target fixed to the rig (any target spec)"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--teach", metavar="FILE.json", help="record the reference's pixels to FILE")
    g.add_argument("--taught", metavar="FILE.json", help="the reference's pixels, taught before")
    p.add_argument("--pairs", type=positive_int, default=30, help="pairs to read (default 30)")
    p.add_argument(
        "--tolerance-mm",
        type=positive_float,
        default=0.1,
        help="bias of a 100 mm distance accepted as fine (default 0.1 mm)",
    )
    p.add_argument("--out", metavar="RIG.yaml", help="write the corrected rig when correctable")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads --calib, the --source files, --taught and the rig reference's files;
    writes --teach (JSON) and --out (a rig file)."""
    plan = Plan()
    plan.add_inputs("--calib", [args.calib])
    plan.add_inputs("--source", source_files(args.source))
    plan.add_inputs("--rig-reference", target_files(args.rig_reference))
    if args.taught:
        plan.add_inputs("--taught", [args.taught])
    if args.teach:
        plan.outputs.append(
            Output("--teach", args.teach, suffixes=(".json",), what="a taught-pixels file")
        )
    if args.out:
        plan.outputs.append(Output("--out", args.out, suffixes=RIG_SUFFIXES, what="a rig file"))
    return plan


def _read_pairs(source, n: int) -> list:
    from stereodist.errors import EndOfStreamError

    pairs = []
    with source:
        for _ in range(n):
            try:
                pairs.append(source.read())
            except EndOfStreamError:
                break
    return pairs


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    import numpy as np

    from stereodist import fileio
    from stereodist.errors import InputError
    from stereodist.live.righealth import (
        AXES,
        RigHealthConfig,
        build_rig_health,
        check_rig,
        load_taught,
        rotate_right,
        taught_to_dict,
    )
    from stereodist.rig import StereoRig
    from stereodist.sources import open_source

    rig = StereoRig.load(args.calib)
    check_pixel_targets(args.rig_reference, rig.image_size, option="--rig-reference")
    if (args.teach or args.taught) and not args.rig_reference:
        raise InputError("--teach/--taught need --rig-reference")
    health = None
    if args.rig_reference:
        cfg = RigHealthConfig(teach_pairs=max(3, min(args.pairs, 30)))
        health = build_rig_health(rig, args.rig_reference, config=cfg)
        if args.taught:
            from pathlib import Path

            try:
                doc = json.loads(Path(args.taught).read_text())
            except OSError as exc:
                raise InputError(f"--taught {args.taught}: {exc.strerror}") from None
            except ValueError as exc:
                raise InputError(f"--taught {args.taught}: {exc}") from None
            load_taught(health, doc, where=f"--taught {args.taught}")
    pairs = _read_pairs(open_source(args.source), args.pairs)
    if not pairs:
        raise InputError(f"--source {args.source}: no pairs")
    if args.teach:
        from stereodist.geometry.sparse_stereo import SparseStereo

        assert health is not None  # --teach needs --rig-reference (refused above)
        try:
            health.teach_from(pairs, SparseStereo(rig), min_pairs=3)
        except InputError as exc:
            raise InputError(f"--rig-reference {args.rig_reference}: {exc}") from None
        doc = taught_to_dict(health)
        fileio.write_text(args.teach, json.dumps(doc, indent=1))
        print(
            f"check-rig: taught {health.ref_name} from {doc['pairs']} pairs -> {args.teach}",
            file=sys.stderr,
        )
        return 0
    res = check_rig(
        rig, pairs, health=health if args.taught else None, tolerance_mm=args.tolerance_mm
    )
    verdict = res.verdict
    out = res.to_dict()
    if verdict == "correctable":
        if args.out:
            assert res.estimate is not None  # a correctable verdict has its estimate
            rotate_right(rig, res.estimate.w).save(args.out)
            verdict = "corrected"
            out["written"] = args.out
        else:
            verdict = "re-calibrate"
            out["why"] += "; give --out to write the corrected rig"
    out["verdict"] = verdict
    if args.json:
        print(json.dumps(out))
    else:
        e = res.estimate
        ang = "no estimate"
        if e is not None:
            d, s = np.degrees(e.w), np.degrees(e.sigma)
            order = (1, 0, 2)
            ang = " ".join(f"{AXES[i]} {d[i]:+.3f}±{s[i]:.3f}°" for i in order) + f" ({e.source})"
        b = (
            f"{res.bias_mm:+.2f}±{res.bias_sigma_mm:.2f} mm"
            if res.bias_mm is not None
            else "unknown"
        )
        extra = f" (written {args.out})" if verdict == "corrected" else f" ({out['why']})"
        print(f"check-rig: {ang}; bias of 100 mm at 150 mm depth: {b}; verdict: {verdict}{extra}")
    return EXIT_RECALIBRATE if verdict == "re-calibrate" else 0
