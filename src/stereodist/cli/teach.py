"""``stereodist teach mouth``: record a held target's 3D position and write the taught point;
``stereodist teach cup``: measure a cup's rim and write the cup file."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from stereodist.cli._paths import (
    add_overwrite,
    check_pixel_targets,
    source_files,
    target_files,
)
from stereodist.outputpaths import Output, Plan

HELP = (
    "teach the mouth (a target held at the lips -> mouth.json), the face (its surface"
    " -> face.json) or a cup (its rim -> cup.json)"
)
DESCRIPTION = """\
Teach the mouth as a fixed point of the rig frame (the cameras ride on the helmet).

The wearer holds a target at the closed lips, still, for a few seconds: a red disc
(--targets red-circles: the one disc in view), an ArUco marker (marker:ID, or
marker:ID@DX,DY,DZ for a point offset from it) or a textured point (point:X,Y). Its
3D position is measured on every pair; the median, outliers and motion are checked
(spread and drift limits), and the mean with its σ is written as a taught-point file
(docs/mouth.md) for --targets fixed:mouth.json. A moving target is refused with the
reason; nothing is written then. Then take the target away, the head unmoved, the lips
in view for --lips-seconds (default 1 s; within 5 s): face-mouth's lips point is read
and its offset from the taught point stored as the file's lips record, which
fixed:mouth.json,check=face checks in 3D (without it, or without the face models, the
file has no record and check=face checks along the lips' normal only).

teach cup: the cup (no marker) in view of both cameras, its top visible, for a few
seconds; its rim's outer radius (with σ), the lip's width and the rim top's look are
measured on every pair where both edges of the lip are seen, and written as a cup
file (schema stereodist.cup/1, docs/cup-rim.md) for --targets cup-rim:cup.json. Too
few such pairs, or radii that disagree, are refused with the reason.
"""
EPILOG = """\
examples:
  stereodist teach mouth --calib rig.yaml --source usb:0,1 --targets red-circles --out mouth.json
  stereodist teach mouth --calib rig.yaml --source video:L.avi,R.avi --targets marker:7 \\
      --out mouth.json --seconds 2
  stereodist teach cup --calib rig.yaml --source usb:0,1 --out cup.json

output (stderr): one line, e.g.
  stereodist teach: mouth at (3.02, 52.47, 141.13) mm, σ (0.05, 0.04, 0.11) mm from 88 of 90
  pairs (spread 0.21 mm, drift 0.05 mm) -> mouth.json
  stereodist teach: lips record: face-mouth's lips at (0.62, -0.55, 1.58) mm from the taught
  point, spread 0.20 mm, from 15 pairs (check=face checks it in 3D)
  stereodist teach: cup rim radius 40.00 ± 0.05 mm, lip 3.5 mm, from 30 of 31 pairs
  (spread 0.03 mm) -> cup.json

  stereodist teach face --calib rig.yaml --source usb:0,1 --mouth mouth.json --out face.json
  (the still lower face as a surface for 'live --face face.json': docs/clearance.md)
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "what",
        choices=["mouth", "face", "cup"],
        help="what to teach (the mouth, the face, a cup)",
    )
    p.add_argument("--calib", required=True, help="rig file (OpenCV YAML/XML)")
    p.add_argument("--source", required=True, help="capture source spec (as for 'live')")
    p.add_argument(
        "--targets",
        help="mouth: the held target: red-circles (one disc in view), marker:ID[@DX,DY,DZ],"
        " point:X,Y (cup: not used)",
    )
    p.add_argument("--out", required=True, help="taught-point or cup file to write (JSON)")
    p.add_argument("--seconds", type=float, default=3.0, help="how long to record (default 3 s)")
    p.add_argument("--name", default="mouth", help="the taught point's target name")
    p.add_argument(
        "--lips-seconds",
        type=float,
        default=1.0,
        help="mouth: then read face-mouth's lips this long, the target taken away, the head"
        " unmoved (the lips record; default 1 s, 0: none)",
    )
    p.add_argument(
        "--max-spread-mm",
        type=float,
        default=None,
        help="refuse when 95 %% of the positions are not within this of the median (1.5)",
    )
    p.add_argument(
        "--max-drift-mm",
        type=float,
        default=None,
        help="refuse when the first and last third differ by more (1.0)",
    )
    from stereodist.cli.teach_face import add_face_arguments

    add_face_arguments(p)  # teach face (cli/teach_face.py)
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads --calib, the --source files and the files of --targets (teach face: --mouth);
    writes --out (mouth: a taught-point file, face: a face-surface file, cup: a cup file;
    all .json)."""
    plan = Plan()
    plan.add_inputs("--calib", [args.calib])
    plan.add_inputs("--source", source_files(args.source))
    plan.add_inputs("--targets", target_files(args.targets))
    mouth = getattr(args, "mouth", None)
    if mouth and len(mouth.split(",")) != 3:  # teach face --mouth FILE.json (else X,Y,Z)
        plan.add_inputs("--mouth", [mouth])
    what = {"face": "a face-surface file", "cup": "a cup file"}.get(
        getattr(args, "what", ""), "a taught-point file"
    )
    plan.outputs.append(Output("--out", args.out, suffixes=(".json",), what=what))
    return plan


def build_one(spec: str, **options: Any) -> list[Any]:
    """The target objects of a ``--targets`` spec meant to name one held target
    (through the target registry, :mod:`stereodist.targets.base`)."""
    from stereodist.targets.base import kinds, split_specs

    reg = kinds()
    return [reg[s.kind].from_spec(s.arg, **options) for s in split_specs(spec)]


def _pairs(source: Any, seconds: float, counter: list[int]):
    """(left, right) of the source's pairs for ``seconds`` of its clock (counted in
    ``counter[0]``)."""
    from stereodist.errors import EndOfStreamError
    from stereodist.sources.base import SideLostError

    t0 = None
    while True:
        try:
            pair = source.read()
        except (EndOfStreamError, SideLostError):
            return
        if t0 is None:
            t0 = pair.t_s
        if pair.t_s - t0 >= seconds:
            return
        counter[0] += 1
        yield pair.left, pair.right


def run_cup(args: argparse.Namespace) -> int:
    """``teach cup``: the cup file of a few seconds of pairs."""
    from stereodist.errors import InputError
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.rig import StereoRig
    from stereodist.sources import open_source
    from stereodist.targets.cup_rim.model import write_cup_model
    from stereodist.targets.cup_rim.teach import CupTeachRefused, teach_cup
    from stereodist.targets.fixed import file_sha256

    if not args.seconds > 0:
        raise InputError(f"--seconds must be positive, got {args.seconds}")
    if args.targets:
        raise InputError("teach cup: --targets is not used (the cup is found without a marker)")
    rig = StereoRig.load(args.calib)
    stereo = SparseStereo(rig)
    source = open_source(args.source)
    count = [0]
    with source:
        try:
            model = teach_cup(_pairs(source, args.seconds, count), stereo)
        except CupTeachRefused as exc:
            raise CupTeachRefused(f"{exc}; nothing written") from None
    info = {
        "method": "teach cup",
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "source": args.source,
        "seconds": args.seconds,
        **model.info,
        "rig": {"file": str(args.calib), "sha256": file_sha256(args.calib)},
    }
    from dataclasses import replace

    model = replace(model, info=info)
    write_cup_model(model, args.out)
    wall = "" if model.wall_mm is None else f", lip {model.wall_mm:.1f} mm"
    print(
        f"stereodist teach: cup rim radius {model.radius_mm:.2f} ± {model.radius_sigma_mm:.2f}"
        f" mm{wall}, from {info['pairs_used']} of {info['pairs_seen']} pairs"
        f" (spread {info['spread_mm']:.2f} mm) -> {args.out}",
        file=sys.stderr,
    )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.what == "cup":
        return run_cup(args)
    from stereodist.errors import EndOfStreamError, InputError
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.rig import StereoRig
    from stereodist.sources import open_source
    from stereodist.sources.base import SideLostError
    from stereodist.targets.fixed import TaughtPoint, file_sha256, write_taught_point
    from stereodist.targets.teach import (
        MAX_DRIFT_MM,
        MAX_SPREAD_MM,
        TeachRefused,
        calibration_point_covariance,
        measure_pair,
        teach_point,
    )

    if args.what == "face":  # cli/teach_face.py
        from stereodist.cli.teach_face import run_face

        return run_face(args)
    if not args.targets:
        raise InputError("teach mouth needs --targets (the held target, e.g. red-circles)")
    if not args.seconds > 0:
        raise InputError(f"--seconds must be positive, got {args.seconds}")
    if not args.lips_seconds >= 0:
        raise InputError(f"--lips-seconds must be >= 0, got {args.lips_seconds}")
    if "," in args.name or not args.name:
        raise InputError(f"--name {args.name!r}: a non-empty name without commas")
    rig = StereoRig.load(args.calib)
    check_pixel_targets(args.targets, rig.image_size, option="--targets")
    stereo = SparseStereo(rig)
    targets = build_one(args.targets)
    source = open_source(args.source)
    xyz, covs, pl, pr = [], [], [], []
    seen = 0
    whys: dict[str, int] = {}
    t0 = None
    with source:
        while True:
            try:
                pair = source.read()
            except EndOfStreamError:
                break
            except SideLostError:
                break
            t = pair.t_s
            if t0 is None:
                t0 = t
            if t - t0 >= args.seconds:
                break
            seen += 1
            pos = measure_pair(targets, pair.left, pair.right, stereo)
            if pos.xyz_mm is None:
                whys[pos.why] = whys.get(pos.why, 0) + 1
                continue
            xyz.append(pos.xyz_mm)
            covs.append(pos.cov_mm)
            if pos.left_px is not None and pos.right_px is not None:  # set together
                pl.append(pos.left_px)
                pr.append(pos.right_px)
        try:
            if len(xyz) < 1:
                raise TeachRefused("no pair measured the target")
            import numpy as np

            cal = None
            if pl:
                cal = calibration_point_covariance(rig, np.mean(pl, 0), np.mean(pr, 0))
            res = teach_point(
                np.array(xyz),
                np.array(covs),
                calibration_cov_mm=cal,
                max_spread_mm=args.max_spread_mm or MAX_SPREAD_MM,
                max_drift_mm=args.max_drift_mm or MAX_DRIFT_MM,
            )
        except TeachRefused as exc:
            worst = max(whys, key=lambda why: whys[why]) if whys else ""
            extra = f" ({whys[worst]} of {seen} pairs: {worst})" if worst else ""
            raise TeachRefused(f"{exc}{extra}; nothing written") from None
        lips, no_lips = None, "--lips-seconds 0"
        if args.lips_seconds > 0:
            from stereodist.cli.teach_lips import record_lips_from_source

            print(
                f"stereodist teach: {args.name} recorded; take the target away, keep the head"
                f" still: the lips for {args.lips_seconds:g} s",
                file=sys.stderr,
            )
            lips, no_lips = record_lips_from_source(
                source, targets, stereo, res.xyz_mm, seconds=args.lips_seconds
            )
    point = TaughtPoint(
        res.xyz_mm,
        res.cov_mm,
        name=args.name,
        taught={
            "method": "teach mouth",
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "target": args.targets,
            "source": args.source,
            "seconds": args.seconds,
            "pairs_seen": seen,
            **res.summary(),
        },
        rig={"file": str(args.calib), "sha256": file_sha256(args.calib)},
        lips=lips,
    )
    from pathlib import Path

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_taught_point(point, args.out)
    x, s = point.xyz_mm, point.sigma_mm
    print(
        f"stereodist teach: {args.name} at ({x[0]:.2f}, {x[1]:.2f}, {x[2]:.2f}) mm, "
        f"σ ({s[0]:.2f}, {s[1]:.2f}, {s[2]:.2f}) mm from {res.pairs_used} of {seen} pairs "
        f"(spread {res.spread_mm:.2f} mm, drift {res.drift_mm:.2f} mm) -> {args.out}",
        file=sys.stderr,
    )
    if lips is not None:
        o = lips.offset_mm
        print(
            f"stereodist teach: lips record: face-mouth's lips at ({o[0]:.2f}, {o[1]:.2f},"
            f" {o[2]:.2f}) mm from the taught point, spread {lips.spread_mm:.2f} mm, from"
            f" {lips.pairs_used} pairs (check=face checks it in 3D)",
            file=sys.stderr,
        )
    else:
        print(
            f"stereodist teach: no lips record ({no_lips}): check=face checks along the lips'"
            " normal only",
            file=sys.stderr,
        )
    return 0
