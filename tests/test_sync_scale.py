"""The scale-free refinement of the offset (J_s, README "Choosing the offset", issue 20).

A VO whose distances are (1 + e) times the truth biases J's minimum by about -e v / a where
the speed trends; J_s = min_s mean (s a_j - d_j)^2 fits the scale away. The drives are
built here from a speed profile (truth known), not from geovo's own output.
"""

from __future__ import annotations

import numpy as np
import pytest

from geovo import sync
from geovo.config import SyncConfig
from geovo.sync.basics import step_lengths_m
from geovo.sync.refine import scale_free_cost

TAU_S = 7.3  # GPS time of VO time 0 (the truth)
VO_DT_S = 0.1  # 10 Hz VO
GPS_SPAN_S = 200.0
VO_SPAN_S = 120.0


def _track(speed_mps):
    """Positions [m] on a 0.01 s grid over the GPS span, integrated from a speed profile
    (a slow curve, so the path is not straight)."""
    t = np.arange(0.0, GPS_SPAN_S + 0.01, 0.01)
    v = speed_mps(t)
    heading = 0.4 * np.sin(2 * np.pi * t / 90.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    ds = np.diff(s, prepend=0.0)
    p = np.column_stack([np.cumsum(ds * np.cos(heading)), np.cumsum(ds * np.sin(heading)),
                         np.zeros_like(t)])
    return t, p


def _drive(scale, speed_mps, gps_sigma_m=0.02, seed=0):
    """(vo_t, vo_p, gps_t, gps_p): 1 Hz GPS with white noise, VO = truth x scale."""
    t, p = _track(speed_mps)
    rng = np.random.default_rng(seed)
    g_t = np.arange(0.0, GPS_SPAN_S + 1e-9, 1.0)
    g_p = np.column_stack([np.interp(g_t, t, p[:, k]) for k in range(3)])
    g_p[:, :2] += rng.normal(0.0, gps_sigma_m, (g_t.size, 2))
    vo_t = np.arange(0.0, VO_SPAN_S + 1e-9, VO_DT_S)
    vo_p = scale * np.column_stack([np.interp(vo_t + TAU_S + 30.0, t, p[:, k])
                                    for k in range(3)])
    return vo_t, vo_p, g_t, g_p


def accelerating(t):
    """Accelerates from 5 to 17 m/s with braking waves: v and a correlate (the bias's cause)."""
    return 5.0 + 0.1 * (t - 30.0).clip(0) + 2.0 * np.sin(2 * np.pi * t / 20.0)


def _tau_j(vo_t, vo_p, g_t, g_p, half_s=0.5, step_s=0.001):
    """J's minimum [s, relative to TAU_S + 30] on a 1 ms grid of sync_cost (the definition)."""
    grid = TAU_S + 30.0 + np.arange(-half_s, half_s + step_s / 2, step_s)
    costs = [sync.sync_cost(x, vo_t, vo_p, g_t, g_p)[0] for x in grid]
    return float(grid[int(np.argmin(costs))])


@pytest.mark.parametrize("scale", [1.01, 0.99])
def test_scale_error_no_longer_biases_the_offset(scale):
    vo_t, vo_p, g_t, g_p = _drive(scale, accelerating)
    truth = TAU_S + 30.0
    err_j = _tau_j(vo_t, vo_p, g_t, g_p) - truth
    res = sync.estimate_offset(vo_t, vo_p, g_t, g_p, SyncConfig())
    assert res.cost_kind == "scale_free", res.scale_fallback
    # the fitted scale maps VO distances onto GPS ones: 1 / scale (GPS noise 2 cm on ~10 m
    # steps: 1e-3 relative is ~10 sigma of the fit)
    assert res.vo_scale == pytest.approx(1.0 / scale, rel=1e-3)
    ci, _ = sync.offset_confidence(vo_t, vo_p, g_t, g_p, res.offset_s, scale=res.vo_scale)
    assert ci[0] <= truth <= ci[1], (res.offset_s - truth, ci)
    err = res.offset_s - truth
    # -e v / a here is ~0.1 s (v ~ 11 m/s, a ~ 0.1 m/s^2 net trend): J's error is tens of
    # ms, the fix leaves only the noise's (~1 ms); "several times" = 5x
    assert abs(err_j) > 0.02, err_j
    assert abs(err) * 5 < abs(err_j), (err, err_j)


def test_exact_scale_gives_j_s_offset():
    """Scale 1, no noise: J and J_s have their minimum at the truth; the refinements stop
    within xatol 1e-4 s each, so the two offsets agree to 2e-4 s."""
    vo_t, vo_p, g_t, g_p = _drive(1.0, accelerating, gps_sigma_m=0.0)
    res = sync.estimate_offset(vo_t, vo_p, g_t, g_p, SyncConfig())
    tau_j = _tau_j(vo_t, vo_p, g_t, g_p, half_s=0.01, step_s=1e-4)
    assert abs(res.offset_s - tau_j) <= 2e-4, (res.offset_s, tau_j, res.cost_kind)
    assert abs(res.offset_s - (TAU_S + 30.0)) <= 2e-4
    assert res.vo_scale == pytest.approx(1.0, abs=1e-6)


def stop_and_go(t):
    """Stands still from 40 to 100 s (half of the VO clip), accelerating before and after."""
    v = accelerating(t)
    return np.where((t > 40.0) & (t < 100.0), 0.0, v)


def test_standing_vo_makes_no_wrong_minimum():
    vo_t, vo_p, g_t, g_p = _drive(1.01, stop_and_go)
    # a standing VO still jitters (1 mm): sum a^2 is tiny but not 0
    vo_p = vo_p + np.random.default_rng(1).normal(0.0, 0.001, vo_p.shape)
    truth = TAU_S + 30.0
    res = sync.estimate_offset(vo_t, vo_p, g_t, g_p, SyncConfig())
    ci, _ = sync.offset_confidence(vo_t, vo_p, g_t, g_p, res.offset_s,
                                   scale=res.vo_scale if res.cost_kind == "scale_free"
                                   else None)
    assert ci[0] <= truth <= ci[1], (res.offset_s - truth, ci, res.cost_kind)
    # an offset where only the standing part of the VO meets a moving GPS: J_s would fit a
    # huge scale to the jitter; it must be undefined there, not a minimum
    d = step_lengths_m(g_p)
    vo_c = np.ascontiguousarray(vo_p.T)
    # VO 5..60 s stands (truth time 42.3..97.3 s); GPS moves at 105..160 s: tau = 100 s
    # puts the VO's standing part on it. Only intervals inside count, so shorten the VO.
    inside = (vo_t >= 5.0) & (vo_t <= 60.0)
    cost, s = scale_free_cost(100.0, vo_t[inside], vo_c[:, inside], g_t, d)
    assert s is None and np.isnan(cost), (cost, s)
