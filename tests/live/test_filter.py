"""Constant-velocity Kalman filter on the distance: no lag on ramps, honest sigma, gating."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.live.filter import DistanceFilter, FilterConfig


def test_tracks_a_constant_speed_approach_without_lag():
    # a cup approaching at 60 mm/s, measured at 30 Hz with 0.05 mm noise
    rng = np.random.default_rng(1)
    f = DistanceFilter(FilterConfig())
    t = np.arange(90) / 30.0
    truth = 120.0 - 60.0 * t
    out = [
        f.update(z, 0.05, t_s=tk)
        for z, tk in zip(truth + rng.normal(0, 0.05, t.size), t, strict=True)
    ]
    err = np.array([o.distance_mm for o in out]) - truth
    # after the first few pairs (speed unknown at start) the mean error (lag) is ~0
    assert abs(err[10:].mean()) < 0.01
    assert abs(out[-1].speed_mm_s + 60.0) < 2.0


def test_sigma_is_honest_and_smaller_than_the_measurement():
    # static distance, noisy measurements: errors fall within the stated 1-sigma ~68 %
    rng = np.random.default_rng(2)
    f = DistanceFilter(FilterConfig(accel_mm_s2=20.0))
    errs, sig = [], []
    for k in range(3000):
        o = f.update(80.0 + rng.normal(0, 0.3), 0.3, t_s=k / 30)
        if k > 30:
            errs.append(o.distance_mm - 80.0)
            sig.append(o.sigma_mm)
    errs, sig = np.array(errs), np.array(sig)
    assert sig.mean() < 0.3  # filtering helps
    cover = np.mean(np.abs(errs) < sig)
    # 0.55..0.80: 68 % expected; the true process has zero acceleration, the model
    # allows some, so the filter is slightly conservative
    assert 0.55 < cover < 0.85, cover


def test_a_jump_beyond_the_gate_restarts_on_the_measurement():
    f = DistanceFilter(FilterConfig())
    for k in range(20):
        f.update(100.0, 0.05, t_s=k / 30)
    o = f.update(110.0, 0.05, t_s=20 / 30)
    assert o.reset is not None and o.distance_mm == pytest.approx(110.0)
    assert o.sigma_mm == pytest.approx(0.05)


def test_reset_forgets_everything():
    f = DistanceFilter(FilterConfig())
    for k in range(10):
        f.update(50.0 + k, 0.05, t_s=k / 30)
    f.reset()
    assert not f.initialised
    o = f.update(70.0, 0.2, t_s=1.0)
    assert (o.distance_mm, o.sigma_mm, o.speed_mm_s) == (70.0, pytest.approx(0.2), 0.0)


def test_disabled_filter_passes_measurements_through():
    f = DistanceFilter(FilterConfig(enabled=False))
    assert [f.update(z, 0.1, t_s=k).distance_mm for k, z in enumerate((3.0, 9.0))] == [3.0, 9.0]
