"""Issue 20 point 2: a second opinion on the offset (README "Choosing the offset").

Candidates of J get a position-stage opinion (one rigid fit of the VO onto the GPS over
the whole overlap) and a fix-quality-weighted Δs; the minimum-overlap rule holds for any
--offset-range; a coarse first pass lifts the 1e7-offset cap for long logs.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from scipy.signal import lfilter

from geovo.config import SyncConfig
from geovo.errors import SyncError
from geovo.geo import from_local_m
from geovo.io.poses import write_tum_trajectory
from geovo.sync import estimate_offset, interpolate_positions, offset_confidence, sync_cost
from geovo.sync import scan as scan_mod
from test_evaluate_cli import run_geovo
from test_hardening_eval import ORIGIN, _gps, _traj, _vo, _world

# ------------------------------------------- equal straights: Δs ambiguous, positions not

SEGMENT_S = 15.0  # one straight + stop + turn in place of the robot below
TRUE_TAU = 60.3


def _robot(turns_deg, dt=0.01):
    """A wheeled robot (the Husky-bag shape): per segment it accelerates 2 s to 2 m/s,
    cruises 8 s, brakes 2 s and turns in place for 3 s by that segment's angle. Every
    straight is 20 m with the same speed profile, so the step lengths repeat every
    SEGMENT_S and J(tau) has one near-equal basin per segment; the turn angles differ, so
    the VO's *shape* fits the GPS only at the true offset."""
    prof_t = np.arange(0.0, SEGMENT_S, dt)
    v = np.interp(prof_t, [0, 2, 10, 12, 15], [0, 2, 2, 0, 0])
    turning = np.where(prof_t >= 12.0, 1.0 / 3.0, 0.0)
    v_all = np.tile(v, len(turns_deg))
    yaw_rate = np.concatenate([np.radians(a) * turning for a in turns_deg])
    t = np.arange(v_all.size) * dt
    yaw = np.cumsum(yaw_rate) * dt
    x = np.cumsum(v_all * np.cos(yaw)) * dt
    y = np.cumsum(v_all * np.sin(yaw)) * dt
    return t, np.stack([x, y, np.zeros_like(x)], axis=1)


def _robot_case(seed):
    turns = np.random.default_rng(42).choice([-120, -90, -60, 60, 90, 120], 20)
    t, world = _robot(turns)
    rng = np.random.default_rng(seed)
    g = np.arange(0.0, t[-1] - 1.0, 0.4)  # fixes at 2.5 Hz
    gp = interpolate_positions(g, t, world)[0] + rng.normal(0, 0.1, (g.size, 3))
    vo_t = np.arange(0.0, 150.0, 0.1)  # wheel odometry at 10 Hz, exact
    vo_p = interpolate_positions(vo_t + TRUE_TAU, t, world)[0]
    return vo_t, vo_p, g, gp


@pytest.mark.parametrize("seed", [1, 10])
def test_positions_overturn_a_wrong_ds_minimum_on_equal_straights(seed):
    vo_t, vo_p, g, gp = _robot_case(seed)
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig())
    # The premise (the failure): J's global minimum is a wrong basin, whole
    # segments away. Seeds 1 and 10 put it 135 s off; measured on seeds 0-11, every
    # one of them had the Δs minimum 30-150 s off.
    grid_min = res.curve_offset_s[np.nanargmin(res.curve_cost_m2)]
    assert abs(grid_min - TRUE_TAU) > SEGMENT_S - 1.0
    assert res.decided_by == "positions"
    # the truth, within its own 95 % interval and one odometry sample (measured <= 0.06 s)
    lo, hi = offset_confidence(vo_t, vo_p, g, gp, res.offset_s)[0]
    assert lo <= TRUE_TAU <= hi
    assert abs(res.offset_s - TRUE_TAU) < 0.1
    # the runner-up is the Δs minimum it overturned: cheaper in J (ratio < 1), worse in shape
    assert abs(res.runner_up.offset_s - grid_min) < 0.2
    assert res.runner_up_cost_ratio < 1.0
    # with 0.1 m fix noise the right shape fits to ~0.2 m; a wrong segment is metres off
    assert res.chosen.position_rms_m < 0.5
    assert res.runner_up.position_rms_m > 5.0
    assert res.warnings[0].startswith("sync: the position stage overturned the Δs minimum")


def test_one_clear_minimum_is_decided_by_ds_and_reports_a_far_runner_up():
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)
    gp = _gps(tf, world, g, seed=5)
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=90.0)
    res = estimate_offset(vo_t, vo_p, g, gp)
    assert res.decided_by == "ds"
    # the chosen offset is J's own minimum (the refinement of the grid minimum, METHOD §3)
    grid_min = res.curve_offset_s[np.nanargmin(res.curve_cost_m2)]
    assert abs(res.offset_s - grid_min) <= res.step_s
    assert res.runner_up is not None and res.runner_up_cost_ratio > 1.5
    assert not any("ambiguous" in w or "overturned" in w for w in res.warnings)


def test_periodic_speed_on_a_straight_stays_ambiguous():
    """On a straight line a shift along it is a translation: the rigid fit cannot tell
    basins apart (RMS within a factor 2), so Δs decides and the warning stays."""
    t = np.arange(0.0, 400.0, 0.01)
    v = 10 + 6 * np.sin(2 * np.pi * t / 20.0)
    world = np.stack([np.cumsum(v) * 0.01, np.zeros_like(t), np.zeros_like(t)], axis=1)
    rng = np.random.default_rng(0)
    vo_t = np.arange(0.0, 150.0, 0.12)
    vo_p = interpolate_positions(vo_t + 100.0, t, world)[0]
    g = np.arange(0.0, 390.0)
    gp = interpolate_positions(g, t, world)[0] + rng.normal(0, 0.1, (g.size, 3))
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=(70.0, 130.0)))
    assert res.decided_by == "ds"
    assert any("ambiguous offset" in w and "cannot tell them apart" in w for w in res.warnings)


# ------------------------------------------------ fix quality: a multipath cluster


@pytest.mark.parametrize("seed", [11, 1, 2, 3, 4])
def test_accuracy_weights_undo_the_multipath_clusters_pull_on_the_offset(seed):
    """20 s of fixes biased 6 m north and 3 m up (test_fix_quality's cluster), reported
    20x less accurate. Inside the cluster the bias is constant and cancels in Δs; only the
    two intervals at its edges get a ~6.7 m jump, and those pull J's minimum (measured
    0.08-0.28 s). Linearised, an interval's pull on the offset is proportional to its weight
    over the total weight x slope^2: sigma_edge^2 = 6^2 + 0.3^2 against 2 x 0.3^2 for a good
    interval gives each edge 1/200 of its unweighted pull, and dropping the weight of the
    20 intervals inside the cluster (also ~1/200-1/400) raises the edges' share by at most
    ~110/88. So the bias's effect on the weighted offset should be ~1/160 of the unweighted
    one; we allow 1/10 (6 m residuals are not small) plus 20 ms: the bounded refinement
    starts from the best cell of a 60 ms grid, and where two cells are near-equal the clean
    and the biased track can start from different ones (measured up to 19 ms, seed 3).
    The bias's effect is measured against the same weights on the clean track."""
    tf, world = _world(200.0)
    g = np.arange(0.0, 110.0)
    clean = _gps(tf, world, g, seed=seed, noise_m=0.3)
    bad = (g >= 50) & (g < 70)
    biased = clean + np.where(bad[:, None], np.array([0.0, 6.0, 3.0]), 0.0)
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=60.0)
    rel = np.where(bad, 6.0, 0.3) / 0.3  # sigma relative to the median fix
    u_clean = estimate_offset(vo_t, vo_p, g, clean).offset_s
    u_bias = estimate_offset(vo_t, vo_p, g, biased).offset_s
    w_clean = estimate_offset(vo_t, vo_p, g, clean, sigma_rel=rel).offset_s
    w_res = estimate_offset(vo_t, vo_p, g, biased, sigma_rel=rel)
    pull_u = abs(u_bias - u_clean)
    pull_w = abs(w_res.offset_s - w_clean)
    print(f"seed {seed}: pull unweighted {1e3 * pull_u:.1f} ms, weighted {1e3 * pull_w:.2f} ms")
    assert pull_u > 0.05  # the premise: the cluster moves the unweighted offset
    assert pull_w < 0.1 * pull_u + 0.02
    assert abs(w_res.offset_s - 40.0) < abs(u_bias - 40.0)
    assert w_res.decided_by == "ds_weighted"
    assert w_res.chosen.cost_weighted_m2 is not None


def test_hdop_weights_keep_the_unweighted_offset_when_they_agree_within_noise():
    """HDOP 0.9-1.5 (fer-bumble's spread) on a clean drive: the weighted minimum moves by
    noise only, inside its interval, so the unweighted offset (Table I's) is kept exactly."""
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)
    gp = _gps(tf, world, g, seed=5)
    vo_t, vo_p = _vo(tf, world, 40.0, duration_s=90.0)
    hdop = np.random.default_rng(3).choice([0.9, 1.1, 1.2, 1.3, 1.5], g.size)
    plain = estimate_offset(vo_t, vo_p, g, gp)
    res = estimate_offset(vo_t, vo_p, g, gp, sigma_rel=hdop / np.median(hdop),
                          sigma_kind="hdop")
    assert res.decided_by == "ds"
    assert res.offset_s == plain.offset_s
    assert res.chosen.cost_weighted_m2 is not None  # ranked on the weighted cost
    with pytest.raises(SyncError, match=r"fix quality must have one value per fix \(150\)"):
        estimate_offset(vo_t, vo_p, g, gp, sigma_rel=np.ones(3))


# ------------------------------------------------ the overlap rule for any range


def _parked_ends_case():
    """The car is parked for the GPS's first 12 s and for the VO's last 12 s (GPS time
    108-120 s, the VO runs 60-120 s): lining up the two parked stretches (offset -48 s,
    12 s of the 60 s VO overlap, 20 %) matches Δs = 0 with the parked receiver's 2 cm
    jitter, far better than the true offset matches the moving fixes' 0.3 m noise."""
    tf, world = _world(200.0)
    g = np.arange(0.0, 150.0)

    def path_time(t):  # stalls: parked until 12 s and from 108 s to 120 s
        t = np.maximum(t, 12.0)
        return np.where(t < 108.0, t, np.maximum(108.0, t - 12.0))

    gp = interpolate_positions(path_time(g), tf, world)[0]
    rng = np.random.default_rng(7)
    gp += rng.normal(0, 1, gp.shape) * np.where(g < 12.0, 0.02, 0.3)[:, None]
    vo_t = np.arange(0.0, 60.0, 0.12)
    vo_p = interpolate_positions(path_time(vo_t + 60.0), tf, world)[0]
    return vo_t, vo_p - vo_p[0], g, gp


def test_a_wide_offset_range_cannot_choose_a_low_overlap_minimum():
    vo_t, vo_p, g, gp = _parked_ends_case()
    # the premise: over the wide range J's lowest point is the parked match, ~20 % overlap
    wide = (-1000.0, 1000.0)
    loose = estimate_offset(vo_t, vo_p, g, gp,
                            SyncConfig(offset_range_s=wide, min_overlap_fraction=0.1))
    overlap = (min(loose.offset_s + vo_t[-1], g[-1]) - max(loose.offset_s, g[0])) / vo_t[-1]
    assert overlap < 0.3, (loose.offset_s, overlap)
    res = estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=wide))
    assert abs(res.offset_s - 60.0) < 0.3
    # the scan covered only offsets with half the VO span (need) inside the GPS span
    need = 0.5 * vo_t[-1]
    assert res.range_s[0] == pytest.approx(g[0] + need - vo_t[-1], abs=1e-9)
    assert res.range_s[1] == pytest.approx(g[-1] - need, abs=1e-9)


def test_a_range_without_enough_overlap_is_refused_in_words():
    vo_t, vo_p, g, gp = _parked_ends_case()
    with pytest.raises(SyncError, match=r"no offset in the offset range \[-500\.000, -40\.000\] "
                                        r"s keeps 50% of the VO span \(59\.9 s\) inside the GPS "
                                        r"span \(min_overlap_fraction\): the range's best "
                                        r"overlap is 33%"):
        estimate_offset(vo_t, vo_p, g, gp, SyncConfig(offset_range_s=(-500.0, -40.0)))


# ------------------------------------------------ a week-long log, a 10-minute clip


def _long_log(days: float):
    """1 Hz fixes over `days` of driving (AR(1) speed and yaw rate: no repeats), 0.3 m
    noise; a 10-minute VO clip at 10 Hz somewhere inside."""
    rng = np.random.default_rng(0)
    n = int(days * 86400)
    speed = np.clip(10.0 + lfilter([1.0], [1.0, -0.98], rng.normal(0, 0.4, n + 1)), 0.5, None)
    yaw_rate = lfilter([1.0], [1.0, -0.95], rng.normal(0, 0.01, n + 1))
    tf = np.arange(0.0, n, 0.5)
    sp, yr = np.interp(tf, np.arange(n + 1), speed), np.interp(tf, np.arange(n + 1), yaw_rate)
    yaw = np.cumsum(yr) * 0.5
    world = np.stack([np.cumsum(sp * np.cos(yaw)) * 0.5, np.cumsum(sp * np.sin(yaw)) * 0.5,
                      np.zeros_like(tf)], axis=1)
    g = np.arange(0.0, n - 10)
    gp = interpolate_positions(g, tf, world)[0] + rng.normal(0, 0.3, (g.size, 3))
    true_tau = 0.37 * n + 0.4321
    vo_t = np.arange(0.0, 600.0, 0.1)
    return vo_t, interpolate_positions(vo_t + true_tau, tf, world)[0], g, gp, true_tau


def test_a_week_long_log_is_searched_coarse_then_fine():
    vo_t, vo_p, g, gp, true_tau = _long_log(7.0)
    # the premise: the fine scan alone would be refused (> 1e7 offsets)
    n_fine, _ = scan_mod._scan_size((g[0] + 300.0 - vo_t[-1], g[-1] - 300.0), 0.05, vo_t, g)
    assert n_fine > scan_mod._MAX_GRID_OFFSETS
    t0 = time.perf_counter()
    res = estimate_offset(vo_t, vo_p, g, gp)
    print(f"604,800 fixes vs 10 min of VO: {time.perf_counter() - t0:.2f} s")
    lo, hi = offset_confidence(vo_t, vo_p, g, gp, res.offset_s)[0]
    assert lo <= true_tau <= hi, (res.offset_s - true_tau, lo, hi)
    # the coarse points are J itself (exact scan at the GPS interval), not an approximation
    coarse = np.flatnonzero(np.isfinite(res.curve_cost_m2)
                            & (np.abs(res.curve_offset_s - np.round(res.curve_offset_s)) < 1e-9))
    for k in coarse[:: max(1, coarse.size // 5)]:
        j, _ = sync_cost(res.curve_offset_s[k], vo_t, vo_p, g, gp)
        assert res.curve_cost_m2[k] == pytest.approx(j, rel=1e-9)  # FFT round-off, test_sync


# ------------------------------------------------ metrics.json through the CLI


def test_evaluate_cli_writes_the_second_opinion_fields(tmp_path):
    vo_t, vo_p, g, gp = _robot_case(1)
    write_tum_trajectory(tmp_path / "odom_tum.txt", _traj(vo_t, vo_p))
    lat, lon, h = from_local_m(gp, ORIGIN, "enu")
    (tmp_path / "gps.csv").write_text("".join(
        f"{t},{a:.9f},{o:.9f},{z:.3f}\n" for t, a, o, z in zip(g, lat, lon, h, strict=True)))
    r = run_geovo("evaluate", "--poses", tmp_path / "odom_tum.txt", "--gps",
                  tmp_path / "gps.csv", "--align", "se3", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["offset_decided_by"] == "positions"
    assert abs(m["offset_s"] - TRUE_TAU) < 0.1
    assert m["offset_runner_up_cost_ratio"] < 1.0
    assert m["offset_position_rms_m"] < 0.5 < 5.0 < m["offset_runner_up_position_rms_m"]
    assert abs(m["offset_runner_up_s"] - TRUE_TAU) > SEGMENT_S - 1.0
    assert m["sync_cost_weighted"] is None  # a CSV without accuracy or HDOP
    assert m["warnings"][0].startswith("sync: the position stage overturned")
