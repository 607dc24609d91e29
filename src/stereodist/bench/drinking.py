"""Benchmark of the drinking scene: cup rim + a fixed mouth point, pairs per second.

:func:`bench_drinking` renders a short sequence of a cup rim approaching (a planar
stand-in, :class:`RimSheet`: a bright rim annulus, the darker inner wall and liquid,
on a dark surround, whose outer edge is a 3D circle of exact truth) on the seed rig,
decodes nothing at run time (the frames are in memory, as a source delivers them),
and times, on one core, per pair: the ``cup-rim`` target's ``locate`` (tracking) plus
the distance to a fixed mouth point with its σ; and the same with a naive baseline
that searches the whole image every pair (EdgeDrawing in both views, no tracking).

SYNOPSIS
    >>> from stereodist.bench.drinking import bench_drinking
    >>> r = bench_drinking(frames=6, pairs=40)          # doctest: +SKIP
    >>> r["tracked_pairs_per_s"] > r["naive_pairs_per_s"]   # doctest: +SKIP
    True
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "RimSheet",
    "bench_drinking",
    "format_report",
    "mouth_near",
    "noisy",
    "occluder",
    "rim_accuracy",
    "rim_scene",
    "rim_sequence",
    "rim_truth",
]

RIM_DN = 215.0  # the rim's top (white ceramic)
INNER_WALL_DN = 135.0
LIQUID_DN = 60.0
SURROUND_DN = 70.0


@dataclass(frozen=True, eq=False)
class RimSheet:
    """A planar stand-in for a cup seen from above: concentric rings on a sheet.

    The sheet's plane is the rim's plane; the rim (outer edge) is the circle of radius
    ``radius_mm`` about the sheet origin, ``rim_width_mm`` wide (the rim's top), inside
    it the inner wall and, from ``liquid_frac`` of the radius, the liquid; the surround
    is dark. Grey (``channels = 1``). A scene object for ``stereodist.sim.render_pair``.
    """

    radius_mm: float = 40.0
    rim_width_mm: float = 4.0
    liquid_frac: float = 0.7
    name: str = "cup"
    margin: float = 1.5

    channels = 1

    @property
    def extent_mm(self) -> tuple[float, float, float, float]:
        m = self.margin * self.radius_mm
        return -m, -m, m, m

    def albedo(self, uv: NDArray) -> NDArray[np.float32]:
        r = np.hypot(uv[:, 0], uv[:, 1])
        out = np.full(len(uv), SURROUND_DN, np.float32)
        out[r < self.radius_mm] = RIM_DN
        out[r < self.radius_mm - self.rim_width_mm] = INNER_WALL_DN
        out[r < self.liquid_frac * self.radius_mm] = LIQUID_DN
        return out

    def keypoints(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        return np.zeros((1, 2)), np.zeros(1, np.int64)


def rim_truth(pose: tuple[NDArray, NDArray], radius_mm: float):
    """(centre (3,), unit normal (3,) towards the camera, radius) in frame L of a
    RimSheet placed at ``pose``."""
    R, t = (np.asarray(a, np.float64) for a in pose)
    n = R[:, 2].copy()
    if n @ t > 0:
        n = -n
    return t.copy(), n, float(radius_mm)


def occluder(pose: tuple[NDArray, NDArray], radius_mm: float, visible: float):
    """A grey plane (a hand) 10 mm in front of a RimSheet at ``pose`` hiding the arc
    of the rim around its +x side so that about ``visible`` of it stays in view
    (parallax makes each view's share differ a little); returns (object, pose)."""
    from stereodist.sim.scene import TexturedPlane

    R, t = (np.asarray(a, np.float64) for a in pose)
    u0 = radius_mm * np.cos(np.pi * (1.0 - visible))
    w, h = 3.0 * radius_mm, 3.0 * radius_mm
    tex = np.full((4, 4), 160, np.uint8)
    plane = TexturedPlane(tex, size_mm=(w, h), name="hand")
    return plane, (R, t + R @ np.array([u0, -h / 2, -10.0]))


def rim_scene(
    centre_mm: tuple[float, float, float],
    *,
    tilt_deg: float = 0.0,
    radius_mm: float = 40.0,
    visible: float = 1.0,
):
    """(scene, truth): a RimSheet at ``centre_mm`` tilted about the camera x axis (a
    cup seen from above-front) and, for ``visible`` < 1, an occluder; truth as
    :func:`rim_truth`."""
    from stereodist.sim import pose_facing

    pose = pose_facing(centre_mm, tilt_x_deg=tilt_deg)
    scene = [(RimSheet(radius_mm=radius_mm), pose)]
    if visible < 1.0:
        scene.append(occluder(pose, radius_mm, visible))
    return scene, rim_truth(pose, radius_mm)


def noisy(image: NDArray[np.uint8], sigma_dn: float, seed: int) -> NDArray[np.uint8]:
    """``image`` plus Gaussian sensor noise of ``sigma_dn``, quantised (the simulator's
    noise model, applied to one noise-free render for a Monte Carlo over seeds)."""
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(image + rng.normal(0.0, sigma_dn, image.shape)), 0, 255).astype(np.uint8)


def mouth_near(truth, *, gap_mm: float = 10.0) -> NDArray[np.float64]:
    """A mouth point ``gap_mm`` above the rim's plane, over the rim's top (-y) side."""
    c, n, r = truth
    up = np.array([0.0, -1.0, 0.0])
    u = up - (up @ n) * n
    u /= np.linalg.norm(u)
    return c + r * u + gap_mm * n


def _median(a: list) -> float:
    return float(np.median(a)) if len(a) else float("nan")


def rim_accuracy(
    cases: list[dict[str, Any]],
    *,
    seeds: int = 10,
    radius_prior: bool = False,
    tracked: bool = False,
) -> list[dict[str, Any]]:
    """Errors of the cup-rim target against exact truth, over noise seeds.

    ARGUMENTS
        cases: dicts of :func:`rim_scene` keywords (``centre_mm``, ``tilt_deg``,
            ``radius_mm``, ``visible``).
        seeds: noise draws (2 DN) on one render per case (blur, vignetting, uneven
            light and gain as ``Effects()``).
        radius_prior: give the target the true radius.
        tracked: locate the rim first on the unoccluded render, then on the case's
            (the occluder arrives while the rim is tracked); else a full search.

    RETURNED VALUE
        one dict per case: the case, ``found`` share, ``valid`` share, median
        ``centre_err_mm``, ``normal_err_deg``, ``radius_err_mm``, ``dist_err_mm``
        (mouth 10 mm over the rim), the median stated ``dist_sigma_mm``, ``within_2s``
        (share of readings within 2σ of the true distance), ``bad_valid`` (VALID
        readings off by more than max(3σ, 0.5 mm)), the median visible fractions, and
        ``max_abs_dist_err_valid_mm``.
    """
    from stereodist.geometry.primitives import Point3D, point_circle_distance, primitive_distance
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import Effects, render_pair, seed_rig
    from stereodist.targets.cup_rim import CupRimTarget

    rig = seed_rig()
    stereo = SparseStereo(rig)
    eff = Effects(noise_sigma_dn=0.0)
    rows = []
    for case in cases:
        scene, truth = rim_scene(**case)
        pair = render_pair(rig, scene, effects=eff)
        clean = render_pair(rig, scene[:1], effects=eff) if tracked else None
        mouth = mouth_near(truth)
        d_true, _ = point_circle_distance(mouth, *truth)
        mp = Point3D(mouth, np.zeros((3, 3)))
        out: dict[str, list] = {k: [] for k in ("c", "n", "r", "d", "s", "v", "vl", "vr")}
        found = valid = bad = 0
        max_valid_err = 0.0
        for k in range(seeds):
            tgt = CupRimTarget(case.get("radius_mm", 40.0) if radius_prior else None)
            if clean is not None:
                tgt.locate(noisy(clean.left, 2.0, 999), noisy(clean.right, 2.0, 998), stereo)
            [obs] = tgt.locate(
                noisy(pair.left, 2.0, 2 * k), noisy(pair.right, 2.0, 2 * k + 1), stereo
            )
            if obs.circle is None:
                continue
            found += 1
            ci = obs.circle
            d, s = primitive_distance(mp, ci)
            is_valid = not obs.flags
            out["c"].append(float(np.linalg.norm(ci.centre - truth[0])))
            out["n"].append(float(np.degrees(np.arccos(min(1.0, abs(ci.normal @ truth[1]))))))
            out["r"].append(abs(ci.radius - truth[2]))
            out["d"].append(d - d_true)
            out["s"].append(s)
            out["v"].append(is_valid)
            out["vl"].append(obs.extra["visible_left"])
            out["vr"].append(obs.extra["visible_right"])
            if is_valid:
                valid += 1
                max_valid_err = max(max_valid_err, abs(d - d_true))
                bad += abs(d - d_true) > max(3 * s, 0.5)
        row = dict(case)
        dd, ss = np.abs(np.array(out["d"])), np.array(out["s"])
        row.update(
            found=found / seeds,
            valid=valid / seeds,
            centre_err_mm=_median(out["c"]),
            normal_err_deg=_median(out["n"]),
            radius_err_mm=_median(out["r"]),
            dist_err_mm=_median(list(dd)),
            dist_sigma_mm=_median(out["s"]),
            within_2s=float(np.mean(dd <= 2 * ss)) if len(dd) else float("nan"),
            bad_valid=bad,
            max_abs_dist_err_valid_mm=max_valid_err,
            visible_left=_median(out["vl"]),
            visible_right=_median(out["vr"]),
        )
        rows.append(row)
    return rows


def rim_sequence(frames: int, *, radius_mm: float = 40.0) -> list[dict[str, Any]]:
    """Poses of a rim approaching at 3.5 mm per pair (105 mm/s at 30 fps) from 200 mm
    while tilting 1° per pair from 35° and drifting sideways; ``{"pose", "truth"}``."""
    from stereodist.sim import pose_facing

    out = []
    for k in range(frames):
        z = 200.0 - 3.5 * k
        pose = pose_facing((15.0 - 0.3 * k, 25.0 - 0.2 * k, z), tilt_x_deg=35.0 - 1.0 * k)
        out.append({"pose": pose, "truth": rim_truth(pose, radius_mm)})
    return out


def bench_drinking(
    *,
    frames: int = 16,
    pairs: int = 400,
    chunk: int = 20,
    scene: str = "drinking",
    start: int = 40,
    decode: str | None = None,
) -> DrinkingBench:
    """Pairs per second of ``cup-rim`` + a fixed mouth point, tracked vs a naive
    full search every pair, on one core, from decoded frames.

    ``frames`` consecutive pairs are rendered once (not timed): with ``scene=
    "drinking"`` the simulator's drinking sequence (``sim.drinking``: ray-cast cup,
    textured face, 30 fps, JPEG q80) from pair ``start`` (mid-approach), the fixed
    mouth being the first pair's true mouth; with ``"sheet"`` :func:`rim_sequence` (a
    planar RimSheet, mouth at (0, -40, 60) mm). They are played forwards and backwards
    (so the motion is continuous); per pair the target
    locates the rim and the distance to the fixed mouth point and its σ are computed
    (``primitive_distance``, what the pipeline does with the two primitives). The two
    methods run in alternating chunks of ``chunk`` pairs, so both see the same machine
    load. Naive: ``reset()`` before every pair, i.e. EdgeDrawing ellipses in both whole
    images, pairing, fit. ``decode``: None times decoded frames; ``"grey"`` or
    ``"bgr"`` keeps each pair as two JPEGs (quality 95, encoded once, not timed) and
    decodes them in the timed loop (``cv2.imdecode``: the luma only, what ``live``
    does for grey-only targets, or full colour), so the figures include decoding.

    RETURNED VALUE
        dict: ``tracked_ms``, ``naive_ms`` (wall time per pair), ``tracked_cpu_ms``,
        ``naive_cpu_ms`` (this process's CPU time per pair: what one free core would
        take on a loaded machine), ``tracked_pairs_per_s``,
        ``naive_pairs_per_s``, ``speedup``, ``tracked_share`` (pairs that were
        tracked, not searched), ``max_centre_err_mm`` (tracked, vs truth),
        ``max_dist_err_mm``, ``valid_share``.
    """
    import cv2

    from stereodist.errors import InputError
    from stereodist.geometry.primitives import Point3D, point_circle_distance, primitive_distance
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import Effects, render_pair, seed_rig
    from stereodist.targets.cup_rim import CupRimTarget, rim_rig

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rig = seed_rig()
        stereo = SparseStereo(rig)
        rim_rig(stereo)  # the one-time lookup tables, not timed
        rendered: list[_Pair] = []
        seq: list[dict[str, Any]] = []  # {"truth": (centre, normal, radius), ...}
        mouth_xyz: NDArray[np.float64]
        if scene == "drinking":
            from stereodist.sim.drinking import drinking_jobs, render_drinking

            jobs = drinking_jobs(start + frames, fps=30.0, effects=Effects(jpeg_quality=80))
            for left, right, tr in render_drinking(jobs[start:], workers=2):
                rendered.append(_Pair(left, right))
                rim = tr["rim"]
                c = (np.array(rim["centre_mm"]), np.array(rim["normal"]), rim["radius_mm"])
                seq.append({"truth": c, "mouth": np.array(tr["mouth"]["xyz_mm"])})
            mouth_xyz = seq[0]["mouth"]
        elif scene == "sheet":
            seq = rim_sequence(frames)
            sheet = RimSheet()
            for k, s in enumerate(seq):
                rp = render_pair(
                    rig, [(sheet, s["pose"])], effects=Effects(jpeg_quality=80), seed=k
                )
                rendered.append(_Pair(rp.left, rp.right))
            mouth_xyz = np.array([0.0, -40.0, 60.0])
        else:
            raise InputError(f"bench_drinking: scene must be 'drinking' or 'sheet', got {scene!r}")
        if decode not in (None, "grey", "bgr"):
            raise InputError(
                f"bench_drinking: decode must be None, 'grey' or 'bgr', got {decode!r}"
            )
        if decode is not None:
            q95 = [cv2.IMWRITE_JPEG_QUALITY, 95]
            rendered = [
                _Pair(*(cv2.imencode(".jpg", im, q95)[1] for im in (p.left, p.right)))
                for p in rendered
            ]
        flag = cv2.IMREAD_GRAYSCALE if decode == "grey" else cv2.IMREAD_COLOR
        order = list(range(frames)) + list(range(frames - 2, 0, -1))
        mouth = Point3D(mouth_xyz, np.eye(3) * 0.01)
        targets = {"tracked": CupRimTarget(), "naive": CupRimTarget()}
        spent = {"tracked": 0.0, "naive": 0.0}
        cpu = {"tracked": 0.0, "naive": 0.0}
        stats = {"n": 0, "tracked": 0, "valid": 0, "cerr": 0.0, "derr": 0.0}
        done = 0
        while done < pairs:
            for method in ("tracked", "naive"):
                tgt = targets[method]
                idx = [order[(done + i) % len(order)] for i in range(chunk)]
                t0 = time.perf_counter()
                c0 = time.process_time()
                results = []
                for i in idx:
                    p = rendered[i]
                    if decode is not None:
                        p = _Pair(cv2.imdecode(p.left, flag), cv2.imdecode(p.right, flag))
                    if method == "naive":
                        tgt.reset()
                    [obs] = tgt.locate(p.left, p.right, stereo)
                    dist = primitive_distance(mouth, obs.circle) if obs.circle else None
                    results.append((i, obs, dist))
                spent[method] += time.perf_counter() - t0
                cpu[method] += time.process_time() - c0
                if method == "tracked":
                    for i, obs, dist in results:
                        stats["n"] += 1
                        stats["tracked"] += obs.extra.get("search") == "track"
                        if obs.circle is None or dist is None:
                            continue
                        truth = seq[i]["truth"]
                        d_true, _ = point_circle_distance(mouth.xyz, *truth)
                        stats["valid"] += not obs.flags
                        e = float(np.linalg.norm(obs.circle.centre - truth[0]))
                        stats["cerr"] = max(stats["cerr"], e)
                        stats["derr"] = max(stats["derr"], abs(dist[0] - d_true))
            done += chunk
    finally:
        cv2.setNumThreads(threads)
    t_tr = spent["tracked"] / done
    t_nv = spent["naive"] / done
    return {
        "scene": scene,
        "decode": decode or "none (decoded frames)",
        "tracked_ms": 1e3 * t_tr,
        "naive_ms": 1e3 * t_nv,
        "tracked_cpu_ms": 1e3 * cpu["tracked"] / done,
        "naive_cpu_ms": 1e3 * cpu["naive"] / done,
        "tracked_pairs_per_s": 1.0 / t_tr,
        "naive_pairs_per_s": 1.0 / t_nv,
        "speedup": t_nv / t_tr,
        "tracked_share": stats["tracked"] / stats["n"],
        "valid_share": stats["valid"] / stats["n"],
        "max_centre_err_mm": stats["cerr"],
        "max_dist_err_mm": stats["derr"],
    }


class DrinkingBench(TypedDict):
    """:func:`bench_drinking`'s figures (its RETURNED VALUE)."""

    scene: str
    decode: str
    tracked_ms: float
    naive_ms: float
    tracked_cpu_ms: float
    naive_cpu_ms: float
    tracked_pairs_per_s: float
    naive_pairs_per_s: float
    speedup: float
    tracked_share: float
    valid_share: float
    max_centre_err_mm: float
    max_dist_err_mm: float


@dataclass(frozen=True)
class _Pair:
    left: NDArray[np.uint8]
    right: NDArray[np.uint8]


def format_report(r: DrinkingBench) -> str:
    """Human-readable lines of :func:`bench_drinking`'s result."""
    return "\n".join(
        [
            "cup-rim + fixed mouth, one core, 640x480 JPEG q80 renders of the"
            f" {r.get('scene', 'drinking')} scene; decoding timed:"
            f" {r.get('decode', 'none (decoded frames)')}:",
            f"  tracked : {r['tracked_ms']:.2f} ms/pair = {r['tracked_pairs_per_s']:.0f} pairs/s"
            f" (CPU {r['tracked_cpu_ms']:.2f} ms = {1e3 / r['tracked_cpu_ms']:.0f} pairs/s;"
            f" {100 * r['tracked_share']:.0f} % of pairs tracked)",
            f"  naive   : {r['naive_ms']:.2f} ms/pair = {r['naive_pairs_per_s']:.0f} pairs/s"
            f" (CPU {r['naive_cpu_ms']:.2f} ms; full search every pair)",
            f"  speed-up: {r['speedup']:.1f}x; VALID {100 * r['valid_share']:.0f} %,"
            f" max centre error {r['max_centre_err_mm']:.3f} mm,"
            f" max distance error {r['max_dist_err_mm']:.3f} mm",
        ]
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m stereodist.bench.drinking [--pairs N] [--frames F] [--scene S]
    [--decode grey|bgr]``: print :func:`format_report` (or JSON with ``--json``)."""
    import argparse
    import json

    ap = argparse.ArgumentParser(prog="python -m stereodist.bench.drinking")
    ap.add_argument("--pairs", type=int, default=400)
    ap.add_argument("--frames", type=int, default=16)
    ap.add_argument("--scene", choices=("drinking", "sheet"), default="drinking")
    ap.add_argument(
        "--decode",
        choices=("grey", "bgr"),
        help="keep the pairs as JPEGs and time their decoding too",
    )
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = bench_drinking(frames=a.frames, pairs=a.pairs, scene=a.scene, decode=a.decode)
    print(json.dumps(r) if a.json else format_report(r))
    return 0


if __name__ == "__main__":  # python -m stereodist.bench.drinking
    raise SystemExit(main())
