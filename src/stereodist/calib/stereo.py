"""The bottom layer of the stereo calibration: types, the joint solve, seeded solves, σ.

Everything above it (the pipeline :mod:`stereodist.calib.solve`, the lens-model choice
:mod:`~stereodist.calib.modelsel`, the board bow :mod:`~stereodist.calib.flatness`, the
split halves of :mod:`~stereodist.calib.crossval`) calls these functions; this module
imports none of them.

- :class:`SolveOptions` (model, strategy, outlier and σ options), :data:`MODELS`;
- :class:`Views` (the corners of a solve) from detected pairs (:func:`views_of`);
- :func:`mono_solve` (one camera alone), :func:`stereo_solve` (one joint
  ``stereoCalibrateExtended`` from a start), :func:`stereo_from_mono` and
  :func:`stereo_plain` (started from the mono solves), :func:`solve_seeded` (a richer
  model from a simpler solution, several starts);
- :func:`add_covariance` (the joint problem's covariance,
  :mod:`stereodist.calib.uncertainty`).

SYNOPSIS
    views = views_of(pair_detections, board)
    ml, mr = mono_solve(views, "left", size, opt), mono_solve(views, "right", size, opt)
    st = stereo_plain(views, size, ml, mr, opt)
    rich = solve_seeded(views, st, with_model(opt, "rational"))
    add_covariance(rich, opt); rich.cov.sigma["baseline_mm"]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.boards import Board
from stereodist.calib.detect import PairDetection
from stereodist.calib.outliers import relative_poses
from stereodist.calib.uncertainty import StereoCovariance, stereo_covariance
from stereodist.errors import CalibrationError, InputError
from stereodist.rig import Camera, StereoRig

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
        1 when the halves agree with the σ, as on the simulator); with fewer, by a
        conservative factor, marked as not measured
        (:func:`stereodist.calib.crossval.assumed_inflation`).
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


def views_of(dets: Sequence[PairDetection], board: Board) -> Views:
    """The :class:`Views` of detected pairs: per pair the corners seen in both images.

    ARGUMENTS
        dets: pairs with both detections (``PairDetection.ok``). board: their board.

    RETURNED VALUE
        :class:`Views` with one view per pair, in order; ``obj`` float32 (N_i, 1, 3)
        (mm), ``left``/``right`` float32 (N_i, 1, 2) (px).
    """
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


def spread_subset(n: int, m: int) -> list[int]:
    """At most ``m`` of the indices ``0 .. n-1``, evenly spread (all of them if n <= m).

    >>> spread_subset(5, 3), spread_subset(2, 3)
    ([0, 2, 4], [0, 1])
    """
    if n <= m:
        return list(range(n))
    return sorted({round(float(v)) for v in np.linspace(0, n - 1, m)})


def mono_solve(views: Views, side: str, size: tuple[int, int], opt: SolveOptions) -> MonoSolution:
    """One camera calibrated alone (``calibrateCameraExtended``, ``opt``'s lens model).

    ARGUMENTS
        views: the corners. side: "left" or "right". size: image (w, h).
        opt: :class:`SolveOptions` (``mono_flags``, ``n_dist``).

    RETURNED VALUE
        :class:`MonoSolution`. Above :data:`MONO_MAX_VIEWS` views the intrinsics come
        from :func:`spread_subset` of them and every view's pose from ``solvePnP``.
    """
    pts = views.left if side == "left" else views.right
    n = len(views)
    sub = spread_subset(n, MONO_MAX_VIEWS)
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


def stereo_solve(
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
    """One joint ``stereoCalibrateExtended`` of ``opt.model`` from a start.

    ARGUMENTS
        views: the corners. size: image (w, h). K1, D1, K2, D2: (3, 3) and (n,)
            starting intrinsics (D padded with zeros or cut to ``opt.n_dist``).
        R0 (3, 3), T0 (3,) mm: starting extrinsics. opt: model and strategy
            ("joint" refines the intrinsics, "mono_then_stereo" holds them).
        start: the name the solution records. criteria: OpenCV's stopping criteria.

    RETURNED VALUE
        :class:`StereoSolution` (no covariance). May raise ``cv2.error``.
    """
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


def stereo_from_mono(
    views: Views, size: tuple[int, int], ml: MonoSolution, mr: MonoSolution, opt: SolveOptions
) -> StereoSolution:
    """:func:`stereo_solve` started from two mono solves and the median of the
    per-view relative poses; the solution keeps ``mono_left``/``mono_right``."""
    rv, T = relative_poses(ml.rvecs, ml.tvecs, mr.rvecs, mr.tvecs)
    R0 = cv2.Rodrigues(np.median(rv, axis=0))[0]
    T0 = np.median(T, axis=0)
    st = stereo_solve(views, size, ml.K, ml.D, mr.K, mr.D, R0, T0, opt, start="mono")
    st.mono_left, st.mono_right = ml, mr
    return st


def stereo_plain(
    views: Views, size: tuple[int, int], ml: MonoSolution, mr: MonoSolution, opt: SolveOptions
) -> StereoSolution:
    """The joint solve, for many views started from a joint solve of an evenly spread
    subset of :data:`MONO_MAX_VIEWS` (OpenCV's dense LM over all view poses costs
    ~O(views³) per iteration; from a start that close it needs only a few)."""
    n = len(views)
    if n <= MONO_MAX_VIEWS:
        return stereo_from_mono(views, size, ml, mr, opt)
    idx = spread_subset(n, MONO_MAX_VIEWS)
    sub = stereo_from_mono(views.subset(idx), size, ml, mr, opt)
    # from this start the parameters move by less than their σ; stopping at a
    # relative step of 1e-8 (EXPLORE_CRITERIA) is 1e-4 σ from CRITERIA's optimum
    st = stereo_solve(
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


def seed_starts(seed: StereoSolution, n_dist: int) -> list[tuple[str, NDArray, NDArray]]:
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
    for name, d1, d2 in seed_starts(seed, n)[: starts or options.starts]:
        try:
            cands.append(
                stereo_solve(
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
            ml = mono_solve(views, "left", size, options)
            mr = mono_solve(views, "right", size, options)
            cands.append(stereo_from_mono(views, size, ml, mr, options))
        except cv2.error:
            pass
    good = [c for c in cands if np.isfinite(c.rms) and np.all(np.isfinite(c.T))]
    if not good:
        raise CalibrationError(f"the {options.model} model did not converge from any start")
    best = min(good, key=lambda c: c.rms)
    if polish and best.start != "mono":
        b = best
        try:
            best = stereo_solve(
                views, size, b.K1, b.D1, b.K2, b.D2, b.R, b.T, options, start=b.start
            )
        except cv2.error:
            best = b
        if not (np.isfinite(best.rms) and best.rms <= b.rms + 1e-9):
            best = b
    best.used = list(seed.used)
    return best


def add_covariance(st: StereoSolution, options: SolveOptions) -> StereoCovariance:
    """Set ``st.cov``: the joint problem's covariance at the solution
    (:func:`stereodist.calib.uncertainty.stereo_covariance`; coefficients held fixed by
    ``options`` are not parameters). In place; returns it."""
    views = st.views
    cov = st.cov = stereo_covariance(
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
    return cov


def with_model(options: SolveOptions, model: str) -> SolveOptions:
    """``options`` with another lens model (one of :data:`MODELS`, or "auto")."""
    return dataclasses.replace(options, model=model)
