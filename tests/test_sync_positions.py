"""Affine clock refined on positions (geovo.sync_positions, issue 10)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import binom

from geovo import sync, sync_positions
from geovo.errors import SyncError

OMEGAS = 2 * np.pi / np.array([23.0, 41.0, 67.0])
ROT_VO = Rotation.from_euler("zyx", [40.0, 3.0, -80.0], degrees=True).as_matrix()
T_VO = np.array([5.0, -2.0, 1.0])


def dist_m(s):
    """Stop-and-go travelled distance: speed 8 (1 + 0.8 mean(sin w s)) m/s (closed form)."""
    s = np.asarray(s, dtype=float)[..., None]
    return 8.0 * (s[..., 0] + 0.8 * np.mean((1 - np.cos(OMEGAS * s)) / OMEGAS, axis=-1))


def speed_mps(s):
    return 8.0 * (1 + 0.8 * np.mean(np.sin(OMEGAS * np.asarray(s, float)[..., None]), axis=-1))


def path_m(s):
    """A winding planar road, (..., 3), at true time s."""
    d = dist_m(s)
    return np.stack([d, 20.0 * np.sin(d / 50.0), np.zeros_like(d)], axis=-1)


def path_velocity(s):
    d, v = dist_m(s), speed_mps(s)
    return np.stack([v, 0.4 * np.cos(d / 50.0) * v, np.zeros_like(d)], axis=-1)


def drive(duration_s, tau_s, rho, rng=None, white_m=0.0, bias_m=0.0, bias_tau_s=30.0,
          vo_dt_s=0.1):
    """VO on the camera clock in its own rotated frame, 1 Hz GPS with white + AR(1) noise."""
    t_cam = np.arange(0.0, duration_s, vo_dt_s)
    vo = path_m((1 + rho) * t_cam) @ ROT_VO.T + T_VO  # true time of a frame: (1 + rho) t_cam
    g = np.arange(np.ceil(tau_s), tau_s + (1 + rho) * duration_s)
    gps = path_m(g - tau_s)
    if white_m:
        gps = gps + white_m * rng.standard_normal(gps.shape)
    if bias_m:
        phi = np.exp(-1.0 / bias_tau_s)
        b = np.zeros_like(gps)
        b[0] = bias_m * rng.standard_normal(3)
        for i in range(1, g.size):
            b[i] = phi * b[i - 1] + bias_m * np.sqrt(1 - phi**2) * rng.standard_normal(3)
        gps = gps + b
    return t_cam, vo, g, gps


def cramer_rao_ppm(g, tau_s, window_s, white_m, fit):
    """SE of rho [ppm] for white noise, from the linearised full model written out here.

    Unknowns: the offset, rho, and per window a rotation vector and a translation. At the
    truth (GPS frame, R_w = I) d r_i / d a = -v_i, d r_i / d rho = -v_i (t_i - t_mid),
    d r_i / d theta_w = -[q_i]x (q_i about the window centroid), d r_i / d T_w = I; the
    covariance is white_m^2 (J'J)^-1 and the rate is its second diagonal element.
    """
    tc = g - tau_s
    inside = (tc >= 1.0) & (tc <= tc[-1] - 1.0)
    g_in = g[inside]
    ids = sync_positions.window_ids(g_in, window_s)
    s = g_in - tau_s
    v, q = path_velocity(s), path_m(s)
    n_w = int(ids[-1]) + 1
    jac = np.zeros((g_in.size, 3, 2 + 6 * n_w))
    jac[:, :, 0] = -v
    jac[:, :, 1] = -v * (s - fit.t_mid_s)[:, None] * 1e-6  # per ppm
    for w in range(n_w):
        m = ids == w
        qc = q[m] - q[m].mean(axis=0)
        cross = np.zeros((m.sum(), 3, 3))
        cross[:, 0, 1], cross[:, 0, 2] = -qc[:, 2], qc[:, 1]
        cross[:, 1, 0], cross[:, 1, 2] = qc[:, 2], -qc[:, 0]
        cross[:, 2, 0], cross[:, 2, 1] = -qc[:, 1], qc[:, 0]
        jac[m, :, 2 + 6 * w: 5 + 6 * w] = cross
        jac[m, :, 5 + 6 * w: 8 + 6 * w] = np.eye(3)
    jm = jac.reshape(-1, jac.shape[-1])
    cov = white_m**2 * np.linalg.pinv(jm.T @ jm)
    return float(np.sqrt(cov[1, 1])), float(np.sqrt(cov[0, 0]))


def test_noise_free_recovers_the_clock_exactly():
    # VO every 0.02 s: linear interpolation is off by <= a dt^2 / 8 ~ 0.1 mm, i.e. < 0.1 ms
    # of time at the lowest speed (1.6 m/s); the estimate may be off by no more than that
    t, vo, g, gps = drive(900.0, 5.3, 60e-6, vo_dt_s=0.02)
    fit = sync_positions.refine_clock_positions(t, vo, g, gps, 5.33, 20e-6)
    assert abs(fit.drift_ppm - 60.0) < 0.1
    assert abs(fit.offset_s - 5.3) < 1e-4
    assert fit.n_windows == 7 and fit.model == "rigid"


def test_white_noise_error_within_four_cramer_rao_sigmas():
    """0.5 m white noise: |error| < 4 SE, SE from the linearised model (not the code's CI).

    P(|N(0,1)| > 4) = 6e-5, so a correct estimator fails this once in ~15,000 runs.
    """
    rng = np.random.default_rng(3)
    t, vo, g, gps = drive(900.0, 5.3, 60e-6, rng, white_m=0.5)
    ds0 = sync.estimate_offset(t, vo, g, gps)
    ds = sync.estimate_offset_affine(t, vo, g, gps, ds0.offset_s)
    fit = sync_positions.refine_clock_positions(t, vo, g, gps, ds.offset_s, ds.rate)
    se_ppm, se_mid_s = cramer_rao_ppm(g, 5.3, 120.0, 0.5, fit)
    assert abs(fit.drift_ppm - 60.0) < 4 * se_ppm
    assert abs(fit.offset_mid_s - (5.3 + 60e-6 * fit.t_mid_s)) < 4 * se_mid_s
    # and the position stage is the sharper one: Δs telescopes the white noise
    assert fit.rate_ci_ppm[1] - fit.rate_ci_ppm[0] < ds.rate_ci_ppm[1] - ds.rate_ci_ppm[0]


def test_interval_covers_under_correlated_gps_error():
    """20 seeds, white 0.3 m + Gauss-Markov 0.5 m, tau 30 s: >= 16 intervals hold the rate.

    For a calibrated 95 % interval P(<= 15 of 20) = binom.cdf(15, 20, 0.95) = 0.003.
    """
    assert binom.cdf(15, 20, 0.95) < 0.005
    rng = np.random.default_rng(7)
    inside_rate, inside_tau = 0, 0
    for _ in range(20):
        t, vo, g, gps = drive(600.0, 4.0, -40e-6, rng, white_m=0.3, bias_m=0.5)
        fit = sync_positions.refine_clock_positions(t, vo, g, gps, 4.02, -20e-6, window_s=60.0)
        inside_rate += fit.rate_ci_ppm[0] <= -40.0 <= fit.rate_ci_ppm[1]
        inside_tau += fit.offset_ci_s[0] <= 4.0 <= fit.offset_ci_s[1]
    assert inside_rate >= 16 and inside_tau >= 16


def test_yaw_model_and_bad_arguments():
    t, vo, g, gps = drive(600.0, 4.0, 30e-6)
    fit = sync_positions.refine_clock_positions(t, vo, g, gps, 4.0, 0.0, window_s=60.0,
                                                model="yaw")
    assert abs(fit.drift_ppm - 30.0) < 1.0 and fit.model == "yaw"
    with pytest.raises(SyncError, match="at least 4 windows"):
        sync_positions.refine_clock_positions(t, vo, g, gps, 4.0, 0.0, window_s=200.0)
    with pytest.raises(SyncError, match="one value per fix"):
        sync_positions.refine_clock_positions(t, vo, g, gps, 4.0, 0.0, sigma_rel=np.ones(3))


def _clock(rate_ppm, hw_ppm, tau=4.0, hw_tau=0.01):
    return sync.ClockFit(tau, 1e-6 * rate_ppm, 0.1, 100, (tau - hw_tau, tau + hw_tau),
                         (rate_ppm - hw_ppm, rate_ppm + hw_ppm), np.zeros(0), np.zeros(0),
                         "affine")


def _pos(rate_ppm, hw_ppm, tau=4.0, hw_tau=0.005):
    return sync_positions.PositionClockFit(
        tau, 1e-6 * rate_ppm, (tau - hw_tau, tau + hw_tau), (rate_ppm - hw_ppm, rate_ppm + hw_ppm),
        tau + 1e-6 * rate_ppm * 300.0, 300.0, 0.2, 600, 5, 120.0, "rigid")


def test_choose_clock_falls_back_with_a_reason():
    ds = _clock(50.0, 30.0)
    used, warn = sync_positions.choose_clock(ds, _pos(58.0, 6.0))
    assert used.stage == "positions" and used.drift_ppm == pytest.approx(58.0) and not warn
    assert used.n_windows == 5 and used.rate_curve_ppm is ds.rate_curve_ppm
    for pos, words in ((_pos(58.0, 40.0), "not narrower"), (_pos(150.0, 6.0), "disagrees"),
                       (_pos(58.0, 6.0, tau=4.5), "offset at the drive's middle")):
        used, warn = sync_positions.choose_clock(ds, pos)
        assert used.stage == "ds" and used.drift_ppm == pytest.approx(50.0)
        assert len(warn) == 1 and words in warn[0]
    used, warn = sync_positions.choose_clock(ds, replace(_pos(58.0, 6.0), at_bound=True))
    assert used.stage == "ds" and "edge of its search range" in warn[0]
    used, warn = sync_positions.choose_clock(ds, None, "too short")
    assert used.stage == "ds" and "too short" in warn[0]


def test_evaluate_cli_affine_writes_the_stage(tmp_path):
    """`--clock affine` on files: metrics.json says which stage gave the clock."""
    from geovo.config import EvaluateConfig, SyncConfig
    from geovo.evaluation import evaluate
    from geovo.io.gps import write_gpx
    from geovo.io.poses import write_kitti_poses
    from geovo.io.timestamps import write_frame_times
    from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
    from geovo.sim.drive import simulate_drive
    from geovo.types import Trajectory

    d = simulate_drive(DriveConfig(
        seed=2, motion=MotionConfig(kind="turns", length_m=None, duration_s=600.0, speed_kmh=30,
                                    speed_variation=0.9, speed_periods_s=(23.0, 41.0, 67.0),
                                    straight_m=150),
        gps=GpsConfig(bias_sigma_m=0.0, jitter_sigma_m=0.5, clock_drift_ppm=60.0),
        render=RenderConfig(enabled=False)))
    write_kitti_poses(tmp_path / "poses.txt",
                      Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices]))
    write_frame_times(tmp_path / "times.txt", d.frame_times_s)
    write_gpx(tmp_path / "gps.gpx", d.gps)

    out = tmp_path / "ev"
    r = subprocess.run([sys.executable, "-m", "geovo", "evaluate", "--poses",
                        tmp_path / "poses.txt", "--frame-times", tmp_path / "times.txt",
                        "--frame-step", "3", "--gps", tmp_path / "gps.gpx", "--clock", "affine",
                        "--clock-window", "60", "--out", out], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["clock_stage"] == "positions" and m["clock_windows"] == 10
    lo, hi = m["clock_drift_ci_ppm"]
    # the truth within two half widths (~4 sigma) of the estimate: a gross-error check only
    assert lo < m["clock_drift_ppm"] < hi and abs(m["clock_drift_ppm"] - 60.0) < hi - lo
    lo, hi = m["offset_ci_s"]
    assert lo < m["offset_s"] < hi and abs(m["offset_s"] - d.offset_s) < hi - lo
    assert "--clock-window" in subprocess.run(
        [sys.executable, "-m", "geovo", "evaluate", "--help"], capture_output=True,
        text=True).stdout
    # 600 s in 200 s windows: 3 windows, too few; the Δs stage stands and says why
    traj = Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])
    res = evaluate(traj, d.gps, EvaluateConfig(frame_step=3, sync=SyncConfig(
        clock="affine", clock_window_s=200.0)))
    assert res.metrics["clock_stage"] == "ds" and res.metrics["clock_windows"] is None
    assert any("position refinement could not run" in w for w in res.warnings)


@pytest.mark.parametrize("ppm", [150.0, 0.0])
def test_offset_mode_trend_warning_under_white_gps_noise(ppm):
    """0.5 m white GPS noise, 10 minutes: the Δs rate alone is too noisy to see 150 ppm
    (±40 ppm errors on 20 minutes, bench_alignment.py); the position stage's rate sees it
    (~17 ppm SE here, so 150 ppm is ~9 SE), and offset_s stays the Δs offset."""
    from geovo.config import EvaluateConfig
    from geovo.evaluation import evaluate
    from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
    from geovo.sim.drive import simulate_drive
    from geovo.types import Trajectory

    d = simulate_drive(DriveConfig(
        seed=5, motion=MotionConfig(kind="turns", length_m=None, duration_s=600.0, speed_kmh=30,
                                    speed_variation=0.9, speed_periods_s=(23.0, 41.0, 67.0),
                                    straight_m=150),
        gps=GpsConfig(bias_sigma_m=0.0, jitter_sigma_m=0.5, clock_drift_ppm=ppm),
        render=RenderConfig(enabled=False)))
    traj = Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])
    res = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
    trend = [w for w in res.warnings if "trend in time" in w]
    assert bool(trend) == (ppm != 0.0)
    assert all("position residuals" in w for w in trend)
    ds = sync.estimate_offset(traj.timestamps_s, traj.positions_m, d.gps.t_s, res.gps_local_m)
    assert res.metrics["clock_model"] == "offset" and res.metrics["offset_s"] == ds.offset_s
