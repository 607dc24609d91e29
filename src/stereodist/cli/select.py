"""``stereodist select``: keep a diverse, sharp subset of N pairs from a large capture."""

from __future__ import annotations

import argparse

from stereodist.cli._paths import add_overwrite
from stereodist.cli._types import positive_float, positive_int
from stereodist.outputpaths import Output, Plan, files_of_glob

HELP = "pick a diverse, sharp subset of calibration pairs (from images or two videos)"
DESCRIPTION = """Detect the board in every pair (both cores), describe each view by ROS
camera_calibration's (X, Y, size, skew) in both cameras, skip blurred and incomplete
pairs, and keep the N pairs that spread farthest over those parameters (the sharper
of near-duplicates). Calibration then needs only those N: a joint solve's cost grows
about quadratically with the number of views.


Writes DIR/left/ and DIR/right/ (files named <pair index>_<name>, so sorted names
still pair up), DIR/selection.json (picked, skipped with reasons, coverage before and
after), and prints a summary and the calibrate command.
"""
EPILOG = """examples:
  stereodist select --left 'cap/left*.png' --right 'cap/right*.png' --inner 9x6 -n 40 --out sel
  stereodist select --left-video L.avi --right-video R.avi --inner 9x6 -n 40 --step 5 --out sel
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("input (images or videos)")
    src.add_argument("--left", metavar="GLOB", help="left images (quote the glob)")
    src.add_argument("--right", metavar="GLOB", help="right images")
    src.add_argument("--left-video", metavar="FILE", help="left video file")
    src.add_argument("--right-video", metavar="FILE", help="right video file")
    src.add_argument("--step", type=positive_int, default=1, help="videos: use every STEP-th frame")
    b = p.add_argument_group("board")
    b.add_argument("--board", choices=("chessboard", "charuco"), default="chessboard")
    b.add_argument("--inner", metavar="COLSxROWS", help="chessboard inner corners, e.g. 9x6")
    b.add_argument("--squares", metavar="COLSxROWS", help="squares (ChArUco)")
    b.add_argument("--square-mm", type=positive_float, default=10.0, help="square size (mm)")
    b.add_argument("--marker-mm", type=positive_float, help="ChArUco marker size (mm)")
    b.add_argument("--dict", default="4x4_50", help="ChArUco dictionary")
    p.add_argument("-n", type=positive_int, default=40, help="pairs to keep (default 40)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--workers", type=positive_int, default=2, help="detection processes (default 2)"
    )
    p.add_argument(
        "--keep-incomplete",
        action="store_true",
        help="chessboard: also keep pairs with corners missing (ChArUco always may)",
    )
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads the --left/--right images or videos; writes --out/selection.json and the
    picked pairs into --out/left and --out/right (empty or new: a selection is not
    mixed with an earlier one)."""
    plan = Plan()
    for option, value in (("--left", args.left), ("--right", args.right)):
        if value:
            plan.add_inputs(option, files_of_glob(value))
    for option, value in (("--left-video", args.left_video), ("--right-video", args.right_video)):
        if value:
            plan.add_inputs(option, [value])
    plan.outputs.append(
        Output("--out", args.out, kind="dir", files=("selection.json",), fresh=("left", "right"))
    )
    return plan


def _files(pattern: str, side: str) -> list[str]:
    import glob

    from stereodist.errors import InputError

    files = sorted(glob.glob(pattern))
    if not files:
        raise InputError(f"no {side} images match {pattern!r}")
    return files


def _read_video(path: str, step: int, side: str):
    import cv2
    import numpy as np

    from stereodist.errors import InputError, SourceOpenError

    if step < 1:
        raise InputError(f"--step must be >= 1, got {step}")
    cap = cv2.VideoCapture(path)
    if not cap.isOpened():
        raise SourceOpenError(f"cannot open {side} video {path}")
    frames, k = [], 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            if k % step == 0:
                frames.append((k, np.ascontiguousarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))))
            k += 1
    finally:
        cap.release()
    if not frames:
        raise InputError(f"{side} video {path} has no readable frames")
    return frames


def _write_video_frames(path: str, wanted: dict[int, str]) -> None:
    import cv2

    from stereodist import fileio

    cap = cv2.VideoCapture(path)
    k = 0
    try:
        while wanted:
            ok, frame = cap.read()
            if not ok:
                break
            if k in wanted:
                fileio.imwrite(wanted.pop(k), frame)
            k += 1
    finally:
        cap.release()


def run(args: argparse.Namespace) -> int:
    import json
    import shutil
    import sys
    from pathlib import Path

    from stereodist.calib.quality import coverage_summary, pair_quality
    from stereodist.calib.rejection import Rejection, RejectKind, kind_of
    from stereodist.calib.select import select_diverse
    from stereodist.calib.solve import detect_pairs
    from stereodist.cli._board import board_from_options
    from stereodist.errors import InputError

    files_mode = args.left is not None or args.right is not None
    video_mode = args.left_video is not None or args.right_video is not None
    if files_mode == video_mode:
        raise InputError("give either --left/--right GLOBs or --left-video/--right-video")
    if files_mode and (args.left is None or args.right is None):
        raise InputError("--left and --right must both be given")
    if video_mode and (args.left_video is None or args.right_video is None):
        raise InputError("--left-video and --right-video must both be given")
    if args.n < 1:
        raise InputError(f"-n must be positive, got {args.n}")
    board = board_from_options(args)
    note = ""
    if files_mode:
        lefts, rights = _files(args.left, "left"), _files(args.right, "right")
        if len(lefts) != len(rights):
            raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
        names = list(zip(lefts, rights, strict=True))
        det_l, det_r = lefts, rights
    else:
        fl = _read_video(args.left_video, args.step, "left")
        fr = _read_video(args.right_video, args.step, "right")
        if len(fl) != len(fr):
            note = f" (videos differ in length: {len(fl)} vs {len(fr)} frames used; pairs by index)"
        m = min(len(fl), len(fr))
        fl, fr = fl[:m], fr[:m]
        names = [(f"frame_{k:06d}", f"frame_{k:06d}") for k, _ in fl]
        det_l, det_r = [f for _, f in fl], [f for _, f in fr]
    dets = detect_pairs(
        det_l, det_r, board, names=names, progress=sys.stderr.isatty(), workers=args.workers
    )
    qualities = [
        pair_quality(d.left, d.right, board, name=d.names[0]) if d.ok else None for d in dets
    ]
    # ChArUco views are usable when partly out of view: only chessboards must be whole
    require_complete = args.board == "chessboard" and not args.keep_incomplete
    chosen, skipped = select_diverse(qualities, args.n, require_complete=require_complete)
    reasons = {i: r for i, r in skipped}
    for d in dets:
        if not d.ok:
            reasons[d.index] = d.reason or Rejection(RejectKind.NO_BOARD, "board not found")
    if not chosen:
        from stereodist.errors import BoardNotFoundError

        kinds = sorted({kind_of(r).value for r in reasons.values()})
        raise BoardNotFoundError(f"no usable pair among {len(dets)} ({'; '.join(kinds)})")
    out = Path(args.out)
    (out / "left").mkdir(parents=True, exist_ok=True)
    (out / "right").mkdir(parents=True, exist_ok=True)
    written = []
    if files_mode:
        for i in sorted(chosen):
            pair = []
            for side, src in (("left", names[i][0]), ("right", names[i][1])):
                dst = out / side / f"{i:04d}_{Path(src).name}"
                shutil.copy2(src, dst)
                pair.append(str(dst))
            written.append(pair)
    else:
        frame_of = [k for k, _ in fl]
        for side, video in (("left", args.left_video), ("right", args.right_video)):
            wanted = {
                frame_of[i]: str(out / side / f"{i:04d}_frame_{frame_of[i]:06d}.png")
                for i in chosen
            }
            _write_video_frames(video, dict(wanted))
        written = [
            [str(out / s / f"{i:04d}_frame_{frame_of[i]:06d}.png") for s in ("left", "right")]
            for i in sorted(chosen)
        ]
    cov_all = coverage_summary([q for q in qualities if q is not None])
    # select_diverse chooses detected pairs only (a quality each)
    picked = {i: q for i in chosen if (q := qualities[i]) is not None}
    cov_sel = coverage_summary(list(picked.values()))
    with_board = sum(q is not None for q in qualities)
    report = {
        "board": board.describe(),
        "pairs_read": len(dets),
        "pairs_with_board": with_board,
        "selected": [
            {
                "pair": list(names[i]),
                "written": w,
                "left": picked[i].left.to_dict(),
                "right": picked[i].right.to_dict(),
            }
            for i, w in zip(sorted(chosen), written, strict=True)
        ],
        "skipped": [
            {"pair": list(names[i]), "reason": str(r), "kind": kind_of(r).value}
            for i, r in sorted(reasons.items())
        ],
        "coverage_all": cov_all,
        "coverage_selected": cov_sel,
    }
    from stereodist import fileio

    fileio.write_text(out / "selection.json", json.dumps(report, indent=1))
    n_blur = sum(kind_of(r) is RejectKind.BLURRED for r in reasons.values())
    n_inc = sum(kind_of(r) is RejectKind.INCOMPLETE for r in reasons.values())
    n_none = len(dets) - with_board
    print(
        f"{len(dets)} pairs read{note}; board in both images in {report['pairs_with_board']}; "
        f"skipped {n_blur} blurred, {n_inc} incomplete, {n_none} without the board"
    )
    print(f"selected {len(chosen)} pairs -> {out}/left, {out}/right (details in selection.json)")
    print(f"coverage of the selection: {cov_sel['summary']}")
    for line in cov_sel.get("notes", []):
        print(f"note: {line}")
    if len(chosen) < args.n:
        print(f"only {len(chosen)} usable pairs for the {args.n} asked", file=sys.stderr)
    inner = f"{board.inner[0]}x{board.inner[1]}"
    opts = (
        f"--inner {inner}"
        if args.board == "chessboard"
        else f"--board charuco --squares {args.squares} --marker-mm {args.marker_mm:g} --dict {args.dict}"
    )
    print(
        f"calibrate with: stereodist calibrate --left '{out}/left/*' --right '{out}/right/*' "
        f"{opts} --square-mm {args.square_mm:g} --out rig.yaml"
    )
    return 0
