"""``stereodist live``: real-time distance with a safety state, streamed to the robot."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections import Counter
from typing import TYPE_CHECKING, Any

from stereodist.cli._paths import add_overwrite, check_pixel_targets, source_files, target_files
from stereodist.cli._types import positive_float, positive_int
from stereodist.outputpaths import Output, Plan

if TYPE_CHECKING:
    from stereodist.rig import StereoRig
    from stereodist.sources.base import FramePair, Source

HELP = (
    "measure in real time from cameras, files or the simulator (JSON lines, UDP, WebSocket, "
    "Foxglove, a dashboard page, MCAP/ROS 2 recordings)"
)
DESCRIPTION = """\
Measure the distance between two targets on every frame pair, in real time, with a
1-sigma uncertainty and a safety state (VALID / DEGRADED / INVALID + reasons), and
stream it as JSON lines (schema stereodist.measurement/1, docs/live.md).

Sources: sim | usb:0,1 | sbs:0 | video:L.avi,R.avi | images:'L/*.png','R/*.png' | mcap:FILE
Targets: red-circles | marker:ID | marker:ID@DX,DY,DZ (offset in mm, marker frame) | point:X,Y
"""
EPILOG = """\
examples:
  stereodist live --source sim:n_frames=30,prerender=true --json-lines
  stereodist live --source usb:0,1 --calib rig.yaml --targets marker:7@0,-35,0,marker:3 \\
      --udp 127.0.0.1:9870 --record run.mcap
  stereodist live --source video:L.avi,R.avi --calib rig.yaml --targets red-circles \\
      --json-lines out.jsonl
  stereodist live --source usb:0,1 --calib rig.yaml --dashboard 0.0.0.0:8080 \\
      --foxglove 127.0.0.1:8765 --record run.mcap --ros2
      (prints the page's URLs on this machine's addresses with its token, a QR code of
      the first for a phone, and the Foxglove URL, on stderr)

output (one line per pair):
  {"schema": "stereodist.measurement/1", "frame": 12, "t_capture_s": 0.4, "latency_ms": 3.1,
   "distance_mm": 49.98, "sigma_mm": 0.03, "state": "VALID", "reasons": [], "targets": [...],
   "skew_ms": 0.0, "fps": 30.0, ...}

exit: 0 when the source ends or --duration/--max-pairs is reached (also when the reader
of stdout closes the pipe early, e.g. | head -1), 130 on Ctrl-C (SIGINT), 143 on SIGTERM;
the summary line is printed on stderr in every case.
"""


def _source_epilog() -> str:
    from stereodist.sources import source_help

    return "source kinds and their KEY=VALUE options:\n" + source_help() + "\n"


EPILOG = EPILOG + "\n" + _source_epilog()


def _hostport(text: str, what: str) -> tuple[str, int]:
    from stereodist.errors import InputError

    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise InputError(f"{what} {text!r}: expected HOST:PORT")
    return host or "127.0.0.1", int(port)


def _announce(what: str, url: str) -> None:
    """One line on stderr with a server's URL (the only place a generated token is shown)."""
    print(f"stereodist live: {what}: {url}", file=sys.stderr, flush=True)


def _announce_dashboard(dash: Any) -> None:
    """The dashboard's URL on stderr; bound off loopback, every URL a phone on the
    same network can open (the machine's addresses, not ``0.0.0.0``) and a QR code of
    the first."""
    if dash.token is None:
        _announce("dashboard", dash.url)
        return
    from stereodist.outputs.dashboard.urls import qr_text

    urls = dash.urls()
    if not urls:
        _announce("dashboard (this machine has no network address: only it can open)", dash.url)
        return
    for u in urls:
        _announce("dashboard", u)
    print(f"stereodist live: scan to open {urls[0]}", file=sys.stderr)
    print(qr_text(urls[0]), file=sys.stderr, flush=True)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--source", required=True, help="capture source spec (see above)")
    p.add_argument(
        "--calib",
        help="rig file (OpenCV YAML/XML); optional for --source sim (its true rig) and for "
        "mcap: (the rig the recording carries)",
    )
    p.add_argument(
        "--targets", default="red-circles", help="the two targets (default: red-circles)"
    )
    p.add_argument(
        "--json-lines",
        nargs="?",
        const="-",
        metavar="FILE",
        help="write JSON lines to FILE (default: stdout)",
    )
    p.add_argument("--udp", metavar="HOST:PORT", help="send each message as a UDP datagram")
    p.add_argument("--ws", metavar="HOST:PORT", help="serve a WebSocket stream")
    p.add_argument(
        "--foxglove",
        metavar="HOST:PORT",
        help="serve a Foxglove live view (foxglove.sdk.v1 WebSocket; port 0: a free one; "
        "layout: docs/foxglove/stereodist-layout.json)",
    )
    p.add_argument(
        "--dashboard",
        metavar="HOST:PORT",
        help="serve the bedside dashboard page (phone or laptop browser; port 0: a free "
        "one). Off 127.0.0.1 a token is required: generated and printed in the URL",
    )
    p.add_argument(
        "--token",
        help="shared secret for --udp/--ws/--foxglove/--dashboard (required for a "
        "non-loopback --udp/--ws; generated for --foxglove/--dashboard when not given)",
    )
    p.add_argument(
        "--record",
        metavar="FILE.mcap",
        help="record pairs, messages and the rig to MCAP (an existing FILE is kept: the "
        "recording gets the next free name FILE-1.mcap, ... unless --overwrite)",
    )
    p.add_argument(
        "--record-format",
        choices=("jpeg", "png"),
        default="jpeg",
        help="image encoding of --record: jpeg (small) or png (lossless: a replay "
        "measures exactly what the live run measured)",
    )
    p.add_argument(
        "--ros2",
        action="store_true",
        help="write --record as a ROS 2 recording (CDR: sensor_msgs/CompressedImage, "
        "CameraInfo, geometry_msgs/PointStamped, tf, stereodist_msgs/Distance; metres) "
        "that ros2 bag play and Foxglove read; default: stereodist's JSON recording",
    )
    p.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds")
    p.add_argument("--max-pairs", type=positive_int, metavar="N", help="stop after N pairs")
    p.add_argument(
        "--max-skew-ms", type=positive_float, default=10.0, help="skew bound (default 10)"
    )
    p.add_argument(
        "--max-epipolar-px",
        type=positive_float,
        default=1.0,
        help="vertical mismatch bound (default 1)",
    )
    p.add_argument(
        "--stale-ms", type=positive_float, default=250.0, help="watchdog timeout (default 250 ms)"
    )
    p.add_argument(
        "--depth-range-mm",
        default="50,300",
        metavar="MIN,MAX",
        help="working depth range (default 50,300)",
    )
    p.add_argument(
        "--no-filter", action="store_true", help="report raw distances (no Kalman filter)"
    )
    drop = p.add_mutually_exclusive_group()
    drop.add_argument(
        "--realtime",
        dest="drop_stale",
        action="store_const",
        const=True,
        help="drop stale pairs (default for cameras and the real-time simulator)",
    )
    drop.add_argument(
        "--every-pair",
        dest="drop_stale",
        action="store_const",
        const=False,
        help="measure every pair (default for files)",
    )
    p.add_argument("--quiet", action="store_true", help="no status line on stderr")
    rig = p.add_argument_group("rig health (docs/rig-health.md)")
    rig.add_argument(
        "--rig-reference",
        metavar="TARGET",
        help="a target fixed to the rig (e.g. marker:9 on the helmet brim): a knock of the "
        "right camera makes readings INVALID 'rig:' (taught over the first pairs)",
    )
    rig.add_argument(
        "--rig-reference-file",
        metavar="FILE.json",
        help="the reference's taught pixels (check-rig --teach) instead of the first pairs",
    )
    rig.add_argument(
        "--rig-correct",
        action="store_true",
        help="apply the estimated rotation correction (reported as rig_correction)",
    )
    rig.add_argument(
        "--rig-check",
        action="store_true",
        help="check pitch/roll from matched features, and the yaw from a measured "
        "marker's side when there is no --rig-reference (implied by --rig-reference "
        "and --rig-size)",
    )
    rig.add_argument(
        "--rig-size",
        metavar="MARKER[,MARKER]",
        help="markers (marker:ID) whose side is the yaw's witness even when they are not "
        "measured (located every pair; without --rig-reference)",
    )
    rig.add_argument(
        "--rig-no-size",
        action="store_true",
        help="do not use markers' sides as a yaw witness",
    )
    from stereodist.cli.live_face import add_face_arguments

    add_face_arguments(p)  # --face (cli/live_face.py)
    add_overwrite(p)


def paths(args: argparse.Namespace) -> Plan:
    """Reads --calib, the --source files, the files of --targets and the rig reference;
    writes --json-lines FILE (a stream) and --record (a recording: renamed, not replaced)."""
    plan = Plan()
    plan.add_inputs("--calib", [args.calib] if args.calib else [])
    plan.add_inputs("--source", source_files(args.source))
    plan.add_inputs("--targets", target_files(args.targets))
    plan.add_inputs("--rig-reference", target_files(args.rig_reference))
    if args.rig_reference_file:
        plan.add_inputs("--rig-reference-file", [args.rig_reference_file])
    if getattr(args, "face", None):
        plan.add_inputs("--face", [args.face])
    if args.json_lines not in (None, "-"):
        plan.outputs.append(Output("--json-lines", args.json_lines, kind="stream"))
    if args.record:
        plan.outputs.append(
            Output(
                "--record",
                args.record,
                kind="recording",
                dest="record",
                suffixes=(".mcap",),
                what="a recording (MCAP)",
            )
        )
    return plan


class StatusLine:
    """fps, latency and state on stderr: refreshed in place on a terminal, a line every
    few seconds otherwise."""

    def __init__(self, stream: Any = None, *, period_s: float | None = None) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period_s = period_s if period_s is not None else (0.25 if self.tty else 5.0)
        self._last = 0.0
        self._shown = False

    def __call__(self, msg: dict[str, Any]) -> None:
        now = time.monotonic()
        if now - self._last < self.period_s:
            return
        self._last = now
        fps = msg.get("fps")
        lat = msg.get("latency_ms")
        d = msg.get("distance_mm")
        text = (
            f"frame {msg['frame']:>6}  "
            + (f"{fps:5.1f} fps  " if fps is not None else "   -- fps  ")
            + f"latency {lat if lat is not None else float('nan'):6.1f} ms  {msg['state']:<8}  "
            + (f"{d:8.2f} mm" if d is not None else "      -- mm")
            + (f"  {msg['reasons'][0]}" if msg["reasons"] else "")
        )
        if self.tty:
            self.stream.write("\r" + text[:150] + "\x1b[K")
            self._shown = True
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()


def _rig_health(args: argparse.Namespace) -> Any:
    """A ``rig -> RigHealth`` factory from the rig-health flags, or None."""
    from stereodist.errors import InputError

    ref = getattr(args, "rig_reference", None)
    sizes = [v for v in (getattr(args, "rig_size", None) or "").split(",") if v.strip()]
    if sizes and ref:
        raise InputError("--rig-size is the witness without a reference: not with --rig-reference")
    if sizes and getattr(args, "rig_no_size", False):
        raise InputError("--rig-size and --rig-no-size contradict each other")
    if not (ref or args.rig_check or sizes):
        if args.rig_correct or args.rig_reference_file:
            raise InputError("--rig-correct/--rig-reference-file need --rig-reference")
        return None
    if args.rig_correct and not ref:
        raise InputError("--rig-correct needs --rig-reference (yaw is fixed by it)")
    doc = None
    if args.rig_reference_file:
        import json
        from pathlib import Path

        try:
            doc = json.loads(Path(args.rig_reference_file).read_text())
        except OSError as exc:
            raise InputError(
                f"--rig-reference-file {args.rig_reference_file}: {exc.strerror}"
            ) from None
        except ValueError as exc:
            raise InputError(f"--rig-reference-file {args.rig_reference_file}: {exc}") from None

    def make(rig: Any) -> Any:
        from stereodist.live.righealth import RigHealthConfig, build_rig_health, load_taught

        cfg = RigHealthConfig(
            apply_correction=args.rig_correct,
            sizes="off" if getattr(args, "rig_no_size", False) else "auto",
        )
        h = build_rig_health(rig, ref, config=cfg, sizes=sizes)
        if doc is not None:
            load_taught(h, doc, where=f"--rig-reference-file {args.rig_reference_file}")
        return h

    return make


def _choose_rig(args: argparse.Namespace, source: Source) -> tuple[StereoRig, str | None]:
    """The rig to measure with and a note for stderr (or None): --calib; else the one
    the source carries (a recording's rig, the simulator's true rig). A recording whose
    rig differs from --calib is measured with --calib, and the note says so."""
    from stereodist.errors import InputError
    from stereodist.rig import StereoRig

    carried = getattr(source, "rig", None)  # sim: its true rig; mcap: the recorded one
    if args.calib:
        rig = StereoRig.load(args.calib)
        why = rig_difference(rig, carried) if source.kind == "mcap" and carried else None
        if why:
            return rig, (
                f"warning: --calib {args.calib} is not the rig recorded in {args.source} "
                f"({why}): measuring with --calib"
            )
        return rig, None
    if carried is not None:
        what = "the simulator's true rig" if source.kind == "sim" else "the recorded rig"
        return carried, f"no --calib: using {what}"
    if source.kind == "mcap":
        raise InputError(
            f"--source {args.source}: the recording carries no rig (recorded before rigs were "
            "stored): give --calib rig.yaml"
        )
    raise InputError(f"--source {args.source}: --calib rig.yaml is required")


def rig_difference(a: Any, b: Any) -> str | None:
    """None when rigs ``a`` and ``b`` have the same parameters (to 1e-9 relative), else
    the first difference in words (``baseline 55.000 vs 60.000 mm``)."""
    import numpy as np

    if a.image_size != b.image_size:
        return (
            f"image size {a.image_size[0]}x{a.image_size[1]} vs {b.image_size[0]}x{b.image_size[1]}"
        )
    if not np.allclose(a.T, b.T, rtol=1e-9, atol=1e-9):
        return f"baseline {a.baseline_mm:.3f} vs {b.baseline_mm:.3f} mm"
    for side in ("left", "right"):
        ca, cb = getattr(a, side), getattr(b, side)
        if not np.allclose(ca.K, cb.K, rtol=1e-9, atol=1e-9):
            return f"{side} fx {ca.fx:.3f} vs {cb.fx:.3f} px (or another intrinsic)"
        if ca.dist.shape != cb.dist.shape or not np.allclose(
            ca.dist, cb.dist, rtol=1e-9, atol=1e-12
        ):
            return f"{side} lens distortion differs"
    if not np.allclose(a.R, b.R, rtol=1e-9, atol=1e-12):
        return "the rotation between the cameras differs"
    return None


def _pace_if_realtime(args: argparse.Namespace, source: Source) -> None:
    """--realtime on a file, a recording or the simulator: deliver its pairs at its own
    pace (a file read as fast as it goes would have almost every pair dropped)."""
    from stereodist.errors import InputError

    if not args.drop_stale or source.is_live:
        return
    if not hasattr(source, "realtime"):
        raise InputError(
            f"--realtime: the {source.kind}: source cannot be paced at its frame rate (read as "
            "fast as it goes, almost every pair would be dropped): use --every-pair, or a "
            "video:, mcap: or sim: source"
        )
    source.realtime = True


def run(args: argparse.Namespace) -> int:
    from stereodist.errors import InputError
    from stereodist.live.filter import FilterConfig
    from stereodist.live.runner import run_live
    from stereodist.live.safety import SafetyConfig
    from stereodist.sources import open_source
    from stereodist.targets.registry import parse_targets

    parse_targets(args.targets)  # fail early on a bad spec
    try:
        lo, hi = (float(v) for v in args.depth_range_mm.split(","))
    except ValueError:
        raise InputError(
            f"--depth-range-mm {args.depth_range_mm!r}: expected MIN,MAX in mm"
        ) from None
    safety = SafetyConfig(
        max_skew_ms=args.max_skew_ms,
        max_epipolar_px=args.max_epipolar_px,
        stale_after_ms=args.stale_ms,
        depth_range_mm=(lo, hi),
    )
    rig_health = _rig_health(args)
    from stereodist.cli.live_face import clearance_step

    clearance = clearance_step(args)  # --face (cli/live_face.py)
    source = open_source(args.source)
    rig, note = _choose_rig(args, source)  # every input checked before an output is created
    check_pixel_targets(args.targets, rig.image_size, option="--targets")
    check_pixel_targets(args.rig_reference, rig.image_size, option="--rig-reference")
    _pace_if_realtime(args, source)
    publishers: list[Any] = []
    status = None if args.quiet else StatusLine()
    tally = _Tally(status)
    stop = _StopSignals()
    summary = None
    code = 0
    if args.ros2 and not args.record:
        raise InputError("--ros2 needs --record FILE.mcap")
    created: list[str] = []  # files this run created (exclusively)
    try:
        if args.json_lines is not None:
            from stereodist.outputs.jsonl import JsonLinesPublisher

            publishers.append(JsonLinesPublisher(args.json_lines, exclusive=not args.overwrite))
            created.append(args.json_lines)
        if args.udp:
            from stereodist.outputs.udp import UdpPublisher

            host, port = _hostport(args.udp, "--udp")
            publishers.append(UdpPublisher(host, port, token=args.token))
        if args.ws:
            from stereodist.outputs.websocket import WebSocketPublisher

            host, port = _hostport(args.ws, "--ws")
            publishers.append(WebSocketPublisher(host, port, token=args.token))
        if args.foxglove:
            from stereodist.outputs.foxglove import FoxglovePublisher
            from stereodist.outputs.net import parse_host_port

            host, port = parse_host_port(args.foxglove, what="--foxglove")
            fox = FoxglovePublisher(host, port, rig, token=args.token)
            publishers.append(fox)
            _announce("Foxglove live view", fox.url)
        if args.dashboard:
            from stereodist.outputs.dashboard import DashboardPublisher
            from stereodist.outputs.net import parse_host_port

            host, port = parse_host_port(args.dashboard, what="--dashboard")
            dash = DashboardPublisher(host, port, rig, token=args.token)
            publishers.append(dash)
            _announce_dashboard(dash)
        if args.record:
            from stereodist.cli.main import renamed_notes

            renamed_notes(args)
        if args.record and args.ros2:
            from stereodist.outputs.ros2 import Ros2McapRecorder

            publishers.append(
                Ros2McapRecorder(
                    args.record, rig, image_format=args.record_format, exclusive=not args.overwrite
                )
            )
        elif args.record:
            from stereodist.outputs.mcap import McapRecorder

            publishers.append(
                McapRecorder(
                    args.record,
                    image_format=args.record_format,
                    source_properties=dict(source.properties) if source.is_open else None,
                    rig=rig,
                    exclusive=not args.overwrite,
                )
            )
        if args.record:
            created.append(args.record)
        if note:
            print(f"stereodist live: {note}", file=sys.stderr)
        # one critical section from the first publisher to the last: a stop signal is
        # honoured only when every output has the message (JSON lines and --record agree)
        n = len(publishers)
        guarded = [
            _Guarded(p, stop, first=i == 0, last=i == n - 1) for i, p in enumerate(publishers)
        ]
        with stop.installed():
            try:
                with source:
                    summary = run_live(
                        source,
                        rig,
                        args.targets,
                        publishers=guarded,
                        duration_s=args.duration,
                        max_pairs=args.max_pairs,
                        safety=safety,
                        filter=FilterConfig(enabled=not args.no_filter),
                        drop_stale=args.drop_stale,
                        on_message=tally,
                        rig_health=rig_health,
                        target_options={"calib": args.calib} if args.calib else None,
                        clearance=clearance,
                    )
            except KeyboardInterrupt:
                signum = stop.received or signal.SIGINT
                code = 128 + int(signum)
                tally.end_reason = signal.Signals(signum).name
            except BrokenPipeError as exc:
                if args.json_lines != "-":
                    raise
                tally.end_reason = "stdout closed"
                exc.stereodist_stdout = True  # type: ignore[attr-defined]
                code = -1
    except BaseException:
        _close_all(publishers)
        if not tally.states and not args.overwrite:
            _remove_unused(created)  # failed before its first message: no empty file left
        raise
    finally:
        if status is not None:
            status.finish()
        _close_all(publishers)
    if summary is not None:
        states = ", ".join(f"{k} {v}" for k, v in sorted(summary.states.items()))
        line = (
            f"{summary.pairs} pairs in {summary.wall_s:.1f} s ({summary.fps:.1f} pairs/s), "
            f"{summary.dropped} dropped, {states}; stopped: {summary.end_reason}"
        )
        line += "".join(check_line(n, r) for n, r in summary.checks.items())
    else:
        line = tally.summary()
    print(f"stereodist live: {line}", file=sys.stderr)
    if code == -1:  # the reader of stdout has gone: quiet, like any filter in a pipe
        from stereodist.cli.main import silence_stdout

        silence_stdout()
        return 0
    return code


class _Tally:
    """What ``run_live`` emitted, counted from its messages (``on_message``), so a run
    ended by a signal or a closed pipe still gets its summary line."""

    def __init__(self, status: StatusLine | None) -> None:
        self.status = status
        self.t0 = time.monotonic()
        self.pairs = 0
        self.drops = 0
        self.states: Counter[str] = Counter()
        self.end_reason = ""
        self.checks: dict[str, dict[str, int]] = {}

    def __call__(self, msg: dict[str, Any]) -> None:
        if msg.get("t_capture_s") is not None:  # a measured pair (not stale/stopped)
            self.pairs += 1
        for t in msg.get("targets", ()):
            chk = (t.get("extra") or {}).get("check")
            if isinstance(chk, dict) and "state" in chk:
                rec = self.checks.setdefault(
                    t["name"], {"pairs": 0, "available": 0, "agree": 0, "disagree": 0}
                )
                rec["pairs"] += 1
                if chk["state"] in ("agree", "disagree"):
                    rec["available"] += 1
                    rec[chk["state"]] += 1
        self.states[msg["state"]] += 1
        self.drops = int(msg.get("drops") or self.drops)
        if self.status is not None:
            self.status(msg)

    def summary(self) -> str:
        wall = time.monotonic() - self.t0
        states = ", ".join(f"{k} {v}" for k, v in sorted(self.states.items()))
        rate = self.pairs / wall if wall > 0 else 0.0
        line = (
            f"{self.pairs} pairs in {wall:.1f} s ({rate:.1f} pairs/s), {self.drops} dropped, "
            f"{states}; stopped: {self.end_reason}"
        )
        for name, rec in self.checks.items():
            shown = {**rec, "available_share": rec["available"] / max(rec["pairs"], 1)}
            line += check_line(name, shown)
        return line


def check_line(name: str, rec: dict[str, Any]) -> str:
    """The summary's words for a taught point's face cross-check record."""
    return (
        f"; {name}: face check available on {100 * rec['available_share']:.0f} % of"
        f" {rec['pairs']} pairs (agree {rec['agree']}, disagree {rec['disagree']})"
    )


class _StopSignals:
    """SIGINT/SIGTERM end the run at a clean point: the handler raises
    KeyboardInterrupt at once, except while a publisher is writing (a half-written
    JSON line or MCAP record), where it is deferred to the end of that write."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.critical = 0

    def _handler(self, signum: int, _frame: Any) -> None:
        self.received = signum
        if self.critical == 0:
            raise KeyboardInterrupt

    def check(self) -> None:
        if self.received is not None and self.critical == 0:
            raise KeyboardInterrupt

    def installed(self) -> Any:
        import contextlib
        import threading

        @contextlib.contextmanager
        def ctx():
            if threading.current_thread() is not threading.main_thread():
                yield  # signals are delivered to the main thread only
                return
            old = {
                s: signal.signal(s, self._handler)
                for s in (signal.SIGINT, signal.SIGTERM)
                if signal.getsignal(s) is not signal.SIG_IGN  # nohup & co: stay ignored
            }
            try:
                yield
            finally:
                for s, h in old.items():
                    signal.signal(s, h)

        return ctx()


class _Guarded:
    """A publisher whose ``publish`` is not cut in half by a stop signal; the guards of
    one run share one critical section per message, from the ``first`` publisher to
    the ``last`` (the runner publishes to them in order)."""

    def __init__(
        self, inner: Any, stop: _StopSignals, *, first: bool = True, last: bool = True
    ) -> None:
        self._inner = inner
        self._stop = stop
        self._first = first  # opens the critical section of one message's fan-out
        self._last = last  # closes it, then honours a deferred signal

    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        if self._first:
            self._stop.critical += 1
        try:
            self._inner.publish(msg, pair=pair)
        except BaseException:
            self._stop.critical = 0  # the fan-out ends here: signals are no longer deferred
            raise
        if self._last:
            self._stop.critical -= 1
            self._stop.check()

    def __getattr__(self, name: str) -> Any:  # record, record_lost, close, ...
        return getattr(self._inner, name)


def _remove_unused(created: list[str]) -> None:
    """Remove the --json-lines / --record files of a run that failed before publishing
    anything: created exclusively by this run, they hold no message, and running it
    again, fixed, must not find them in the way. Devices and pipes are left alone."""
    import contextlib
    import os

    for path in created:
        if path != "-" and os.path.isfile(path):
            with contextlib.suppress(OSError):
                os.remove(path)


def _close_all(publishers: list[Any]) -> None:
    """Close every publisher, even when one fails to (e.g. flushing a closed pipe)."""
    for p in publishers:
        try:
            p.close()
        except BrokenPipeError:
            pass
