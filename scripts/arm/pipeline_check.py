"""The live path gives the same millimetres on aarch64 as on x86 (issue 13's ARM check).

Rendering is not what is checked on ARM (the ray-caster takes ~1 h per frame pair set
under emulation), the measurement is: so the host renders, the emulated arm64 Python
measures, and the two are compared.

    python scripts/arm/pipeline_check.py render DIR [DECODE]  # host: videos, rig, x86 readings
    python scripts/arm/pipeline_check.py check DIR            # arm64: measure again, compare

DECODE: ``auto`` (default, run_live's own choice) or ``no-planes`` (the same, but BGR
where it would pick the JPEG planes); ``check`` uses the host's choice. check.sh passes
``no-planes`` when the arm64 side cannot decode planes (no PyTurboJPEG 1.x or
libturbojpeg there), so that both sides run the same decoder.

``render`` writes, for red circles and markers (the two `stereodist bench` kinds), the
rendered moving targets as a 640x480 MJPG video pair (quality 95), the rig as OpenCV
YAML and the readings of ``run_live`` on those videos (the real ``video:`` source:
OpenCV's VideoCapture and its JPEG decoder, the pipeline, the JSON-lines messages).
``check`` runs the same on the other machine and compares pair by pair: the same
states, the same reasons, the distances within 1e-3 mm. Tolerance: the code is the
same float64 arithmetic on both; only OpenCV's and libjpeg-turbo's SIMD paths (AVX2 vs
NEON) may round differently. 1e-3 mm is ~50x below a reading's σ (0.02-0.06 mm here),
so rounding passes while a porting error (a pixel convention, a dtype, a threshold that
flips) fails. Exit 0 when everything agrees, 1 with the differences otherwise.
"""

from __future__ import annotations

import io
import json
import platform
import sys
from pathlib import Path

KINDS = ("markers", "circles")
N_PAIRS = 8
TOL_MM = 1e-3


def _readings(d: Path, kind: str, decode: str = "auto") -> tuple[str, list[dict]]:
    import cv2

    from stereodist.bench.live import TARGET_SPECS
    from stereodist.live.pipeline import MeasurementPipeline
    from stereodist.live.runner import auto_decode, run_live
    from stereodist.outputs.jsonl import JsonLinesPublisher
    from stereodist.rig import StereoRig
    from stereodist.sources.video import VideoPairSource

    cv2.setNumThreads(1)
    rig = StereoRig.load(d / f"{kind}.yaml")
    if decode == "no-planes":
        decode = auto_decode(MeasurementPipeline(rig, TARGET_SPECS[kind]))
        decode = "bgr" if decode == "ycbcr" else decode
    src = VideoPairSource(d / f"{kind}_left.avi", d / f"{kind}_right.avi")
    msgs: list[dict] = []
    run_live(
        src,
        rig,
        TARGET_SPECS[kind],
        publishers=[JsonLinesPublisher(io.StringIO())],
        on_message=msgs.append,
        decode=decode,
    )
    keep = ("frame", "state", "reasons", "distance_mm", "sigma_mm")
    used = src.properties.get("decode", src.decode)  # what was decoded (the fallbacks)
    return str(used), [{k: m.get(k) for k in keep} for m in msgs]


def render(d: Path, decode: str = "auto") -> None:
    import cv2

    from stereodist.bench.live import render_frames

    d.mkdir(parents=True, exist_ok=True)
    for kind in KINDS:
        rig, frames = render_frames(kind, n=N_PAIRS)
        rig.save(d / f"{kind}.yaml")
        for k, side in enumerate(("left", "right")):
            vw = cv2.VideoWriter(
                str(d / f"{kind}_{side}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480)
            )
            vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 95.0)
            for f in frames:
                vw.write(f[k])
            vw.release()
        used, readings = _readings(d, kind, decode)
        ref = {"machine": platform.machine(), "decode": used, "readings": readings}
        (d / f"{kind}_x86.json").write_text(json.dumps(ref, indent=1))
        print(
            f"pipeline-check: {kind}: {len(readings)} readings on {ref['machine']} (decode {used})"
        )


def check(d: Path) -> int:
    bad = 0
    for kind in KINDS:
        host = json.loads((d / f"{kind}_x86.json").read_text())
        ref = host["readings"]
        decode, got = _readings(d, kind, host["decode"])
        worst = 0.0
        if decode != host["decode"]:  # e.g. libturbojpeg0 missing on one side
            print(
                f"pipeline-check: {kind}: decoded {decode!r} here but {host['decode']!r} on "
                "x86 (the same decoder is needed on both: see sources.ycbcr)"
            )
            bad += 1
            continue
        if len(got) != len(ref):
            print(f"pipeline-check: {kind}: {len(got)} readings, x86 had {len(ref)}")
            bad += 1
            continue
        for a, b in zip(got, ref, strict=True):
            same = (a["frame"], a["state"], a["reasons"]) == (b["frame"], b["state"], b["reasons"])
            if a["distance_mm"] is None or b["distance_mm"] is None:
                same = same and a["distance_mm"] is b["distance_mm"]
            else:
                diff = abs(a["distance_mm"] - b["distance_mm"])
                worst = max(worst, diff)
                same = same and diff <= TOL_MM
            if not same:
                print(f"pipeline-check: {kind} differs: {platform.machine()} {a} vs x86 {b}")
                bad += 1
        states = sorted({r["state"] for r in got})
        print(
            f"pipeline-check: {kind}: {len(got)} readings on {platform.machine()} (decode "
            f"{decode}), states {states}, largest |distance - x86| {worst:.2e} mm (limit {TOL_MM:g})"
        )
    return 1 if bad else 0


def main(argv: list[str]) -> int:
    if not (2 <= len(argv) <= 3) or argv[0] not in ("render", "check"):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    d = Path(argv[1])
    if argv[0] == "render":
        render(d, argv[2] if len(argv) == 3 else "auto")
        return 0
    return check(d)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
