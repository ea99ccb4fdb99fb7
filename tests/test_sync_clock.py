"""Affine camera clock and the offset's 95 % interval (issue 10, METHOD §8)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom

from geovo import sync
from geovo.config import EvaluateConfig, SyncConfig
from geovo.evaluation import evaluate
from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
from geovo.sim.drive import simulate_drive
from geovo.types import Trajectory

OMEGAS = 2 * np.pi / np.array([23.0, 41.0, 67.0])


def travelled_m(s: np.ndarray) -> np.ndarray:
    """Closed-form distance of a stop-and-go speed 8 (1 + 0.8 mean(sin w s)) m/s."""
    s = np.asarray(s, dtype=float)[..., None]
    return 8.0 * (s[..., 0] + 0.8 * np.mean((1 - np.cos(OMEGAS * s)) / OMEGAS, axis=-1))


def straight_drive(duration_s, tau_s, rho, noise_m=0.0, rng=None):
    """VO at 25/3 Hz on the camera clock, 1 Hz GPS, along x (Δs needs no turns)."""
    t_cam = np.arange(0.0, duration_s, 0.12)
    vo = np.zeros((t_cam.size, 3))
    vo[:, 0] = travelled_m((1 + rho) * t_cam)  # true time of a frame: (1 + rho) t_cam
    g = np.arange(0.0, tau_s + (1 + rho) * duration_s + 3.0)
    gps = np.zeros((g.size, 3))
    gps[:, 0] = travelled_m(np.maximum(g - tau_s, -50.0))
    if noise_m:
        gps = gps + noise_m * rng.standard_normal(gps.shape)
    return t_cam, vo, g, gps


def test_affine_fit_recovers_rate_and_offset_noise_free():
    t, vo, g, gps = straight_drive(900.0, 5.3, 80e-6)
    base = sync.estimate_offset(t, vo, g, gps)
    fit = sync.estimate_offset_affine(t, vo, g, gps, base.offset_s)
    # noise-free: only linear interpolation between key-frames separates model and data
    assert abs(fit.drift_ppm - 80.0) < 1.0
    assert abs(fit.offset_s - 5.3) < 1e-3
    assert fit.rate_ci_ppm[0] <= fit.drift_ppm <= fit.rate_ci_ppm[1]
    np.testing.assert_allclose(fit.camera_time_s(fit.gps_time_s(t)), t, atol=1e-9)
    # the offset-only model puts tau near the drive's middle instead (80 ppm x 450 s = 36 ms)
    assert abs(base.offset_s - 5.3) > 0.02


def test_offset_interval_is_calibrated():
    """40 noisy replicates of a short drive: >= 32 intervals must hold the truth.

    For a calibrated 95 % interval, P(fewer than 32 of 40) = binom.cdf(31, 40, 0.95) ~ 1e-4.
    """
    assert binom.cdf(31, 40, 0.95) < 1e-3
    rng = np.random.default_rng(12)
    inside, widths = 0, []
    for _ in range(40):
        t, vo, g, gps = straight_drive(120.0, 4.0, 0.0, noise_m=0.3, rng=rng)
        res = sync.estimate_offset(t, vo, g, gps)
        lo, hi = sync.offset_confidence(t, vo, g, gps, res.offset_s)[0]
        inside += lo <= 4.0 <= hi
        widths.append(hi - lo)
    assert inside >= 32
    # and it is not trivially wide: well under a second on 120 intervals of 0.3 m noise
    assert np.median(widths) < 0.2


def _sim(ppm: float, seed: int = 0):
    cfg = DriveConfig(
        seed=seed,
        motion=MotionConfig(kind="turns", length_m=None, duration_s=400.0, speed_kmh=30,
                            speed_variation=0.9, speed_periods_s=(23.0, 41.0, 67.0),
                            straight_m=150),
        gps=GpsConfig(error_sigma_m=(0.5, 0.5), clock_drift_ppm=ppm),
        render=RenderConfig(enabled=False),
    )
    d = simulate_drive(cfg)
    return d, Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])


@pytest.mark.parametrize("ppm", [150.0, 0.0])
def test_offset_mode_warns_on_a_trend_and_affine_recovers(ppm):
    d, traj = _sim(ppm)
    off = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
    trend = [w for w in off.warnings if "trend in time" in w]
    assert bool(trend) == (ppm != 0.0)
    assert off.metrics["clock_drift_ppm"] is None and off.metrics["clock_model"] == "offset"
    aff = evaluate(traj, d.gps, EvaluateConfig(frame_step=3, sync=SyncConfig(clock="affine")))
    # the bounds (for 20 min; this drive is 400 s, so its intervals are ~3x wider)
    assert abs(aff.metrics["clock_drift_ppm"] - ppm) < 20.0
    assert abs(aff.sync.offset_s - d.offset_s) < 0.010
    lo, hi = aff.metrics["offset_ci_s"]
    assert hi - lo < 0.05
    # georeferencing uses g = tau + (1 + rho) t_cam: the frames' true GPS times
    t_true = d.offset_s + (1 + 1e-6 * ppm) * traj.timestamps_s
    assert np.max(np.abs(aff.gps_time_s(traj.timestamps_s) - t_true)) < 0.015
