"""Temporal filter of the measured distance: a constant-velocity Kalman filter.

Why this filter (docs/live.md has the longer argument): the robot needs low latency
*and* an honest σ. A constant-velocity (CV) Kalman filter on the scalar distance

- has no lag for a distance changing at constant speed (the approach of a cup), unlike
  a low-pass or One-Euro filter, whose lag is a bias that its output cannot state;
- carries its own posterior variance ``P[0, 0]``, which is the σ of the filtered value
  under the stated model; the calibration part of σ (systematic, it does not average
  out over frames) is added back after filtering, so filtering never makes σ look
  better than the rig allows;
- gates every measurement on its normalised innovation; a measurement more than
  ``gate_sigma`` σ away from the prediction (a manoeuvre beyond the model, or a
  detection glitch) resets the filter to the raw measurement instead of being averaged
  with a stale prediction, and the pair is flagged;
- is reset on every INVALID pair, so a value from before a fault is never carried into
  a VALID reading after it.

State ``[d, v]`` (mm, mm/s); process noise: white acceleration of σ ``accel_mm_s2``
(discrete white-noise-acceleration model); measurement: the raw distance with the
σ of its pixel noise.

SYNOPSIS
    >>> f = DistanceFilter(FilterConfig())
    >>> out = [f.update(100.0 + 0.5 * k, 0.05, t_s=k / 30) for k in range(30)]
    >>> abs(out[-1].distance_mm - 114.5) < 0.05
    True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stereodist.errors import InputError


@dataclass(frozen=True)
class FilterConfig:
    """Constant-velocity Kalman filter settings.

    accel_mm_s2: 1-σ of the (white) acceleration of the distance (mm/s²). A robot
        arm bringing a cup to the mouth accelerates at a few hundred mm/s², a person's
        head moves faster; 1000 mm/s² follows both (a filter that fights real motion
        is worse than none), and still smooths when the pixel noise is large.
    init_speed_mm_s: 1-σ of the unknown speed when the filter (re)starts (mm/s).
    gate_sigma: innovations beyond this many σ reset the filter to the measurement.
    enabled: False passes measurements through (σ unchanged).
    """

    accel_mm_s2: float = 1000.0
    init_speed_mm_s: float = 300.0
    gate_sigma: float = 4.0
    enabled: bool = True

    def __post_init__(self) -> None:
        for name in ("accel_mm_s2", "init_speed_mm_s", "gate_sigma"):
            if not float(getattr(self, name)) > 0:
                raise InputError(f"filter {name}: must be positive, got {getattr(self, name)}")


@dataclass(frozen=True)
class Filtered:
    """Filter output: ``distance_mm``, its 1-σ ``sigma_mm`` (pixel-noise part only;
    the caller adds the systematic part), ``speed_mm_s`` (d distance / dt: negative
    when the targets approach each other) and ``reset`` (text) when the filter
    restarted on this measurement because the innovation failed the gate.

    speed_sigma_mm_s: 1-σ of ``speed_mm_s`` (pixel-noise part), None while the speed
    is unknown. cov_d_speed: covariance of distance and speed (mm²/s), None with it.
    updates: measurements since the filter (re)started (1 on the first one). The
    speed is known from the second measurement after a (re)start on; before that it
    is only the prior (0 ± ``init_speed_mm_s``) and reported as unknown. A disabled
    filter never knows the speed.
    """

    distance_mm: float
    sigma_mm: float
    speed_mm_s: float
    reset: str | None = None
    speed_sigma_mm_s: float | None = None
    cov_d_speed: float | None = None
    updates: int = 0

    @property
    def speed_known(self) -> bool:
        return self.speed_sigma_mm_s is not None


class DistanceFilter:
    """Constant-velocity Kalman filter on a scalar distance (see module docstring)."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget everything (called on every INVALID pair)."""
        # the state [d, v] and its covariance [[p00, p01], [p01, p11]] as plain floats:
        # 2x2 numpy arithmetic costs more in call overhead than in arithmetic
        self._x: tuple[float, float] | None = None
        self._P = (0.0, 0.0, 0.0)  # (p00, p01, p11)
        self._t: float | None = None
        self._n = 0

    @property
    def initialised(self) -> bool:
        return self._x is not None

    def _start(self, z: float, r: float, t_s: float) -> None:
        self._x = (float(z), 0.0)
        self._P = (r, 0.0, self.config.init_speed_mm_s**2)
        self._t = t_s
        self._n = 1

    def update(self, z_mm: float, sigma_mm: float, *, t_s: float) -> Filtered:
        """Add one measurement ``z_mm`` with 1-σ ``sigma_mm`` taken at time ``t_s`` (s).

        The constant-velocity prediction ``x = F x``, ``P = F P Fᵀ + Q`` (``F = [[1,
        dt], [0, 1]]``, ``Q = a² G Gᵀ``, ``G = [dt²/2, dt]``) and the update with the
        Joseph form ``P = (I - K H) P (I - K H)ᵀ + K r Kᵀ`` (``H = [1, 0]``, keeps P
        symmetric positive definite), written out for the 2x2 case.
        """
        r = max(float(sigma_mm), 1e-6) ** 2
        cfg = self.config
        if not cfg.enabled:
            return Filtered(float(z_mm), math.sqrt(r), 0.0)
        if self._x is None or self._t is None:
            self._start(z_mm, r, t_s)
            return Filtered(float(z_mm), math.sqrt(r), 0.0, updates=1)
        dt = max(float(t_s) - self._t, 1e-4)
        a2 = cfg.accel_mm_s2**2
        g0, g1 = 0.5 * dt * dt, dt
        d0, v0 = self._x
        p00, p01, p11 = self._P
        # predict
        x0, x1 = d0 + dt * v0, v0
        f01 = p01 + dt * p11  # (F P)[0, 1]
        q00 = (p00 + dt * p01) + dt * f01 + g0 * g0 * a2
        q01 = f01 + g0 * g1 * a2
        q11 = p11 + g1 * g1 * a2
        S = q00 + r
        innov = float(z_mm) - x0
        if innov * innov > cfg.gate_sigma**2 * S:
            text = f"innovation {abs(innov) / math.sqrt(S):.1f} σ, filter restarted"
            self._start(z_mm, r, t_s)
            return Filtered(float(z_mm), math.sqrt(r), 0.0, reset=text, updates=1)
        k0, k1 = q00 / S, q01 / S
        self._x = (x0 + k0 * innov, x1 + k1 * innov)
        # Joseph form with I - K H = [[1 - k0, 0], [-k1, 1]]
        a = 1.0 - k0
        n00 = a * a * q00 + k0 * k0 * r
        n01 = a * (q01 - k1 * q00) + k0 * k1 * r
        n11 = q11 - 2.0 * k1 * q01 + k1 * k1 * q00 + k1 * k1 * r
        self._P = (n00, n01, n11)
        self._t = float(t_s)
        self._n += 1
        return Filtered(
            self._x[0],
            math.sqrt(max(n00, 0.0)),
            self._x[1],
            speed_sigma_mm_s=math.sqrt(max(n11, 0.0)),
            cov_d_speed=n01,
            updates=self._n,
        )


# A time to contact is reported only when the closing speed is positive by at least this
# many of its σ: below that the targets may as well be still, and d / v is unbounded noise.
TTC_MIN_SPEED_SIGMAS = 2.0


@dataclass(frozen=True)
class Closing:
    """How fast two targets approach, and when they would touch at that speed.

    closing_speed_mm_s: ``-d(distance)/dt`` (positive: approaching), with its 1-σ
    ``closing_speed_sigma_mm_s``; None while the filter does not know the speed.
    time_to_contact_s: ``distance / closing_speed`` at constant speed, with its 1-σ;
    None unless the closing speed is known and above ``TTC_MIN_SPEED_SIGMAS`` σ (not
    moving apart, not standing still).
    """

    closing_speed_mm_s: float | None = None
    closing_speed_sigma_mm_s: float | None = None
    time_to_contact_s: float | None = None
    time_to_contact_sigma_s: float | None = None


def closing(f: Filtered, *, calibration_rel_sigma: float = 0.0) -> Closing:
    """Closing speed and time to contact from the filter's state (pure).

    SYNOPSIS
        >>> c = closing(Filtered(100.0, 0.05, -50.0, speed_sigma_mm_s=2.0,
        ...                      cov_d_speed=0.0, updates=10))
        >>> c.closing_speed_mm_s, c.time_to_contact_s
        (50.0, 2.0)

    ARGUMENTS
        f: the filter's output for this pair.
        calibration_rel_sigma: the relative 1-σ of the distance from the calibration
            (a scale error: it scales the speed by the same factor, so it is added to
            the speed's σ; it cancels in the time to contact, d / v).

    RETURNED VALUE
        A :class:`Closing`. First-order propagation with the filter's covariance:
        ``σ_T² = (σ_d² - 2 T cov(d, c) + T² σ_c²) / c²`` with ``T = d / c``, ``c = -v``
        (``cov(d, c) = -cov(d, v)``).
    """
    if not f.speed_known or f.speed_sigma_mm_s is None:
        return Closing()
    c = -float(f.speed_mm_s)
    s_pix = float(f.speed_sigma_mm_s)
    s_c = math.hypot(s_pix, calibration_rel_sigma * c)
    out = Closing(c, s_c)
    if c <= 0 or c < TTC_MIN_SPEED_SIGMAS * s_c:
        return out
    T = float(f.distance_mm) / c
    cov_dc = -float(f.cov_d_speed or 0.0)
    var = (f.sigma_mm**2 - 2 * T * cov_dc + T * T * s_pix**2) / (c * c)
    return Closing(c, s_c, T, math.sqrt(max(var, 0.0)))
