"""A given cup's radius as its confident pairs measured it (print3): the rim's edges
decided by it where the given radius' looser prior leaves them undecided.

``cup-rim:R`` enters the fits as R ± :data:`.model.SPEC_SIGMA_MM` (0.5 mm). The
confident pairs that learn the cup's wall (:meth:`.target.CupRimTarget._learn`)
measure its radius too (:class:`.model.CupLearner`: ±0.05-0.1 mm); a free ``cup-rim``
holds that radius as its prior (:data:`.params.LEARNT_PRIOR_FLOOR_MM`), a given one
drops it. Given that radius in every fit (R and it combined) both printed rows gain but
another row's track takes a different path near the lips and loses as many pairs
(docs/rim-matrix.md, "print2"). Here it is used only where the given prior has
already failed, to decide which edges are the rim:

- a troubled track (:meth:`.track.Tracking._troubled`: its near half on a print's top
  below the rim, the fit's radius slid to 39.7 mm): the same edges fitted with the
  learnt radius' prior; the edges that fit keeps (the residual rule of the robust
  fit) fitted again with R's prior, kept when the track is not troubled on them and
  their radius is the learnt one (:meth:`LearntRadius._learnt_edges`); else the far
  half re-seats the track as before;
- a lost track's lip found again by the whole-image search near where the track left
  it (``continued``: partly seen, a partial arc whose radius R's prior leaves loose):
  its edges fitted with the learnt radius' prior, kept when seen on MIN_VISIBLE of the
  rim, one circle, its halves within HALVES_MAX and its radius the learnt one
  (:meth:`LearntRadius._learnt_continued`); its reading then carries that prior, as a
  free ``cup-rim``'s does.

The learnt radius is used only when it agrees with R within R's σ (the user's ruler
and the pairs tell one cup), and only for a given radius (a learnt or taught cup's
prior is already its own). A white cup's tracked pairs never run it (not troubled,
not lost).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist.geometry.rim import RimFit, StackedViews, data_radius, fit_circle_robust
from stereodist.geometry.rim_kernels import residuals_jac_k
from stereodist.targets.cup_rim.edges import rim_info
from stereodist.targets.cup_rim.model import CupLearner, CupModel
from stereodist.targets.cup_rim.params import (
    FAR_HALF_RADIUS_MM,
    HALF_MIN_POINTS,
    HALVES_MAX,
    LEARNT_PRIOR_FLOOR_MM,
    MAX_RESIDUAL_PX,
    MIN_VISIBLE,
    MODEL_ID_SHARE,
)
from stereodist.targets.cup_rim.verdict import not_one_circle

__all__ = ["LEARNT_OUTLIER_K", "LearntRadius", "learnt_prior", "rim_edges"]

#: the edges of the rim under the learnt radius' fit: within max(this x its edge σ,
#: LEARNT_OUTLIER_MIN_PX) of it (the robust fit's outlier bound, rim_kernels)
LEARNT_OUTLIER_K = 3.5
LEARNT_OUTLIER_MIN_PX = 0.3


def learnt_prior(model: CupModel | None, learner: CupLearner) -> tuple[float, float] | None:
    """``(radius, σ)`` mm of a given cup (``cup-rim:R``) as its confident pairs
    measured it, σ no tighter than LEARNT_PRIOR_FLOOR_MM: once its wall is learnt, and
    when that radius is within R's σ of R; else None.

    >>> lr = CupLearner(pairs=3)
    >>> for r in (39.96, 39.98, 39.97):
    ...     lr.add(r, 0.03, 3.5)
    >>> m = CupModel.from_radius(40.0)
    >>> learnt_prior(m, lr) is None          # its wall not learnt yet
    True
    >>> m = CupModel(40.0, 0.5, wall_mm=3.5)
    >>> learnt_prior(m, lr)
    (39.97, 0.1)
    >>> learnt_prior(CupModel(39.4, 0.5, wall_mm=3.5), lr) is None   # not R's cup
    True
    """
    m = model
    if m is None or m.source != "spec" or m.wall_mm is None:
        return None
    got = learner.model()
    if got is None:
        return None
    r, s = float(got.radius_mm), max(float(got.radius_sigma_mm), LEARNT_PRIOR_FLOOR_MM)
    if abs(r - float(m.radius_mm)) > float(m.radius_sigma_mm):
        return None
    return (r, s)


def rim_edges(sv: StackedViews, fit: RimFit) -> NDArray[np.bool_]:
    """(M,) whether each edge point of ``sv`` is on the circle ``fit``: its residual
    within max(LEARNT_OUTLIER_K x the fit's edge σ, LEARNT_OUTLIER_MIN_PX)."""
    J = np.empty((len(sv.u), 6))
    rv, _wd = residuals_jac_k(sv.u, sv.g, sv.view, sv.Ps, fit.centre, fit.normal, fit.radius, J)
    return np.abs(rv) <= max(LEARNT_OUTLIER_K * float(fit.sigma_edge_px), LEARNT_OUTLIER_MIN_PX)


class LearntRadius:
    """The learnt radius of a given cup deciding the rim's edges (module docstring), a
    mixin of :class:`.track.Tracking` (it uses the target's ``model``, ``learner``,
    ``_fit``, ``_prior``, ``_troubled`` and ``_halves``)."""

    model: CupModel | None
    learner: CupLearner
    _fitting_inner: bool
    _fit: Callable[..., Any]
    _prior: Callable[[], tuple[float, float] | None]
    _troubled: Callable[..., bool]
    _halves: Callable[..., Any]

    def _learnt_prior(self) -> tuple[float, float] | None:
        """:func:`learnt_prior` of this target's cup (None while an inner edge is fitted)."""
        if self._fitting_inner:
            return None
        return learnt_prior(self.model, self.learner)

    def _learnt_agrees(self, fit: RimFit, prior: tuple[float, float] | None) -> bool:
        """Whether ``fit``'s radius (the edges' own, without ``prior``) is the learnt
        cup's: within the model's gate, MODEL_ID_SHARE of its wall and
        FAR_HALF_RADIUS_MM of it (a far half's bound, :meth:`.track.Tracking._far_half`)."""
        lp = self._learnt_prior()
        m = self.model
        if lp is None or m is None or m.wall_mm is None:
            return False
        r, s = data_radius(fit, prior)
        return abs(r - lp[0]) <= min(m.gate_mm(s), MODEL_ID_SHARE * m.wall_mm, FAR_HALF_RADIUS_MM)

    def _learnt_edges(self, cand: Any) -> Any:
        """A troubled track's candidate ``cand`` (:class:`.track.Candidate`) re-fitted on
        the edges the learnt radius' fit keeps, with R's prior (module docstring), or
        None (no learnt radius, too few edges, no fit, or the track troubled on it)."""
        lp = self._learnt_prior()
        used = cand.info.get("edges_used")
        if lp is None or used is None:
            return None
        sv, raw, th = used
        f = cand.fit
        fit_l = fit_circle_robust(sv, (f.centre, f.normal, f.radius), radius_prior=lp)
        if fit_l is None:
            return None
        sub = sv.subset(rim_edges(sv, fit_l))
        if min(sub.sizes) < HALF_MIN_POINTS:
            return None
        fit2 = self._fit(sub, (fit_l.centre, fit_l.normal, fit_l.radius))
        if fit2 is None:
            return None
        info = rim_info(fit2, raw, th)
        if min(info["visible"]) < MIN_VISIBLE:
            return None
        info["edges_used"] = (sub, raw, th)
        new = type(cand)(fit2, info, cand.ring, cand.identity, self._prior())
        if self._troubled(new) or not self._learnt_agrees(fit2, new.prior):
            return None
        new.info["learnt_radius"] = "edges"
        return new

    def _learnt_continued(self, cand: Any) -> Any:
        """A lost track's lip found again (``cand``, the search's ``continued``) fitted
        with the learnt radius' prior (module docstring); ``cand`` itself when there is
        no learnt radius or that fit does not hold."""
        lp = self._learnt_prior()
        used = cand.info.get("edges_used")
        if lp is None or used is None:
            return cand
        sv, raw, th = used
        f = cand.fit
        fit2 = fit_circle_robust(sv, (f.centre, f.normal, f.radius), radius_prior=lp)
        if fit2 is None or fit2.rms_px > MAX_RESIDUAL_PX or not_one_circle(fit2):
            return cand
        info = rim_info(fit2, raw, th)
        if min(info["visible"]) < MIN_VISIBLE or not self._learnt_agrees(fit2, lp):
            return cand
        info["edges_used"] = (sv, raw, th)
        new = type(cand)(fit2, info, cand.ring, cand.identity, lp)
        hv = self._halves(new, own_prior=True)
        if hv is None or hv[0] > HALVES_MAX:
            return cand
        new.info["halves"] = hv
        new.info["continued"] = True
        new.info["learnt_radius"] = "continued"
        return new
