"""Re-measuring the lag between the two views after a freeze or a jump (``live.pairing``).

A camera that freezes for ``F`` frames and then resumes delivers, from then on, frames
``L`` behind the other camera's, for some ``L`` between 0 (it caught up: the usual case)
and ``F`` (it resumed where it stopped). Nothing on the resumed pair itself says which:
with a target moving at a steady speed every ``L`` gives an equally plausible pair. What
does say it is the other view's **history**: the resumed view shows the scene of the
instant at which the other view saw the target where this view's position corresponds
to. :class:`LagMeter` keeps, per target, the recent positions of both views and a
*same-instant map* from the left view's position to the right view's, learned while the
pairing was known to be right, and finds the ``L`` for which the map carries the other
view's past position onto this view's present one.

The map (rectified pixels, where a point of the scene is on the same row in both views):
``y_R = y_L + dy0`` (``dy0``: the target's calibration residual, measured in step), and
the disparity ``d = x_L - x_R`` as an affine function of the position along the left
view's line of motion, ``d = a + b s``. Both hold exactly for a target moving along any
straight 3D line, at any speed (a line projects to a line, and ``d`` and ``s`` are ratios
with the same denominator, the depth), so speed changes, stops and reversals during the
freeze do not matter; a curved path does, to second order. Without a map (the target did
not move along a line before the freeze, the map is older than ``model_age_pairs``, or
the target left its line) the rows alone are compared: model-free, but blind to motion
along the rows (along the baseline).

The decision for one target on one pair (:meth:`LagMeter.measure`): for each candidate
lag ``s`` (right view ``s`` frames ahead; ``s < 0`` behind) the residual ``r_s`` between
the pair ``left(t + s) ~ right(t)`` (or ``left(t) ~ right(t - s)``) and the map, in
units of one frame's motion of the target ``step``. A lag is measured when the best
residual is within ``tolerance`` (0.35) of 0, every other candidate's beyond
``1 - tolerance``, and ``step`` at least ``min_step_px`` and ``SEPARATION`` times the
scatter of a residual (the positions' about the map, and the map's own uncertainty
there): a clean whole number of frames, unique in the range. Still targets measure nothing; when several lags fit (a
target passing a place twice, a periodic motion: two instants look alike) the pair
as it is still reads right if 0 is among them (its two positions are one instant's),
and that is all that is said (``unique`` False).

SYNOPSIS
    >>> from stereodist.live.pairing import PairingConfig
    >>> m = LagMeter(PairingConfig())
    >>> for t in range(12):                          # in step: the map is learned
    ...     m.observe(t, "disc", (100.0 + 3 * t, 200.0), (40.0 + 2.5 * t, 200.2))
    ...     m.learn(t, "disc")
    >>> for t in range(12, 20):                      # the right view shows t - 4
    ...     m.observe(t, "disc", (100.0 + 3 * t, 200.0), (40.0 + 2.5 * (t - 4), 200.2))
    >>> m.measure(19, "disc", lo=-8, hi=4)
    (-4, True)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Lag", "LagConfig", "LagMeter", "SameInstantMap"]

Lag = tuple[int, bool]  # (frames the right view is ahead, shown unique)

_Pos = tuple[float, float, float, float]  # (x_L, y_L, x_R, y_R)
# One frame's motion must be this many times a residual's scatter: the right lag then
# passes (within tolerance 0.35 of a frame: 2.8 σ) and its neighbours fail (0.65 of a
# frame away: 5.2 σ) but for a one-in-ten-million noise.
SEPARATION = 8.0
# Floor of that scatter (px): a few hundredths is what our targets' positions are good to.
MIN_SCATTER_PX = 0.03
# A map's line needs this many in-step samples (its scatter estimated with 4 dof or
# more); how well they fix its slope is in the map's uncertainty (``sigma_at``).
MIN_LINE_SAMPLES = 6


@dataclass(frozen=True)
class SameInstantMap:
    """A target's map from its left position to its right position at the same instant
    (module docstring), fitted on pairs known to be in step.

    ``x0, y0``: the mean left position; ``ux, uy``: the left view's unit direction of
    motion; ``a, b``: the disparity ``d = a + b s`` with ``s = (p - p0) · u``;
    ``dy0``: mean ``y_L - y_R``; ``s_lo, s_hi``: the span of ``s`` fitted; ``sigma``:
    the fit's residual scatter of ``d`` (px), ``sigma_dy`` that of ``y_L - y_R``, ``n``
    its samples, ``s_var`` their
    ``Σ s²``; ``last``: the index of the last pair fitted. ``line``: the fit has a line (the target moved along one); otherwise only
    ``dy0`` is used (the rows).
    """

    x0: float
    y0: float
    ux: float
    uy: float
    a: float
    b: float
    dy0: float
    s_lo: float
    s_hi: float
    sigma: float
    sigma_dy: float
    n: int
    s_var: float
    last: int
    line: bool

    @classmethod
    def fit(cls, samples: list[tuple[int, _Pos]], *, min_span_px: float) -> SameInstantMap:
        """The map of in-step samples ``[(index, (x_L, y_L, x_R, y_R))]`` (at least 1)."""
        n = len(samples)
        xs = [p[0] for _, p in samples]
        ys = [p[1] for _, p in samples]
        ds = [p[0] - p[2] for _, p in samples]
        x0, y0 = math.fsum(xs) / n, math.fsum(ys) / n
        dy0 = math.fsum(p[1] - p[3] for _, p in samples) / n
        # the left view's direction of motion: the principal axis of its positions
        sxx = math.fsum((x - x0) ** 2 for x in xs)
        syy = math.fsum((y - y0) ** 2 for y in ys)
        sxy = math.fsum((x - x0) * (y - y0) for x, y in zip(xs, ys, strict=True))
        theta = 0.5 * math.atan2(2 * sxy, sxx - syy)
        ux, uy = math.cos(theta), math.sin(theta)
        ss = [(x - x0) * ux + (y - y0) * uy for x, y in zip(xs, ys, strict=True)]
        s_lo, s_hi = min(ss), max(ss)
        d_mean = math.fsum(ds) / n
        line = n >= MIN_LINE_SAMPLES and s_hi - s_lo >= min_span_px
        b = 0.0
        s_var = math.fsum(v * v for v in ss)
        if line:
            b = math.fsum(v * (d - d_mean) for v, d in zip(ss, ds, strict=True)) / s_var
        res = [d - d_mean - b * v for v, d in zip(ss, ds, strict=True)]
        sigma = math.sqrt(math.fsum(r * r for r in res) / max(n - 2, 1))
        dys = [p[1] - p[3] - dy0 for _, p in samples]
        sigma_dy = math.sqrt(math.fsum(r * r for r in dys) / max(n - 1, 1))
        # perpendicular scatter of the left positions: a target off a line has none
        perp = math.sqrt(
            math.fsum(((x - x0) * uy - (y - y0) * ux) ** 2 for x, y in zip(xs, ys, strict=True))
            / max(n - 1, 1)
        )
        line = line and sigma <= 0.25 and perp <= 0.5
        return cls(
            x0,
            y0,
            ux,
            uy,
            d_mean,
            b,
            dy0,
            s_lo,
            s_hi,
            sigma,
            sigma_dy,
            n,
            s_var,
            samples[-1][0],
            line,
        )

    def along(self, x: float, y: float) -> tuple[float, float]:
        """The left position's ``(s, distance off the line)`` (px)."""
        dx, dy = x - self.x0, y - self.y0
        return dx * self.ux + dy * self.uy, abs(dx * self.uy - dy * self.ux)

    def right_of(self, x: float, y: float) -> tuple[float, float]:
        """The right position of the left position ``(x, y)`` at the same instant."""
        s, _ = self.along(x, y)
        return x - (self.a + self.b * s), y - self.dy0

    def sigma_at(self, x: float, y: float) -> float:
        """1-σ (px) of :meth:`right_of` at the left position ``(x, y)``: the fit's
        scatter through its intercept and, on a line, its slope extrapolated there."""
        v = 1.0 / self.n
        if self.line:
            s, _ = self.along(x, y)
            v += s * s / self.s_var
        return self.sigma * math.sqrt(v)


class LagConfig(Protocol):
    """The bounds :class:`LagMeter` reads (:class:`~stereodist.live.pairing.PairingConfig`
    has them)."""

    @property
    def history_pairs(self) -> int: ...
    @property
    def model_pairs(self) -> int: ...
    @property
    def model_age_pairs(self) -> int: ...
    @property
    def min_step_px(self) -> float: ...
    @property
    def tolerance(self) -> float: ...


class _History:
    """One target's recent positions by pair index, whether each view was fresh (not a
    repeated image), and the indices in order (for forgetting the oldest)."""

    __slots__ = ("fresh", "order", "pos")

    def __init__(self) -> None:
        self.pos: dict[int, _Pos] = {}
        self.fresh: dict[int, tuple[bool, bool]] = {}
        self.order: deque[int] = deque()


class LagMeter:
    """Per target: the last ``history_pairs`` positions of both views, the in-step
    samples of its :class:`SameInstantMap`, and the lag measurement (module docstring).

    ARGUMENTS
        config: the bounds (:class:`LagConfig`: a
            :class:`~stereodist.live.pairing.PairingConfig`).
    """

    def __init__(self, config: LagConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget every target."""
        self._hist: dict[str, _History] = {}
        self._samples: dict[str, deque[tuple[int, _Pos]]] = {}
        self._maps: dict[str, SameInstantMap] = {}

    def observe(
        self,
        index: int,
        name: str,
        left: tuple[float, float],
        right: tuple[float, float],
        *,
        frozen: tuple[bool, bool] = (False, False),
    ) -> None:
        """Record a target's positions (both views, rectified px) at pair ``index``;
        ``frozen``: that view's image repeats its previous one (it shows an older
        instant, not this pair's)."""
        h = self._hist.get(name)
        if h is None:
            h = self._hist[name] = _History()
        h.pos[index] = (left[0], left[1], right[0], right[1])
        h.fresh[index] = (not frozen[0], not frozen[1])
        order = h.order
        order.append(index)
        old = index - self.config.history_pairs
        while order[0] <= old:
            k = order.popleft()
            h.pos.pop(k, None)
            h.fresh.pop(k, None)

    def learn(self, index: int, name: str) -> None:
        """The pair ``index`` of target ``name`` (observed) is known to be in step: a
        sample of its map."""
        h = self._hist.get(name)
        p = None if h is None else h.pos.get(index)
        if p is None:
            return
        smp = self._samples.get(name)
        if smp is None:
            smp = self._samples[name] = deque(maxlen=self.config.model_pairs)
        smp.append((index, p))
        self._maps.pop(name, None)  # refitted when needed

    def _map(self, name: str) -> SameInstantMap | None:
        m = self._maps.get(name)
        if m is None:
            smp = self._samples.get(name)
            if smp is None or len(smp) < 3:
                return None
            m = self._maps[name] = SameInstantMap.fit(
                list(smp), min_span_px=self.config.min_step_px
            )
        return m

    def measure(self, index: int, name: str, *, lo: int, hi: int) -> Lag | None:
        """The lag of target ``name`` at pair ``index`` (frames the right view is ahead
        of the left), among ``lo..hi``, or None when its motion does not show it
        (module docstring): measured with the map's line (when the target is still on
        it) and with the rows alone; either may show it, they must not disagree.

        RETURNED VALUE
            ``(lag, unique)``: ``unique`` False for a lag of 0 that fits while other
            lags fit too (the other view looked the same at those instants: a target
            that passes a place twice, a periodic motion). The pair as it is then
            reads right (its two positions are one instant's on the map's line), but
            which lag the views have is not shown; or None.
        """
        h = self._hist.get(name)
        if h is None:
            return None
        pos, fresh = h.pos, h.fresh
        now = pos.get(index)
        m = self._map(name)
        if now is None or m is None or fresh.get(index) != (True, True):
            return None
        line = m.line and index - m.last <= self.config.model_age_pairs
        if line:  # the target must still be on the line it was learned on
            s_now, off = m.along(now[0], now[1])
            line = off <= 1.0 + 0.02 * abs(s_now)
        got = [self._decide(index, pos, fresh, m, lo, hi, line=False)]
        if line:
            got.append(self._decide(index, pos, fresh, m, lo, hi, line=True))
        lags = {g[0] for g in got if g is not None}
        if len(lags) != 1:
            return None
        lag = lags.pop()
        return lag, any(g[1] for g in got if g is not None)

    def _decide(
        self,
        index: int,
        pos: dict[int, _Pos],
        fresh: dict[int, tuple[bool, bool]],
        m: SameInstantMap,
        lo: int,
        hi: int,
        *,
        line: bool,
    ) -> Lag | None:
        """One way of :meth:`measure`: through the map's line (both coordinates) or
        the rows alone (``line=False``: the vertical coordinate, model-free)."""
        cfg = self.config
        now = pos[index]

        def left_at(k: int) -> tuple[float, float] | None:
            p = pos.get(k)
            return (p[0], p[1]) if p is not None and fresh[k][0] else None

        def right_at(k: int) -> tuple[float, float] | None:
            p = pos.get(k)
            return (p[2], p[3]) if p is not None and fresh[k][1] else None

        def apart(a: tuple[float, float], b: tuple[float, float]) -> float:
            return math.hypot(a[0] - b[0], a[1] - b[1]) if line else abs(a[1] - b[1])

        def predicted(lp: tuple[float, float]) -> tuple[float, float]:
            return m.right_of(*lp) if line else (lp[0], lp[1] - m.dy0)

        # per candidate: the right position against where the map puts the other
        # view's position of the same instant (the view that lags is compared with the
        # other view's past), and one frame's motion of the target next to that instant
        res: dict[int, float] = {}
        step: dict[int, float] = {}
        spread = 0.0
        lp: tuple[float, float] | None
        rp: tuple[float, float] | None
        for s in range(lo, hi + 1):
            if s <= 0:
                lp, rp, prev = left_at(index + s), (now[2], now[3]), left_at(index + s - 1)
            else:
                lp, rp, prev = (now[0], now[1]), right_at(index - s), right_at(index - s - 1)
            if lp is None or rp is None:
                continue
            q = predicted(lp)
            res[s] = apart(rp, q)
            spread = max(spread, m.sigma_at(*lp) if line else m.sigma_dy / math.sqrt(m.n))
            if prev is not None:
                step[s] = apart(q, predicted(prev)) if s <= 0 else apart(rp, prev)
        if len(res) < 2:
            return None
        best = min(res, key=res.__getitem__)
        near = [step[k] for k in (best - 1, best, best + 1) if k in step]
        if not near:
            return None
        st = min(near)  # the target's motion per frame around the instant matched
        tol = cfg.tolerance
        # the scatter of a residual: the positions' own about the map (both views) and
        # the map's uncertainty where it is used
        noise = max(m.sigma if line else m.sigma_dy, MIN_SCATTER_PX)
        sig = math.hypot(noise, spread)
        if st < cfg.min_step_px or st < SEPARATION * sig:
            return None  # too slow to tell the frames apart, or the map too uncertain
        fits = [k for k, r in res.items() if r <= tol * st]
        if any(tol * st < r < (1 - tol) * st for r in res.values()):
            return None  # neither a frame's motion apart nor the same: no lag
        if fits == [best]:
            return best, True
        if 0 in fits and line:
            # two instants look alike (a reversal, a periodic motion): which lag is not
            # shown, but the pair as it is fits the line in both coordinates, i.e. its
            # two positions are one instant's (the rows alone would not say that: the
            # disparity is not checked by them)
            return 0, False
        return None
