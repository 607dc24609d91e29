"""Sparse stereo geometry of the live path: exact triangulation, honest covariances."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.live.stereo import SparseStereo


@pytest.fixture(scope="module")
def setup():
    from stereodist.sim import seed_rig

    rig = seed_rig()
    X = np.array([[-40.0, 20.0, 140.0], [30.0, -25.0, 180.0], [0.0, 0.0, 60.0]])
    pl = rig.left.project(X)
    pr = rig.right.project(X @ rig.R.T + rig.T)
    return rig, SparseStereo(rig), X, pl, pr


def test_triangulation_of_exact_projections_is_exact(setup):
    _rig, st, X, pl, pr = setup
    got = st.triangulate(st.rectify_left(pl), st.rectify_right(pr))
    assert np.abs(got - X).max() < 1e-6  # mm; exact up to the undistortion's 1e-9 px
    assert np.allclose(st.unrectify(st.rectify_left(pl), side="left"), pl, atol=1e-6)
    assert np.allclose(st.unrectify(st.rectify_right(pr), side="right"), pr, atol=1e-6)


def test_covariance_matches_monte_carlo(setup):
    _rig, st, X, pl, pr = setup
    sigma = 0.1
    C = st.covariance(pl, pr, st.rectify_left(pl), st.rectify_right(pr), sigma)
    rng = np.random.default_rng(0)
    n = 4000
    samples = []
    for _ in range(n):
        ql = pl + rng.normal(0, sigma, pl.shape)
        qr = pr + rng.normal(0, sigma, pr.shape)
        samples.append(st.triangulate(st.rectify_left(ql), st.rectify_right(qr)))
    S = np.array(samples)  # (n, 3 points, 3)
    for i in range(len(X)):
        emp = np.cov(S[:, i].T)
        # 4000 samples: the empirical σ is good to ~2 %; first order to < 1 % here
        ratio = np.sqrt(np.diag(emp)) / np.sqrt(np.diag(C[i]))
        assert np.all(np.abs(ratio - 1) < 0.08), (i, ratio)


def test_cached_jacobians_are_within_one_percent(setup):
    rig, st, _X, pl, pr = setup
    rl, rr = st.rectify_left(pl), st.rectify_right(pr)
    cached = st.covariance(pl, pr, rl, rr, 0.1)
    exact = SparseStereo(rig)
    exact._jacobians_cached = lambda px, side: exact.rectify_jacobians(px, side=side)
    ref = exact.covariance(pl, pr, rl, rr, 0.1)
    r = np.sqrt(np.diagonal(cached, axis1=1, axis2=2) / np.diagonal(ref, axis1=1, axis2=2))
    assert np.abs(r - 1).max() < 0.01
