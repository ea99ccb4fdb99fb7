"""align_auto (issue 10): conditioned window, robust position fit, rotation interval."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from align_bounds import rotation_ci_bounds_deg
from geovo import align
from geovo.config import AlignConfig, EvaluateConfig
from geovo.evaluation import evaluate
from geovo.sim.config import DriveConfig, GpsConfig, MotionConfig, RenderConfig
from geovo.sim.drive import simulate_drive
from geovo.types import Trajectory

LEVER_M = (0.0, -0.5, -1.2)  # antenna 0.5 m above and 1.2 m behind the camera: |l| = 1.30 m


def turn_drive(seed: int, *, noise: bool = True, lever=LEVER_M, length_m: float = 300.0,
               turn_deg: float = 50.0) -> DriveConfig:
    """The issue's rotation case: straight start, one turn in the middle, consumer GPS."""
    arc = math.radians(turn_deg) * 25.0
    gps = (GpsConfig(bias_sigma_m=1.0, error_correlation_s=30.0, jitter_sigma_m=0.3,
                     vertical_factor=1.5, lever_arm_m=lever) if noise else
           GpsConfig(error_sigma_m=(0.0, 0.0), jitter_sigma_m=0.0, dropped_fixes=0,
                     lever_arm_m=lever))
    return DriveConfig(
        seed=seed,
        motion=MotionConfig(kind="turns", length_m=length_m,
                            start_straight_m=length_m / 2 - arc / 2, turn_angles_deg=(turn_deg,),
                            straight_m=10_000, speed_kmh=40,
                            speed_variation=0.4, jitter_pitch_deg=0.1, jitter_roll_deg=0.1),
        gps=gps, render=RenderConfig(enabled=False),
    )


def _true_traj(d) -> Trajectory:
    return Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])


def _err_deg(res, d) -> float:
    return align.rotation_errors_deg(res.alignment.rotation, d.rotation_vo_to_enu)[0]


def _track(n_straight: int, n_turn: int, step_m: float = 8.0) -> np.ndarray:
    """Level 1 Hz track: straight east, then a left turn of 90 deg over n_turn intervals."""
    heading = np.concatenate([np.zeros(n_straight), np.linspace(0, np.pi / 2, n_turn)])
    d = step_m * np.column_stack([np.cos(heading), np.sin(heading), np.zeros(heading.size)])
    return np.vstack([np.zeros(3), np.cumsum(d, axis=0)])


def test_window_is_first_one_that_turns():
    gps = _track(10, 6)
    valid = np.ones(len(gps) - 1, dtype=bool)
    i, j = align.find_window(gps, valid, 20.0, 30.0, 60)
    # heading of interval k (k >= 10) is (k - 10) * 18 deg: 20 deg is first exceeded at k = 12
    assert (i, j) == (0, 12)
    # a window may not be longer than max_intervals: with 8 the first qualifying start is 5
    assert align.find_window(gps, valid, 20.0, 30.0, 8) == (5, 12)
    assert align.find_window(_track(20, 0), np.ones(20, dtype=bool), 20.0, 30.0, 60) is None


def test_low_speed_intervals_do_not_count():
    gps = _track(10, 6)
    valid = np.ones(len(gps) - 1, dtype=bool)
    valid[10:] = False  # the turn driven "below the low-speed threshold"
    assert align.find_window(gps, valid, 20.0, 30.0, 60) is None


def test_noise_free_rotation_is_exact_from_a_straight_start():
    rot = Rotation.from_euler("zyx", [130.0, 3.0, -2.0], degrees=True).as_matrix()
    gps = _track(10, 6)
    vo = (gps - [5.0, -2.0, 1.0]) @ rot  # gps = rot @ vo + t
    a = align.align_auto(vo, gps, cfg=AlignConfig(bootstrap_samples=50))
    assert a.window == (0, 12)
    # an exact fit leaves only solver round-off (xtol 1e-8 on a 1e-2 rad scale)
    assert align.rotation_errors_deg(a.rotation, rot)[0] < 1e-5
    np.testing.assert_allclose(a.apply(vo), gps, atol=1e-5)
    # the paper's first-n on the same data: 4 collinear increments, flagged degenerate
    assert align.align_first_n(vo, gps).degenerate


def test_straight_drive_warns_poorly_conditioned():
    gps = _track(30, 0) + np.random.default_rng(0).normal(0, 0.3, (31, 3))
    vo = _track(30, 0)
    a = align.align_auto(vo, gps, cfg=AlignConfig(bootstrap_samples=100))
    assert a.degenerate
    text = " ".join(a.warnings)
    assert "no well-conditioned window" in text and "poorly conditioned" in text


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auto_on_consumer_gps_beats_first_n_and_covers(seed):
    """A fast slice of the benchmark: 300 m, straight start, 1 m bias / 0.3 m white GPS."""
    d = simulate_drive(turn_drive(seed))
    traj = _true_traj(d)
    auto = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
    first = evaluate(traj, d.gps, EvaluateConfig(frame_step=3, align=AlignConfig(method="first-n")))
    e_auto = _err_deg(auto, d)
    # 3 deg: the worst case over 20 seeds (bench_alignment.py has the statistics)
    assert e_auto < 3.0
    assert e_auto < _err_deg(first, d)
    assert e_auto <= auto.metrics["align_rotation_ci_deg"]
    m = auto.metrics
    # the interval is as wide as the simulated GPS error model (= the configured one: 1 m
    # Gauss-Markov bias over 30 s, 0.3 m white, heights x 1.5, HDOP scaling) makes it over
    # the fitted stretch, not any width that contains the error; the bias sigma is the
    # larger of the configured one and the residuals' RMS, as align_auto documents
    i0, j = m["align_stretch"]
    fit = slice(i0, j + 2)  # intervals i0..j join fixes i0..j+1
    q = auto.vo_at_gps_aligned_m[fit]
    g = auto.gps_local_m[auto.overlap][fit]
    hdop = auto.gps.hdop[auto.overlap][fit]
    sigma_b = max(1.0, float(np.sqrt(np.mean((g - q)[:, :2] ** 2))))
    lo, hi = rotation_ci_bounds_deg(q, auto.gps_times_overlap_s[fit], sigma_b, 30.0, 0.3, 1.5,
                                    gls=False, rel=hdop / np.median(auto.gps.hdop[auto.overlap]))
    assert 0.8 * lo <= m["align_rotation_ci_deg"] <= 1.2 * hi
    assert m["align_window"][0] == 0 and m["align_stretch"][1] >= m["align_window"][1]
    assert abs(m["align_heading_deg"] - align.heading_of(d.rotation_vo_to_enu)) < 3.0
    assert m["align_tilt_deg"] < 3.0  # the simulated camera is level up to 0.1 deg jitter


def test_lever_arm_is_applied_before_comparison():
    """Noise-free GPS of an antenna 1.3 m from the camera: given, the fit is exact."""
    d = simulate_drive(turn_drive(0, noise=False, turn_deg=90.0))
    traj = _true_traj(d)
    without = evaluate(traj, d.gps, EvaluateConfig(frame_step=3))
    given = evaluate(traj, d.gps, EvaluateConfig(frame_step=3, lever_arm_m=LEVER_M))
    # noise-free: what is left is linear interpolation between 8.3 Hz key-frames in the turn
    assert given.metrics["ape_auto_rmse_m"] < 0.05
    assert without.metrics["ape_auto_rmse_m"] > 5 * given.metrics["ape_auto_rmse_m"]
    assert _err_deg(given, d) < 0.05
    assert _err_deg(given, d) < _err_deg(without, d)
