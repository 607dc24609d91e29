"""Lens-model choice by held-out error (k-fold over pairs), not by in-sample RMS.

A richer lens model always lowers the in-sample RMS; whether it describes the lens
better shows only on pairs it was not fitted to. For each candidate model (simplest
first) the pairs are split into ``k`` interleaved folds; the model is fitted on
``k - 1`` folds (warm-started from its fit on all pairs) and judged on the held-out
fold by three figures, the same held-out corners for every model:

- **reprojection** (the choice): the held-out board's pose is fitted to both images
  with the calibration fixed (6 parameters per pair), RMS of the corner residuals
  ``sqrt(mean |r|²)`` over both cameras, px;
- **scale**: the held-out corners are triangulated and the true board is fitted to
  them by a similarity (Umeyama); ``s - 1`` is the relative scale error (RMS over
  pairs) — a wrong lens model or baseline shows up here as millimetres;
- **adjacent-corner RMS**: triangulated distance of grid neighbours minus the square
  size, mm.

Candidates are tried simplest first (``forward=True`` stops at the first model that
does not beat the best simpler one by a standard error; by default all are fitted
and reported). The winner is the simplest model whose held-out reprojection RMS is within one
standard error (over held-out pairs) of the best ("one-standard-error rule": a more
complex model must earn its parameters). A candidate whose held-out error is worse
than a simpler model's by more than two standard errors is *refused* (with the
figures as the reason): that is what a wrong minimum or over-fitting looks like.

SYNOPSIS
    choice = choose_model(views, plain_solution, SolveOptions(model="auto"))
    choice.winner, choice.reason, [c.to_dict() for c in choice.candidates]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from stereodist.calib.stereo import (
    EXPLORE_CRITERIA,
    SolveOptions,
    StereoSolution,
    Views,
    solve_seeded,
    spread_subset,
    stereo_solve,
)
from stereodist.errors import CalibrationError, InputError


@dataclass(frozen=True)
class HeldOutFigures:
    """One candidate model's figures.

    model, n_dist: the model and its coefficient count per camera. start: which start
    won its fit on all pairs. in_sample_rms_px: stereo RMS of that fit.
    reproj_rms_px, reproj_se_px: held-out reprojection RMS and its standard error
    (std of the per-pair values / sqrt(pairs)). scale_rms: RMS of ``s - 1`` over
    held-out pairs (relative). adjacent_rms_mm: held-out adjacent-corner RMS.
    pairs, folds: held-out pairs and folds. refused: why it was refused, or None.
    """

    model: str
    n_dist: int
    start: str
    in_sample_rms_px: float
    reproj_rms_px: float
    reproj_se_px: float
    scale_rms: float
    adjacent_rms_mm: float
    pairs: int
    folds: int
    refused: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ModelChoice:
    """The outcome: ``winner`` (model name), ``reason`` (one sentence), ``candidates``."""

    winner: str
    reason: str
    candidates: tuple[HeldOutFigures, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "winner": self.winner,
            "reason": self.reason,
            "candidates": [c.to_dict() for c in self.candidates],
        }

    def figures(self, model: str) -> HeldOutFigures:
        return next(c for c in self.candidates if c.model == model)


# -- held-out evaluation of one view -------------------------------------------------------
def umeyama(src: NDArray, dst: NDArray, *, with_scale: bool = True):
    """Similarity ``dst ≈ s R src + t`` by least squares (Umeyama 1991).

    ARGUMENTS
        src, dst: (N, 3) corresponding points, N >= 3, not collinear.
        with_scale: False fixes s = 1 (rigid fit).

    RETURNED VALUE
        (s, R (3, 3), t (3,)).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    d = np.sign(np.linalg.det(U) * np.linalg.det(Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / (a**2).sum(axis=1).mean()) if with_scale else 1.0
    return s, R, md - s * R @ ms


def _adjacent(obj: NDArray) -> tuple[NDArray, NDArray, float]:
    d = np.linalg.norm(obj[:, None] - obj[None], axis=2)
    step = float(np.min(d[d > 1e-9]))
    i, j = np.nonzero(np.triu(np.abs(d - step) < 1e-6 * step, 1))
    return i, j, step


def _pose_residuals(p: NDArray, obj: NDArray, ql: NDArray, qr: NDArray, sol) -> NDArray:
    rv, tv = p[:3], p[3:]
    a = cv2.projectPoints(obj, rv, tv, sol.K1, sol.D1)[0].reshape(-1, 2) - ql
    Rb = cv2.Rodrigues(rv)[0]
    xr = (obj @ Rb.T + tv) @ np.asarray(sol.R).T + sol.T
    b = cv2.projectPoints(xr, np.zeros(3), np.zeros(3), sol.K2, sol.D2)[0].reshape(-1, 2) - qr
    return np.concatenate([a.ravel(), b.ravel()])


def evaluate_view(
    sol: StereoSolution, obj: NDArray, ql: NDArray, qr: NDArray, rect: Any
) -> tuple[float, float, NDArray[np.float64]]:
    """Held-out figures of one pair under a calibration.

    ARGUMENTS
        sol: the calibration (trained without this pair). obj: (N, 3) board points
        (mm). ql, qr: (N, 2) detected corners. rect: ``rectification_of(sol.rig())``.

    RETURNED VALUE
        (reprojection RMS px, scale error s - 1, (M,) adjacent-corner errors mm).
    """
    from scipy.optimize import least_squares

    from stereodist.geometry.triangulation import triangulate

    X = triangulate(sol.rig(), ql, qr, rectification=rect).points_L
    ok = np.isfinite(X).all(axis=1)
    if ok.sum() < 4:
        return float("nan"), float("nan"), np.zeros(0)
    s, _, _ = umeyama(obj[ok], X[ok])
    i, j, step = _adjacent(obj)
    dadj = np.linalg.norm(X[i] - X[j], axis=1) - step
    _, R1, t1 = umeyama(obj[ok], X[ok], with_scale=False)
    p0 = np.concatenate([cv2.Rodrigues(R1)[0].ravel(), t1])
    fit = least_squares(_pose_residuals, p0, args=(obj, ql, qr, sol), method="lm", x_scale="jac")
    r = fit.fun.reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1)))), s - 1.0, dadj[np.isfinite(dadj)]


def held_out(
    views: Views, full: StereoSolution, options: SolveOptions, *, folds: int
) -> HeldOutFigures:
    """k-fold held-out figures of ``options.model``, each fold warm-started from ``full``
    (the model's fit on all ``views``)."""
    from stereodist.geometry.triangulation import rectification_of

    n = len(views)
    k = max(2, min(folds, n // 3))
    reproj, scale, adj = [], [], []
    for f in range(k):
        test = list(range(f, n, k))
        train = [i for i in range(n) if i % k != f]
        try:
            st = stereo_solve(
                views.subset(train),
                full.size,
                full.K1,
                full.D1,
                full.K2,
                full.D2,
                full.R,
                full.T,
                options,
                start="fold",
                criteria=EXPLORE_CRITERIA,
            )
            finite = all(np.all(np.isfinite(a)) for a in (st.K1, st.D1, st.K2, st.D2, st.T))
            rect = rectification_of(st.rig()) if finite and np.isfinite(st.rms) else None
        except (cv2.error, InputError):
            rect = None
        if rect is None:
            reproj += [float("nan")] * len(test)
            continue
        for i in test:
            obj = views.obj[i].reshape(-1, 3).astype(np.float64)
            ql = views.left[i].reshape(-1, 2).astype(np.float64)
            qr = views.right[i].reshape(-1, 2).astype(np.float64)
            e, view_scale, da = evaluate_view(st, obj, ql, qr, rect)
            reproj.append(e)
            scale.append(view_scale)
            adj.append(da)
    rp = np.asarray(reproj, np.float64)
    if not np.all(np.isfinite(rp)):
        rp_ok = rp[np.isfinite(rp)]
        bad = int(rp.size - rp_ok.size)
        rms = float("inf")
        se = float("inf")
        refused = f"{bad} held-out pairs could not be evaluated (the fit diverged)"
    else:
        rms = float(np.sqrt(np.mean(rp**2)))
        # standard error of the RMS over pairs: delta method on the mean of squares
        se = float(np.std(rp**2, ddof=1) / np.sqrt(rp.size) / (2 * rms)) if rp.size > 1 else 0.0
        refused = None
    sc = np.asarray(scale, np.float64)
    ad = np.concatenate(adj) if adj else np.zeros(0)
    return HeldOutFigures(
        model=options.model,
        n_dist=options.n_dist,
        start=full.start,
        in_sample_rms_px=full.rms,
        reproj_rms_px=rms,
        reproj_se_px=se,
        scale_rms=float(np.sqrt(np.nanmean(sc**2))) if sc.size else float("nan"),
        adjacent_rms_mm=float(np.sqrt(np.mean(ad**2))) if ad.size else float("nan"),
        pairs=int(rp.size),
        folds=k,
        refused=refused,
    )


def choose_model(
    views: Views,
    plain: StereoSolution,
    options: SolveOptions,
    *,
    candidates: Sequence[str] | None = None,
    forward: bool = False,
) -> tuple[ModelChoice, dict[str, StereoSolution]]:
    """Fit every candidate (each seeded from the previous, several starts) and choose.

    ARGUMENTS
        views: the corners of the usable pairs. plain: the plumb-bob solution on them.
        options: solve options (model ignored; ``starts``, ``folds``,
            ``select_max_pairs`` used). candidates: models, simplest first (default
            ``options.candidates``; the first must be "plumb_bob").
        forward: stop adding richer models once one fails to beat the best simpler
            one by a standard error (forward selection, cheaper; the rest are not
            fitted nor listed). Default False: every candidate is fitted and reported.

    RETURNED VALUE
        (:class:`ModelChoice`, {model: its fit on the selection subset}).

    RAISES
        CalibrationError: no candidate could be evaluated.
    """
    cands = list(candidates or options.candidates)
    idx = spread_subset(len(views), options.select_max_pairs)
    sub = views.subset(idx)
    fits: dict[str, StereoSolution] = {}
    figs: list[HeldOutFigures] = []
    prev = plain
    for m in cands:
        opt = dataclasses.replace(options, model=m)
        if m == plain.model and len(idx) == len(views):
            fit = plain
        else:
            # the first rich model is also tried from OpenCV's own start; richer ones
            # start from the previous model's basin
            first_rich = m != plain.model and prev is plain
            try:
                fit = solve_seeded(
                    sub,
                    prev,
                    opt,
                    starts=None if first_rich else 1,
                    scratch=first_rich,
                    polish=False,
                )
            except CalibrationError:
                continue
        fits[m] = fit
        fig = held_out(sub, fit, opt, folds=options.folds)
        figs.append(fig)
        if forward and len(figs) > 1:
            best_before = min(
                (f for f in figs[:-1] if f.refused is None),
                key=lambda f: f.reproj_rms_px,
                default=None,
            )
            if best_before is not None and not (
                fig.refused is None
                and fig.reproj_rms_px < best_before.reproj_rms_px - best_before.reproj_se_px
            ):
                break  # no gain from this one: richer ones are not tried
        prev = fit
    if not figs:
        raise CalibrationError("no lens model could be fitted")
    # refuse a model whose held-out error is worse than a simpler model's beyond the
    # noise of the comparison (two standard errors): a wrong minimum or over-fitting
    out: list[HeldOutFigures] = []
    best_simpler, best_se, best_name = float("inf"), 0.0, ""
    for f in figs:
        margin = 2.0 * max(best_se, f.reproj_se_px)
        if f.refused is None and f.reproj_rms_px > best_simpler + margin:
            f = dataclasses.replace(
                f,
                refused=(
                    f"held-out reprojection {f.reproj_rms_px:.3f} px is worse than "
                    f"{best_name}'s {best_simpler:.3f} px by more than 2 standard errors"
                ),
            )
        if f.refused is None and f.reproj_rms_px < best_simpler:
            best_simpler, best_se, best_name = f.reproj_rms_px, f.reproj_se_px, f.model
        out.append(f)
    ok = [f for f in out if f.refused is None]
    if not ok:
        raise CalibrationError(
            "no lens model gives a finite held-out error: "
            + "; ".join(f"{f.model}: {f.refused}" for f in out)
        )
    best = min(ok, key=lambda f: f.reproj_rms_px)
    limit = best.reproj_rms_px + best.reproj_se_px
    winner = next(f for f in ok if f.reproj_rms_px <= limit)
    if winner.model == best.model:
        simpler = [f for f in ok if cands.index(f.model) < cands.index(winner.model)]
        if simpler:
            s = simpler[-1]
            reason = (
                f"{winner.model}: held-out reprojection {winner.reproj_rms_px:.3f} ± "
                f"{winner.reproj_se_px:.3f} px, better than {s.model}'s "
                f"{s.reproj_rms_px:.3f} px by more than one standard error"
            )
        else:
            reason = (
                f"{winner.model}: lowest held-out reprojection {winner.reproj_rms_px:.3f} px "
                "and the simplest model"
            )
    else:
        reason = (
            f"{winner.model}: held-out reprojection {winner.reproj_rms_px:.3f} px is within "
            f"one standard error ({best.reproj_se_px:.3f} px) of the best ({best.model}, "
            f"{best.reproj_rms_px:.3f} px) with fewer parameters"
        )
    return ModelChoice(winner.model, reason, tuple(out)), fits
