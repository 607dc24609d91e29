"""Write rendered pairs as a dataset: PNG pairs, ``truth.json`` and ``rig_truth.yaml``.

``truth.json`` (schema ``stereodist.simtruth/1``, units mm and px)::

    {"schema": "stereodist.simtruth/1", "units": "mm", "image_size": [w, h],
     "rig": StereoRig.to_dict(), ...meta (scene, board, effects, seed)...,
     "pairs": [{"index": 0, "left": "left_00.png", "right": "right_00.png",
                "seed": int, "objects": {name: ObjectTruth.to_dict()}}]}

Non-finite values (a point behind a camera) are written as null.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stereodist import fileio
from stereodist.errors import InputError
from stereodist.rig import StereoRig
from stereodist.sim.render import ObjectTruth, RenderedPair

TRUTH_SCHEMA = "stereodist.simtruth/1"


def pair_names(n: int) -> list[tuple[str, str]]:
    """File names of n pairs: ``left_00.png``/``right_00.png`` (more digits past 100)."""
    digits = max(2, len(str(max(n - 1, 0))))
    return [(f"left_{i:0{digits}d}.png", f"right_{i:0{digits}d}.png") for i in range(n)]


def write_dataset(
    directory: str | Path,
    rig: StereoRig,
    pairs: Sequence[RenderedPair],
    *,
    meta: dict[str, Any] | None = None,
    extra: Sequence[dict[str, Any]] | None = None,
) -> tuple[list[Path], list[Path]]:
    """Write pairs, truth and the true rig into ``directory`` (created if needed).

    ARGUMENTS
        directory: output folder. rig: the true rig (written as ``rig_truth.yaml``).
        pairs: the rendered pairs. meta: top-level fields added to truth.json.
        extra: optional per-pair dicts merged into each pair's entry.

    RETURNED VALUE
        (left paths, right paths).
    """
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output directory ({exc.strerror})") from exc
    if extra is not None and len(extra) != len(pairs):
        raise InputError(f"extra: {len(extra)} entries for {len(pairs)} pairs")
    lefts: list[Path] = []
    rights: list[Path] = []
    entries = []
    for i, ((ln, rn), pair) in enumerate(zip(pair_names(len(pairs)), pairs, strict=True)):
        for name, img, acc in ((ln, pair.left, lefts), (rn, pair.right, rights)):
            path = out / name
            if not fileio.imwrite(path, img):
                raise InputError(f"{path}: cannot write the image")
            acc.append(path)
        entry = {
            "index": i,
            "left": ln,
            "right": rn,
            "seed": pair.seed,
            "objects": {k: v.to_dict() for k, v in pair.truth.items()},
        }
        if extra is not None:
            entry.update(extra[i])
        entries.append(entry)
    doc = {
        "schema": TRUTH_SCHEMA,
        "units": "mm",
        "pixel_convention": "pixel centres at integer coordinates (docs/conventions.md)",
        "image_size": list(rig.image_size),
        "rig": rig.to_dict(),
        **(meta or {}),
        "pairs": entries,
    }
    fileio.write_text(out / "truth.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    rig.save(out / "rig_truth.yaml")
    return lefts, rights


def read_truth(directory: str | Path) -> tuple[dict[str, Any], list[dict[str, ObjectTruth]]]:
    """Read ``truth.json`` written by :func:`write_dataset`.

    RETURNED VALUE
        (doc, per_pair): the parsed JSON document, and per pair a dict of
        ObjectTruth by object name (null pixels back to NaN).
    """
    import numpy as np

    path = Path(directory) / "truth.json"
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from exc
    if doc.get("schema") != TRUTH_SCHEMA:
        raise InputError(f"{path}: schema {doc.get('schema')!r}, expected {TRUTH_SCHEMA!r}")

    def arr(rows: list, width: int) -> np.ndarray:
        a = np.array([[np.nan if v is None else v for v in r] for r in rows], np.float64)
        return a.reshape(-1, width)

    pairs = []
    for entry in doc["pairs"]:
        objs = {}
        for name, o in entry["objects"].items():
            objs[name] = ObjectTruth(
                points_L=arr(o["points_L_mm"], 3),
                px_left=arr(o["px_left"], 2),
                px_right=arr(o["px_right"], 2),
                in_left=np.array(o["in_left"], bool),
                in_right=np.array(o["in_right"], bool),
                ids=np.array(o["ids"], np.int64),
                pose=(np.array(o["pose"]["R"]), np.array(o["pose"]["t_mm"])),
            )
        pairs.append(objs)
    return doc, pairs
