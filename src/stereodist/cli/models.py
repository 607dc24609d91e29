"""``stereodist models``: install or list the model files ``face-mouth`` needs."""

from __future__ import annotations

import argparse

from stereodist.outputpaths import Output, Plan

HELP = "install or list the face models (MediaPipe's, Apache-2.0) that face-mouth runs"
DESCRIPTION = """\
face-mouth runs MediaPipe's face detector and face landmark models with LiteRT
(pip install ai-edge-litert: the landmark model ~2.5x faster) when it is installed,
else with OpenCV's dnn ($STEREODIST_FACE_RUNTIME=opencv|litert|auto chooses); 'list'
says which. 'install' fetches the mediapipe==0.10.21 wheel with pip (--no-deps, nothing else is
installed), extracts the two model files into the model folder and checks their
sizes and sha256. The folder is $STEREODIST_MODELS, else ~/.cache/stereodist/models.
"""
EPILOG = """\
examples:
  stereodist models install
  stereodist models install --wheel mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl
  stereodist models list
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["install", "list"], help="install, or list what is there")
    p.add_argument("--dir", help="model folder (default $STEREODIST_MODELS or the user cache)")
    p.add_argument("--wheel", help="an already downloaded mediapipe 0.10.21 wheel (offline)")


def paths(args: argparse.Namespace) -> Plan:
    """install: reads --wheel, writes into the model folder (files already there and
    correct are kept, a wrong one is replaced by the checked one: no --overwrite)."""
    if args.action != "install":
        return Plan()
    from stereodist.models import models_dir

    plan = Plan(outputs=[Output("--dir", args.dir or models_dir(), kind="dir")])
    plan.add_inputs("--wheel", [args.wheel] if args.wheel else [])
    return plan


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from stereodist.models import MODELS, check_file, install, models_dir

    d = Path(args.dir) if args.dir else models_dir()
    if args.action == "install":
        if args.wheel and not Path(args.wheel).is_file():
            from stereodist.errors import InputError

            raise InputError(f"--wheel {args.wheel}: no such file")
        for p in install(d, wheel=args.wheel):
            print(f"{p} ({p.stat().st_size} bytes, sha256 ok)")
        return 0
    from stereodist.targets.face_landmarks import choose_runtime

    bad = 0
    for m in MODELS.values():
        why = check_file(d / m.name, m)
        print(f"{d / m.name}: {'ok' if why is None else why}")
        bad += why is not None
    runtime = choose_runtime()
    print(
        "runtime: LiteRT (ai_edge_litert)"
        if runtime == "litert"
        else "runtime: OpenCV dnn (pip install ai-edge-litert: the landmark model ~2.5x faster)"
    )
    if bad:
        from stereodist.errors import InputError

        raise InputError(
            f"{bad} of {len(MODELS)} model file(s) missing or wrong in {d}: "
            "run 'stereodist models install'"
        )
    return 0
