"""Tests of geovo.sync: interpolation, Δs/Δφ, the exact fast J(tau) scan, offset recovery."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from geovo.config import SyncConfig
from geovo.errors import SyncError
from geovo.sync import (
    estimate_offset,
    increments,
    interpolate_positions,
    scan_curve,
    step_lengths_m,
    sync_cost,
    turn_angles_deg,
)

DT_FINE_S = 0.02


def _drive(rng: np.random.Generator, duration_s: float, mean_speed=15.0, speed_std=9.0):
    """A smooth non-periodic drive: (fine times, world positions, speed).

    Speed is Gaussian-smoothed white noise (correlation ~3 s, clipped at 0.5 m/s:
    stop-and-go), heading turns with a smoothed random yaw rate.
    """
    t = np.arange(-50.0, duration_s + 50.0, DT_FINE_S)
    n = t.size
    v = gaussian_filter1d(rng.normal(size=n), 3.0 / DT_FINE_S)
    v = np.maximum(mean_speed + speed_std * v / v.std(), 0.5)
    w = gaussian_filter1d(rng.normal(size=n), 5.0 / DT_FINE_S)
    yaw = np.cumsum(0.15 * w / w.std()) * DT_FINE_S
    x = np.cumsum(v * np.cos(yaw)) * DT_FINE_S
    y = np.cumsum(v * np.sin(yaw)) * DT_FINE_S
    z = 2.0 * np.sin(2 * np.pi * t / 300.0)
    return t, np.stack([x, y, z], axis=1), v


def _vo_times(rng: np.random.Generator, duration_s: float) -> np.ndarray:
    """Key-frame times: every 3rd frame of a 25 Hz camera with per-frame jitter (±4 ms)."""
    frames = np.arange(0.0, duration_s, 1 / 25) + rng.uniform(-0.004, 0.004, int(duration_s * 25))
    frames = np.sort(frames)
    return frames[::3] - frames[0]


def _random_rigid(rng: np.random.Generator):
    return Rotation.random(random_state=rng).as_matrix(), rng.normal(0, 100, 3)


# ------------------------------------------------------------------ basics


def test_interpolation_exact_on_linear_motion_and_nan_outside():
    t = np.array([0.0, 0.5, 2.0, 2.1, 5.0])
    a, b = np.array([1.0, -2.0, 3.0]), np.array([0.5, 4.0, -1.0])
    p = a + t[:, None] * b  # linear in t: interpolation must reproduce it exactly
    q = np.array([-0.1, 0.0, 0.25, 1.3, 2.05, 5.0, 5.01])
    out, inside = interpolate_positions(q, t, p)
    assert inside.tolist() == [False, True, True, True, True, True, False]
    np.testing.assert_allclose(out[inside], a + q[inside, None] * b, rtol=0, atol=1e-12)
    assert np.all(np.isnan(out[~inside]))


def test_step_lengths_and_turn_angles_from_geometry():
    p = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 0], [3, 4, 2], [3, 6, 2], [1, 4, 2]], float)
    np.testing.assert_allclose(increments(p)[0], [3, 4, 0])
    np.testing.assert_allclose(step_lengths_m(p), [5, 0, 2, 2, np.sqrt(8)])
    ang = turn_angles_deg(p)
    assert np.isnan(ang[0]) and np.isnan(ang[1])  # a zero-length step has no direction
    assert ang[2] == pytest.approx(90.0)  # +z then +y
    assert ang[3] == pytest.approx(135.0)  # +y then (-1,-1)/sqrt2


def test_step_and_turn_invariant_under_rigid_transform():
    rng = np.random.default_rng(3)
    _, p, _ = _drive(rng, 60)
    p = p[::50]
    r, t = _random_rigid(rng)
    q = p @ r.T + t
    np.testing.assert_allclose(step_lengths_m(q), step_lengths_m(p), rtol=0, atol=1e-9)
    np.testing.assert_allclose(turn_angles_deg(q), turn_angles_deg(p), rtol=0, atol=1e-9)


# ------------------------------------------------------- exact fast scan


def _small_case(seed: int):
    rng = np.random.default_rng(seed)
    t_f, world, _ = _drive(rng, 260)
    vo_t = _vo_times(rng, 150)
    vo_p = interpolate_positions(vo_t + 60.0, t_f, world)[0]
    g = np.arange(0.0, 240.0)
    g = np.delete(g, [20, 21, 22, 90, 150])  # gaps of 4 s and 2 s
    g[180:] += 0.3  # a second phase: the last fixes are logged 0.3 s off the whole second
    gp = interpolate_positions(g, t_f, world)[0] + rng.normal(0, 0.5, (g.size, 3))
    return vo_t, vo_p, g, gp


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_scan_equals_direct_sync_cost_at_grid_points(seed):
    vo_t, vo_p, g, gp = _small_case(seed)
    rng_s = (-200.0, 300.0)  # includes offsets without overlap (FFT wrap-around)
    off_f, cost_f, n_f, h = scan_curve(rng_s, 0.06, vo_t, vo_p, g, gp, 1, force="fft")
    off_d, cost_d, n_d, _ = scan_curve(rng_s, 0.06, vo_t, vo_p, g, gp, 1, force="direct")
    off_l, cost_l, n_l, _ = scan_curve(rng_s, 0.06, vo_t, vo_p, g, gp, 1, force="loop")
    np.testing.assert_array_equal(off_f, off_d)
    np.testing.assert_array_equal(n_f, n_d)
    np.testing.assert_array_equal(n_l, n_d)
    ok = np.isfinite(cost_d)
    assert np.array_equal(ok, np.isfinite(cost_f)) and ok.sum() > 1000
    assert not ok.all()  # the range also has offsets without overlap
    # FFT round-off relative to the magnitudes involved is ~1e-13; 1e-9 is the contract.
    np.testing.assert_allclose(cost_f[ok], cost_d[ok], rtol=1e-9, atol=0)
    np.testing.assert_allclose(cost_l[ok], cost_d[ok], rtol=1e-9, atol=0)
    # and against the public one-offset formula at scattered grid points
    for k in np.linspace(0, off_f.size - 1, 25).astype(int):
        c, n = sync_cost(off_f[k], vo_t, vo_p, g, gp)
        assert n == n_f[k]
        if n:
            assert cost_f[k] == pytest.approx(c, rel=1e-9)
    # the step divides the 1 s GPS interval and is at most half a key-frame interval
    assert abs(1.0 / h - round(1.0 / h)) < 1e-9 and h <= 0.06


# -------------------------------------------------------- offset recovery


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_known_offset_recovered_within_5ms(seed):
    """1 Hz GPS with 0.5 m noise per axis, VO at 25/3 Hz with frame jitter, no hint.

    Why 5 ms holds: near the optimum each residual is r_j = -δ Δv_j - n_j, with Δv_j
    the speed change over interval j and n_j = u_j·(e_{j+1} - e_j) the GPS noise
    along the track (e: per-fix noise, σ = 0.5 m per axis). Least squares gives
    δ = -Σ Δv_j n_j / Σ Δv_j², whose std is
    σ sqrt(Σ_i ||Δv_{i-1} u_{i-1} - Δv_i u_i||²) / Σ Δv_j². We compute that from the
    true path and require it below 1.25 ms, so 5 ms is > 4 sigma (~11,000 intervals
    of stop-and-go driving). VO interpolation between key-frames (0.12 s) errs
    by a dt²/8 ≈ 5 mm along track, random in phase: negligible against 0.5 m.
    """
    rng = np.random.default_rng(seed)
    duration = 13_000.0
    t_f, world, speed = _drive(rng, duration)
    true_tau = 1000.0 + rng.uniform(0, 100)
    vo_t = _vo_times(rng, 11_000.0)
    r, t = _random_rigid(rng)  # VO lives in its own frame: Δs is frame-free
    vo_p = interpolate_positions(vo_t + true_tau, t_f, world)[0] @ r.T + t
    g = np.arange(0.0, duration)
    g_true = interpolate_positions(g, t_f, world)[0]
    gp = g_true + rng.normal(0, 0.5, g_true.shape)

    inside = (g >= true_tau) & (g <= true_tau + vo_t[-1])
    gi = g_true[inside]
    v = np.interp(g[inside], t_f, speed)
    dv = np.diff(v)[:, None] * (np.diff(gi, axis=0) / step_lengths_m(gi)[:, None])
    num = np.sum(np.linalg.norm(np.diff(dv, axis=0), axis=1) ** 2)
    sigma_pred = 0.5 * np.sqrt(num) / np.sum(np.diff(v) ** 2)
    assert sigma_pred < 1.25e-3

    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig())
    print(f"offset error {1e3 * (res.offset_s - true_tau):+.2f} ms, predicted sigma "
          f"{1e3 * sigma_pred:.2f} ms")
    assert abs(res.offset_s - true_tau) < 5e-3
    assert res.step_s <= 0.5 * np.median(np.diff(vo_t)) + 1e-12
    assert res.n_intervals == pytest.approx(inside.sum() - 1, abs=2)
    assert not any("ambiguous" in w or "edge" in w for w in res.warnings)
    # the J curve's finite part covers the default range of half-VO overlap
    assert res.range_s[0] < true_tau < res.range_s[1]


def test_given_offset_skips_search_and_reports_its_cost():
    vo_t, vo_p, g, gp = _small_case(4)
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_s=59.9))
    c, n = sync_cost(59.9, vo_t, vo_p, g, gp)
    assert res.offset_s == 59.9 and res.cost_m2 == pytest.approx(c) and res.n_intervals == n


def test_gaps_are_reported():
    vo_t, vo_p, g, gp = _small_case(5)
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig())
    starts = [s for s, _ in res.gaps]
    durs = [d for _, d in res.gaps]
    assert starts[:2] == [19.0, 89.0] and durs[:2] == [4.0, 2.0]
    assert any(w.startswith("gps:") for w in res.warnings)


def test_edge_minimum_is_warned():
    vo_t, vo_p, g, gp = _small_case(6)  # true offset 60 s
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=(62.0, 80.0)))
    assert any("edge of the search range" in w for w in res.warnings)


def test_periodic_speed_is_ambiguous():
    """A speed profile repeating every 20 s makes J(tau) repeat every 20 s too."""
    t = np.arange(0.0, 400.0, 0.01)
    v = 10 + 6 * np.sin(2 * np.pi * t / 20.0)
    world = np.stack([np.cumsum(v) * 0.01, np.zeros_like(t), np.zeros_like(t)], axis=1)
    rng = np.random.default_rng(0)
    vo_t = _vo_times(rng, 150)
    vo_p = interpolate_positions(vo_t + 100.0, t, world)[0]
    g = np.arange(0.0, 390.0)
    gp = interpolate_positions(g, t, world)[0] + rng.normal(0, 0.1, (g.size, 3))
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=(70.0, 130.0)))
    assert any("ambiguous" in w for w in res.warnings)


def test_no_overlap_raises_sync_error():
    vo_t, vo_p, g, gp = _small_case(7)
    with pytest.raises(SyncError, match="no offset"):
        estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=(1000.0, 2000.0)))
    with pytest.raises(SyncError, match="at least"):
        estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_s=5000.0))


def test_non_increasing_vo_times_raise_sync_error():
    vo_t, vo_p, g, gp = _small_case(8)
    bad = vo_t.copy()
    bad[10] = bad[9]
    with pytest.raises(SyncError, match="strictly increasing; index 10"):
        estimate_offset(bad, vo_p, g, gp)


# ------------------------------------------------------------ real data


def _fer_inputs(root, vo_name):
    from geovo.geo import track_to_local_m
    from geovo.io.gps import read_gpx
    from geovo.io.poses import read_kitti_poses
    from geovo.io.timestamps import read_frame_times

    traj = read_kitti_poses(root / "vo" / vo_name)
    frames = read_frame_times(root / "frame_times.txt")
    vo_t = frames[::3][: len(traj)]  # --frame-step 3: pose i is frame 3i
    gps = read_gpx(root / "gps_track.gpx")
    return vo_t, traj.positions_m, gps.t_s, track_to_local_m(gps, "enu")


def test_fer_bumble_offset_found_without_hint(fer_bumble):
    """All four VO runs share one camera clock and one GPS log, so they must agree on tau;
    each estimate must sit within one key-frame interval of its own curve's minimum."""
    offsets = []
    for name in sorted(p.name for p in (fer_bumble / "vo").glob("*.txt")):
        vo_t, vo_p, g_t, g_p = _fer_inputs(fer_bumble, name)
        res = estimate_offset(vo_t, vo_p, g_t, g_p, SyncConfig())
        frame_dt = float(np.median(np.diff(vo_t)))
        curve_min = res.curve_offset_s[np.nanargmin(res.curve_cost_m2)]
        assert abs(res.offset_s - curve_min) < frame_dt
        assert not any("edge" in w or "ambiguous" in w for w in res.warnings), res.warnings
        assert res.n_intervals >= 100  # ~111 s of VO inside 127 s of 1 Hz GPS
        offsets.append(res.offset_s)
    assert len(offsets) == 4
    assert np.ptp(offsets) < 0.12  # one key-frame interval
