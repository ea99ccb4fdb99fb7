"""The Gauss-Markov GPS error model: stationary variance and lag correlation (METHOD §8)."""

from __future__ import annotations

import math

import numpy as np

from geovo.sim.gps_noise import gauss_markov, gps_error_enu


def test_gauss_markov_variance_and_correlation_match_the_model():
    rng = np.random.default_rng(3)
    t = np.arange(200_000) * 1.0
    x = gauss_markov(t, 30.0, 2.0, rng)
    # 200k samples with correlation time 30 s: ~3300 independent blocks, so the variance
    # estimate has a relative standard error of ~sqrt(2/3300) = 2.5 %; allow 4 sigma.
    assert abs(np.var(x) / 4.0 - 1.0) < 0.10
    rho = np.corrcoef(x[:-1], x[1:])[0, 1]
    assert abs(rho - math.exp(-1.0 / 30.0)) < 0.01


def test_irregular_times_use_their_own_step():
    rng = np.random.default_rng(4)
    # pairs 0.1 s apart (nearly equal) separated by 1000 s (independent)
    t = np.concatenate([[k * 1000.0, k * 1000.0 + 0.1] for k in range(20_000)])
    x = gauss_markov(t, 30.0, 1.0, rng)
    near = np.corrcoef(x[0::2], x[1::2])[0, 1]
    far = np.corrcoef(x[1:-1:2], x[2::2])[0, 1]
    assert near > 0.99
    assert abs(far) < 0.05  # 20k pairs: standard error 0.007


def test_vertical_factor_scales_up():
    rng = np.random.default_rng(5)
    e = gps_error_enu(np.arange(50_000.0), 1.0, 30.0, 0.3, 1.5, rng)
    sd = e.std(axis=0)
    expected_h = math.sqrt(1.0 + 0.09)
    assert np.allclose(sd[:2], expected_h, rtol=0.1)
    assert abs(sd[2] / expected_h - 1.5) < 0.15
