"""Tests of geovo.align: first-N rotation, degeneracy, Umeyama vs evo, yaw-only."""

from __future__ import annotations

import numpy as np
import pytest
from evo.core.geometry import umeyama_alignment
from scipy.spatial.transform import Rotation

from geovo.align import CAMERA_TO_LEVEL, align, align_first_n, align_yaw, umeyama
from geovo.config import AlignConfig
from geovo.errors import AlignmentError


def _turning_path(n: int = 40, seed: int = 0) -> np.ndarray:
    """GPS-frame positions at 1 Hz along a path that turns and climbs from the start."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=float)
    heading = 0.25 * t + 0.3 * np.sin(t / 3.0)
    speed = 8.0 + 2.0 * np.sin(t / 5.0)
    step = np.stack([speed * np.cos(heading), speed * np.sin(heading),
                     0.5 * np.cos(t / 4.0)], axis=1)
    return np.cumsum(step, axis=0) + rng.normal(0, 50, 3)


def _to_vo(gps: np.ndarray, r: np.ndarray, t: np.ndarray, s: float = 1.0) -> np.ndarray:
    """VO positions such that gps = s R vo + t exactly."""
    return (gps - t) @ r / s


@pytest.mark.parametrize("seed", range(5))
def test_first_n_recovers_random_rotation_noise_free(seed):
    rng = np.random.default_rng(seed)
    gps = _turning_path(seed=seed)
    r = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(0, 30, 3)
    vo = _to_vo(gps, r, t)
    a = align_first_n(vo, gps, n=4)
    err_deg = np.degrees(Rotation.from_matrix(a.rotation.T @ r).magnitude())
    assert err_deg < 0.1
    assert not a.degenerate and a.warnings == []
    # T = p_gps(0) - R p_vo(0): with the exact R, every point maps onto the GPS
    np.testing.assert_allclose(a.apply(vo), gps, atol=1e-6)
    assert a.rotation_deg == pytest.approx(np.degrees(Rotation.from_matrix(r).magnitude()))


def test_first_n_uses_window_start_for_translation():
    rng = np.random.default_rng(7)
    gps = _turning_path()
    r = Rotation.random(random_state=rng).as_matrix()
    vo = _to_vo(gps, r, np.array([5.0, -3.0, 2.0]))
    a = align_first_n(vo, gps, n=4, start=12)
    np.testing.assert_allclose(a.apply(vo[12:13]), gps[12:13], atol=1e-9)


@pytest.mark.parametrize("n", [2, 3, 6])
def test_first_n_other_window_sizes(n):
    rng = np.random.default_rng(n)
    gps = _turning_path()
    r = Rotation.random(random_state=rng).as_matrix()
    a = align_first_n(_to_vo(gps, r, np.zeros(3)), gps, n=n)
    assert np.degrees(Rotation.from_matrix(a.rotation.T @ r).magnitude()) < 0.1
    assert not a.degenerate


def test_straight_start_is_degenerate_and_turning_start_is_not():
    gps = _turning_path()
    straight = np.cumsum(np.tile([[6.0, 2.0, 0.1]], (10, 1)), axis=0)
    # a straight first part (with 1 cm lateral wiggle, < 3 deg) then the turning path
    straight[:, 1] += 0.01 * (-1.0) ** np.arange(10)
    path = np.vstack([straight, straight[-1] + _turning_path()[1:] - _turning_path()[0]])
    r = Rotation.from_euler("xyz", [10, -40, 70], degrees=True).as_matrix()
    vo = _to_vo(path, r, np.zeros(3))
    a = align_first_n(vo, path, n=4, start=0)
    assert a.degenerate
    assert any("--align-n" in w and "start interval" in w for w in a.warnings)
    b = align_first_n(vo, path, n=4, start=12)
    assert not b.degenerate
    c = align_first_n(_to_vo(gps, r, np.zeros(3)), gps, n=4)
    assert not c.degenerate


def test_exactly_collinear_still_returns_flagged_rotation():
    gps = np.outer(np.arange(6.0), [3.0, 4.0, 0.0])
    r = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    vo = _to_vo(gps, r, np.zeros(3))
    a = align_first_n(vo, gps, n=4)
    assert a.degenerate
    # the driving direction itself is still mapped correctly
    d = a.rotation @ (vo[1] - vo[0])
    np.testing.assert_allclose(d, gps[1] - gps[0], atol=1e-9)


def test_zero_length_increments_are_skipped():
    rng = np.random.default_rng(2)
    gps = _turning_path()
    gps = np.insert(gps, 1, gps[1], axis=0)  # a stop: interval 1 has zero length
    r = Rotation.random(random_state=rng).as_matrix()
    vo = _to_vo(gps, r, np.zeros(3))
    a = align_first_n(vo, gps, n=4)
    assert np.degrees(Rotation.from_matrix(a.rotation.T @ r).magnitude()) < 0.1


def test_too_few_points_raise_alignment_error():
    gps = _turning_path(4)
    with pytest.raises(AlignmentError, match="at least 5 matched GPS fixes"):
        align_first_n(gps, gps, n=4)
    still = np.zeros((8, 3))
    with pytest.raises(AlignmentError, match="non-zero increments"):
        align_first_n(still, still, n=4)


@pytest.mark.parametrize("with_scale", [False, True])
def test_umeyama_equals_evo(with_scale):
    rng = np.random.default_rng(5)
    gps = _turning_path(60)
    r = Rotation.random(random_state=rng).as_matrix()
    vo = _to_vo(gps, r, rng.normal(0, 20, 3), s=1.7) + rng.normal(0, 0.3, gps.shape)
    a = umeyama(vo, gps, with_scale)
    r_e, t_e, s_e = umeyama_alignment(vo.T, gps.T, with_scale)
    np.testing.assert_allclose(a.rotation, r_e, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.translation_m, t_e, rtol=0, atol=1e-9)
    assert a.scale == pytest.approx(s_e, rel=1e-9)
    if with_scale:
        assert a.scale == pytest.approx(1.7, rel=1e-2)  # 0.3 m noise on ~100 m extents


def test_yaw_alignment_of_a_level_camera():
    """A level camera rotated only about the vertical: yaw alignment is exact."""
    gps = _turning_path(30)
    gps[:, 2] = 0.3 * np.arange(30)
    yaw = np.radians(-63.0)
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    r = rz @ CAMERA_TO_LEVEL
    vo = _to_vo(gps, r, np.array([4.0, 5.0, 6.0]))
    a = align_yaw(vo, gps)
    np.testing.assert_allclose(a.rotation, r, atol=1e-9)
    np.testing.assert_allclose(a.apply(vo), gps, atol=1e-9)
    # camera forward (+z) ends up along the yaw direction rotated from north
    np.testing.assert_allclose(a.rotation @ [0, 0, 1], rz @ [0, 1, 0], atol=1e-9)


def test_dispatch_and_unknown_method():
    gps = _turning_path()
    assert align("sim3", gps, gps, AlignConfig()).method == "sim3"
    assert align("first-n", gps, gps).method == "first-n"
    with pytest.raises(AlignmentError, match="unknown alignment"):
        align("bogus", gps, gps)  # type: ignore[arg-type]


def test_fer_bumble_start_is_a_turn_not_degenerate(fer_bumble):
    """The reference drive starts in a turn (METHOD §4), so N=4 must not be flagged."""
    from geovo.geo import track_to_local_m
    from geovo.io.gps import read_gpx
    from geovo.io.poses import read_kitti_poses
    from geovo.io.timestamps import read_frame_times
    from geovo.sync import estimate_offset, interpolate_positions

    traj = read_kitti_poses(fer_bumble / "vo" / "libviso2_lcd_corrected.txt")
    vo_t = read_frame_times(fer_bumble / "frame_times.txt")[::3][: len(traj)]
    gps = read_gpx(fer_bumble / "gps_track.gpx")
    g_p = track_to_local_m(gps, "enu")
    tau = estimate_offset(vo_t, traj.positions_m, gps.t_s, g_p).offset_s
    vo_at, inside = interpolate_positions(gps.t_s - tau, vo_t, traj.positions_m)
    a = align_first_n(vo_at[inside], g_p[inside], n=4)
    assert not a.degenerate
    # camera y (down) must map close to -up after alignment: the car drives on a road
    down = a.rotation @ np.array([0.0, 1.0, 0.0])
    assert down[2] < -0.95
