"""Simulator motion model: geometry of the path, speed profile and camera axes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from geovo.errors import ConfigError
from geovo.sim.config import MotionConfig, RigConfig
from geovo.sim.motion import frame_count, make_motion, relative_poses


def _rng() -> np.random.Generator:
    return np.random.default_rng(0)


def test_straight_drive_follows_heading_at_constant_speed():
    cfg = MotionConfig(kind="straight", length_m=170.0, speed_kmh=50.0, heading_deg=60.0)
    m = make_motion(cfg, RigConfig(), _rng())
    # 170 m at 50 km/h = 12.24 s exactly (no speed variation)
    assert m.duration_s == pytest.approx(170.0 / (50 / 3.6), rel=1e-9)
    t = np.linspace(0, m.duration_s, 7)
    p = m.poses(t)
    # compass 60 deg = east-north-east: direction (sin 60, cos 60) in (east, north)
    direction = np.array([math.sin(math.radians(60)), math.cos(math.radians(60)), 0.0])
    expected = (50 / 3.6) * t[:, None] * direction + np.array([0, 0, 1.5])
    # the path is integrated on a 5 cm grid: positions are exact to float precision on a line
    np.testing.assert_allclose(p[:, :3, 3], expected, atol=1e-6)
    # camera z (forward) = direction of travel, y (down) = -up, x = right of travel
    np.testing.assert_allclose(p[:, :3, 2], np.tile(direction, (7, 1)), atol=1e-12)
    np.testing.assert_allclose(p[:, :3, 1], np.tile([0, 0, -1.0], (7, 1)), atol=1e-12)
    right = np.cross(direction, [0, 0, 1.0])
    np.testing.assert_allclose(p[:, :3, 0], np.tile(right, (7, 1)), atol=1e-12)


def test_turns_change_heading_by_the_configured_angles():
    cfg = MotionConfig(kind="turns", length_m=400.0, turn_radius_m=25.0,
                       turn_angles_deg=(90.0, -45.0), straight_m=30.0, heading_deg=0.0)
    m = make_motion(cfg, RigConfig(), _rng())
    s_after_first = 25.0 * math.pi / 2 + 1.0  # inside the straight after the first turn
    th = np.interp(s_after_first, m.s_grid_m, m.heading_grid_rad)
    # heading starts north (math angle 90 deg), a left turn of 90 deg points west (180 deg)
    assert math.degrees(th) == pytest.approx(180.0, abs=0.01)
    s_after_second = 25.0 * math.pi / 2 + 30.0 + 25.0 * math.pi / 4 + 1.0
    th2 = np.interp(s_after_second, m.s_grid_m, m.heading_grid_rad)
    assert math.degrees(th2) == pytest.approx(135.0, abs=0.01)
    # a quarter circle of radius 25 m moves the car 25 m north and 25 m west
    i = np.searchsorted(m.s_grid_m, 25.0 * math.pi / 2)
    np.testing.assert_allclose(m.xy_grid_m[i], [-25.0, 25.0], atol=0.05)


def test_speed_variation_keeps_speed_positive_and_distance_consistent():
    cfg = MotionConfig(length_m=None, duration_s=60.0, speed_kmh=50.0, speed_variation=0.4)
    m = make_motion(cfg, RigConfig(), _rng())
    t = np.linspace(-5, 60, 6501)
    v = m.speed_at(t)
    assert v.min() >= (50 / 3.6) * 0.6 - 1e-9
    # closed-form distance must integrate the speed (trapezoid on a 10 ms grid: err < 1 mm)
    s_num = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    np.testing.assert_allclose(m.distance_m(t) - m.distance_m(t[0]), s_num, atol=1e-3)


def test_poses_are_rotations_and_relative_poses_start_at_identity():
    cfg = MotionConfig(kind="turns", jitter_pitch_deg=0.5, jitter_roll_deg=0.5)
    m = make_motion(cfg, RigConfig(), _rng())
    p = m.poses(np.linspace(0, m.duration_s, 50))
    r = p[:, :3, :3]
    np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.tile(np.eye(3), (50, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    rel = relative_poses(p)
    np.testing.assert_allclose(rel[0], np.eye(4), atol=1e-12)


def test_frame_count_and_short_drive():
    assert frame_count(12.24, 25.0) == 307  # frames at 0, 0.04, ..., 12.24 s
    with pytest.raises(ConfigError, match="at least 2"):
        frame_count(0.01, 25.0)


def test_heading_equals_the_plain_sum_over_pieces():
    """The linear-time heading is the plain loop over every piece, bit for bit (the loop is
    the definition: theta0 + sum_i k_i clip(s - start_i, 0, L_i)), also on piece starts and
    outside the path, where rounding of the starts could make two terms partial."""
    from geovo.sim.motion import _heading_function

    rng = np.random.default_rng(7)
    for _ in range(20):
        n = int(rng.integers(1, 200))
        pieces = [(float(rng.choice([0.05, 1 / 30, rng.uniform(0.05, 150.0)])),
                   float(rng.choice([0.0, rng.normal() / 20]))) for _ in range(n)]
        theta0 = float(rng.uniform(-3, 3))
        total = sum(p[0] for p in pieces)
        s = np.concatenate([rng.uniform(-2.0, total + 5.0, 500),
                            np.cumsum([0.0] + [p[0] for p in pieces]),
                            np.arange(0.0, total, 0.05)])
        plain = np.full(s.shape, theta0)
        start = 0.0
        for length, k in pieces:
            plain += k * np.clip(s - start, 0.0, length)
            start += length
        assert np.array_equal(_heading_function(pieces, theta0)(s), plain)
