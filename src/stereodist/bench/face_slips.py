"""``check=face`` with a lips record on the simulator's drinking scene: the figures of
docs/mouth.md ("The lips record").

The mouth is taught as ``stereodist teach mouth`` does on the simulator's teaching
sequence (:mod:`stereodist.sim.teach`: the drinking scene's face at rest, a red disc on
a card 1 mm in front of the mouth, then the disc taken away): the taught point is the
disc's centre (tremor-free: ``teach mouth`` lands 0.005 mm from its mean), the record
face-mouth's readings of the lips on ``lips_pairs`` pairs after the disc is gone
(:func:`teach_record`). On the drinking scene's approach (the head moving 3.7 mm and
1.5° against the rig, the cup coming to the lower lip) the taught point follows the
head (:func:`taught_at`: un-slipped), or is moved by a slip; each pair's face-mouth
reading is checked with the record (:func:`~stereodist.targets.fixed.cross_check`,
``record=``) and without it (the along-normal check; taught σ 0.3 mm as in
:func:`stereodist.bench.face_generator.slips`).

``python -m stereodist.bench.face_slips [--pairs 70]`` prints a Markdown table: per
slip, the pairs the check spoke, flagged (the first second; the whole approach) with
and without the record.

SYNOPSIS
    rec, taught = teach_record(seed_rig())
    rows = record_slips(seed_rig(), rec, taught, pairs=16)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from stereodist.bench.face_generator import SLIPS_MM

if TYPE_CHECKING:
    from stereodist.rig import StereoRig
    from stereodist.targets.lips_record import LipsRecord

# slips of the taught point (frame L, mm); "±los": 10 mm along the mouth's line of sight
# (the generator's 10 mm slips, less its taught point at the mouth and 1 mm in front)
SLIPS: dict[str, tuple[float, float, float] | str] = {
    "un-slipped": (0.0, 0.0, 0.0),
    **{k: v for k, v in SLIPS_MM.items() if k.startswith(("+10", "-10", "10 "))},
    **{f"{z:+d} z": (0.0, 0.0, float(z)) for z in (-9, -8, -7, -5, -3, 3, 5, 7, 8, 9)},
}


def teach_record(
    rig: StereoRig, *, lips_pairs: int = 8, fps: float = 15.0, seed: int = 11
) -> tuple[LipsRecord, NDArray[np.float64]]:
    """The taught point (the disc's centre at rest, frame L) and its lips record: the
    teaching sequence's pairs after the disc is taken away, through face-mouth and
    :func:`~stereodist.targets.lips_record.record_lips`."""
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim.effects import Effects
    from stereodist.sim.teach import TeachJob, TeachScene, render_teach_frame
    from stereodist.targets.face_mouth import FaceMouthTarget
    from stereodist.targets.lips_record import record_lips

    scene = TeachScene(removed_s=0.0, tremor_mm=0.0)
    st = SparseStereo(rig)
    face = FaceMouthTarget()
    R0, t0 = scene.drinking.head_pose(0.0)
    taught = R0 @ scene.disc_centre_H(0.0) + t0
    lips = []
    for i in range(lips_pairs):
        left, right, _ = render_teach_frame(TeachJob(scene, rig, i, fps, Effects(), seed))
        o = face.locate(left, right, st)[0]
        if o.xyz_mm is not None and not o.flags:
            lips.append(np.asarray(o.xyz_mm, np.float64))
    return record_lips(np.array(lips), taught), taught


def taught_at(taught_rest: NDArray[np.float64], head_pose: dict[str, Any]) -> NDArray[np.float64]:
    """The un-slipped taught point at a drinking pair: the point taught with the head at
    rest, moved with the head (``truth["head_pose"]``: ``R``, ``t_mm``)."""
    from stereodist.sim.drinking import DrinkingScene

    R0, t0 = DrinkingScene().rest_head_pose()
    R, t = np.asarray(head_pose["R"]), np.asarray(head_pose["t_mm"])
    return np.asarray(R @ (R0.T @ (taught_rest - t0)) + t, np.float64)


def slip_offset(dv: tuple[float, float, float] | str, mouth: NDArray[np.float64]) -> NDArray:
    """A slip of :data:`SLIPS` as a vector (mm)."""
    if isinstance(dv, str):
        los = mouth / np.linalg.norm(mouth)
        return np.asarray(10.0 * los if dv == "+los" else -10.0 * los)
    return np.asarray(dv, np.float64)


def record_slips(
    rig: StereoRig,
    record: LipsRecord,
    taught_rest: NDArray[np.float64],
    *,
    pairs: int = 70,
    fps: float = 15.0,
    first_s: float = 1.0,
) -> list[dict[str, Any]]:
    """Per slip of :data:`SLIPS`: the pairs the check spoke and flagged, in the first
    ``first_s`` seconds and over all ``pairs``, with the record and without it, and
    the record check's Mahalanobis range; last, the un-slipped point of the first pair
    kept while the head moves."""
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim.drinking import drinking_jobs, render_drinking
    from stereodist.targets.face_mouth import FaceMouthTarget
    from stereodist.targets.fixed import cross_check

    st = SparseStereo(rig)
    face = FaceMouthTarget()
    kept = "kept at the first pair's (the head moves against it)"
    got: dict[str, list[tuple[float, str, str, float]]] = {k: [] for k in [*SLIPS, kept]}
    first_pair = None
    for left, right, truth in render_drinking(drinking_jobs(pairs, fps=fps), workers=1):
        o = face.locate(left, right, st)[0]
        t = float(truth["t_left_s"])
        base = taught_at(taught_rest, truth["head_pose"])
        first_pair = base if first_pair is None else first_pair
        m = np.asarray(truth["mouth"]["xyz_mm"], np.float64)
        for k in got:
            p = first_pair if k == kept else base + slip_offset(SLIPS[k], m)
            with_rec = cross_check(p, 0.09 * np.eye(3), o, record=record).summary
            without = cross_check(p, 0.09 * np.eye(3), o).summary
            if with_rec["state"] != "unavailable":
                got[k].append((t, with_rec["state"], without["state"], with_rec["mahalanobis"]))
    rows = []
    for k, res in got.items():
        first = [r for r in res if r[0] <= first_s + 1e-9]

        def n(rs: list, i: int) -> int:
            return sum(r[i] == "disagree" for r in rs)

        flagged = [r[0] for r in res if r[1] == "disagree"]
        ms = [r[3] for r in res]
        rows.append(
            dict(
                name=k, spoke_first=len(first), flagged_first=n(first, 1),
                flagged_first_without=n(first, 2), spoke=len(res), flagged=n(res, 1),
                flagged_without=n(res, 2), first_s=flagged[0] if flagged else None,
                mahalanobis=(min(ms), max(ms)) if ms else None,
            )
        )  # fmt: skip
    return rows


def record_slips_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| taught point | first second: flagged with the record (without) of | first flagged (s)"
        " | whole approach: flagged with (without) of | Mahalanobis (record) |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        m = "-" if r["mahalanobis"] is None else "{:.2f}-{:.2f}".format(*r["mahalanobis"])
        first = "-" if r["first_s"] is None else f"{r['first_s']:.2f}"
        lines.append(
            f"| {r['name']} | {r['flagged_first']} ({r['flagged_first_without']}) of"
            f" {r['spoke_first']} | {first} | {r['flagged']} ({r['flagged_without']}) of"
            f" {r['spoke']} | {m} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a benchmark script
    """``python -m stereodist.bench.face_slips [--pairs N] [--lips-pairs N]``."""
    import argparse

    from stereodist.sim import seed_rig

    ap = argparse.ArgumentParser(prog="python -m stereodist.bench.face_slips")
    ap.add_argument("--pairs", type=int, default=70, help="drinking pairs at 15 fps (70)")
    ap.add_argument("--lips-pairs", type=int, default=15, help="teaching pairs, no disc (15)")
    a = ap.parse_args(argv)
    rig = seed_rig()
    rec, taught = teach_record(rig, lips_pairs=a.lips_pairs)
    sd = ", ".join(f"{v:.3f}" for v in rec.sd_mm)
    print(
        f"lips record: offset {np.round(rec.offset_mm, 3).tolist()} mm from {rec.pairs_used}"
        f" pairs, spread {rec.spread_mm:.3f} mm, sd ({sd}) mm"
    )
    print(record_slips_table(record_slips(rig, rec, taught, pairs=a.pairs)))


if __name__ == "__main__":  # pragma: no cover
    main()
