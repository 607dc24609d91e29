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

import numpy as np

from stereodist.errors import InputError

_EYE2 = np.eye(2)
_H = np.array([1.0, 0.0])  # the measurement picks the distance out of [d, v]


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
    the caller adds the systematic part), ``speed_mm_s`` and ``reset`` (text) when the
    filter restarted on this measurement because the innovation failed the gate."""

    distance_mm: float
    sigma_mm: float
    speed_mm_s: float
    reset: str | None = None


class DistanceFilter:
    """Constant-velocity Kalman filter on a scalar distance (see module docstring)."""

    def __init__(self, config: FilterConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget everything (called on every INVALID pair)."""
        self._x: np.ndarray | None = None
        self._P = np.zeros((2, 2))
        self._t: float | None = None

    @property
    def initialised(self) -> bool:
        return self._x is not None

    def _start(self, z: float, r: float, t_s: float) -> None:
        self._x = np.array([z, 0.0])
        self._P = np.diag([r, self.config.init_speed_mm_s**2])
        self._t = t_s

    def update(self, z_mm: float, sigma_mm: float, *, t_s: float) -> Filtered:
        """Add one measurement ``z_mm`` with 1-σ ``sigma_mm`` taken at time ``t_s`` (s)."""
        r = max(float(sigma_mm), 1e-6) ** 2
        cfg = self.config
        if not cfg.enabled:
            return Filtered(float(z_mm), math.sqrt(r), 0.0)
        if self._x is None or self._t is None:
            self._start(z_mm, r, t_s)
            return Filtered(float(z_mm), math.sqrt(r), 0.0)
        dt = max(float(t_s) - self._t, 1e-4)
        F = np.array([[1.0, dt], [0.0, 1.0]])
        G = np.array([0.5 * dt * dt, dt])
        Q = np.outer(G, G) * cfg.accel_mm_s2**2
        x = F @ self._x
        P = F @ self._P @ F.T + Q
        S = P[0, 0] + r
        innov = float(z_mm) - x[0]
        if innov * innov > cfg.gate_sigma**2 * S:
            text = f"innovation {abs(innov) / math.sqrt(S):.1f} σ, filter restarted"
            self._start(z_mm, r, t_s)
            return Filtered(float(z_mm), math.sqrt(r), 0.0, reset=text)
        K = P[:, 0] / S
        self._x = x + K * innov
        # Joseph form keeps P symmetric positive definite.
        IKH = _EYE2 - np.outer(K, _H)
        self._P = IKH @ P @ IKH.T + np.outer(K, K) * r
        self._t = float(t_s)
        return Filtered(float(self._x[0]), math.sqrt(max(self._P[0, 0], 0.0)), float(self._x[1]))
