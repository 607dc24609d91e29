"""``stereodist calibrate``: stereo calibration from left/right image pairs."""

from __future__ import annotations

import argparse
import glob
import json
import sys

from stereodist.cli._paths import add_overwrite
from stereodist.cli._types import positive_float, positive_int
from stereodist.outputpaths import RIG_SUFFIXES, Output, Plan, files_of_glob

HELP = "calibrate a stereo rig from left/right chessboard or ChArUco pairs"
DESCRIPTION = """\
Calibrate both cameras and the pair from images of a chessboard (default) or a
ChArUco board. Pairs are matched by sorted file name. Pairs whose board is not
found, and pairs that do not fit the rest (board moved between the two exposures,
motion blur, mis-paired files), are dropped with their reason.
"""
EPILOG = """\
examples:
  stereodist calibrate --left 'cap/left*.png' --right 'cap/right*.png' \\
      --inner 9x6 --square-mm 10 --out rig.yaml
  stereodist calibrate --left 'L/*.png' --right 'R/*.png' --board charuco \\
      --squares 10x7 --square-mm 10 --marker-mm 7 --dict 4x4_50 --out rig.yaml --json

output (human):
  pairs: 40 found, 39 used, 1 rejected
  RMS 0.21 px   baseline 55.44 ± 0.01 mm
  ...
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--left", required=True, help="glob of the left images (quote it)")
    p.add_argument("--right", required=True, help="glob of the right images (quote it)")
    p.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard")
    p.add_argument("--inner", help="chessboard inner corners COLSxROWS, e.g. 9x6")
    p.add_argument("--squares", help="ChArUco squares COLSxROWS, e.g. 10x7")
    p.add_argument("--square-mm", type=positive_float, required=True, help="square size in mm")
    p.add_argument("--marker-mm", type=positive_float, help="ChArUco marker size in mm")
    p.add_argument("--dict", default="4x4_50", help="ChArUco ArUco dictionary (default 4x4_50)")
    p.add_argument("--out", required=True, help="rig file to write (.yaml or .xml)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--model",
        choices=("auto", "plumb_bob", "rational", "thin_prism"),
        default="auto",
        help="lens model (default auto: the candidates' k-fold held-out error decides; "
        "a forced model is refused when held-out pairs show it worse than a simpler one)",
    )
    p.add_argument("--no-reject", action="store_true", help="keep pairs that do not fit")
    p.add_argument(
        "--force",
        action="store_true",
        help="write the rig even when the verdict is 'redo' (too few pairs, poor fit, ...)",
    )
    p.add_argument(
        "--cross-validate",
        action="store_true",
        help="also calibrate two disjoint halves and compare with the predicted spread",
    )
    p.add_argument("--report", metavar="DIR", help="write an HTML report into DIR")
    p.add_argument(
        "--workers", type=positive_int, default=2, help="detection processes (default 2)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads the --left/--right images; writes --out (a rig file) and --report/report.html."""
    plan = Plan()
    plan.add_inputs("--left", files_of_glob(args.left))
    plan.add_inputs("--right", files_of_glob(args.right))
    plan.outputs.append(Output("--out", args.out, suffixes=RIG_SUFFIXES, what="a rig file"))
    if args.report:
        plan.outputs.append(Output("--report", args.report, kind="dir", files=("report.html",)))
    return plan


def _glob(pattern: str, side: str) -> list[str]:
    from stereodist.errors import InputError

    files = sorted(glob.glob(pattern))
    if not files:
        raise InputError(f"no {side} images match {pattern!r}")
    return files


def _inner_hint(board, lefts: list[str], tries: int = 3) -> str:
    """When a chessboard is found nowhere: say that ``--inner`` counts inner corners, and
    try the usual mistake (the squares counted instead: one more in each direction) on
    a few images to suggest the right value."""
    from stereodist.boards import Chessboard

    if not isinstance(board, Chessboard):
        return ""
    import cv2

    from stereodist.calib.detect import detect_board
    from stereodist.errors import BoardNotFoundError

    c, r = board.inner
    text = (
        f"; --inner counts the INNER corners (where four squares meet), one less than "
        f"the squares in each direction: a board of {c}x{r} squares is --inner {c - 1}x{r - 1}"
    )
    if c - 1 < 2 or r - 1 < 2:
        return text
    guess = Chessboard((c - 1, r - 1), board.square_mm)
    for path in lefts[:tries]:
        img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if img is None:
            continue
        try:
            detect_board(img, guess)
        except BoardNotFoundError:
            continue
        return f"{text}; a {c - 1}x{r - 1} board IS found in {path}: use --inner {c - 1}x{r - 1}"
    return text


def _coverage(result) -> object:
    try:
        from stereodist.calib import quality
    except ImportError:
        return None
    fn = getattr(quality, "coverage_summary", None)
    if fn is None:
        return None
    used = set(result.used)
    return fn([d for d in result.detections if d.index in used], board=result.board)


def _verdict(result) -> tuple[str, list[tuple[str, str]]]:
    """The report's verdict (good / usable / redo) and its rules, without images."""
    from stereodist.calib.report import collect, verdict

    return verdict(collect(result, read_images=False))


def run(args: argparse.Namespace) -> int:
    from stereodist.calib.solve import SolveOptions, calibrate_files
    from stereodist.cli._board import board_from_options
    from stereodist.errors import CalibrationError, InputError

    board = board_from_options(args)
    if args.report:
        try:
            from stereodist.calib import report as report_mod
        except ImportError:
            raise InputError("report not available") from None
        if not hasattr(report_mod, "write_report"):
            raise InputError("report not available")
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    lefts = _glob(args.left, "left")
    rights = _glob(args.right, "right")
    if len(lefts) != len(rights):
        raise InputError(
            f"{len(lefts)} left images ({args.left!r}) but {len(rights)} right images "
            f"({args.right!r})"
        )
    options = SolveOptions(model=args.model, reject=not args.no_reject)
    from stereodist.errors import BoardNotFoundError

    try:
        result = calibrate_files(
            lefts,
            rights,
            board,
            progress=not args.no_progress and sys.stderr.isatty(),
            workers=args.workers,
            options=options,
        )
    except BoardNotFoundError as exc:
        raise BoardNotFoundError(f"{exc}{_inner_hint(board, lefts)}") from None
    result.coverage = _coverage(result)
    level, rules = _verdict(result)
    redo = [text for lv, text in rules if lv == "redo"]
    if redo and not args.force:
        raise CalibrationError(
            f"not writing {args.out}: verdict 'redo' ({'; '.join(redo)}); "
            "capture more or better pairs, or pass --force"
        )
    if redo:
        sys.stderr.write(
            f"warning: verdict 'redo' ({'; '.join(redo)}); written because of --force\n"
        )
    result.rig.save(args.out)
    out = result.to_json()
    out["verdict"] = {"level": level, "rules": [{"level": lv, "text": t} for lv, t in rules]}
    if args.cross_validate:
        from stereodist.calib.crossval import cross_validate

        out["cross_validation"] = cross_validate(result, options=options)
    if args.report:
        report_mod.write_report(result, args.report)
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
        return 0
    _print_human(result, out, args.out)
    return 0


def _print_human(result, out: dict, path: str) -> None:
    rig, s = result.rig, result.rig.sigma
    w = sys.stdout.write
    w(
        f"pairs: {result.pairs_found} found, {result.pairs_used} used, "
        f"{len(result.rejected)} rejected\n"
    )
    inf = rig.meta.get("sigma_inflation")
    basis = rig.meta.get("sigma_basis", "pixel_noise")
    w(
        f"RMS {rig.rms_px:.3f} px   baseline {rig.baseline_mm:.3f} ± "
        f"{s.get('baseline_mm', float('nan')):.3f} mm (1σ, {basis.replace('_', ' ')})\n"
    )
    if inf:
        pix = rig.meta.get("sigma_pixel_noise", {})
        w(
            f"σ used for measurement: {basis.replace('_', '-')} (pixel-noise σ of the baseline "
            f"{pix.get('baseline_mm', float('nan')):.3f} mm x {inf['factor']:.2f}); "
            f"{inf['reason']}\n"
        )
    w(f"{'':6s}{'fx':>16s}{'fy':>16s}{'cx':>16s}{'cy':>16s}\n")
    for side, cam in (("left", rig.left), ("right", rig.right)):
        cells = [
            f"{getattr(cam, k):9.2f}±{s.get(f'{k}_{side}', float('nan')):<5.2f}"
            for k in ("fx", "fy", "cx", "cy")
        ]
        w(f"{side:6s}" + "".join(f"{c:>16s}" for c in cells) + "\n")
    w("T_mm  " + " ".join(f"{v:9.3f}" for v in rig.T) + "\n")
    for (l, r), reason in result.rejected:
        w(f"rejected {l} | {r}: {reason}\n")
    bow = out.get("board_bow")
    if bow:
        w(
            f"board bow: x {bow['bx_mm']:+.3f} mm, y {bow['by_mm']:+.3f} mm "
            + (
                f"(kept: Δχ² {bow['delta_chi2']:.0f} > {bow['threshold']:g}; RMS "
                f"{bow['rms_flat_px']:.3f} -> {bow['rms_bowed_px']:.3f} px, baseline "
                f"{bow['baseline_change_mm']:+.3f} mm, fx left {bow['fx_left_change_pct']:+.3f} %)"
                if bow["supported"]
                else f"(not supported by the data: Δχ² {bow['delta_chi2']:.1f}; board taken as flat)"
            )
            + "\n"
        )
    mc = out.get("model_choice")
    if mc:
        w(f"lens model {mc['winner']}: {mc['reason']}\n")
        w(
            f"  {'model':11s}{'in-sample':>10s}{'held-out':>10s}{'±':>7s}{'scale':>9s}{'adjacent':>10s}\n"
        )
        for c in mc["candidates"]:
            w(
                f"  {c['model']:11s}{c['in_sample_rms_px']:9.3f}px{c['reproj_rms_px']:8.3f}px"
                f"{c['reproj_se_px']:7.3f}{c['scale_rms'] * 100:8.3f}%{c['adjacent_rms_mm']:8.3f}mm"
                + (f"  refused: {c['refused']}" if c["refused"] else "")
                + "\n"
            )
    if "cross_validation" in out:
        cv = out["cross_validation"]
        zb = cv["z"].get("baseline_mm", float("nan"))
        w(
            f"cross-validation ({cv['halves'][0]}+{cv['halves'][1]} pairs): baseline "
            f"difference {cv['difference']['baseline_mm']:+.3f} mm = {zb:+.2f}σ; worst "
            f"{cv['worst']['parameter']} {cv['worst']['z']:+.2f}σ (pixel-noise σ)"
            + (
                f"; {cv['within_2_inflated']:.0%} of parameters within 2 of the inflated σ"
                if "within_2_inflated" in cv
                else ""
            )
            + "\n"
        )
    v = out.get("verdict")
    if v:
        w(f"verdict: {v['level']}\n")
        for r in v["rules"]:
            if r["level"] != "good":
                w(f"  [{r['level']}] {r['text']}\n")
    w(f"wrote {path}\n")
