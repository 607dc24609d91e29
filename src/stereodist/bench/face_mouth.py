"""The face-mouth accuracy grid and speed figure on a textured face photo.

The face is ``skimage.data.astronaut()`` (a public-domain NASA portrait) on a plane,
scaled to life size (outer eye corners 90 mm apart), placed so that its mouth centre
is at a known point of frame L, turned by a yaw (about the face's vertical axis
through the mouth) or pitch, and rendered through a rig.

Rendering: a planar photo is a warp, so the pair is rendered directly, not with the
general ray caster (whose edge supersampling runs on every pixel of a photo and takes
minutes per pair): each pixel's exact ray (``stereodist.sim.render.ray_table``, lens
distortion inverted exactly) meets the plane at a texture point, sampled bilinearly
(``cv2.remap``; the texture's 1.4 mm texels are coarser than a pixel's footprint at
8-25 cm, so there is no aliasing to filter), plus optional occluding planes (nearest
hit wins), then Gaussian noise. The truth is exact: the mouth's 3D point is where the
texture's mouth pixel is placed.

The texture's mouth pixel, :data:`MOUTH_TEXEL`, is the mean of the inner midline lip
landmarks :data:`stereodist.targets.face_mouth.MOUTH_CENTRE` (13, 14: where the lips
meet) found by the landmark model on the flat photo itself, the mean over 24 jittered
crops (``sim.faces.photo_marks("astronaut")``; before 24 Dec the four midline points'
mean, (222.80, 146.95) from one crop): the definition of "the mouth" is the model's
own on a frontal view. (The simulator's curved face, :mod:`stereodist.sim.face`,
marks the mouth by hand at texel (223.0, 145.5): 0.6 texels = 0.9 mm higher.)

SYNOPSIS
    from stereodist.bench.face_mouth import FaceScene, render_face, accuracy_grid
    pair = render_face(seed_rig(), FaceScene(mouth_mm=(30, 15, 150), yaw_deg=30))
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.rig import StereoRig

# the inner midline lip landmarks' mean on astronaut() (512 x 512), texels (x, y)
MOUTH_TEXEL = (223.05, 146.11)
EYE_CORNERS_TEXEL_PX = 62.25  # landmarks 33-263 on the same photo
EYE_CORNERS_MM = 90.0  # an adult's outer eye corner distance
MM_PER_TEXEL = EYE_CORNERS_MM / EYE_CORNERS_TEXEL_PX


def face_texture() -> NDArray[np.uint8]:
    """(512, 512, 3) BGR astronaut photo (scikit-image's data, public domain)."""
    from skimage import data

    return np.ascontiguousarray(cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))


@dataclass(frozen=True)
class Plane:
    """A textured or plain rectangle: ``R_L`` (3, 3), ``t_L`` (3,) place its (u, v, 0)
    (mm) in frame L; it spans [0, w] x [0, h] mm; ``texture`` (H, W, 3) uint8 covers it,
    or ``colour`` (BGR) fills it."""

    R_L: NDArray[np.float64]
    t_L: NDArray[np.float64]
    size_mm: tuple[float, float]
    texture: NDArray[np.uint8] | None = None
    colour: tuple[float, float, float] = (60.0, 60.0, 60.0)


@dataclass(frozen=True)
class FaceScene:
    """The face with its mouth at ``mouth_mm`` (frame L), turned by ``yaw_deg`` (about
    its vertical axis) and ``pitch_deg`` (about its horizontal axis), and occluders."""

    mouth_mm: tuple[float, float, float]
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    occluders: tuple[Plane, ...] = field(default_factory=tuple)

    def face_plane(self, texture: NDArray[np.uint8]) -> Plane:
        from stereodist.sim.scene import pose_facing

        s = MM_PER_TEXEL
        anchor = ((MOUTH_TEXEL[0] + 0.5) * s, (MOUTH_TEXEL[1] + 0.5) * s)
        R, t = pose_facing(
            self.mouth_mm, tilt_y_deg=self.yaw_deg, tilt_x_deg=self.pitch_deg, anchor_obj=anchor
        )
        h, w = texture.shape[:2]
        return Plane(R, t, (w * s, h * s), texture)


def occluder_in_front(
    mouth_mm: Any, *, gap_mm: float, size_mm: float = 30.0, textured: bool = True, seed: int = 0
) -> Plane:
    """A square facing the camera, centred on the line of sight to the mouth, ``gap_mm``
    in front of it (a cup in front of the lips): random blobs (textured) or plain grey."""
    m = np.asarray(mouth_mm, np.float64)
    c = m * (1 - gap_mm / np.linalg.norm(m))
    tex = None
    if textured:
        rng = np.random.default_rng(seed)
        tex = cv2.GaussianBlur(rng.uniform(0, 255, (64, 64, 3)).astype(np.float32), (0, 0), 1.5)
        tex = np.clip((tex - 128) * 3 + 128, 0, 255).astype(np.uint8)
    R = np.eye(3)
    t = c - np.array([size_mm / 2, size_mm / 2, 0.0])
    return Plane(R, t, (size_mm, size_mm), tex)


def _view(
    rig: StereoRig, side: str, planes: list[Plane], noise_dn: float, rng: np.random.Generator
) -> NDArray[np.uint8]:
    from stereodist.sim.render import BACKGROUND_DN, ray_table

    cam = rig.left if side == "left" else rig.right
    n = ray_table(cam).n  # (H, W, 2) normalised coordinates of the pixel centres
    H, W = n.shape[:2]
    d_cam = np.concatenate([n, np.ones((H, W, 1))], axis=2).reshape(-1, 3)
    if side == "left":
        o, d = np.zeros(3), d_cam
    else:
        o, d = -rig.R.T @ rig.T, d_cam @ rig.R  # R.T @ d for each ray
    best = np.full(H * W, np.inf)
    out = np.full((H * W, 3), BACKGROUND_DN, np.float32)
    for p in planes:
        nrm = p.R_L[:, 2]
        den = d @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((p.t_L - o) @ nrm) / den
        X = o + s[:, None] * d
        uv = (X - p.t_L) @ p.R_L[:, :2]
        w, h = p.size_mm
        hit = (s > 0) & (s < best) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0)
        hit &= uv[:, 1] < h
        if not hit.any():
            continue
        if p.texture is None:
            col = np.broadcast_to(np.asarray(p.colour, np.float32), (int(hit.sum()), 3))
        else:
            th, tw = p.texture.shape[:2]
            mx = np.where(hit, uv[:, 0] * tw / w - 0.5, -10.0).astype(np.float32).reshape(H, W)
            my = np.where(hit, uv[:, 1] * th / h - 0.5, -10.0).astype(np.float32).reshape(H, W)
            full = cv2.remap(p.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            col = full.reshape(-1, 3)[hit]
        out[hit] = col
        best[hit] = s[hit]
    img = out.reshape(H, W, 3)
    if noise_dn > 0:
        img = img + rng.normal(0, noise_dn, img.shape).astype(np.float32)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_face(
    rig: StereoRig,
    scene: FaceScene,
    *,
    texture: NDArray[np.uint8] | None = None,
    noise_dn: float = 2.0,
    seed: int = 0,
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """(left, right) raw BGR views of the face scene (module docstring)."""
    tex = face_texture() if texture is None else texture
    planes = [scene.face_plane(tex), *scene.occluders]
    rng = np.random.default_rng(seed)
    return _view(rig, "left", planes, noise_dn, rng), _view(rig, "right", planes, noise_dn, rng)


@dataclass(frozen=True)
class GridRow:
    """One grid cell: distance, yaw, pitch, error (3,) mm, σ (3,) mm, the error in σ
    along its own direction (Mahalanobis, 1 dof projection), VALID (no flag)."""

    z_mm: float
    yaw_deg: float
    pitch_deg: float
    error_mm: NDArray[np.float64] | None
    sigma_mm: NDArray[np.float64] | None
    error_sigmas: float
    valid: bool
    note: str = ""
    tilt_est_deg: float = math.nan
    crop_px: float = math.nan
    yaw_est_deg: float = math.nan


def curved_scene(
    mouth_mm: Any, *, yaw_deg: float = 0.0, pitch_deg: float = 0.0, occluder: Any = None
) -> list[tuple[Any, Any]]:
    """The simulator's curved textured face (:mod:`stereodist.sim.face`) with its mouth
    centre at ``mouth_mm``, turned by ``yaw_deg`` (about its vertical axis; positive:
    the person's left side closer) and ``pitch_deg`` (positive: the camera looks down on
    the face), plus an optional occluder ``(object, pose)``."""
    from stereodist.sim.face import FaceSurface, face_pose

    face = FaceSurface()
    scene = [(face, face_pose(mouth_mm, tilt_x_deg=pitch_deg, tilt_y_deg=yaw_deg, face=face))]
    if occluder is not None:
        scene.append(occluder)
    return scene


def curved_occluder(
    mouth_mm: Any, *, gap_mm: float, size_mm: float = 40.0, textured: bool = True, seed: int = 0
) -> tuple[Any, Any]:
    """A square facing the camera, centred on the line of sight to the mouth, ``gap_mm``
    in front of it (a cup in front of the lips): seeded random blobs or plain grey,
    for :func:`curved_scene`."""
    from stereodist.sim.scene import DiscSheet, TexturedPlane, pose_facing

    m = np.asarray(mouth_mm, np.float64)
    c = m * (1 - gap_mm / np.linalg.norm(m))
    if textured:
        rng = np.random.default_rng(seed)
        tex = cv2.GaussianBlur(rng.uniform(0, 255, (48, 48, 3)).astype(np.float32), (0, 0), 1.5)
        tex = np.clip((tex - 128) * 3 + 128, 0, 255).astype(np.uint8)
        obj: Any = TexturedPlane(tex, size_mm=(size_mm, size_mm), name="occluder")
    else:
        obj = DiscSheet(
            np.array([[size_mm / 2, size_mm / 2]]),
            radius_mm=size_mm / 2 - 0.01,
            size_mm=(size_mm, size_mm),
            disc_bgr=(200.0, 200.0, 200.0),
            paper_bgr=(200.0, 200.0, 200.0),
            name="occluder",
        )
    return obj, pose_facing(c, anchor_obj=(size_mm / 2, size_mm / 2))


def accuracy_grid(
    rig: StereoRig,
    *,
    distances_mm: tuple[float, ...] = (250, 200, 150, 120, 100, 80),
    yaws_deg: tuple[float, ...] = (0, 15, 30, 50),
    pitches_deg: tuple[float, ...] = (),
    lateral_mm: tuple[float, float] = (30.0, 15.0),
    models_dir: str | None = None,
    surface: str = "curved",
) -> list[GridRow]:
    """Run face-mouth over the grid. Per yaw (and per pitch) one approach: distances in
    the given order (far to near), the face crop carried from pair to pair as in a real
    approach (the detector misses close, tilted faces). ``surface``: ``"curved"`` (the
    simulator's curved face, exact truth of its hand-marked mouth) or ``"flat"`` (the
    photo on a plane, the model's own mouth as truth)."""
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import Effects, render_pair
    from stereodist.targets.face_mouth import FaceMouthTarget

    st = SparseStereo(rig)
    target = FaceMouthTarget(models_dir=models_dir)
    tex = face_texture()
    rows: list[GridRow] = []
    turns = [(y, 0.0) for y in yaws_deg] + [(0.0, p) for p in pitches_deg]
    for yaw, pitch in turns:
        target.reset()
        for z in distances_mm:
            m = np.array([lateral_mm[0], lateral_mm[1], float(z)])
            if surface == "flat":
                left, right = render_face(
                    rig, FaceScene(tuple(m), yaw_deg=yaw, pitch_deg=pitch), texture=tex, seed=int(z)
                )
            else:
                pair = render_pair(
                    rig,
                    curved_scene(m, yaw_deg=yaw, pitch_deg=pitch),
                    effects=Effects(),
                    seed=int(z),
                )
                left, right = pair.left, pair.right
                m = pair.truth["face"].points_L[0]
            o = target.locate(left, right, st)[0]
            if o.xyz_mm is None or o.cov_mm is None:  # no reading (both or none)
                rows.append(GridRow(z, yaw, pitch, None, None, math.nan, False, o.note))
                continue
            e = o.xyz_mm - m
            C = o.cov_mm
            u = e / max(np.linalg.norm(e), 1e-12)
            k = float(np.linalg.norm(e) / math.sqrt(max(u @ C @ u, 1e-12)))
            rows.append(
                GridRow(
                    z,
                    yaw,
                    pitch,
                    e,
                    np.sqrt(np.diag(C)),
                    k,
                    not o.flags,
                    "; ".join(r for _, r in o.flags),
                    float(o.extra.get("tilt_deg", math.nan)),
                    float(o.extra.get("crop_px", math.nan)),
                    float(o.extra.get("yaw_deg", math.nan)),
                )
            )
    return rows


def speed(
    rig: StereoRig,
    *,
    pairs: int = 60,
    models_dir: str | None = None,
    runtimes: tuple[str, ...] | None = None,
    rounds: int = 5,
) -> dict[str, Any]:
    """Pairs per second by CPU time (``time.process_time``: other processes on the
    machine do not count) of ``face-mouth`` (tracked crop, one OpenCV thread) on one
    rendered head-on pair at 15 cm, per runtime of the face models (default: OpenCV's
    dnn, and LiteRT when installed), the runtimes alternated in ``rounds`` chunks of
    ``pairs`` pairs so both see the same machine load; medians over the rounds.

    RETURNED VALUE
        ``{"runtimes": {name: {"ms_per_pair", "pairs_per_s", "landmarks_ms" (both
        views: crop warp, model, back to raw pixels), "model_ms" (the two forward
        passes alone), "rest_ms" (locate less the landmarks)}}, "load": (1-minute load
        average at the start and the end)}``; with two runtimes also ``"ratio"``
        (OpenCV's ms per pair / LiteRT's).
    """
    import os

    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.targets.face_landmarks import LM_SIZE, FaceModels, litert_available
    from stereodist.targets.face_mouth import FaceMouthTarget

    if runtimes is None:
        runtimes = ("opencv", "litert") if litert_available() else ("opencv",)
    load0 = os.getloadavg()[0]
    prev = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        st = SparseStereo(rig)
        left, right = render_face(rig, FaceScene((30.0, 15.0, 150.0)))
        targets = {}
        for r in runtimes:
            # (one pair over and over is a still face: the model's run would be reused,
            # face_track; this figure times the full path)
            t = FaceMouthTarget(models_dir=models_dir, reuse_still=False)
            t.models = FaceModels(models_dir, runtime=r)
            for _ in range(3):
                t.locate(left, right, st)
            targets[r] = t
        times: dict[str, dict[str, list[float]]] = {
            r: {"full": [], "lm": [], "model": []} for r in runtimes
        }
        for _ in range(rounds):
            for r, t in targets.items():
                t0 = time.process_time()
                for _ in range(pairs):
                    t.locate(left, right, st)
                times[r]["full"].append((time.process_time() - t0) / pairs)
                crops = [t.crops["left"], t.crops["right"]]
                assert crops[0] is not None and crops[1] is not None
                t0 = time.process_time()
                for _ in range(pairs):
                    t.models.landmarks(left, crops[0])
                    t.models.landmarks(right, crops[1])
                times[r]["lm"].append((time.process_time() - t0) / pairs)
                patches = [
                    cv2.warpAffine(img, c.affine(), (LM_SIZE, LM_SIZE))
                    for img, c in ((left, crops[0]), (right, crops[1]))
                ]
                t0 = time.process_time()
                for _ in range(pairs):
                    for p in patches:
                        t.models.landmarker.run(p, LM_SIZE, 1 / 255.0, 0.0)
                times[r]["model"].append((time.process_time() - t0) / pairs)
    finally:
        cv2.setNumThreads(prev)
    out: dict[str, Any] = {"runtimes": {}, "load": (load0, os.getloadavg()[0])}
    for r, tm in times.items():
        full, lm, model = (float(np.median(tm[k])) for k in ("full", "lm", "model"))
        out["runtimes"][r] = {
            "ms_per_pair": 1000 * full,
            "pairs_per_s": 1.0 / full,
            "landmarks_ms": 1000 * lm,
            "model_ms": 1000 * model,
            "rest_ms": 1000 * (full - lm),
        }
    if len(times) == 2 and "opencv" in times and "litert" in times:
        rt = out["runtimes"]
        out["ratio"] = rt["opencv"]["ms_per_pair"] / rt["litert"]["ms_per_pair"]
    return out


def speed_report(s: dict[str, Any]) -> str:
    """The lines :func:`main` prints for :func:`speed`'s result."""
    lines = []
    for r, v in s["runtimes"].items():
        lines.append(
            f"face-mouth, runtime {r}: {v['pairs_per_s']:.1f} pairs/s by CPU time"
            f" ({v['ms_per_pair']:.2f} ms per pair, one thread): landmarks of both views"
            f" {v['landmarks_ms']:.2f} ms (the two forward passes {v['model_ms']:.2f} ms),"
            f" the rest {v['rest_ms']:.2f} ms"
        )
    if "ratio" in s:
        lines.append(f"LiteRT / OpenCV dnn, same run: {s['ratio']:.2f}x the pairs per second")
    lo, hi = s["load"]
    lines.append(f"(medians of alternated rounds; load average {lo:.1f} -> {hi:.1f})")
    return "\n".join(lines)


def grid_table(rows: list[GridRow]) -> str:
    """The grid as a markdown table: |error| mm (σ along the error) per cell, and the
    share of cells within 2σ."""
    lines = [
        "| yaw ° | pitch ° | Z mm | error mm (x, y, z) | abs. error mm | error / σ | state |",
        "|---|---|---|---|---|---|---|",
    ]
    for g in rows:
        if g.error_mm is None:
            lines.append(f"| {g.yaw_deg:g} | {g.pitch_deg:g} | {g.z_mm:g} | - | - | - | {g.note} |")
            continue
        e = g.error_mm
        state = "VALID" if g.valid else "DEGRADED"
        lines.append(
            f"| {g.yaw_deg:g} | {g.pitch_deg:g} | {g.z_mm:g} | {e[0]:+.1f}, {e[1]:+.1f}, {e[2]:+.1f}"
            f" | {np.linalg.norm(e):.1f} | {g.error_sigmas:.2f} | {state} |"
        )
    got = [g for g in rows if g.error_mm is not None]
    inside = sum(g.error_sigmas <= 2 for g in got)
    lines.append("")
    lines.append(
        f"{inside} of {len(got)} readings within 2σ ({100 * inside / max(len(got), 1):.0f} %);"
        f" {len(rows) - len(got)} cell(s) without a reading."
    )
    return "\n".join(lines)


def occlusion_table(
    rig: StereoRig,
    *,
    distances_mm: tuple[float, ...] = (250, 200, 150, 100),
    cases: tuple[tuple[str, float], ...] = (
        ("textured", 5),
        ("textured", 10),
        ("textured", 15),
        ("textured", 25),
        ("plain", 3),
        ("plain", 20),
    ),
    models_dir: str | None = None,
) -> str:
    """A markdown table: face-mouth's state and error with a 40 mm square ``gap`` mm
    in front of the curved face's mouth (after one clean pair: the tracked case)."""
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import Effects, render_pair
    from stereodist.targets.face_mouth import FaceMouthTarget

    st = SparseStereo(rig)
    head = "| Z mm | " + " | ".join(f"{k} {g:g} mm" for k, g in cases) + " |"
    lines = [head, "|---|" + "---|" * len(cases)]
    for z in distances_mm:
        m = np.array([30.0, 15.0, float(z)])
        cells = []
        for kind, gap in cases:
            t = FaceMouthTarget(models_dir=models_dir)
            p = render_pair(rig, curved_scene(m), effects=Effects(), seed=1)
            t.locate(p.left, p.right, st)
            truth = p.truth["face"].points_L[0]
            occ = curved_occluder(truth, gap_mm=gap, textured=(kind == "textured"))
            p = render_pair(rig, curved_scene(m, occluder=occ), effects=Effects(), seed=2)
            o = t.locate(p.left, p.right, st)[0]
            if o.xyz_mm is None:
                cells.append("no reading")
                continue
            e = float(np.linalg.norm(o.xyz_mm - truth))
            cells.append(("DEGRADED" if o.flags else "**VALID**") + f" ({e:.1f} mm)")
        lines.append(f"| {z:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a benchmark script
    """``python -m stereodist.bench.face_mouth [curved|flat|occlusion] [--pairs N]
    [--no-speed | --speed-only]``: the grid table and the speed (or the occlusion
    table). ``--help`` says so."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="python -m stereodist.bench.face_mouth",
        description="face-mouth on a rendered astronaut face: the accuracy grid (yaw 0-50°,"
        " pitch 30/50°, 80-250 mm) against the exact truth, then the speed (CPU time per"
        " pair of FaceMouthTarget.locate on one thread, tracked, per runtime of the face"
        " models: OpenCV's dnn and LiteRT when installed, alternated; the landmarks and"
        " the two forward passes alone); or the occlusion table.",
    )
    ap.add_argument(
        "surface",
        nargs="?",
        default="curved",
        choices=("curved", "flat", "occlusion"),
        help="curved: the simulator's curved face (hand-marked mouth); flat: the photo on a"
        " plane (the model's own mouth); occlusion: a 40 mm square in front of the lips",
    )
    ap.add_argument(
        "--pairs", type=int, default=60, help="pairs per round timed for the speed (60, 5 rounds)"
    )
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--no-speed", action="store_true", help="the grid only")
    g.add_argument("--speed-only", action="store_true", help="the speed only")
    a = ap.parse_args(argv)
    if a.pairs < 1:
        ap.error(f"--pairs must be >= 1, got {a.pairs}")

    from stereodist.sim import seed_rig

    rig = seed_rig()
    if a.surface == "occlusion":
        print(occlusion_table(rig))
        return
    if not a.speed_only:
        rows = accuracy_grid(rig, pitches_deg=(30, 50), surface=a.surface)
        print(f"surface: {a.surface}\n")
        print(grid_table(rows), flush=True)
    if a.no_speed:
        return
    print("\n" + speed_report(speed(rig, pairs=a.pairs)))


if __name__ == "__main__":  # pragma: no cover
    main()
