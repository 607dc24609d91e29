"""Cross-validation: calibrate on two disjoint halves and compare with the predicted spread.

RMS alone does not tell a good calibration from a lucky one (mrcal's point). If the
σ are right, the difference between two independent calibrations of the same rig,
divided by ``sqrt(σ_a² + σ_b²)``, is a standard normal variable per parameter; values
well beyond ±3 mean the σ are too small (model error, systematic detection error,
or a rig that changed during the capture).

SYNOPSIS
    cv = cross_validate(result)          # from calibrate_images / calibrate_files
    cv["z"]["baseline_mm"], cv["worst"]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stereodist.calib.flatness import bent_views
from stereodist.calib.result import CalibrationResult
from stereodist.calib.stereo import (
    DEFAULT_OPTIONS,
    SolveOptions,
    StereoSolution,
    add_covariance,
    stereo_solve,
    views_of,
)
from stereodist.errors import CalibrationError

KEYS = ("fx_left", "fy_left", "cx_left", "cy_left", "fx_right", "fy_right", "cx_right", "cy_right")


def _values(st: StereoSolution) -> dict[str, float]:
    import cv2

    v = {}
    for side, K in (("left", st.K1), ("right", st.K2)):
        v[f"fx_{side}"], v[f"fy_{side}"] = float(K[0, 0]), float(K[1, 1])
        v[f"cx_{side}"], v[f"cy_{side}"] = float(K[0, 2]), float(K[1, 2])
    om = cv2.Rodrigues(np.asarray(st.R))[0].ravel()
    v["rx"], v["ry"], v["rz"] = (float(x) for x in om)
    v["tx_mm"], v["ty_mm"], v["tz_mm"] = (float(x) for x in st.T)
    v["baseline_mm"] = float(np.linalg.norm(st.T))
    return v


def _half_options(result: CalibrationResult, options: SolveOptions) -> SolveOptions:
    """The halves are solved with the result's lens model (no new model choice) and
    without the outlier rules (the pairs were already vetted)."""
    model = result.solution.model if result.solution is not None else options.model
    return dataclasses.replace(options, model=model, reject=False)


def split_z(
    result: CalibrationResult,
    half_a: Sequence[int],
    half_b: Sequence[int],
    *,
    options: SolveOptions = DEFAULT_OPTIONS,
) -> tuple[
    dict[str, float], dict[str, float], dict[str, float], dict[str, float], dict[str, float]
]:
    """Calibrate two disjoint sets of used pairs (input indices); return
    (values a, values b, difference, predicted σ of the difference, z).

    Each half is solved from the full set's solution (``result.solution``): a half of
    a strongly distorted set can otherwise stop in another local minimum (seen on the
    simulator: 10σ).

    RAISES
        CalibrationError: the result carries no solution (not made by
        :func:`stereodist.calib.solve.calibrate_images` / ``calibrate_files``).
    """
    dets = {d.index: d for d in result.detections}
    opt = _half_options(result, options)
    full = result.solution
    if full is None:
        raise CalibrationError("split halves need the calibration's solution (result.solution)")
    vals, sig = [], []
    for half in (half_a, half_b):
        v = views_of([dets[i] for i in half], result.board)
        if full.board_shape is not None:
            v = bent_views(v, full.board_shape)
        st = stereo_solve(
            v, full.size, full.K1, full.D1, full.K2, full.D2, full.R, full.T, opt, start="half"
        )
        cov = add_covariance(st, opt)
        vals.append(_values(st))
        sig.append(cov.sigma)
    keys = [k for k in vals[0] if k in sig[0] and k in sig[1]]
    diff = {k: vals[0][k] - vals[1][k] for k in keys}
    pred = {k: float(np.hypot(sig[0][k], sig[1][k])) for k in keys}
    z = {k: diff[k] / pred[k] for k in keys if pred[k] > 0}
    return vals[0], vals[1], diff, pred, z


def cross_validate(
    result: CalibrationResult, *, options: SolveOptions = DEFAULT_OPTIONS
) -> dict[str, Any]:
    """Split the used pairs into two interleaved halves, calibrate each, compare.

    RETURNED VALUE
        dict with ``halves`` (pair counts), ``a`` / ``b`` (parameter values),
        ``difference``, ``predicted_sigma`` (``sqrt(σ_a² + σ_b²)``, pixel-noise σ),
        ``z`` (difference / predicted σ) per parameter, ``worst`` (the parameter with
        the largest ``|z|`` and its value), and, when the result's σ were inflated
        (:func:`sigma_inflation`), ``factor`` and ``z_inflated`` (z / factor: against
        the σ the measurement uses) with ``within_2_inflated`` (fraction of the 14 rig
        parameters with |z| ≤ 2; the derived baseline is in ``z_inflated`` but not
        counted).
    """
    used = list(result.used)
    if len(used) < 2 * 4:
        raise CalibrationError(f"cross-validation needs at least 8 used pairs, have {len(used)}")
    half_a, half_b = used[0::2], used[1::2]
    a, b, diff, pred, z = split_z(result, half_a, half_b, options=options)
    out: dict[str, Any] = {"halves": [len(half_a), len(half_b)], "a": a, "b": b}
    out["difference"], out["predicted_sigma"], out["z"] = diff, pred, z
    worst = max(z, key=lambda k: abs(z[k]))
    out["worst"] = {"parameter": worst, "z": z[worst]}
    rig_cov = result.rig.covariance
    if rig_cov is not None and rig_cov.factors is not None:  # factors: set when built
        f = float(np.max(rig_cov.factors))
        out["factor"] = f
        out["z_inflated"] = {k: v / f for k, v in z.items()}
        # the parameters (baseline_mm is derived from tx, ty, tz: reported, not counted)
        zp = [v for k, v in out["z_inflated"].items() if k != "baseline_mm"]
        out["within_2_inflated"] = float(np.mean([abs(v) <= 2 for v in zp]))
    return out


@dataclass(frozen=True)
class SigmaInflation:
    """How much larger than the pixel-noise σ the parameters scatter between subsets.

    factor: the σ multiplier (1 = no inflation). evidence: mean z² over the splits
        (1 expected when the pixel-noise σ are right; None when not measured).
        threshold: the mean z² above which the σ are inflated. splits: random
        half-splits used. pairs: pairs per split (both halves). z: per split,
        {parameter: z}. reason: one sentence. measured: False when the factor could
        not be measured (too few pairs, no split calibrated) and
        :data:`CONSERVATIVE_FACTOR` stands in for it (:func:`assumed_inflation`).
    """

    factor: float
    evidence: float | None
    threshold: float
    splits: int
    pairs: int
    z: tuple[dict[str, float], ...]
    reason: str
    measured: bool = True

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["z"] = [dict(x) for x in self.z]
        return d


# Parameters whose split-half z estimate the inflation (baseline_mm is ~ -tx_mm: not
# counted twice).
_INFLATION_KEYS = (*KEYS, "rx", "ry", "rz", "tx_mm", "ty_mm", "tz_mm")
# Mean z² above which the pixel-noise σ are called too small. With correct σ, z² has
# mean 1; ~60 correlated z (fx/fy, tx/rz... move together) rarely average above 2 by
# chance (the simulator's sets: 0.6-1.3).
INFLATION_THRESHOLD = 2.0
NORMAL_Q90 = 1.6449  # 90 % of |z| of a standard normal lie below this
# Fewest used pairs for measuring the inflation (two halves of at least 4).
MIN_PAIRS_INFLATION = 8
# The σ multiplier when the inflation cannot be measured (fewer than 8 pairs). The
# factors measured on the real sets (docs/calibration.md): Bouguet 2.65 (13 pairs),
# webcam 4.65 (29 pairs); on random 6+6 / 7+7 halves of them 2.5-2.6 and 3.9-4.2; the
# simulator 1. The largest, rounded up: interleaved 7+6 halves of Bouguet then differ
# by 0.93 combined σ in baseline (4.66 pixel-noise σ), 6+6 halves of the webcam set by
# 1.7 (8.5).
CONSERVATIVE_FACTOR = 5.0


def sigma_inflation(
    result: CalibrationResult,
    *,
    splits: int = 4,
    max_pairs: int = 40,
    seed: int = 0,
    options: SolveOptions = DEFAULT_OPTIONS,
) -> SigmaInflation:
    """Estimate how much the pixel-noise σ must grow to cover real scatter.

    The used pairs (at most ``max_pairs``, evenly spread) are split ``splits`` times
    at random (seeded) into two halves, each calibrated; ``z = (a - b) / sqrt(σ_a² +
    σ_b²)`` per parameter. If the mean z² exceeds :data:`INFLATION_THRESHOLD` the σ
    are too small and ``factor = max(sqrt(mean z²), q90(|z|) / 1.645)`` (the second
    term: the z are heavy-tailed on real sets — a few parameters move far more than
    the rest — and the measurement's 2σ should still hold for 90 % of them);
    otherwise ``factor = 1``. The interleaved split of :func:`cross_validate` is not
    one of these random splits, so it checks the factor independently.

    Why one factor and not one per parameter: four splits give four z per parameter,
    too few to estimate each; lens-model error and correlated detection errors move
    all parameters together. A systematic error does not shrink with more pairs, so a
    factor measured on halves of ``max_pairs`` pairs is a lower bound for more pairs.

    RAISES
        CalibrationError: fewer than :data:`MIN_PAIRS_INFLATION` (8) used pairs, or no
        split could be calibrated (then :func:`assumed_inflation` stands in).
    """
    used = list(result.used)
    if len(used) < MIN_PAIRS_INFLATION:
        raise CalibrationError(
            f"σ inflation needs at least {MIN_PAIRS_INFLATION} used pairs, have {len(used)}"
        )
    if len(used) > max_pairs:
        used = [used[round(float(v))] for v in np.linspace(0, len(used) - 1, max_pairs)]
    rng = np.random.default_rng(seed)
    zs: list[dict[str, float]] = []
    for _ in range(splits):
        perm = [used[i] for i in rng.permutation(len(used))]
        h = len(perm) // 2
        try:
            *_, z = split_z(result, sorted(perm[:h]), sorted(perm[h:]), options=options)
        except CalibrationError:
            continue
        zs.append(z)
    allz = np.array([z[k] for z in zs for k in _INFLATION_KEYS if k in z], np.float64)
    allz = allz[np.isfinite(allz)]
    if allz.size == 0:
        raise CalibrationError("σ inflation: no split could be calibrated")
    ev = float(np.mean(allz**2))
    if ev > INFLATION_THRESHOLD:
        f = max(np.sqrt(ev), float(np.quantile(np.abs(allz), 0.9)) / NORMAL_Q90)
        reason = (
            f"split halves differ by {np.sqrt(ev):.1f}x their pixel-noise σ (RMS z over "
            f"{len(zs)} random splits of {len(used)} pairs): σ inflated {f:.2f}x"
        )
    else:
        f = 1.0
        reason = (
            f"split halves agree with their pixel-noise σ (mean z² {ev:.2f} <= "
            f"{INFLATION_THRESHOLD:g} over {len(zs)} random splits): σ not inflated"
        )
    return SigmaInflation(
        factor=float(f),
        evidence=ev,
        threshold=INFLATION_THRESHOLD,
        splits=len(zs),
        pairs=len(used),
        z=tuple(zs),
        reason=reason,
    )


def assumed_inflation(pairs: int, why: str) -> SigmaInflation:
    """The inflation when it cannot be measured: :data:`CONSERVATIVE_FACTOR`, said so.

    ARGUMENTS
        pairs: used pairs of the calibration. why: why it was not measured (a clause,
            e.g. "only 6 pairs (8 needed)").

    RETURNED VALUE
        :class:`SigmaInflation` with ``measured=False``, no evidence, no splits.
    """
    f = CONSERVATIVE_FACTOR
    return SigmaInflation(
        factor=f,
        evidence=None,
        threshold=INFLATION_THRESHOLD,
        splits=0,
        pairs=pairs,
        z=(),
        reason=(
            f"σ inflation not measured ({why}): pixel-noise σ multiplied by a conservative "
            f"{f:g} (the largest factor measured on real sets, 4.65, rounded up)"
        ),
        measured=False,
    )


def apply_inflation(result: CalibrationResult, inflation: SigmaInflation) -> None:
    """Give ``result.rig`` the inflated covariance and σ (what measurements use); the
    pixel-noise σ stay in ``rig.meta["sigma_pixel_noise"]``. In place."""
    rig = result.rig
    cov = rig.covariance
    if cov is None:
        return
    pix = cov.pixel_noise()
    f = inflation.factor
    basis = "cross_validated" if inflation.measured else "conservative"
    new_cov = pix.inflated(np.full(len(pix.names), f), basis=basis) if f > 1.0 else pix
    pixel_sigma = (
        dict(result.covariance.sigma) if result.covariance is not None else dict(rig.sigma)
    )
    sigma = {k: v * f for k, v in pixel_sigma.items()}
    meta = dict(rig.meta)
    meta["sigma_pixel_noise"] = pixel_sigma
    meta["sigma_basis"] = new_cov.basis
    meta["sigma_inflation"] = {
        "factor": f,
        "evidence_mean_z2": inflation.evidence,
        "threshold": inflation.threshold,
        "splits": inflation.splits,
        "pairs": inflation.pairs,
        "reason": inflation.reason,
        "measured": inflation.measured,
    }
    result.rig = rig.replace(covariance=new_cov, sigma=sigma, meta=meta)
    result.extra["sigma_inflation"] = meta["sigma_inflation"]
    result.extra["sigma_pixel_noise"] = pixel_sigma
