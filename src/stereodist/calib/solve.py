"""Stereo calibration: detection of many pairs, the solve, outlier rejection, σ.

Pipeline (:func:`calibrate_images` / :func:`calibrate_files`):

1. detect the board in both images of every pair (two worker processes, progress via
   a flag); a pair whose left or right detection fails is skipped with its reason;
   stereo uses the corners seen in both images (common ids, for ChArUco);
2. reject blurred pairs (edge width far above the set's median);
3. calibrate each camera alone (``calibrateCamera``), and reject pairs whose per-pair
   relative pose (right board pose ∘ inverse left board pose) disagrees with the
   robust median: a board that moved between the exposures, or mis-paired files;
4. joint ``stereoCalibrateExtended`` (plumb-bob) from the mono intrinsics
   (``CALIB_USE_INTRINSIC_GUESS``: intrinsics refined with the extrinsics);
5. lens model by k-fold held-out error (:mod:`stereodist.calib.modelsel`): richer
   models seeded from the plain solution with several starts; the winner solved on all
   pairs (``--model`` forces one, refused when held-out pairs show it worse);
6. per-pair RMS, reject pairs whose stereo RMS is a robust outlier, re-solve
   (warm-started), repeat;
7. board flatness: two bow terms, kept when the data support them
   (:mod:`stereodist.calib.flatness`);
8. covariance of all parameters from the joint problem's Jacobian
   (:mod:`stereodist.calib.uncertainty`), then (``calibrate_*``, 8 or more pairs) its
   inflation by what random split halves show (:mod:`stereodist.calib.crossval`).

Every stage's outcome is typed: :class:`StereoSolution` (not a dict),
:class:`~stereodist.calib.rejection.Rejection` reasons with a kind, and the rig's
:class:`~stereodist.rig.ParameterCovariance`.

SYNOPSIS
    result = calibrate_files(sorted(glob("L/*.png")), sorted(glob("R/*.png")),
                             Chessboard((9, 6), 10.0), progress=True)
    result.rig.baseline_mm, result.rig.sigma["baseline_mm"], result.rejected
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.boards import Board, CharucoBoard, Chessboard
from stereodist.calib.detect import Detection, detect_board
from stereodist.calib.outliers import (
    pose_deviation,
    relative_poses,
    robust_outliers,
    robust_threshold,
)
from stereodist.calib.rejection import Rejection, RejectKind, kind_of
from stereodist.calib.uncertainty import StereoCovariance, stereo_covariance
from stereodist.errors import BoardNotFoundError, CalibrationError, InputError
from stereodist.rig import Camera, ParameterCovariance, StereoRig

MIN_PAIRS = 3
# Fewest corners seen in both images for a pair to count.
MIN_COMMON_CORNERS = 8
CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
# Looser stopping for exploring starts and for k-fold refits from a warm start: they
# rank models and starts (differences of 1e-3 px and more), the winner is polished
# with CRITERIA.
EXPLORE_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-8)


# Lens models: name -> (OpenCV flags, coefficients per camera), simplest first. OpenCV
# 5.1 also has the tilted-sensor model (14, Scheimpflug optics, not a wide-angle lens)
# and cv2.fisheye (equidistant, a different projection the rig model does not hold).
MODELS: dict[str, tuple[int, int]] = {
    "plumb_bob": (0, 5),
    "rational": (cv2.CALIB_RATIONAL_MODEL, 8),
    "thin_prism": (cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL, 12),
}
# Fewest usable pairs for estimating the board's bow.
MIN_PAIRS_BOW = 8
# Fewest usable pairs for the held-out model choice: with fewer, a fold trains on too
# few views for the rich models' 16-24 lens coefficients, and "auto" is plumb-bob.
MIN_PAIRS_MODEL_CHOICE = 10


@dataclass(frozen=True)
class SolveOptions:
    """How to solve (chosen by measurement, docs/calibration.md).

    model: "auto" (the candidates are fitted and the one of lowest held-out error
        wins, :mod:`stereodist.calib.modelsel`), or one of :data:`MODELS` —
        "plumb_bob" (5 coefficients k1 k2 p1 p2 k3), "rational" (8), "thin_prism"
        (rational + s1..s4, 12). A model other than plumb_bob is seeded from the
        plumb-bob solution with several starts and refused when its held-out error
        is worse than the simpler models'.
    candidates: the models "auto" compares, simplest first.
    starts: seeded starts per rich model (plus OpenCV's own start).
    folds: k of the k-fold held-out comparison. select_max_pairs: the comparison runs
        on at most this many pairs (evenly spread over the set; cost).
    fix_k3: hold k3 at zero.
    strategy: "joint" (stereo refines the intrinsics too) or "mono_then_stereo"
        (intrinsics from each camera alone, ``CALIB_FIX_INTRINSIC``).
    reject: run the outlier rules.
    k_mad, ratio, excess_px: a pair's stereo RMS is an outlier above
        ``max(median + k·1.4826·MAD, ratio·median, median + excess_px)``; the last
        term keeps pairs a few hundredths of a px worse than a very tight median
        (steep views on clean images) — a board that moved by 0.3 mm at 15 cm already
        adds ~0.7 px.
    max_rounds: most solve-reject rounds.
    inflate_sigma: with 8 or more used pairs, inflate the pixel-noise σ by what random
        split halves show (:func:`stereodist.calib.crossval.sigma_inflation`; factor
        1 when the halves agree with the σ, as on the simulator).
    board_bow: with 8 or more used pairs, estimate two bow terms of the board
        (:mod:`stereodist.calib.flatness`) and keep them when the data support them.
    """

    model: str = "auto"
    candidates: tuple[str, ...] = ("plumb_bob", "rational", "thin_prism")
    starts: int = 3
    folds: int = 4
    select_max_pairs: int = 24
    fix_k3: bool = False
    strategy: str = "joint"
    reject: bool = True
    k_mad: float = 6.0
    ratio: float = 1.6
    excess_px: float = 0.15
    max_rounds: int = 4
    inflate_sigma: bool = True
    board_bow: bool = True

    def __post_init__(self) -> None:
        if self.model != "auto" and self.model not in MODELS:
            raise InputError(
                f"model must be 'auto' or one of {', '.join(MODELS)}, got {self.model!r}"
            )
        if (
            not self.candidates
            or self.candidates[0] != "plumb_bob"
            or any(c not in MODELS for c in self.candidates)
        ):
            raise InputError(
                f"candidates must start with 'plumb_bob' and name models of {list(MODELS)}"
            )
        if self.strategy not in ("joint", "mono_then_stereo"):
            raise InputError(
                f"strategy must be 'joint' or 'mono_then_stereo', got {self.strategy!r}"
            )

    @property
    def mono_flags(self) -> int:
        f = MODELS.get(self.model, MODELS["plumb_bob"])[0]
        if self.fix_k3:
            f |= cv2.CALIB_FIX_K3
        return f

    @property
    def n_dist(self) -> int:
        return MODELS.get(self.model, MODELS["plumb_bob"])[1]

    @property
    def fixed_dist(self) -> tuple[int, ...]:
        return (4,) if self.fix_k3 else ()


DEFAULT_OPTIONS = SolveOptions()


@dataclass(frozen=True)
class PairDetection:
    """Outcome of detecting the board in one pair."""

    index: int
    names: tuple[str, str]
    left: Detection | None
    right: Detection | None
    image_size: tuple[int, int] | None
    reason: Rejection | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None


@dataclass
class CalibrationResult:
    """What :func:`calibrate_images` returns.

    rig: the calibrated :class:`StereoRig` (rms_px, sigma, meta filled in).
    per_pair_rms: {pair index: stereo RMS (px, both cameras)} of the used pairs.
    rejected: [(pair names (left, right), reason)] of every skipped or dropped pair.
    pairs_found: pairs with the board detected in both images; pairs_used: in the
        final solve. names: (left, right) of every input pair, by index.
    detections: per input pair its :class:`PairDetection`.
    used: indices of the pairs of the final solve.
    covariance: the joint :class:`~stereodist.calib.uncertainty.StereoCovariance`.
    timing_s: seconds per stage. coverage: filled by ``stereodist.calib.quality``
    when present. solution: the final :class:`StereoSolution` (views, per-view poses,
    mono results, model choice).
    """

    rig: StereoRig
    per_pair_rms: dict[int, float]
    rejected: list[tuple[tuple[str, str], Rejection]]
    pairs_found: int
    pairs_used: int
    names: list[tuple[str, str]]
    detections: list[PairDetection]
    used: list[int]
    board: Board
    covariance: Any = None
    timing_s: dict[str, float] = field(default_factory=dict)
    coverage: Any = None
    extra: dict[str, Any] = field(default_factory=dict)
    solution: StereoSolution | None = field(default=None, repr=False)

    def corner_residuals(self) -> dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per used pair: (left, right) (N, 2) residuals ``projected - detected`` (px) of
        the corners seen in both images, from the final joint solve."""
        st = self.solution
        if st is None:
            return {}
        return dict(zip(self.used, st.residuals(), strict=True))

    def to_json(self) -> dict[str, Any]:
        """The ``calibrate --json`` object."""
        d: dict[str, Any] = {
            "rms_px": self.rig.rms_px,
            "pairs_found": self.pairs_found,
            "pairs_used": self.pairs_used,
            "rejected": [
                {"pair": list(p), "reason": str(r), "kind": kind_of(r).value}
                for p, r in self.rejected
            ],
        }
        d.update(self.rig.to_dict())
        d["sigma"] = dict(self.rig.sigma)
        res = self.corner_residuals()
        d["per_pair_rms"] = [
            {
                "pair": list(self.names[i]),
                "rms_px": float(v),
                "worst_corner_px": (
                    float(max(np.linalg.norm(r, axis=1).max() for r in res[i]))
                    if i in res
                    else None
                ),
            }
            for i, v in self.per_pair_rms.items()
        ]
        d["coverage"] = self.coverage
        d.update(self.extra)
        return d


# -- detection ------------------------------------------------------------------------
def _read(path: str) -> NDArray[np.uint8]:
    if not Path(path).is_file():
        raise InputError(f"image not found: {path}")
    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputError(f"cannot read image {path} (not an image or corrupt)")
    return img


def _detect_one(
    index: int, left: Any, right: Any, names: tuple[str, str], board: Board, kw: dict
) -> PairDetection:
    if isinstance(left, str):
        left, right = _read(left), _read(right)
    sl, sr = (left.shape[1], left.shape[0]), (right.shape[1], right.shape[0])
    if sl != sr:
        return PairDetection(
            index,
            names,
            None,
            None,
            None,
            Rejection(RejectKind.SIZE_MISMATCH, f"image size differs: left {sl}, right {sr}"),
        )
    dets: list[Detection | None] = []
    for side, img in (("left", left), ("right", right)):
        try:
            dets.append(detect_board(img, board, **kw))
        except BoardNotFoundError as exc:
            msg = str(exc)
            if msg.startswith("no board"):
                why = Rejection(RejectKind.NO_BOARD, f"no board in {side} image")
            else:
                why = Rejection(RejectKind.TOO_FEW_CORNERS, f"{msg} in {side} image")
            return PairDetection(index, names, None, None, sl, why)
    dl, dr = dets
    assert dl is not None and dr is not None
    common = np.intersect1d(dl.ids, dr.ids)
    if common.size < MIN_COMMON_CORNERS:
        return PairDetection(
            index,
            names,
            dl,
            dr,
            sl,
            Rejection(
                RejectKind.TOO_FEW_CORNERS, f"only {common.size} corners seen in both images"
            ),
        )
    return PairDetection(index, names, dl, dr, sl)


def _worker_init() -> None:
    cv2.setNumThreads(1)


def _detect_star(args: tuple) -> PairDetection:
    return _detect_one(*args)


def detect_pairs(
    lefts: Sequence[Any],
    rights: Sequence[Any],
    board: Board,
    *,
    names: Sequence[tuple[str, str]] | None = None,
    progress: bool | Callable[[int, int], None] = False,
    workers: int = 2,
    detect_kw: dict | None = None,
) -> list[PairDetection]:
    """Detect the board in every pair (images or file paths), in ``workers`` processes.

    ARGUMENTS
        lefts, rights: equally long sequences of (H, W[, 3]) uint8 images or paths.
        board: the board. names: (left, right) name of each pair (default indices).
        progress: True for a tqdm bar on stderr, or a callback ``(done, total)``.
        workers: processes (1 = in this process).
        detect_kw: options passed to :func:`~stereodist.calib.detect.detect_board`.

    RETURNED VALUE
        one :class:`PairDetection` per pair, in input order.

    RAISES
        InputError: a file is missing or unreadable, or the counts differ.
    """
    if len(lefts) != len(rights):
        raise InputError(f"{len(lefts)} left images but {len(rights)} right images")
    n = len(lefts)
    if names is None:
        names = [(f"left[{i}]", f"right[{i}]") for i in range(n)]
    lefts = [str(p) if isinstance(p, Path) else p for p in lefts]
    rights = [str(p) if isinstance(p, Path) else p for p in rights]
    jobs = [(i, lefts[i], rights[i], tuple(names[i]), board, detect_kw or {}) for i in range(n)]
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="detecting", unit="pair", leave=False)

    def tick(done: int) -> None:
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(done, n)

    out: list[PairDetection] = []
    try:
        if workers <= 1 or n < 4:
            for j in jobs:
                out.append(_detect_star(j))
                tick(len(out))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("forkserver")
            # the server imports OpenCV and this module once; workers fork from it
            ctx.set_forkserver_preload(["stereodist.calib.solve"])
            with ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_worker_init
            ) as ex:
                for r in ex.map(_detect_star, jobs, chunksize=1):
                    out.append(r)
                    tick(len(out))
    finally:
        if bar is not None:
            bar.close()
    return out


# -- solve ----------------------------------------------------------------------------
@dataclass
class Views:
    """Corners of the pairs in a solve, per view: ``obj`` (N_i, 1, 3) board points (mm),
    ``left``, ``right`` (N_i, 1, 2) detected corners (px), the corners seen in both."""

    obj: list[NDArray[np.float32]]
    left: list[NDArray[np.float32]]
    right: list[NDArray[np.float32]]

    def __len__(self) -> int:
        return len(self.obj)

    def subset(self, idx: Sequence[int]) -> Views:
        """The views at positions ``idx``."""
        return Views(
            [self.obj[i] for i in idx], [self.left[i] for i in idx], [self.right[i] for i in idx]
        )


_Views = Views  # older name, used by scripts and tests


def _views(dets: Sequence[PairDetection], board: Board) -> Views:
    objp = board.object_points()
    v = Views([], [], [])
    for d in dets:
        assert d.left is not None and d.right is not None
        common = np.intersect1d(d.left.ids, d.right.ids)
        il = np.searchsorted(d.left.ids, common)
        ir = np.searchsorted(d.right.ids, common)
        v.obj.append(objp[common].astype(np.float32).reshape(-1, 1, 3))
        v.left.append(d.left.corners[il].astype(np.float32).reshape(-1, 1, 2))
        v.right.append(d.right.corners[ir].astype(np.float32).reshape(-1, 1, 2))
    return v


@dataclass
class MonoSolution:
    """One camera calibrated alone: RMS (px), K (3, 3), D (n,), per-view board poses
    rvecs, tvecs (V, 3) and per-view RMS (V,)."""

    rms: float
    K: NDArray[np.float64]
    D: NDArray[np.float64]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    per_view: NDArray[np.float64]


@dataclass
class StereoSolution:
    """A joint stereo solve.

    model: lens model name (:data:`MODELS`). rms: stereo RMS (px). K1, D1, K2, D2: the
    cameras. R (3, 3), T (3,) mm: ``x_R = R x_L + T``. rvecs, tvecs (V, 3): board pose of
    each view in the left camera. per_view (V, 2): per-view RMS left, right. size:
    image (w, h). views: the corners solved. used: input pair index of each view.
    mono_left/right: the mono solves that started it (None when seeded). cov: the
    joint covariance (None until computed). start: which start won (multi-start).
    choice: the held-out model comparison that led to this model, if one ran.
    board_shape: the bowed board the views' points lie on (None: flat). bow: the
    bow estimate (kept or not).
    """

    model: str
    rms: float
    K1: NDArray[np.float64]
    D1: NDArray[np.float64]
    K2: NDArray[np.float64]
    D2: NDArray[np.float64]
    R: NDArray[np.float64]
    T: NDArray[np.float64]
    rvecs: NDArray[np.float64]
    tvecs: NDArray[np.float64]
    per_view: NDArray[np.float64]
    size: tuple[int, int]
    views: Views
    used: list[int] = field(default_factory=list)
    mono_left: MonoSolution | None = None
    mono_right: MonoSolution | None = None
    cov: StereoCovariance | None = None
    start: str = "mono"
    choice: Any = None  # stereodist.calib.modelsel.ModelChoice, when a choice was made
    board_shape: Any = None  # stereodist.calib.flatness.BoardShape when a bow was kept
    bow: Any = None  # stereodist.calib.flatness.BowFit, when the bow was estimated

    @property
    def pair_rms(self) -> NDArray[np.float64]:
        """(V,) stereo RMS of each view (both cameras, px)."""
        e = self.per_view
        return np.sqrt((e[:, 0] ** 2 + e[:, 1] ** 2) / 2.0)

    def rig(self) -> StereoRig:
        """The rig of this solution (no σ)."""
        return StereoRig(
            left=Camera(K=self.K1, dist=self.D1, image_size=self.size),
            right=Camera(K=self.K2, dist=self.D2, image_size=self.size),
            R=self.R,
            T=self.T,
            rms_px=self.rms,
        )

    def residuals(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per view (left, right) (N, 2) ``projected - detected`` (px)."""
        out = []
        for k in range(len(self.views)):
            obj = self.views.obj[k].reshape(-1, 3).astype(np.float64)
            rv, tv = self.rvecs[k], self.tvecs[k]
            ql = cv2.projectPoints(obj, rv, tv, self.K1, self.D1)[0].reshape(-1, 2)
            R_L = cv2.Rodrigues(rv)[0]
            xr = (obj @ R_L.T + tv) @ np.asarray(self.R).T + self.T
            qr = cv2.projectPoints(xr, np.zeros(3), np.zeros(3), self.K2, self.D2)[0]
            out.append(
                (
                    ql - self.views.left[k].reshape(-1, 2),
                    qr.reshape(-1, 2) - self.views.right[k].reshape(-1, 2),
                )
            )
        return out


# Mono calibrations only start the joint solve and feed the pose rule: above this many
# views the intrinsics come from an evenly spread subset and each view's board pose
# from solvePnP (calibrateCamera's cost grows faster than linearly with views).
MONO_MAX_VIEWS = 40


def _mono(views: Views, side: str, size: tuple[int, int], opt: SolveOptions) -> MonoSolution:
    pts = views.left if side == "left" else views.right
    n = len(views)
    sub = list(range(n))
    if n > MONO_MAX_VIEWS:
        sub = sorted({round(float(v)) for v in np.linspace(0, n - 1, MONO_MAX_VIEWS)})
    rms, K, D, rv, tv, _, _, err = cv2.calibrateCameraExtended(
        [views.obj[i] for i in sub],
        [pts[i] for i in sub],
        size,
        None,
        None,
        flags=opt.mono_flags,
        criteria=CRITERIA,
    )
    rvecs = np.array(rv).reshape(-1, 3)
    tvecs = np.array(tv).reshape(-1, 3)
    per_view = np.asarray(err).ravel()
    if len(sub) < n:
        rvecs, tvecs, per_view = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)
        for i in range(n):
            _, r, t = cv2.solvePnP(views.obj[i], pts[i], K, D)
            rvecs[i], tvecs[i] = r.ravel(), t.ravel()
            q = cv2.projectPoints(views.obj[i], r, t, K, D)[0].reshape(-1, 2)
            per_view[i] = float(np.sqrt(np.mean(np.sum((q - pts[i].reshape(-1, 2)) ** 2, 1))))
    return MonoSolution(
        rms=float(rms),
        K=K,
        D=D.ravel()[: opt.n_dist].copy(),
        rvecs=rvecs,
        tvecs=tvecs,
        per_view=per_view,
    )


def _stereo_call(
    views: Views,
    size: tuple[int, int],
    K1: NDArray,
    D1: NDArray,
    K2: NDArray,
    D2: NDArray,
    R0: NDArray,
    T0: NDArray,
    opt: SolveOptions,
    *,
    start: str,
    criteria: tuple = CRITERIA,
) -> StereoSolution:
    flags = opt.mono_flags | cv2.CALIB_USE_EXTRINSIC_GUESS
    flags |= cv2.CALIB_USE_INTRINSIC_GUESS if opt.strategy == "joint" else cv2.CALIB_FIX_INTRINSIC
    n = opt.n_dist

    def pad(D: NDArray) -> NDArray:
        d = np.zeros(max(n, 5))
        d0 = np.asarray(D, np.float64).ravel()[:n]
        d[: d0.size] = d0
        return d.reshape(1, -1)

    out = cv2.stereoCalibrateExtended(
        views.obj,
        views.left,
        views.right,
        np.array(K1, np.float64),
        pad(D1),
        np.array(K2, np.float64),
        pad(D2),
        size,
        np.array(R0, np.float64),
        np.asarray(T0, np.float64).reshape(3, 1).copy(),
        flags=flags,
        criteria=criteria,
    )
    rms, K1, D1, K2, D2, R, T, _E, _F, rvecs, tvecs, err = out
    return StereoSolution(
        model=opt.model,
        rms=float(rms),
        K1=K1,
        D1=D1.ravel()[:n].copy(),
        K2=K2,
        D2=D2.ravel()[:n].copy(),
        R=R,
        T=T.ravel().copy(),
        rvecs=np.array(rvecs).reshape(-1, 3),
        tvecs=np.array(tvecs).reshape(-1, 3),
        per_view=np.asarray(err).reshape(-1, 2),
        size=size,
        views=views,
        start=start,
    )


def _stereo(
    views: Views, size: tuple[int, int], ml: MonoSolution, mr: MonoSolution, opt: SolveOptions
) -> StereoSolution:
    # initial extrinsics: median of the per-pair relative poses
    rv, T = relative_poses(ml.rvecs, ml.tvecs, mr.rvecs, mr.tvecs)
    R0 = cv2.Rodrigues(np.median(rv, axis=0))[0]
    T0 = np.median(T, axis=0)
    st = _stereo_call(views, size, ml.K, ml.D, mr.K, mr.D, R0, T0, opt, start="mono")
    st.mono_left, st.mono_right = ml, mr
    return st


def _stereo_plain(
    views: Views, size: tuple[int, int], ml: MonoSolution, mr: MonoSolution, opt: SolveOptions
) -> StereoSolution:
    """The joint solve, for many views started from a joint solve of an evenly spread
    subset of :data:`MONO_MAX_VIEWS` (OpenCV's dense LM over all view poses costs
    ~O(views³) per iteration; from a start that close it needs only a few)."""
    n = len(views)
    if n <= MONO_MAX_VIEWS:
        return _stereo(views, size, ml, mr, opt)
    idx = sorted({round(float(v)) for v in np.linspace(0, n - 1, MONO_MAX_VIEWS)})
    sub = _stereo(views.subset(idx), size, ml, mr, opt)
    # from this start the parameters move by less than their σ; stopping at a
    # relative step of 1e-8 (EXPLORE_CRITERIA) is 1e-4 σ from CRITERIA's optimum
    st = _stereo_call(
        views,
        size,
        sub.K1,
        sub.D1,
        sub.K2,
        sub.D2,
        sub.R,
        sub.T,
        opt,
        start="subset",
        criteria=EXPLORE_CRITERIA,
    )
    st.mono_left, st.mono_right = ml, mr
    return st


def _seed_starts(seed: StereoSolution, n_dist: int) -> list[tuple[str, NDArray, NDArray]]:
    """Distortion starts for a richer model from a simpler solution: the seed's
    coefficients padded with zeros, and (rational models, seeded from a non-rational
    one) the same with numerator and denominator both raised by c
    (``(1+(k1+c)r²...)/(1+c r²)``: the same near the centre, another path through the
    nearly degenerate numerator/denominator directions, where wide-lens fits live)."""
    starts = [("seed", seed.D1, seed.D2)]
    if n_dist >= 8 and seed.D1.size < 8:
        for c in (1.0, 3.0):
            d1, d2 = np.zeros(n_dist), np.zeros(n_dist)
            d1[: seed.D1.size], d2[: seed.D2.size] = seed.D1, seed.D2
            d1[0] += c
            d2[0] += c
            d1[5] = d2[5] = c
            starts.append((f"seed, k1 and k4 +{c:g}", d1, d2))
    return starts


def solve_seeded(
    views: Views,
    seed: StereoSolution,
    options: SolveOptions,
    *,
    starts: int | None = None,
    scratch: bool = True,
    polish: bool = True,
) -> StereoSolution:
    """Joint solve of ``options.model`` started from a (simpler) solution, several starts.

    SYNOPSIS
        rich = solve_seeded(plain.views, plain, SolveOptions(model="rational"))

    ARGUMENTS
        views: the corners (usually ``seed.views``). seed: a solution (any model; its
            views need not be these): K, R, T and its distortion (zero-padded) start
            the solve. options: the model to fit. starts: at most this many seeded
            starts (default ``options.starts``). scratch: also try OpenCV's own start
            (mono calibrations of this model from nothing, what ``--model`` did
            before). polish: refine the winner with the full stopping criteria.

    RETURNED VALUE
        The :class:`StereoSolution` of lowest RMS among the starts (the same model on
        the same data, so in-sample RMS is the right judge here); ``start`` names it.

    RAISES
        CalibrationError: no start converged to a finite RMS.
    """
    n = options.n_dist
    size = seed.size
    cands: list[StereoSolution] = []
    for name, d1, d2 in _seed_starts(seed, n)[: starts or options.starts]:
        try:
            cands.append(
                _stereo_call(
                    views,
                    size,
                    seed.K1,
                    d1,
                    seed.K2,
                    d2,
                    seed.R,
                    seed.T,
                    options,
                    start=name,
                    criteria=EXPLORE_CRITERIA,
                )
            )
        except cv2.error:
            continue
    if scratch:
        try:
            ml = _mono(views, "left", size, options)
            mr = _mono(views, "right", size, options)
            cands.append(_stereo(views, size, ml, mr, options))
        except cv2.error:
            pass
    good = [c for c in cands if np.isfinite(c.rms) and np.all(np.isfinite(c.T))]
    if not good:
        raise CalibrationError(f"the {options.model} model did not converge from any start")
    best = min(good, key=lambda c: c.rms)
    if polish and best.start != "mono":
        b = best
        try:
            best = _stereo_call(
                views, size, b.K1, b.D1, b.K2, b.D2, b.R, b.T, options, start=b.start
            )
        except cv2.error:
            best = b
        if not (np.isfinite(best.rms) and best.rms <= b.rms + 1e-9):
            best = b
    best.used = list(seed.used)
    return best


def _pair_rms(st: StereoSolution) -> NDArray[np.float64]:
    return st.pair_rms


def _add_covariance(st: StereoSolution, options: SolveOptions) -> None:
    views = st.views
    st.cov = stereo_covariance(
        [o.reshape(-1, 3) for o in views.obj],
        [p.reshape(-1, 2) for p in views.left],
        [p.reshape(-1, 2) for p in views.right],
        st.K1,
        st.D1,
        st.K2,
        st.D2,
        st.R,
        st.T,
        st.rvecs,
        st.tvecs,
        fixed_dist=options.fixed_dist,
    )


def _replace_model(options: SolveOptions, model: str) -> SolveOptions:
    import dataclasses

    return dataclasses.replace(options, model=model)


def solve_pairs(
    dets: Sequence[PairDetection],
    board: Board,
    *,
    options: SolveOptions = DEFAULT_OPTIONS,
    covariance: bool = True,
) -> tuple[StereoSolution, list[tuple[int, Rejection]], dict[str, float]]:
    """Calibrate from detected pairs, rejecting outliers. Returns (solution, rejected, timing).

    ``rejected`` holds (pair index, :class:`Rejection`) of pairs dropped by the outlier
    rules; ``solution`` the final :class:`StereoSolution` (``used`` = pair indices,
    ``cov`` unless ``covariance=False``, ``choice`` = the :class:`ModelChoice` when
    the model was chosen or checked by held-out error).

    RAISES
        CalibrationError: too few usable pairs, or a forced model (``options.model``
        other than plumb_bob / auto) whose held-out error is worse than plumb-bob's.
    """
    from stereodist.calib.modelsel import choose_model

    timing: dict[str, float] = {}
    usable = [d for d in dets if d.ok]
    rejected: list[tuple[int, Rejection]] = []
    if len(usable) < MIN_PAIRS:
        raise CalibrationError(f"too few usable pairs: {len(usable)} (need at least {MIN_PAIRS})")
    size = usable[0].image_size
    assert size is not None
    plain_opt = _replace_model(options, "plumb_bob")
    # 1. blur
    if options.reject and len(usable) >= 8:
        ew = np.array([max(d.left.edge_width_px, d.right.edge_width_px) for d in usable])
        # edge widths of sharp views vary by a few tenths of a px with the view angle
        bad = robust_outliers(ew, k=options.k_mad, ratio=options.ratio, excess=1.0)
        med = float(np.nanmedian(ew))
        for d, e, b in zip(usable, ew, bad, strict=True):
            if b:
                rejected.append(
                    (
                        d.index,
                        Rejection(
                            RejectKind.BLURRED,
                            f"blurred: edge width {e:.1f} px vs median {med:.1f} px",
                        ),
                    )
                )
        usable = [d for d, b in zip(usable, bad, strict=True) if not b]
    t0 = time.perf_counter()
    views = _views(usable, board)
    ml = _mono(views, "left", size, plain_opt)
    mr = _mono(views, "right", size, plain_opt)
    timing["mono_s"] = time.perf_counter() - t0
    # 2. per-pair relative pose vs the robust median pose
    if options.reject and len(usable) >= 8:
        rv, T = relative_poses(ml.rvecs, ml.tvecs, mr.rvecs, mr.tvecs)
        Rm = cv2.Rodrigues(np.median(rv, axis=0))[0]
        Tm = np.median(T, axis=0)
        ang, dist = pose_deviation(rv, T, Rm, Tm)
        # the translation of a per-pair PnP is uncertain mostly along the view
        # direction, in proportion to the board's distance: normalise by depth.
        depth = np.linalg.norm(ml.tvecs, axis=1)
        rel = dist / depth
        # gross only: a per-pair pose is noisy; the joint residual rule below is finer
        bad_a = robust_outliers(ang, k=2 * options.k_mad, ratio=3 * options.ratio)
        bad_t = robust_outliers(rel, k=2 * options.k_mad, ratio=3 * options.ratio)
        keep = []
        for d, a, t, ba, bt in zip(usable, ang, dist, bad_a, bad_t, strict=True):
            if ba or bt:
                rejected.append(
                    (
                        d.index,
                        Rejection(
                            RejectKind.STEREO_INCONSISTENT,
                            f"stereo-inconsistent: pair's relative pose differs by {a:.2f} deg, "
                            f"{t:.1f} mm from the median (board moved or files mis-paired)",
                        ),
                    )
                )
            else:
                keep.append(d)
        if len(keep) != len(usable):
            usable = keep
            views = _views(usable, board)
            ml = _mono(views, "left", size, plain_opt)
            mr = _mono(views, "right", size, plain_opt)
    if len(usable) < MIN_PAIRS:
        raise CalibrationError(f"too few usable pairs after rejection: {len(usable)}")
    # 3. joint solve (plumb-bob first), model choice by held-out error
    t0 = time.perf_counter()
    st = _stereo_plain(views, size, ml, mr, plain_opt)
    st.used = [d.index for d in usable]
    timing["stereo_plain_s"] = time.perf_counter() - t0
    choice = None
    model = options.model
    if model != "plumb_bob" and len(usable) >= MIN_PAIRS_MODEL_CHOICE:
        t_choice = time.perf_counter()
        cands = options.candidates
        if model != "auto":
            cands = (
                tuple(c for c in cands[: cands.index(model) + 1])
                if model in cands
                else (
                    "plumb_bob",
                    model,
                )
            )
        choice, fits = choose_model(views, st, options, candidates=cands)
        timing["model_choice_s"] = time.perf_counter() - t_choice
        if model == "auto":
            model = choice.winner
        else:
            f = choice.figures(model) if any(c.model == model for c in choice.candidates) else None
            if f is None or f.refused:
                why = f.refused if f is not None else "it could not be fitted"
                raise CalibrationError(
                    f"--model {model} refused: {why} (the plumb_bob model fits these pairs "
                    "better on held-out pairs; use the default model choice)"
                )
        if model != "plumb_bob":
            seed = fits[model]
            st = solve_seeded(views, seed, _replace_model(options, model), starts=1, scratch=False)
            st.used = [d.index for d in usable]
    elif model not in ("plumb_bob", "auto"):
        # too few pairs for a held-out check: seeded, several starts
        st = solve_seeded(views, st, _replace_model(options, model))
        st.used = [d.index for d in usable]
    final_opt = _replace_model(options, model)
    for _ in range(options.max_rounds if options.reject else 0):
        prms = st.pair_rms
        if len(usable) < 8:
            break
        lim = {"k": options.k_mad, "ratio": options.ratio, "excess": options.excess_px}
        bad = robust_outliers(prms, **lim)
        if not np.any(bad):
            break
        thr = robust_threshold(prms, **lim)
        for k, (d, e, b) in enumerate(zip(usable, prms, bad, strict=True)):
            if b:
                el, er = st.per_view[k]
                rejected.append(
                    (
                        d.index,
                        Rejection(
                            RejectKind.DOES_NOT_FIT,
                            f"does not fit: stereo RMS {e:.2f} px (left {el:.2f}, right {er:.2f}) "
                            f"above the robust limit {thr:.2f} px",
                        ),
                    )
                )
        keep_k = [k for k, b in enumerate(bad) if not b]
        usable = [usable[k] for k in keep_k]
        views = _views(usable, board)
        # warm start from the solve with the outliers (the same optimum, without
        # the mono stage again)
        st = solve_seeded(views, st, final_opt, starts=1, scratch=False)
        st.used = [d.index for d in usable]
    timing["stereo_s"] = time.perf_counter() - t0
    st.used = [d.index for d in usable]
    # 4. board flatness: two bow terms, kept when the data support them
    if options.board_bow and len(usable) >= MIN_PAIRS_BOW:
        from stereodist.calib.flatness import bent_views, estimate_bow
        from stereodist.calib.modelsel import _subset_index

        t0 = time.perf_counter()
        idx = _subset_index(len(views), options.select_max_pairs)
        fit = estimate_bow(views.subset(idx), st, final_opt, board_points=board.object_points())
        if fit.supported:
            used_now = list(st.used)
            choice_now = st.choice
            st = solve_seeded(bent_views(views, fit.shape), st, final_opt, starts=1, scratch=False)
            st.used, st.choice = used_now, choice_now
            st.board_shape = fit.shape
        st.bow = fit
        timing["board_bow_s"] = time.perf_counter() - t0
    if st.mono_left is None:
        st.mono_left, st.mono_right = ml, mr
    if st.choice is None:
        st.choice = choice
    if not covariance:
        return st, rejected, timing
    t0 = time.perf_counter()
    _add_covariance(st, final_opt)
    timing["covariance_s"] = time.perf_counter() - t0
    return st, rejected, timing


def _result(
    dets: list[PairDetection],
    board: Board,
    options: SolveOptions,
    t_detect: float,
    *,
    strict_sizes: bool = False,
) -> CalibrationResult:
    sizes: dict[tuple[int, int], list[str]] = {}
    for d in dets:
        if d.image_size is not None:
            sizes.setdefault(d.image_size, []).append(d.names[0])
        elif strict_sizes and d.reason is not None and d.reason.kind is RejectKind.SIZE_MISMATCH:
            raise InputError(f"{d.names[0]} and {d.names[1]}: {d.reason}")
    if len(sizes) > 1:
        common = max(sizes, key=lambda k: len(sizes[k]))
        odd = next(k for k in sizes if k != common)
        raise InputError(
            f"{sizes[odd][0]} is {odd[0]}x{odd[1]} but the other images are {common[0]}x{common[1]}"
        )
    names = [d.names for d in dets]
    found = [d for d in dets if d.ok]
    if not found:
        if all(d.reason is not None and d.reason.kind is RejectKind.NO_BOARD for d in dets):
            raise BoardNotFoundError(f"no board found in any of the {len(dets)} pairs")
        raise CalibrationError(
            f"no usable pair among {len(dets)}: "
            + "; ".join(sorted({str(d.reason or "") for d in dets}))
        )
    st, rej, timing = solve_pairs(dets, board, options=options)
    timing["detect_s"] = t_detect
    rejected: list[tuple[tuple[str, str], Rejection]] = [
        (d.names, d.reason) for d in dets if d.reason is not None
    ]
    rejected += [(names[i], r) for i, r in rej]
    order = {n: k for k, n in enumerate(names)}
    rejected.sort(key=lambda x: order[x[0]])
    cov = st.cov
    assert cov is not None
    meta = {
        "board": board.describe(),
        "pairs_used": len(st.used),
        "per_pair_rms": {
            f"{names[i][0]}|{names[i][1]}": float(e)
            for i, e in zip(st.used, st.pair_rms, strict=True)
        },
        "rms_left_mono": st.mono_left.rms if st.mono_left else None,
        "rms_right_mono": st.mono_right.rms if st.mono_right else None,
        "solve": {
            "model": st.model,
            "requested_model": options.model,
            "fix_k3": options.fix_k3,
            "strategy": options.strategy,
            "start": st.start,
        },
        "residual_sigma_px": cov.residual_sigma_px,
    }
    if st.choice is not None:
        meta["model_choice"] = st.choice.to_dict()
    if st.bow is not None:
        meta["board_bow"] = st.bow.to_dict()
    rig = StereoRig(
        left=Camera(K=st.K1, dist=st.D1, image_size=st.size),
        right=Camera(K=st.K2, dist=st.D2, image_size=st.size),
        R=st.R,
        T=st.T,
        rms_px=st.rms,
        sigma=dict(cov.sigma),
        meta=meta,
        covariance=ParameterCovariance(names=cov.names, matrix=cov.cov),
    )
    res = CalibrationResult(
        rig=rig,
        per_pair_rms=dict(zip(st.used, (float(v) for v in st.pair_rms), strict=True)),
        rejected=rejected,
        pairs_found=len(found),
        pairs_used=len(st.used),
        names=names,
        detections=dets,
        used=list(st.used),
        board=board,
        covariance=cov,
        timing_s=timing,
        solution=st,
    )
    if st.choice is not None:
        res.extra["model_choice"] = st.choice.to_dict()
    if st.bow is not None:
        res.extra["board_bow"] = st.bow.to_dict()
    if options.inflate_sigma and res.pairs_used >= 8:
        from stereodist.calib.crossval import apply_inflation, sigma_inflation

        t0 = time.perf_counter()
        apply_inflation(res, sigma_inflation(res, options=options))
        timing["sigma_inflation_s"] = time.perf_counter() - t0
    else:
        res.rig = rig.replace(meta={**rig.meta, "sigma_basis": "pixel_noise"})
    return res


def calibrate_images(
    pairs: Sequence[tuple[NDArray, NDArray]],
    board: Board,
    *,
    names: Sequence[tuple[str, str]] | None = None,
    progress: bool | Callable[[int, int], None] = False,
    workers: int = 2,
    options: SolveOptions = DEFAULT_OPTIONS,
    detect_kw: dict | None = None,
) -> CalibrationResult:
    """Calibrate a stereo rig from (left, right) image pairs of ``board``.

    ARGUMENTS
        pairs: (left, right) (H, W[, 3]) uint8 images.
        board: :class:`~stereodist.boards.Chessboard` or ``CharucoBoard``.
        names: (left, right) names used in ``rejected`` (default ``left[i]``...).
        progress: tqdm bar (True) or callback ``(done, total)``.
        workers: detection processes. options: :class:`SolveOptions`.
        detect_kw: options for :func:`~stereodist.calib.detect.detect_board`.

    RAISES
        BoardNotFoundError (no board in any pair), CalibrationError (too few usable
        pairs), InputError (images of different sizes).
    """
    t0 = time.perf_counter()
    dets = detect_pairs(
        [p[0] for p in pairs],
        [p[1] for p in pairs],
        board,
        names=names,
        progress=progress,
        workers=workers,
        detect_kw=detect_kw,
    )
    return _result(dets, board, options, time.perf_counter() - t0)


def calibrate_files(
    left_paths: Sequence[str | Path],
    right_paths: Sequence[str | Path],
    board: Board,
    *,
    progress: bool | Callable[[int, int], None] = False,
    workers: int = 2,
    options: SolveOptions = DEFAULT_OPTIONS,
    detect_kw: dict | None = None,
    strict_sizes: bool = True,
) -> CalibrationResult:
    """:func:`calibrate_images` on image files; pairs are (left_paths[i], right_paths[i]).

    strict_sizes: an image whose size differs from the rest (or from its partner) is
    an error naming the file (False: such a pair is skipped with its reason).

    RAISES
        InputError: counts differ, a file is missing/unreadable, or sizes differ.
    """
    if len(left_paths) != len(right_paths):
        raise InputError(f"{len(left_paths)} left images but {len(right_paths)} right images")
    if not left_paths:
        raise InputError("no images given")
    for p in [*left_paths, *right_paths]:
        if not Path(p).is_file():
            raise InputError(f"image not found: {p}")
    names = [(str(a), str(b)) for a, b in zip(left_paths, right_paths, strict=True)]
    t0 = time.perf_counter()
    dets = detect_pairs(
        [str(p) for p in left_paths],
        [str(p) for p in right_paths],
        board,
        names=names,
        progress=progress,
        workers=workers,
        detect_kw=detect_kw,
    )
    return _result(dets, board, options, time.perf_counter() - t0, strict_sizes=strict_sizes)


def board_from_args(
    *,
    kind: str,
    inner: str | None = None,
    squares: str | None = None,
    square_mm: float,
    marker_mm: float | None = None,
    dictionary: str = "4x4_50",
) -> Board:
    """Build the board from CLI-style arguments (``9x6`` strings)."""
    from stereodist.boards import parse_grid

    if kind == "chessboard":
        if inner is None:
            if squares is None:
                raise InputError("a chessboard needs --inner COLSxROWS (inner corners)")
            c, r = parse_grid(squares)
            return Chessboard((c - 1, r - 1), square_mm)
        return Chessboard(parse_grid(inner), square_mm)
    if kind == "charuco":
        if squares is None:
            raise InputError("a ChArUco board needs --squares COLSxROWS")
        if marker_mm is None:
            raise InputError("a ChArUco board needs --marker-mm")
        return CharucoBoard(parse_grid(squares), square_mm, marker_mm, dictionary)
    raise InputError(f"unknown board kind {kind!r} (chessboard or charuco)")
