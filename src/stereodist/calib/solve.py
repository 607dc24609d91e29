"""Stereo calibration: detection of many pairs, the solve, outlier rejection, σ.

The orchestration over the bottom layer :mod:`stereodist.calib.stereo` (types, the
joint solve, seeded solves, covariance). Pipeline (:func:`calibrate_images` /
:func:`calibrate_files`):

1. detect the board in both images of every pair
   (:func:`stereodist.calib.detect.detect_pairs`: two worker processes, progress via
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
   (:mod:`stereodist.calib.uncertainty`), then (``calibrate_*``) its inflation by what
   random split halves show (:mod:`stereodist.calib.crossval`; with fewer than 8
   pairs a conservative factor, said to be one).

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
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.boards import Board
from stereodist.calib.crossval import (
    MIN_PAIRS_INFLATION,
    apply_inflation,
    assumed_inflation,
    sigma_inflation,
)
from stereodist.calib.detect import PairDetection, detect_pairs
from stereodist.calib.flatness import bent_views, estimate_bow
from stereodist.calib.modelsel import choose_model
from stereodist.calib.outliers import (
    pose_deviation,
    relative_poses,
    robust_outliers,
    robust_threshold,
)
from stereodist.calib.rejection import Rejection, RejectKind
from stereodist.calib.result import CalibrationResult
from stereodist.calib.stereo import (
    CRITERIA,
    DEFAULT_OPTIONS,
    EXPLORE_CRITERIA,
    MODELS,
    SolveOptions,
    StereoSolution,
    Views,
    add_covariance,
    mono_solve,
    solve_seeded,
    spread_subset,
    stereo_plain,
    views_of,
    with_model,
)
from stereodist.errors import BoardNotFoundError, CalibrationError, InputError
from stereodist.rig import Camera, ParameterCovariance, StereoRig

# Names of the layers below, re-exported: what callers of this module used before the
# split (``from stereodist.calib.solve import SolveOptions, detect_pairs, ...``).
__all__ = [
    "CRITERIA",
    "DEFAULT_OPTIONS",
    "EXPLORE_CRITERIA",
    "MIN_PAIRS",
    "MODELS",
    "CalibrationResult",
    "PairDetection",
    "SolveOptions",
    "StereoSolution",
    "Views",
    "calibrate_detections",
    "calibrate_files",
    "calibrate_images",
    "detect_pairs",
    "solve_pairs",
    "solve_seeded",
]

MIN_PAIRS = 3
# Fewest usable pairs for estimating the board's bow.
MIN_PAIRS_BOW = 8
# Fewest usable pairs for the held-out model choice: with fewer, a fold trains on too
# few views for the rich models' 16-24 lens coefficients, and "auto" is plumb-bob.
MIN_PAIRS_MODEL_CHOICE = 10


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
    timing: dict[str, float] = {}
    usable = [d for d in dets if d.ok]
    rejected: list[tuple[int, Rejection]] = []
    if len(usable) < MIN_PAIRS:
        raise CalibrationError(f"too few usable pairs: {len(usable)} (need at least {MIN_PAIRS})")
    size = usable[0].image_size
    assert size is not None
    plain_opt = with_model(options, "plumb_bob")
    # 1. blur
    if options.reject and len(usable) >= 8:
        ew = np.array([_edge_width(d) for d in usable])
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
    views = views_of(usable, board)
    ml = mono_solve(views, "left", size, plain_opt)
    mr = mono_solve(views, "right", size, plain_opt)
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
            views = views_of(usable, board)
            ml = mono_solve(views, "left", size, plain_opt)
            mr = mono_solve(views, "right", size, plain_opt)
    if len(usable) < MIN_PAIRS:
        raise CalibrationError(f"too few usable pairs after rejection: {len(usable)}")
    # 3. joint solve (plumb-bob first), model choice by held-out error
    t0 = time.perf_counter()
    st = stereo_plain(views, size, ml, mr, plain_opt)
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
            st = solve_seeded(views, seed, with_model(options, model), starts=1, scratch=False)
            st.used = [d.index for d in usable]
    elif model not in ("plumb_bob", "auto"):
        # too few pairs for a held-out check: seeded, several starts
        st = solve_seeded(views, st, with_model(options, model))
        st.used = [d.index for d in usable]
    final_opt = with_model(options, model)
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
        views = views_of(usable, board)
        # warm start from the solve with the outliers (the same optimum, without
        # the mono stage again)
        st = solve_seeded(views, st, final_opt, starts=1, scratch=False)
        st.used = [d.index for d in usable]
    timing["stereo_s"] = time.perf_counter() - t0
    st.used = [d.index for d in usable]
    # 4. board flatness: two bow terms, kept when the data support them
    if options.board_bow and len(usable) >= MIN_PAIRS_BOW:
        t0 = time.perf_counter()
        idx = spread_subset(len(views), options.select_max_pairs)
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
    add_covariance(st, final_opt)
    timing["covariance_s"] = time.perf_counter() - t0
    return st, rejected, timing


def _edge_width(d: PairDetection) -> float:
    """The blurrier view's edge width (px) of a usable pair (``ok``: both detected)."""
    assert d.left is not None and d.right is not None
    return max(d.left.edge_width_px, d.right.edge_width_px)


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
    if options.inflate_sigma:
        t0 = time.perf_counter()
        if res.pairs_used < MIN_PAIRS_INFLATION:
            inflation = assumed_inflation(
                res.pairs_used, f"only {res.pairs_used} pairs ({MIN_PAIRS_INFLATION} needed)"
            )
        else:
            try:
                inflation = sigma_inflation(res, options=options)
            except CalibrationError as exc:
                inflation = assumed_inflation(res.pairs_used, str(exc))
        apply_inflation(res, inflation)
        timing["sigma_inflation_s"] = time.perf_counter() - t0
    else:
        res.rig = rig.replace(meta={**rig.meta, "sigma_basis": "pixel_noise"})
    return res


def calibrate_detections(
    dets: Sequence[PairDetection],
    board: Board,
    *,
    options: SolveOptions = DEFAULT_OPTIONS,
) -> CalibrationResult:
    """:func:`calibrate_images` on pairs already detected (:func:`detect_pairs`): the
    same solve, rules, σ inflation and result (``timing_s["detect_s"]`` is 0).

    RAISES
        as :func:`calibrate_images`.
    """
    return _result(list(dets), board, options, 0.0)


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
