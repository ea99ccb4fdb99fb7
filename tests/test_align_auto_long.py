"""auto never loses badly to a plain rigid fit (issue 20, point 1): a long drive whose start
window is a chicane followed by 600 m of straight road, under consumer GPS noise."""

from __future__ import annotations

import numpy as np
import pytest

from geovo import align
from geovo.sim.gps_noise import gps_error_enu


def _long_drive(seed: int, n: int = 1800):
    """30 min at 10 m/s, 1 Hz: a chicane (+25 deg and back: ~10 m lateral lever, so the roll
    about the driving direction is weakly seen), 600 m straight, then random turns; GPS with
    a 1.5 m Gauss-Markov bias (30 s), 0.3 m white, heights x1.5; the pseudo-VO is the truth
    with 0.02 % scale and 0.02 deg of yaw drift, in the frame-0 camera frame looking east."""
    rng = np.random.default_rng(seed)
    head = np.zeros(n - 1)
    head[20:25] = np.radians(np.linspace(5, 25, 5))
    head[25:30] = np.radians(np.linspace(20, 0, 5))
    rate = np.radians(rng.normal(0, 4.0, n - 1))
    rate[:90] = 0.0
    head[90:] = np.cumsum(rate[90:])
    step = np.column_stack([10 * np.cos(head), 10 * np.sin(head),
                            0.3 * np.sin(np.arange(n - 1) / 60.0)])
    truth = np.vstack([np.zeros(3), np.cumsum(step, axis=0)])
    t = np.arange(n, dtype=float)
    gps = truth + gps_error_enu(t, 1.5, 30.0, 0.3, 1.5, rng)
    yaw = np.radians(0.02) * t / t[-1]
    c, s = np.cos(yaw), np.sin(yaw)
    rel = truth - truth[0]
    level = 1.0002 * np.column_stack([c * rel[:, 0] - s * rel[:, 1],
                                      s * rel[:, 0] + c * rel[:, 1], rel[:, 2]])
    east = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # forward -> east
    vo = level @ (east @ align.CAMERA_TO_LEVEL)  # rows R^T p: VO in the camera frame
    return t, vo, gps


def _ape(a: align.Alignment, vo: np.ndarray, gps: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a.apply(vo) - gps) ** 2, axis=1))))


@pytest.mark.parametrize("seed", [0, 1])
def test_auto_on_a_long_drive_stays_within_125_percent_of_se3(seed):
    t, vo, gps = _long_drive(seed)
    auto = align.align_auto(vo, gps, t_s=t, cfg=align.AlignConfig(bootstrap_samples=200))
    se3 = align.umeyama(vo, gps, with_scale=False)
    # se3 is the least-squares minimum of the APE over rigid transforms: auto >= se3, and the
    # issue's acceptance bound is 1.25x
    assert _ape(se3, vo, gps) <= _ape(auto, vo, gps) <= 1.25 * _ape(se3, vo, gps)
    assert auto.auto_path == "grown"
    assert any("grew to intervals" in w for w in auto.warnings)
    # the chicane alone (the old auto: window stretch of 300 m) tilts by degrees; the check
    # that this case can fail: the 300 m stretch's own fit is far worse than se3
    i0, j0 = auto.window
    e = int(np.flatnonzero(np.cumsum(np.linalg.norm(np.diff(gps, axis=0), axis=1)) >= 300)[0])
    short = align.umeyama(vo[i0:e + 2], gps[i0:e + 2], with_scale=False)
    assert _ape(short, vo, gps) > 5.0 * _ape(se3, vo, gps)


def test_a_straight_drive_falls_back_to_level_and_yaw():
    # straight and level: the roll about the driving direction is not observable at all
    n = 200
    t = np.arange(n, dtype=float)
    truth = np.column_stack([10.0 * t, np.zeros(n), np.zeros(n)])
    rng = np.random.default_rng(3)
    gps = truth + gps_error_enu(t, 1.0, 30.0, 0.3, 1.5, rng)
    east = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    vo = truth @ (east @ align.CAMERA_TO_LEVEL)
    auto = align.align_auto(vo, gps, t_s=t, cfg=align.AlignConfig(bootstrap_samples=200))
    assert auto.auto_path == "level-yaw"
    assert any("fell back to a levelled camera and a yaw fit" in w for w in auto.warnings)
    yaw = align.align_yaw(vo, gps)
    np.testing.assert_allclose(auto.rotation, yaw.rotation, atol=1e-12)  # the same fit


def _laps(seed: int, yaw_drift_deg: float, n: int = 1800):
    """30 min at 10 m/s, 1 Hz, round a 400 m square block (4.5 laps): a compact drive, so a
    stretch of one lap is already conditioned (rotation CI x the track's radius < 2 sigma).
    GPS as in _long_drive but a 1 m bias; the pseudo-VO is the truth (yaw_drift_deg of heading
    drift over the drive) in the frame-0 camera frame looking east. Returns t, vo, gps, truth."""
    rng = np.random.default_rng(seed)
    s = 10.0 * np.arange(n - 1)
    head = np.radians(90.0) * np.floor(s / 400.0)  # a left corner every 400 m
    step = np.column_stack([10 * np.cos(head), 10 * np.sin(head),
                            0.3 * np.sin(np.arange(n - 1) / 60.0)])
    truth = np.vstack([np.zeros(3), np.cumsum(step, axis=0)])
    t = np.arange(n, dtype=float)
    gps = truth + gps_error_enu(t, 1.0, 30.0, 0.3, 1.5, rng)
    yaw = np.radians(yaw_drift_deg) * t / t[-1]
    c, s_ = np.cos(yaw), np.sin(yaw)
    level = np.column_stack([c * truth[:, 0] - s_ * truth[:, 1],
                             s_ * truth[:, 0] + c * truth[:, 1], truth[:, 2]])
    east = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    return t, level @ (east @ align.CAMERA_TO_LEVEL), gps, truth


@pytest.mark.parametrize("seed", [0, 1])
def test_a_grown_stretch_takes_the_whole_overlap_when_the_vo_agrees_with_the_gps(seed):
    # Before the fix the stretch stopped at the first conditioned length (~1 lap, fixes
    # 0..331 of 1800) and auto's APE against the truth was 2.1x (seed 0) and 2.9x (seed 1)
    # se3's: the GPS bias averaged over 5 minutes instead of 30.
    t, vo, gps, truth = _laps(seed, yaw_drift_deg=0.0)
    auto = align.align_auto(vo, gps, t_s=t, cfg=align.AlignConfig(bootstrap_samples=200))
    se3 = align.umeyama(vo, gps, with_scale=False)
    assert auto.auto_path == "grown"
    assert auto.stretch == (0, len(t) - 2)  # intervals: the whole overlap
    # the acceptance bound, here against the truth (known in this construction)
    assert _ape(auto, vo, truth) <= 1.25 * _ape(se3, vo, truth)
    # the case can fail: a fit over the first lap alone (what auto used) is much worse
    lap = align.umeyama(vo[:333], gps[:333], with_scale=False)
    assert _ape(lap, vo, truth) > 1.5 * _ape(se3, vo, truth)


def test_a_drifting_vo_keeps_the_shorter_stretch():
    # 2 deg of heading drift over 18 km: ~tens of metres, far above the GPS error, so the
    # whole overlap does not agree with the GPS and auto keeps the first conditioned stretch
    t, vo, gps, _ = _laps(0, yaw_drift_deg=2.0)
    auto = align.align_auto(vo, gps, t_s=t, cfg=align.AlignConfig(bootstrap_samples=200))
    assert auto.auto_path == "grown"
    assert auto.stretch[0] == 0 and auto.stretch[1] < len(t) // 2
