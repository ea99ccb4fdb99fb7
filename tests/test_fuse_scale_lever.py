"""geovo.fuse: the VO scale state finds a known scale error within its sigma, and the lever
arm moves the fused camera by what the geometry of a turn predicts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from fuse_samples import drive
from geovo.config import FuseConfig
from geovo.fuse import fuse
from geovo.fuse.attitude import angle_diff_deg, heading_pitch_roll_deg

MODEL = FuseConfig(vo_noise="config", gps_sigma_m=0.5, bias_sigma_m=0.5, bias_tau_s=60.0)


def _fuse(d: dict, cfg: FuseConfig, lever=(0.0, 0.0, 0.0)):
    # the initial guess: the truth's first pose, 1 m off (only the initial guess)
    return fuse(d["traj"], d["gps"], d["timing"], d["truth_rot"][0], d["truth_p"][0] + 1.0, cfg,
                lever)


def _rmse_h(r, d) -> float:
    e = (r.key_poses[:, :3, 3] - d["truth_p"])[:, :2]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def test_scale_state_finds_a_known_scale_error():
    """A VO whose every step is 0.9x the truth: the scale state's estimate (true step / VO
    step = 1/0.9) at the middle key-frame, normalised by its own sigma, is N(0, 1) over
    independent drives when the covariance is honest: the sum of squares over 6 drives lies
    in chi-square(6)'s two-sided 99.8 % interval. And the scale state takes the scale error
    out of the fused positions: closer to the truth than without it on every drive."""
    n = 6
    z2 = []
    cfg = MODEL.model_copy(update={"estimate_scale": True})
    for seed in range(n):
        d = drive(seed, duration_s=20.0, yaw_rate_dps=4.0, vo_scale=0.9)
        r = _fuse(d, cfg)
        k = len(r.key_t_cam_s) // 2
        z2.append(((r.key_vo_scale[k] - 1.0 / 0.9) / r.key_vo_scale_sigma[k]) ** 2)
        # metrics.json's value: the mean over the steps, weighted by the VO's step lengths
        steps_m = np.linalg.norm(np.diff(d["traj"].positions_m, axis=0), axis=1)
        assert r.metrics["fused_vo_scale"] == pytest.approx(
            np.average(r.key_vo_scale[:-1], weights=steps_m), rel=1e-12)
        assert r.metrics["fused_vo_scale_sigma"] > 0
        without = _fuse(d, MODEL.model_copy(update={"estimate_scale": False}))
        assert "fused_vo_scale" not in without.metrics
        assert _rmse_h(r, d) < _rmse_h(without, d), seed
    lo, hi = chi2.ppf([0.001, 0.999], n)
    assert lo < sum(z2) < hi, (sum(z2), lo, hi)


def test_scale_state_leaves_a_true_scale_alone():
    """With a VO of the right scale the state stays at 1 within 3 sigma."""
    d = drive(11, duration_s=30.0, yaw_rate_dps=4.0)
    r = _fuse(d, MODEL.model_copy(update={"estimate_scale": True}))
    m = r.metrics
    assert abs(m["fused_vo_scale"] - 1.0) < 3 * m["fused_vo_scale_sigma"], m


def test_lever_arm_moves_the_fused_camera_as_the_turn_predicts():
    """The antenna 1.3 m ahead of the camera and 0.5 m above it, on a steady 19 deg/s right
    turn at 10 m/s (radius v / omega = 30.2 m), white GPS noise only. Told the lever arm,
    the fusion puts the camera on the truth; told zero, it puts the camera where the
    antenna is: 1.3 m ahead on average (in the true camera's own frame) and turned by
    atan(omega l / v) = 2.46 deg, the angle by which the antenna's circle leads the
    camera's (METHOD §8). Tolerances: 0.5 m white noise on ~30 fixes averages to ~0.1 m and
    ~0.1 deg on this circle; the bounds are 1.5-3x that."""
    omega, v, ahead = 19.0, 10.0, 1.3
    lever = (0.0, -0.5, ahead)  # camera x right, y down, z forward
    d = drive(2, duration_s=30.0, speed_mps=v, yaw_rate_dps=omega, bias_m=0.0, white_m=0.5,
              lever_arm_m=lever)
    cfg = MODEL.model_copy(update={"bias_sigma_m": 0.0})
    right = _fuse(d, cfg, lever)
    zero = _fuse(d, cfg)
    h_true, _, _ = heading_pitch_roll_deg(d["truth_rot"])
    predicted_deg = math.degrees(math.atan(math.radians(omega) * ahead / v))
    for r, fwd, dh in ((right, 0.0, 0.0), (zero, ahead, predicted_deg)):
        e = r.key_poses[:, :3, 3] - d["truth_p"]
        e_cam = np.einsum("nji,nj->ni", d["truth_rot"], e)  # in the true camera's axes
        assert abs(e_cam[:, 2].mean() - fwd) < 0.15, (fwd, e_cam.mean(axis=0))
        assert abs(e_cam[:, 0].mean()) < 0.15, e_cam.mean(axis=0)
        h, _, _ = heading_pitch_roll_deg(r.key_poses[:, :3, :3])
        assert abs(angle_diff_deg(h, h_true).mean() - dh) < 0.3, (dh, angle_diff_deg(h, h_true))
    assert _rmse_h(right, d) < 0.3 < ahead - 0.15 < _rmse_h(zero, d)


def test_a_collapsing_vo_gives_way_to_the_gps():
    """A VO whose translation collapses to 0.1x for 3 s (25 steps: 34 m of driving it does
    not see), as the simulator's VO does in far scenes. Noise that grows with the VO's own
    (short) steps makes those steps look precise: the fused track follows the VO and misses
    by more than a third of the 34 m. With the noise growing with the GPS's distance
    (vo_step_from_gps) and the VO factors under a Huber kernel, the GPS wins there: under a
    quarter of it, and the rest of the drive stays near its GPS-white-noise level (< 1.5 m;
    1.1 m measured on 3 seeds)."""
    from geovo.types import Trajectory

    d = drive(1, duration_s=30.0, yaw_rate_dps=3.0, a_t=0.1)
    rel = np.linalg.inv(d["traj"].poses[:-1]) @ d["traj"].poses[1:]
    lost = float(np.sum(0.9 * np.linalg.norm(rel[100:125, :3, 3], axis=1)))
    rel[100:125, :3, 3] *= 0.1
    poses = [np.eye(4)]
    for m in rel:
        poses.append(poses[-1] @ m)
    d["traj"] = Trajectory(np.stack(poses), d["traj"].timestamps_s)
    cfg = MODEL.model_copy(update={"vo_sigma_t_per_m": 0.1})
    errs = {}
    for name, upd in (("plain", {"vo_step_from_gps": False}),
                      ("robust", {"vo_step_from_gps": True, "vo_huber_k": 1.345})):
        r = _fuse(d, cfg.model_copy(update=upd))
        errs[name] = np.linalg.norm((r.key_poses[:, :3, 3] - d["truth_p"])[:, :2], axis=1)
    assert errs["plain"][95:130].max() > lost / 3, (errs["plain"][95:130].max(), lost)
    assert errs["robust"][95:130].max() < lost / 4, (errs["robust"][95:130].max(), lost)
    assert np.sqrt(np.mean(errs["robust"][:90] ** 2)) < 1.5
