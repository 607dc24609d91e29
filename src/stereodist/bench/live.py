"""Benchmark of the live path: sparse pipeline vs the naive one, and a soak run.

:func:`run` times, on the same pre-rendered 640x480 pairs in the same process:

- **capture decode**: JPEG decode of both images (what an MJPG camera costs);
- **sparse** (the live pipeline): detection in the raw images in small windows around
  the last positions, rectification of the detected points only, triangulation,
  filter, safety; and publishing (one JSON line to an in-memory stream);
- **naive** (the textbook recipe): remap both full images with the rectification maps
  (``cv2.remap``), detect the targets on the whole rectified images, triangulate with Q.

The two paths run in alternating chunks of the same pairs, so both see the same
machine load (the ratio is what a shared machine can measure reliably).

The drinking kinds (``drinking``: ``cup-rim`` + the taught ``fixed:`` mouth;
``face-mouth``: ``cup-rim`` + ``face-mouth``) run on 16 consecutive pairs of the
simulator's drinking sequence (``sim.drinking``: ray-cast cup, textured face, 30 fps,
JPEG q80, from pair 40: mid-approach, the same frames as ``bench.drinking``), played
forwards and backwards so the motion stays continuous. Their naive path is the same
pipeline searching the whole image every pair (every target ``reset()`` before each
pair: EdgeDrawing ellipses in both full images for the rim, the face detector on the
full image for the landmarks), i.e. no tracking; there are no rectified images to
remap (the rim is fitted in the raw images). ``drinking`` also reports
``bench.drinking.bench_drinking`` (the target alone, tracked vs full search, wall and
CPU time).

Per-stage times (ms per pair) and pairs/s for both, and their ratio. One core:
``cv2.setNumThreads(1)``, one process; both cores: two processes, each a full
pipeline on its own share of the pairs (pairs/s summed).

:func:`soak` runs the real-time runner (capture thread, latest-frame slot, watchdog)
on a paced source cycling through a few pre-rendered pairs for a given time, and
samples memory (RSS and tracemalloc) and latency; :class:`SoakResult` reports start,
middle and end, and the fitted growth per minute.
"""

from __future__ import annotations

import io
import json
import os
import time
import tracemalloc
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from stereodist.errors import InputError
from stereodist.sources.base import FramePair
from stereodist.sources.memory import PlayedPairs

if TYPE_CHECKING:
    from stereodist.bench.drinking import DrinkingBench

KINDS = ("markers", "circles", "drinking", "face-mouth")
DRINKING_KINDS = ("drinking", "face-mouth")
TARGET_SPECS = {"markers": "marker:3,marker:7", "circles": "red-circles"}
DRINKING_START = 40  # first pair of the drinking sequence used (mid-approach, 30 fps)


def target_spec(kind: str) -> str:
    """The ``--targets`` spec timed for ``kind`` (the drinking kinds: the mouth taught
    at the head's rest position of ``sim.drinking.DrinkingScene()``)."""
    if kind in TARGET_SPECS:
        return TARGET_SPECS[kind]
    if kind == "drinking":
        from stereodist.sim.drinking import DrinkingScene

        sc = DrinkingScene()
        R0, t0 = sc.rest_head_pose()
        x, y, z = R0 @ sc.face.lip_points()["mouth"] + t0
        return f"cup-rim,fixed:{x:.3f},{y:.3f},{z:.3f}"
    if kind == "face-mouth":
        return "cup-rim,face-mouth"
    raise InputError(f"bench target kind must be one of {KINDS}, got {kind!r}")


def frame_order(kind: str, n: int, count: int) -> list[int]:
    """Indices into the ``n`` rendered pairs: cyclic for the periodic lab scenes, forwards
    then backwards for the drinking sequence (not periodic)."""
    if kind not in DRINKING_KINDS:
        return cyclic(n, count)
    base = list(range(n)) + list(range(n - 2, 0, -1))
    return [base[i % len(base)] for i in range(count)]


# --------------------------------------------------------------------------- test scenes
def _scene(kind: str, k: int, n: int):
    from stereodist.sim import DiscSheet, TexturedPlane, aruco_marker_plane, pose_facing

    a: TexturedPlane | DiscSheet
    b: TexturedPlane | DiscSheet
    # one period of a smooth back-and-forth motion over the n frames, so cycling
    # through them (k mod n) is a continuous motion with accelerations < 600 mm/s²
    s = 0.5 - 0.5 * np.cos(2 * np.pi * k / n)
    if kind == "markers":
        a = aruco_marker_plane(3, size_mm=16.0, name="a")
        b = aruco_marker_plane(7, size_mm=16.0, name="b")
        anchor = (12.0, 12.0)
    else:
        a = DiscSheet(np.array([[10.0, 10.0]]), radius_mm=4.0, size_mm=(20.0, 20.0), name="a")
        b = DiscSheet(np.array([[10.0, 10.0]]), radius_mm=4.0, size_mm=(20.0, 20.0), name="b")
        anchor = (10.0, 10.0)
    pa = pose_facing((-30.0 + 3 * s, 2.0, 150.0), anchor_obj=anchor, tilt_y_deg=10)
    pb = pose_facing((28.0 - 4 * s, -4.0 + 2 * s, 170.0 - 8 * s), anchor_obj=anchor)
    return [(a, pa), (b, pb)]


def render_frames(
    kind: str, *, n: int = 16, seed: int = 0
) -> tuple[Any, list[tuple[np.ndarray, np.ndarray]]]:
    """(rig, n rendered BGR pairs) of two moving targets of ``kind`` for the seed-like rig."""
    from stereodist.sim import render_pair, seed_rig

    if kind not in KINDS:
        raise InputError(f"bench target kind must be one of {KINDS}, got {kind!r}")
    rig = seed_rig()
    if kind in DRINKING_KINDS:
        from stereodist.sim import Effects
        from stereodist.sim.drinking import drinking_jobs, render_drinking

        jobs = drinking_jobs(
            DRINKING_START + n, rig=rig, fps=30.0, effects=Effects(jpeg_quality=80), seed=seed
        )
        frames = [(lft, rgt) for lft, rgt, _ in render_drinking(jobs[DRINKING_START:], workers=2)]
        return rig, frames
    frames = []
    for k in range(n):
        rp = render_pair(rig, _scene(kind, k, n), seed=seed + k)
        frames.append((rp.left, rp.right))
    return rig, frames


def cyclic(n: int, count: int) -> list[int]:
    """Frame indices 0, 1, .., n-1, 0, 1, ... (the frames are one period of the motion)."""
    return [i % n for i in range(count)]


# ------------------------------------------------------------------------------ timings
@dataclass
class PathResult:
    """Per-stage times (ms per pair) and the rate of one path."""

    name: str
    stage_ms: dict[str, float]
    pairs: int
    wall_s: float
    cpu_s: float | None = None  # this process's CPU time (what one free core would take)

    @property
    def pairs_per_s(self) -> float:
        return self.pairs / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def cpu_pairs_per_s(self) -> float | None:
        return self.pairs / self.cpu_s if self.cpu_s else None

    @property
    def ms_per_pair(self) -> float:
        return 1000.0 * self.wall_s / max(self.pairs, 1)


#: what the live path decodes for each kind (``live.runner.auto_decode`` with JSON lines)
LIVE_DECODE = {"markers": "grey", "circles": "ycbcr", "drinking": "grey", "face-mouth": "bgr"}


def live_decoder(kind: str) -> tuple[str, Callable[[Any], Any]]:
    """(name, decode function) of the MJPG packet decoder the video/USB sources run for
    a kind on this install (``sources.jpeg.decoder``: simplejpeg, the optional planes
    decoder, or OpenCV)."""
    from stereodist.sources import jpeg

    mode = LIVE_DECODE.get(kind, "bgr")
    if mode == "grey":
        return jpeg.decoder("grey"), jpeg.decode_grey
    if mode == "ycbcr":
        name = jpeg.decoder("ycbcr")
        if jpeg.planes_available() or not jpeg.simplejpeg_available():

            def planes_or_bgr(buf: Any) -> Any:
                y = jpeg.decode_planes(buf)
                return y if y is not None else jpeg.decode_bgr_replicated(buf)

            return name, planes_or_bgr
        # luma, colour on demand: the red circles ask for one view's colour on one
        # pair in COLOUR_EVERY // 2 while tracking (targets.red_circles): that share of
        # the colour decodes is timed with the luma
        from stereodist.targets.red_circles import COLOUR_EVERY

        calls = [0]

        def luma_and_scheduled_colour(buf: Any) -> Any:
            img = jpeg.decode_luma(buf)
            calls[0] += 1
            if img is not None and calls[0] % COLOUR_EVERY == 0:
                img.bgr()
            return img

        return f"{name}, colour of 1 view in {COLOUR_EVERY // 2} pairs", luma_and_scheduled_colour
    return "OpenCV BGR", lambda buf: cv2.imdecode(buf, cv2.IMREAD_COLOR)


def time_decode(
    jpegs: Sequence[tuple[bytes, bytes]],
    order: Sequence[int],
    *,
    flags: int = cv2.IMREAD_COLOR,
    decode: Callable[[Any], Any] | None = None,
) -> PathResult:
    """JPEG decode of both images of each pair: ``decode(buf)`` (a packet decoder of
    ``sources.jpeg``, see :func:`live_decoder`), else ``cv2.imdecode`` with ``flags``."""
    t0 = time.perf_counter()
    for i in order:
        jl, jr = jpegs[i]
        bl, br = np.frombuffer(jl, np.uint8), np.frombuffer(jr, np.uint8)
        if decode is None:
            cv2.imdecode(bl, flags)
            cv2.imdecode(br, flags)
        else:
            decode(bl)
            decode(br)
    wall = time.perf_counter() - t0
    return PathResult("decode", {"decode": 1000 * wall / len(order)}, len(order), wall)


class SparsePath:
    """The live pipeline on decoded frames, plus publishing a JSON line per pair.

    :meth:`run` may be called repeatedly (chunks interleaved with the naive path, so
    both see the same machine load); times accumulate.
    """

    def __init__(
        self, rig: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]], targets: str
    ) -> None:
        from stereodist.live.pipeline import MeasurementPipeline
        from stereodist.outputs.jsonl import JsonLinesPublisher

        self.frames = frames
        self.pipe = MeasurementPipeline(rig, targets)
        self.pub = JsonLinesPublisher(io.StringIO())
        self.pipe.process(FramePair(0, *frames[0], 0.0, 0.0))  # warm-up: full-image search
        self.pipe.timer = type(self.pipe.timer)()
        self.k = 0
        self.wall = self.t_pub = self.cpu = 0.0
        self.states: dict[str, int] = {}

    def run(self, order: Sequence[int]) -> None:
        clock = time.perf_counter
        t0 = clock()
        c0 = time.process_time()
        for i in order:
            self.k += 1
            t = self.k / 30.0
            msg = self.pipe.process(FramePair(self.k, *self.frames[i], t, t))
            t1 = clock()
            self.pub.publish(msg)
            self.t_pub += clock() - t1
            self.states[msg["state"]] = self.states.get(msg["state"], 0) + 1
        self.wall += clock() - t0
        self.cpu += time.process_time() - c0

    def result(self) -> PathResult:
        n = max(self.k, 1)
        stage = self.pipe.timer.per_pair_ms()
        stage["publish"] = 1000 * self.t_pub / n
        stage["other"] = 1000 * self.wall / n - sum(stage.values())
        stage["valid_fraction"] = self.states.get("VALID", 0) / n
        stage["measured_fraction"] = 1.0 - self.states.get("INVALID", 0) / n
        return PathResult("sparse", stage, self.k, self.wall, self.cpu)


class NaiveSearchPath(SparsePath):
    """The live pipeline with every target reset before each pair: a whole-image
    search every pair, no tracking (the drinking kinds' naive path)."""

    def __init__(
        self, rig: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]], targets: str
    ) -> None:
        super().__init__(rig, frames, targets)
        self.name = "naive"

    def run(self, order: Sequence[int]) -> None:
        targets = self.pipe.targets
        inner = self.pipe.process

        def process(pair: FramePair, **kw: Any) -> dict[str, Any]:
            for t in targets:
                t.reset()
            return inner(pair, **kw)

        self.pipe.process = process  # type: ignore[method-assign]
        try:
            super().run(order)
        finally:
            del self.pipe.process

    def result(self) -> PathResult:
        r = super().result()
        r.name = "naive"
        return r


class NaivePath:
    """Remap both full images, detect on the whole rectified images, triangulate with Q."""

    def __init__(
        self, rig: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]], kind: str
    ) -> None:
        from stereodist.geometry.triangulation import rectification_of
        from stereodist.targets.markers import MarkerDetector

        self.rect = rectification_of(rig)
        self.frames, self.kind = frames, kind
        size = rig.image_size
        self.maps = [
            cv2.initUndistortRectifyMap(c.K, c.dist, R, P, size, cv2.CV_16SC2)
            for c, R, P in (
                (rig.left, self.rect.R1, self.rect.P1),
                (rig.right, self.rect.R2, self.rect.P2),
            )
        ]
        self.det = MarkerDetector()
        self.st = {"remap": 0.0, "detect": 0.0, "triangulate": 0.0}
        self.n = 0
        self.wall = self.cpu = 0.0

    def _centres(self, rl: np.ndarray, rr: np.ndarray):
        from stereodist.targets.markers import diagonal_intersection

        if self.kind == "markers":
            ml, mr = self.det.detect_all(rl), self.det.detect_all(rr)
            cl = [ml[m] for m in (3, 7) if m in ml]
            cr = [mr[m] for m in (3, 7) if m in mr]
            if len(cl) < 2 or len(cr) < 2:
                return None
            return np.array([diagonal_intersection(c) for c in cl]), np.array(
                [diagonal_intersection(c) for c in cr]
            )
        from stereodist.targets.circles import find_red_circles

        fl = find_red_circles(rl, initial="blobs")
        fr = find_red_circles(rr, initial="blobs")
        if len(fl) < 2 or len(fr) < 2:
            return None
        pl = np.array([[c.x, c.y] for c in sorted(fl[:2], key=lambda c: c.x)])
        pr = np.array([[c.x, c.y] for c in sorted(fr[:2], key=lambda c: c.x)])
        return pl, pr

    def run(self, order: Sequence[int]) -> None:
        from stereodist.geometry.triangulation import points_from_disparity

        clock = time.perf_counter
        t0 = clock()
        c0 = time.process_time()
        for i in order:
            left, right = self.frames[i]
            a = clock()
            rl = cv2.remap(left, *self.maps[0], cv2.INTER_LINEAR)
            rr = cv2.remap(right, *self.maps[1], cv2.INTER_LINEAR)
            b = clock()
            got = self._centres(rl, rr)
            c_ = clock()
            if got is not None:
                pl, pr = got
                X = points_from_disparity(self.rect.Q, pl, pl[:, 0] - pr[:, 0])
                float(np.linalg.norm(X[0] - X[1]))
            d = clock()
            self.st["remap"] += b - a
            self.st["detect"] += c_ - b
            self.st["triangulate"] += d - c_
            self.n += 1
        self.wall += clock() - t0
        self.cpu += time.process_time() - c0

    def result(self) -> PathResult:
        n = max(self.n, 1)
        return PathResult(
            "naive", {k: 1000 * v / n for k, v in self.st.items()}, self.n, self.wall, self.cpu
        )


def time_paths(
    rig: Any,
    frames: Sequence[tuple[np.ndarray, np.ndarray]],
    order: Sequence[int],
    kind: str,
    *,
    chunks: int = 10,
) -> tuple[PathResult, PathResult]:
    """Sparse and naive paths on the same pairs, in alternating chunks (same load)."""
    sp = SparsePath(rig, frames, target_spec(kind))
    nv: SparsePath | NaivePath
    if kind in DRINKING_KINDS:
        nv = NaiveSearchPath(rig, frames, target_spec(kind))
    else:
        nv = NaivePath(rig, frames, kind)
    step = max(len(order) // chunks, 1)
    for c in range(0, len(order), step):
        sp.run(order[c : c + step])
        nv.run(order[c : c + step])
    return sp.result(), nv.result()


def time_sparse(
    rig: Any, frames: Sequence[tuple[np.ndarray, np.ndarray]], order: Sequence[int], targets: str
) -> PathResult:
    """The sparse path alone (see :class:`SparsePath`)."""
    sp = SparsePath(rig, frames, targets)
    sp.run(order)
    return sp.result()


def _worker(args: tuple[str, int, int, int, Any]) -> tuple[int, float]:
    kind, n_frames, pairs, seed, given = args
    cv2.setNumThreads(1)
    rig, frames = given if given is not None else frames_cached(kind, n_frames, seed)
    order = frame_order(kind, len(frames), pairs)
    r = time_sparse(rig, frames, order, target_spec(kind))
    return r.pairs, r.wall_s


_CACHE: dict[tuple[str, int, int], Any] = {}


def frames_cached(kind: str, n: int, seed: int):
    key = (kind, n, seed)
    if key not in _CACHE:
        _CACHE[key] = render_frames(kind, n=n, seed=seed)
    return _CACHE[key]


@dataclass
class BenchResult:
    """Result of :func:`run` for one target kind."""

    kind: str
    decode: PathResult
    sparse: PathResult
    naive: PathResult
    two_core_pairs_per_s: float | None = None
    target_only: DrinkingBench | None = None  # bench.drinking.bench_drinking (drinking)
    decode_grey: PathResult | None = None  # luma only: what the live path decodes for markers
    decode_live: PathResult | None = None  # the packet decoder the live path runs (decoder)
    decoder: str = ""

    @property
    def ratio(self) -> float:
        return self.sparse.pairs_per_s / max(self.naive.pairs_per_s, 1e-9)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "pairs": self.sparse.pairs,
            "decode_ms": self.decode.stage_ms["decode"],
            "decode_grey_ms": None
            if self.decode_grey is None
            else self.decode_grey.stage_ms["decode"],
            "decoder": self.decoder,
            "decode_live_ms": None
            if self.decode_live is None
            else self.decode_live.stage_ms["decode"],
            "sparse": {"pairs_per_s": self.sparse.pairs_per_s, "stage_ms": self.sparse.stage_ms},
            "naive": {"pairs_per_s": self.naive.pairs_per_s, "stage_ms": self.naive.stage_ms},
            "ratio": self.ratio,
            "sparse_cpu_pairs_per_s": self.sparse.cpu_pairs_per_s,
            "naive_cpu_pairs_per_s": self.naive.cpu_pairs_per_s,
            "sparse_with_decode_pairs_per_s": 1000.0
            / (self.sparse.ms_per_pair + self.decode.stage_ms["decode"]),
            "two_core_sparse_pairs_per_s": self.two_core_pairs_per_s,
            "targets": target_spec(self.kind),
            "target_only": self.target_only,
        }

    def table(self) -> str:
        """A plain-text table of the stages."""
        lines = [
            f"targets: {self.kind} ({target_spec(self.kind)}), 640x480, {self.sparse.pairs} pairs",
            f"{'stage':<14}{'sparse ms':>11}{'naive ms':>11}",
            f"{'decode (JPEG)':<14}{self.decode.stage_ms['decode']:>11.3f}{self.decode.stage_ms['decode']:>11.3f}",
        ]
        if self.decode_grey is not None:
            lines.append(f"{'decode (grey)':<14}{self.decode_grey.stage_ms['decode']:>11.3f}")
        if self.decode_live is not None:
            lines.append(
                f"{'decode (live)':<14}{self.decode_live.stage_ms['decode']:>11.3f}"
                f"   (what the live path runs here: {self.decoder})"
            )
        s, n = self.sparse.stage_ms, self.naive.stage_ms
        for k in ("remap", "detect", "rectify", "triangulate", "filter", "publish", "other"):
            a = s.get(k)
            b = n.get(k)
            lines.append(
                f"{k:<14}{'' if a is None else f'{a:.3f}':>11}{'' if b is None else f'{b:.3f}':>11}"
            )
        lines.append(
            f"{'total':<14}{self.sparse.ms_per_pair:>11.3f}{self.naive.ms_per_pair:>11.3f}"
            "   (decoded frames)"
        )
        lines.append(
            f"one core: sparse {self.sparse.pairs_per_s:.0f} pairs/s, naive "
            f"{self.naive.pairs_per_s:.0f} pairs/s, ratio {self.ratio:.1f}x"
        )
        cs, cn = self.sparse.cpu_pairs_per_s, self.naive.cpu_pairs_per_s
        if cs and cn:
            lines.append(
                f"  by CPU time (one free core): sparse {cs:.0f} pairs/s, naive {cn:.0f} "
                f"pairs/s, ratio {cs / cn:.1f}x"
            )
        if self.two_core_pairs_per_s is not None:
            lines.append(f"two cores (2 processes): sparse {self.two_core_pairs_per_s:.0f} pairs/s")
        lines.append(f"VALID fraction (sparse): {s.get('valid_fraction', 0):.2f}")
        if self.kind in DRINKING_KINDS:
            lines.append(
                "naive here: the same pipeline, every target reset before each pair "
                "(whole-image search, no tracking)"
            )
        if self.target_only is not None:
            from stereodist.bench.drinking import format_report

            lines.append("the target alone (bench.drinking):")
            lines.append(format_report(self.target_only))
        return "\n".join(lines)


def run(
    *,
    kinds: Sequence[str] = KINDS,
    pairs: int = 600,
    n_frames: int = 16,
    two_cores: bool = True,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[BenchResult]:
    """Benchmark each target kind (see the module docstring); single-threaded OpenCV."""
    cv2.setNumThreads(1)
    out = []
    for kind in kinds:
        if progress:
            progress(f"rendering {n_frames} pairs of {kind}")
        rig, frames = frames_cached(kind, n_frames, seed)
        order = frame_order(kind, len(frames), pairs)
        jpegs = [
            (
                cv2.imencode(".jpg", l, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes(),
                cv2.imencode(".jpg", r, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes(),
            )
            for l, r in frames
        ]
        if progress:
            progress(f"timing {kind}: decode, sparse, naive ({pairs} pairs each)")
        dec = time_decode(jpegs, order)
        sp, nv = time_paths(rig, frames, order, kind)
        grey = time_decode(jpegs, order, flags=cv2.IMREAD_GRAYSCALE) if kind == "markers" else None
        name, fn = live_decoder(kind)
        res = BenchResult(
            kind, dec, sp, nv, decode_grey=grey, decode_live=time_decode(jpegs, order, decode=fn)
        )
        res.decoder = name
        if kind == "drinking":
            from stereodist.bench.drinking import bench_drinking

            if progress:
                progress("timing the cup-rim target alone (bench.drinking)")
            res.target_only = bench_drinking(frames=n_frames, pairs=min(pairs, 400))
        if two_cores:
            if progress:
                progress(f"timing {kind}: sparse on 2 processes")
            # the drinking frames (slow ray-cast renders) go to the workers pickled
            given = (rig, frames) if kind in DRINKING_KINDS else None
            with ProcessPoolExecutor(2) as ex:
                # warm both workers (render + ray tables), then time a parallel run
                list(ex.map(_worker, [(kind, n_frames, 4, seed, given)] * 2))
                t0 = time.perf_counter()
                parts = list(ex.map(_worker, [(kind, n_frames, pairs // 2, seed, given)] * 2))
                wall = time.perf_counter() - t0
            res.two_core_pairs_per_s = sum(p for p, _ in parts) / wall
        out.append(res)
    return out


# --------------------------------------------------------------------------------- soak
def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc (0 where unavailable)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return 0.0


@dataclass
class SoakResult:
    """Samples of a soak run: ``t_s``, ``rss_mb``, ``traced_mb``, ``latency_ms`` (each a
    list, one per sample period) and the run's summary."""

    t_s: list[float] = field(default_factory=list)
    rss_mb: list[float] = field(default_factory=list)
    traced_mb: list[float] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)
    pairs: int = 0
    dropped: int = 0
    states: dict[str, int] = field(default_factory=dict)
    reasons: dict[str, int] = field(default_factory=dict)  # by prefix, for non-VALID

    def _third(self, values: list[float], which: int) -> float:
        n = len(values)
        if n == 0:
            return float("nan")
        a, b = (which * n) // 3, max(((which + 1) * n) // 3, (which * n) // 3 + 1)
        return float(np.median(values[a:b]))

    def slope_per_min(self, values: list[float]) -> float:
        """Least-squares growth of ``values`` per minute."""
        if len(values) < 3:
            return 0.0
        t = np.asarray(self.t_s) / 60.0
        return float(np.polyfit(t, np.asarray(values), 1)[0])

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "pairs": self.pairs,
            "dropped": self.dropped,
            "states": self.states,
            "reasons": self.reasons,
        }
        for name in ("rss_mb", "traced_mb", "latency_ms"):
            v = getattr(self, name)
            out[name] = {
                "start": self._third(v, 0),
                "middle": self._third(v, 1),
                "end": self._third(v, 2),
                "slope_per_min": self.slope_per_min(v),
            }
        return out

    def table(self) -> str:
        s = self.summary()
        lines = [f"{'':<12}{'start':>10}{'middle':>10}{'end':>10}{'per min':>10}"]
        for name, label in (
            ("rss_mb", "RSS MB"),
            ("traced_mb", "traced MB"),
            ("latency_ms", "latency ms"),
        ):
            d = s[name]
            lines.append(
                f"{label:<12}{d['start']:>10.2f}{d['middle']:>10.2f}{d['end']:>10.2f}{d['slope_per_min']:>+10.3f}"
            )
        lines.append(f"pairs {self.pairs}, dropped {self.dropped}, states {self.states}")
        if self.reasons:
            lines.append(f"reasons (non-VALID): {self.reasons}")
        return "\n".join(lines)


class SoakSampler:
    """A soak run's ``on_message``: counts the reasons by prefix into ``res.reasons`` and,
    every ``sample_s`` from :meth:`start`, appends to ``res`` the time, the RSS, the
    Python heap traced by ``tracemalloc`` (which the caller starts) and the median
    latency of the messages since the last sample; ``progress(t)`` after each."""

    def __init__(
        self, res: SoakResult, sample_s: float, progress: Callable[[float], None] | None
    ) -> None:
        self.res, self.sample_s, self.progress = res, sample_s, progress
        self._lat: list[float] = []
        self._t0 = time.monotonic()
        self._next = sample_s

    def start(self) -> None:
        """Sample times count from now."""
        self._t0, self._next = time.monotonic(), self.sample_s

    def __call__(self, msg: dict[str, Any]) -> None:
        res = self.res
        for r in msg["reasons"]:
            key = r.split(":")[0]
            res.reasons[key] = res.reasons.get(key, 0) + 1
        if msg.get("latency_ms") is not None:
            self._lat.append(msg["latency_ms"])
        t = time.monotonic() - self._t0
        if t >= self._next:
            self._next += self.sample_s
            cur, _ = tracemalloc.get_traced_memory()
            res.t_s.append(t)
            res.rss_mb.append(rss_mb())
            res.traced_mb.append(cur / 2**20)
            res.latency_ms.append(float(np.median(self._lat)) if self._lat else float("nan"))
            self._lat.clear()
            if self.progress:
                self.progress(t)


def soak(
    *,
    seconds: float,
    fps: float = 30.0,
    kind: str = "markers",
    n_frames: int = 16,
    sample_s: float = 1.0,
    progress: Callable[[float], None] | None = None,
) -> SoakResult:
    """Real-time run of ``seconds`` at ``fps`` (see the module docstring).

    Memory is sampled every ``sample_s``: RSS, and the Python heap traced by
    ``tracemalloc`` (started here, after the frames are rendered and the pipeline
    warmed up). Latency per sample is the median of the messages in that period.
    """
    from stereodist.live.runner import run_live

    rig, frames = frames_cached(kind, n_frames, 0)
    res = SoakResult()
    on_message = SoakSampler(res, sample_s, progress)

    # warm-up (ray tables, first full-image searches) outside the measurement
    run_live(
        PlayedPairs(frames, fps=max(fps, 60.0)),
        rig,
        target_spec(kind),
        max_pairs=20,
        drop_stale=True,
    )
    tracemalloc.start()
    try:
        on_message.start()
        summary = run_live(
            PlayedPairs(frames, fps=fps),
            rig,
            target_spec(kind),
            duration_s=seconds,
            drop_stale=True,
            on_message=on_message,
        )
    finally:
        tracemalloc.stop()
    res.pairs = summary.pairs
    res.dropped = summary.dropped
    res.states = dict(summary.states)
    return res


def to_json(results: Sequence[BenchResult]) -> str:
    return json.dumps([r.to_dict() for r in results], indent=2)
