"""``stereodist bench``: speed of the live path (sparse vs naive), soak run, calibration."""

from __future__ import annotations

import argparse
import json
import sys

from stereodist.outputpaths import Plan

HELP = "benchmark the live pipeline (sparse vs naive, 1 and 2 cores) or soak-test it"
DESCRIPTION = """\
Times the live measurement path on pre-rendered 640x480 pairs of two moving targets:
per stage (JPEG decode, detection, point rectification, triangulation, filter,
publish) for the sparse pipeline and for the naive one (remap both full images, detect
on them), in the same run, with the ratio; on one core (cv2.setNumThreads(1), one
process) and on both (two processes).

The drinking targets (drinking: cup-rim + a taught fixed: mouth; face-mouth: cup-rim +
face-mouth) run on pairs of the simulated drinking sequence (ray-cast cup and face);
their naive path is the same pipeline searching the whole image every pair (no
tracking). face-mouth needs its models ('stereodist models install'); with --targets
all it is skipped, with a note, when they are missing.

--soak S runs the real-time runner for S seconds at --fps on a paced source cycling
through pre-rendered pairs and prints memory (RSS, tracemalloc) and latency at the
start, middle and end, with the fitted growth per minute.
"""
EPILOG = """\
examples:
  stereodist bench                       # all target kinds, 1000 pairs each
  stereodist bench --targets drinking    # cup-rim + fixed mouth on the drinking scene
  stereodist bench --targets markers --pairs 2000 --json
  stereodist bench --soak 600 --fps 30   # the 10-minute soak run
  stereodist bench --calibration         # calibration speed (240 simulated pairs)
  stereodist bench --slow-client 6       # a client that stops reading vs none (A/B)
  stereodist bench --views-soak 600      # 10 min at 30 fps, dashboard + Foxglove open,
                                         # two clients connecting/disconnecting
  stereodist bench --drinking --pairs 200 # cup-rim + fixed mouth, tracked vs full search
  stereodist bench --clearance --pairs 300 # the drinking pipeline with and without --face
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--targets",
        choices=("markers", "circles", "both", "drinking", "face-mouth", "all"),
        default="all",
        help="target kind(s) to time: both = markers and circles; all (default) = those, "
        "drinking (cup-rim + fixed mouth) and face-mouth (cup-rim + face-mouth)",
    )
    p.add_argument("--pairs", type=int, default=1000, help="pairs per path (default 1000)")
    p.add_argument(
        "--frames",
        type=int,
        default=16,
        help="pre-rendered pairs cycled through (one period of the motion; default 16)",
    )
    p.add_argument("--one-core-only", action="store_true", help="skip the two-process run")
    p.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    p.add_argument("--soak", type=float, metavar="S", help="soak run of S seconds instead")
    p.add_argument("--fps", type=float, default=30.0, help="soak source rate (default 30)")
    p.add_argument(
        "--slow-client",
        type=int,
        metavar="ROUNDS",
        help="loop rate with a stalled client on the dashboard, Foxglove and WebSocket "
        "servers vs readers only: ROUNDS A/B chunks of --pairs pairs (stereodist.bench.views)",
    )
    p.add_argument(
        "--views-soak",
        type=float,
        metavar="S",
        help="soak run of S seconds at --fps with the dashboard, Foxglove and WebSocket "
        "servers, two open clients and two connecting/disconnecting every --churn-s",
    )
    p.add_argument(
        "--churn-s", type=float, default=3.0, help="client churn period of --views-soak (3 s)"
    )
    p.add_argument(
        "--calibration",
        action="store_true",
        help="run the calibration benchmark (stereodist.bench.calibration) instead",
    )
    p.add_argument(
        "--drinking",
        action="store_true",
        help="time cup-rim + a fixed mouth point on the simulated drinking sequence, tracked"
        " vs a full search every pair, one core (stereodist.bench.drinking) instead",
    )
    p.add_argument(
        "--clearance",
        action="store_true",
        help="time the drinking pipeline with and without --face (the clearance and the "
        "corridor's dense depth), one core (stereodist.bench.clearance) instead",
    )
    p.add_argument(
        "--calib-pairs",
        type=int,
        default=240,
        metavar="N",
        help="pairs calibrated end to end by --calibration (default 240, the seed's)",
    )


def paths(args: argparse.Namespace) -> Plan:
    """Reads and writes no file (renders in memory, temporary folders)."""
    return Plan()


def run(args: argparse.Namespace) -> int:
    from stereodist.errors import InputError

    if args.pairs < 10:
        raise InputError(f"--pairs {args.pairs}: need at least 10")
    if args.frames < 2:
        raise InputError(f"--frames {args.frames}: need at least 2")
    if args.drinking:
        from stereodist.bench import drinking

        drink = drinking.bench_drinking(frames=args.frames, pairs=args.pairs)
        print(json.dumps(drink) if args.json else drinking.format_report(drink))
        return 0
    if args.clearance:
        from stereodist.bench import clearance

        r = clearance.bench_clearance(frames=args.frames, pairs=args.pairs)
        print(json.dumps(r) if args.json else clearance.format_report(r))
        return 0
    if args.calibration:
        try:
            from stereodist.bench import calibration
        except ImportError:
            raise InputError("the calibration benchmark is not part of this build") from None
        r = calibration.run(pairs=args.calib_pairs, progress=True)
        print(json.dumps(r) if args.json else calibration.format_report(r))
        return 0

    from tqdm import tqdm

    from stereodist.bench import live

    if args.slow_client is not None or args.views_soak is not None:
        return _views(args)

    if args.soak is not None:
        if not args.soak > 0 or not args.fps > 0:
            raise InputError("--soak and --fps must be positive")
        bar = tqdm(total=round(args.soak), unit="s", desc="soak", file=sys.stderr)

        def tick(t: float) -> None:
            bar.n = min(round(t), bar.total)
            bar.refresh()

        try:
            res = live.soak(seconds=args.soak, fps=args.fps, n_frames=args.frames, progress=tick)
        finally:
            bar.close()
        if args.json:
            print(json.dumps(res.summary(), indent=2))
        else:
            print(f"soak: {args.soak:.0f} s at {args.fps:g} fps, markers, 640x480")
            print(res.table())
        return 0

    if args.targets == "all":
        kinds: tuple[str, ...] = live.KINDS
        from stereodist.models import ModelMissingError, model_path

        try:
            for name in ("face_detection_short_range.tflite", "face_landmark.tflite"):
                model_path(name)
        except ModelMissingError as exc:
            print(f"stereodist bench: face-mouth skipped: {exc}", file=sys.stderr)
            kinds = tuple(k for k in kinds if k != "face-mouth")
    elif args.targets == "both":
        kinds = ("markers", "circles")
    else:
        kinds = (args.targets,)
    results = live.run(
        kinds=kinds,
        pairs=args.pairs,
        n_frames=args.frames,
        two_cores=not args.one_core_only,
        progress=lambda text: print(f"stereodist bench: {text}", file=sys.stderr),
    )
    if args.json:
        print(live.to_json(results))
    else:
        for result in results:
            print(result.table())
            print()
    return 0


def _views(args: argparse.Namespace) -> int:
    """--slow-client and --views-soak (stereodist.bench.views)."""
    from tqdm import tqdm

    from stereodist.bench import views
    from stereodist.errors import InputError

    if args.slow_client is not None:
        if args.slow_client < 1:
            raise InputError("--slow-client: need at least 1 round")
        slow = views.slow_client(
            pairs=args.pairs,
            rounds=args.slow_client,
            n_frames=args.frames,
            progress=lambda text: print(f"stereodist bench: {text}", file=sys.stderr),
        )
        print(
            f"slow client: markers, 640x480, {args.pairs} pairs per chunk, as fast as the loop "
            "goes; dashboard + Foxglove + WebSocket servers, one reading client each"
        )
        print(slow.table())
        return 0
    if not args.views_soak > 0 or not args.fps > 0 or not args.churn_s > 0:
        raise InputError("--views-soak, --fps and --churn-s must be positive")
    bar = tqdm(total=round(args.views_soak), unit="s", desc="views soak", file=sys.stderr)

    def tick(t: float) -> None:
        bar.n = min(round(t), bar.total)
        bar.refresh()

    try:
        res = views.soak(
            seconds=args.views_soak,
            fps=args.fps,
            churn_s=args.churn_s,
            n_frames=args.frames,
            progress=tick,
        )
    finally:
        bar.close()
    if args.json:
        print(
            json.dumps(
                {
                    **res.summary(),
                    "connects": res.connects,
                    "connect_failures": res.connect_failures,
                },
                indent=2,
            )
        )
    else:
        print(
            f"views soak: {args.views_soak:.0f} s at {args.fps:g} fps, markers, 640x480, "
            f"dashboard + Foxglove + WebSocket, 2 open clients, 2 churning every {args.churn_s:g} s"
        )
        print(res.table())
        print(
            f"client connections: {res.connects} ({res.connect_failures} failed); "
            f"frames received by the open clients: {res.reader_frames}"
        )
    return 0
