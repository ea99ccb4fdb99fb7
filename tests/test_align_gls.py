"""The auto alignment's optional GLS weighting (AlignConfig.gps_error_model, issue 10)."""

from __future__ import annotations

import numpy as np

from align_bounds import rotation_ci_bounds_deg
from geovo.align import _whitener, align_auto, rotation_errors_deg
from geovo.config import AlignConfig


def test_gauss_markov_whitener_inverts_the_model_covariance():
    t = np.cumsum(np.r_[0.0, np.full(39, 1.0), 3.0, np.full(9, 1.0)])  # a 3 s gap inside
    rel = np.r_[np.ones(20), np.full(10, 4.0), np.full(20, 0.5)]
    cfg = AlignConfig(gps_error_model="gauss-markov", gps_sigma_m=1.0, gps_bias_tau_s=30.0,
                      gps_white_sigma_m=0.3, vertical_factor=1.5)
    w = _whitener(t, rel, cfg)
    # the covariance written out independently: shared bias + per-fix white + excess
    cov = np.exp(-np.abs(t[:, None] - t[None, :]) / 30.0)
    cov += np.diag(0.09 * rel**2 + np.maximum(rel**2 - 1.0, 0.0))
    for axis, vf in enumerate((1.0, 1.0, 1.5)):
        e = np.zeros((t.size, t.size, 3))
        e[:, :, axis] = np.eye(t.size)
        m = w(e)[:, :, axis].T  # the whitening matrix of this axis
        np.testing.assert_allclose(m @ (cov * vf**2) @ m.T, np.eye(t.size), atol=1e-9)
    # the white model is the plain sigma weighting
    w0 = _whitener(t, rel, AlignConfig())
    np.testing.assert_allclose(w0(np.ones((t.size, 3)))[:, 2], 1.0 / (1.5 * rel))


def test_gauss_markov_fit_recovers_a_noise_free_rotation():
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 60.0, 61)
    vo = np.column_stack([10 * s, 30 * np.sin(s / 15.0), 0.2 * s])
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    gps = vo @ rot.T + np.array([3.0, -4.0, 1.0])
    fit = align_auto(vo, gps, t_s=s, cfg=AlignConfig(gps_error_model="gauss-markov",
                                                     refine_distance_m=None))
    assert rotation_errors_deg(fit.rotation, rot)[0] < 1e-6
    noisy = gps + 0.3 * rng.standard_normal(gps.shape)
    fit = align_auto(vo, noisy, t_s=s, cfg=AlignConfig(gps_error_model="gauss-markov",
                                                       refine_distance_m=None))
    err = rotation_errors_deg(fit.rotation, rot)[0]
    assert err <= fit.rotation_ci_deg  # 0.3 m over ~600 m: far inside its 95 % radius
    # ... and the radius is the one the configured error model (1 m bias over 30 s, 0.3 m
    # white, heights x 1.5) implies for this geometry, not any width that would contain the
    # error: 0.8 / 1.2 allow the bootstrap's quantile noise (1000 replicates) and Huber
    lo, hi = rotation_ci_bounds_deg(gps, s, 1.0, 30.0, 0.3, 1.5, gls=True)
    assert 0.8 * lo <= fit.rotation_ci_deg <= 1.2 * hi, (lo, fit.rotation_ci_deg, hi)
