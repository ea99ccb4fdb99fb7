"""Affine camera clock from the Δs cost: a rate profile around the offset-only estimate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from geovo.errors import SyncError
from geovo.sync.basics import _check_inputs, step_lengths_m
from geovo.sync.interval import _fixed_intervals, _residuals, offset_confidence

# ------------------------------------------------------- clock drift, confidence
#
# Affine clock (METHOD §8): t_gps = tau + (1 + rho) t_cam, so the VO position at GPS
# time g is p_vo((g - tau) / (1 + rho)). tau keeps its meaning (GPS time of camera
# frame 0). J(tau, rho) is the same mean squared Δs residual on the warped times.
# It is minimised as a profile: for each rho on a grid, the best tau near
# tau0 - rho t_mid (tau0 the offset-only estimate, which fits the drive's middle);
# then a bounded refinement of rho around the best grid cell. All costs of one fit
# use one fixed set of intervals (inside the VO span for every rho and tau tried),
# so the mean cannot jump when an interval enters or leaves.
#
# This Δs profile is the coarse stage and the fallback of `--clock affine`. A time
# error delta changes a step length by only a delta (a the acceleration) and the
# white GPS noise of neighbouring fixes telescopes in the Δs sums, so its rate
# averages badly (measured up to 65 ppm off on a 20-minute drive with 0.5 m white
# GPS noise). geovo.sync.positions refines (tau, rho) on positions, where the
# sensitivity is the speed v (a position moves by v delta):
#   min over (tau, rho) of sum_w min over (R_w, T_w) of
#       sum_{i in w} w_i |R_w p_vo((g_i - tau) / (1 + rho)) + T_w - g_i|^2,
# one closed-form rigid fit per window of GPS time, the windows sharing the clock;
# 95 % intervals by a jackknife over the windows; measured at the Cramér-Rao bound
# of that model (benchmarks/bench_alignment.py). The offset-only model keeps the
# Δs offset (METHOD §3: Table I's number, and no alignment model is needed for it).

_CLOCK_TAU_HALF_S = 0.25  # tau bracket around tau0 - rho t_mid per profile point
_CLOCK_TAU_STEP_S = 0.05
_CLOCK_MAX_INTERVALS = 2000


@dataclass(frozen=True)
class ClockFit:
    """Offset, rate and their 95 % intervals; the rate profile is the J(rho) figure."""

    offset_s: float
    rate: float  # rho: camera clock rate error, dimensionless (1e-6 = 1 ppm)
    cost_m2: float
    n_intervals: int
    offset_ci_s: tuple[float, float]
    rate_ci_ppm: tuple[float, float] | None
    rate_curve_ppm: np.ndarray
    rate_curve_cost_m2: np.ndarray
    model: str  # "offset" or "affine"
    # Camera time of frame 0. The rate acts on time since frame 0, so camera clocks in
    # epoch seconds keep tau's meaning; offset_s is then g - t_cam at frame 0, like the
    # offset-only model. 0 for the usual frame-0 = 0 clocks: g = tau + (1 + rho) t_cam.
    t0_cam_s: float = 0.0
    # which stage gave offset_s and rate in the affine model: "positions" (sync.positions,
    # per-window rigid fits) or "ds" (the Δs profile below); n_windows of the position stage
    stage: str = "ds"
    n_windows: int = 0

    @property
    def drift_ppm(self) -> float:
        return 1e6 * self.rate

    def gps_time_s(self, t_cam_s: np.ndarray) -> np.ndarray:
        """g = tau + t_cam + rho (t_cam - t0) (METHOD §8; t0 = 0: tau + (1 + rho) t_cam)."""
        t = np.asarray(t_cam_s, dtype=np.float64)
        return self.offset_s + t + self.rate * (t - self.t0_cam_s)

    def camera_time_s(self, t_gps_s: np.ndarray) -> np.ndarray:
        """Inverse of gps_time_s."""
        g = np.asarray(t_gps_s, dtype=np.float64)
        return self.t0_cam_s + (g - self.offset_s - self.t0_cam_s) / (1.0 + self.rate)



def _profile_tau(rho, centre, vo_t, vo_c, g_t, d_gps, idx) -> tuple[float, float]:
    """(best tau, J) at a fixed rho: scan around centre, then bounded refinement."""
    taus = centre + np.arange(-_CLOCK_TAU_HALF_S, _CLOCK_TAU_HALF_S + 1e-12, _CLOCK_TAU_STEP_S)

    def j(tau: float) -> float:
        r = _residuals(tau, rho, vo_t, vo_c, g_t, d_gps, idx)
        return float(np.mean(r * r))

    costs = np.array([j(t) for t in taus])
    b = int(np.argmin(costs))
    res = minimize_scalar(j, bounds=(taus[b] - _CLOCK_TAU_STEP_S, taus[b] + _CLOCK_TAU_STEP_S),
                          method="bounded", options={"xatol": 2e-5})
    if res.fun <= costs[b]:
        return float(res.x), float(res.fun)
    return float(taus[b]), float(costs[b])



def estimate_offset_affine(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    offset0_s: float,
    max_drift_ppm: float = 300.0,
    step_ppm: float = 10.0,
) -> ClockFit:
    """tau and rho minimising J(tau, rho) near the offset-only estimate offset0_s (see above)."""
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    d_gps = step_lengths_m(g_p)
    rho_max = 1e-6 * max_drift_ppm
    margin = _CLOCK_TAU_HALF_S + 2 * _CLOCK_TAU_STEP_S + rho_max * vo_t[-1]
    idx = _fixed_intervals(vo_t, g_t, offset0_s, 0.0, margin)
    if idx.size < 5:
        raise SyncError(
            f"affine clock fit needs at least 5 GPS intervals inside the VO span with a "
            f"{margin:.2f} s margin, found {idx.size}; narrow the rate range (max_drift_ppm)"
        )
    t_mid = float(np.mean(0.5 * (g_t[idx] + g_t[idx + 1]) - offset0_s))
    all_idx = idx
    if idx.size > _CLOCK_MAX_INTERVALS:
        # the profile runs on evenly spaced intervals (the same time span); ~25 cost
        # evaluations per rate would otherwise dominate `evaluate` on 10^5 fixes
        idx = idx[np.linspace(0, idx.size - 1, _CLOCK_MAX_INTERVALS).astype(int)]
    grid = np.arange(-max_drift_ppm, max_drift_ppm + 1e-9, step_ppm)
    prof = [_profile_tau(1e-6 * ppm, offset0_s - 1e-6 * ppm * t_mid, vo_t, vo_c, g_t, d_gps, idx)
            for ppm in grid]
    costs = np.array([c for _, c in prof])
    b = int(np.argmin(costs))

    def profile(ppm: float) -> float:
        return _profile_tau(1e-6 * ppm, offset0_s - 1e-6 * ppm * t_mid, vo_t, vo_c, g_t,
                            d_gps, idx)[1]

    lo, hi = max(grid[0], grid[b] - step_ppm), min(grid[-1], grid[b] + step_ppm)
    ppm = float(grid[b])
    res = minimize_scalar(profile, bounds=(lo, hi), method="bounded", options={"xatol": 0.05})
    if res.fun <= costs[b]:
        ppm = float(res.x)
    rho = 1e-6 * ppm
    tau, cost = _profile_tau(rho, offset0_s - rho * t_mid, vo_t, vo_c, g_t, d_gps, idx)
    tau_ci, rho_ci = offset_confidence(vo_t, vo_p_m, g_t, g_p, tau, rho, fit_rate=True)
    return ClockFit(tau, rho, cost, int(all_idx.size), tau_ci, rho_ci, grid, costs, "affine")
