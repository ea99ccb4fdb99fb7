"""Affine clock refined on positions: one (tau, rho) shared by per-window rigid fits (METHOD §8).

Why positions. The Δs stage (sync.estimate_offset_affine) compares step lengths; a
time error delta changes a step length by a delta (a the acceleration), and summing
Δs residuals over a drive telescopes the white GPS noise of neighbouring fixes, so
its rate averages badly. A time error delta moves a GPS-compared *position* by
v(t) delta instead: the sensitivity is the speed, ~5x the acceleration on a
stop-and-go drive, and each fix's noise enters once.

Model. Camera time of GPS time g: t_cam = (g - tau) / (1 + rho), VO interpolated
linearly there (clamped at its ends). The fixes inside the VO span (with a margin
covering the search bounds) are cut into windows of ``window_s`` of GPS time (a
last window shorter than half that joins the one before). Each window w has its
own rigid transform (R_w, T_w): a real VO drifts, so one transform for a whole
drive would let the drift pose as a clock error; over a window of 1-3 minutes the
drift is small. For given (tau, rho) the transforms are closed form (weighted
Umeyama without scale, weights 1 / sigma_rel^2 from the fix quality, HDOP or the
receiver's accuracy), so the cost
    C(tau, rho) = sum_w sum_{i in w} w_i |R_w p_vo(t_cam,i) + T_w - g_i|^2
is a function of the two clock parameters only (variable projection, Golub &
Pereyra 1973) and is minimised by Gauss-Newton (scipy least_squares, trust region,
central-difference Jacobian of the profiled residuals) from the Δs estimate,
within +-0.5 s of its offset and the configured rate range. The parameters are the
offset at the middle of the used camera time, a = tau + rho t_mid, and rho: a and
rho are then nearly uncorrelated, and tau = a - rho t_mid.
``model="yaw"`` levels the VO once (a global Umeyama at the start clock) and
fits only a heading and a translation per window (measured on the 20-minute
stop-and-go drive, 20 seeds, 0.5 m white GPS noise: the same errors as rigid to
0.1 ppm, so the per-window freedom costs little; kept as an option for VO whose
tilt is trusted more than its heading).

What a window cannot see. A rigid transform absorbs a constant shift (straight
line at constant speed) and a rotation (an arc at constant speed), so the timing
information is the speed *variation* within each window; a drive at constant
speed on straights constrains the clock here no better than in Δs, and the
interval below says so.

Confidence: a delete-one-window jackknife, linearised. Within a window the GPS bias
(Gauss-Markov, tau_b ~ 30 s) and the VO drift correlate the residuals arbitrarily;
windows of >= 1 minute are nearly independent of each other, so the windows are
the resampling unit (no assumed GPS sigma). Leaving window g out moves the estimate
by one Gauss-Newton step delta_g = (A - A_g)^-1 J_g' r_g (A = J'J over all windows,
A_g, J_g, r_g window g's share of the profiled Jacobian and residuals), and
    Cov = (G-1)/G sum_g (delta_g - mean delta)(delta_g - mean delta)'.
This is the CR3 cluster-robust variance (MacKinnon & White 1985; Bell & McCaffrey
2002). The plain cluster sandwich (J'J)^-1 [G/(G-1) sum_g s_g s_g'] (J'J)^-1 was
measured first and under-covered the rate (17/20 seeds, 20-minute drive): the
end windows carry most of the rate's information and the fit shrinks their own
residuals; the jackknife undoes that shrinkage (20/20). With G windows the 95 %
interval uses Student's t with G - 1 degrees of freedom (Cameron & Miller 2015,
J. Human Resources 50, §VI). Coverage over simulated seeds is in
benchmarks/bench_alignment.py and tests/test_sync_positions.py.

When not to use it (`choose_clock`): fewer than ``MIN_WINDOWS`` windows, a
minimum on the search bounds, a position interval not narrower than the Δs one
(no speed variation, a short drive, VO drift), or a disagreement with the Δs
estimate larger than the two intervals' half widths added: then the Δs estimate
stands, with a warning that says why. Measured on `geovo simulate drive`'s own VO
(600 s stop-and-go, 33 % final drift): the per-window residuals are ~20 m RMS and
the stage falls back; on fer-bumble (111 s) too.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import t as student_t

from geovo.errors import SyncError
from geovo.sync.basics import _check_inputs, _interp
from geovo.sync.clock import ClockFit

MIN_WINDOWS = 4  # fewer clusters leave the rate's interval with < 3 degrees of freedom
_MIN_FIXES_PER_WINDOW = 10
_A_BOUND_S = 0.5  # search +- this around the Δs offset at the drive's middle
_STEP_A_S = 5e-3  # central-difference steps of the Jacobian (VO is piecewise linear)
_STEP_RHO = 5e-7


@dataclass(frozen=True)
class PositionClockFit:
    """tau, rho from the position stage, with 95 % intervals and what they rest on."""

    offset_s: float  # tau, GPS time of camera time 0 (relative clock of the caller)
    rate: float
    offset_ci_s: tuple[float, float]
    rate_ci_ppm: tuple[float, float]
    offset_mid_s: float  # a = tau + rho t_mid: the offset at the middle of the used span
    t_mid_s: float
    cost_m2: float  # weighted mean squared position residual after the per-window fits
    n_fixes: int
    n_windows: int
    window_s: float
    model: str
    at_bound: bool = False  # the minimum lies on the search bounds (a real VO's drift pulls)

    @property
    def drift_ppm(self) -> float:
        return 1e6 * self.rate


def window_ids(g_t_s: np.ndarray, window_s: float) -> np.ndarray:
    """Window index of each (sorted) GPS time: cuts every window_s; a short tail joins."""
    g = np.asarray(g_t_s, dtype=np.float64)
    ids = np.floor((g - g[0]) / window_s).astype(np.int64)
    last = int(ids[-1])
    if last > 0 and g[-1] - (g[0] + last * window_s) < 0.5 * window_s:
        ids[ids == last] = last - 1
    # windows with too few fixes (a gap) join the one before
    counts = np.bincount(ids)
    keep = np.flatnonzero(counts >= _MIN_FIXES_PER_WINDOW)
    if keep.size == 0:
        return np.zeros_like(ids)
    remap = np.searchsorted(keep, np.arange(counts.size), side="right") - 1
    return np.maximum(remap, 0)[ids]


def _umeyama_batched(p: np.ndarray, g: np.ndarray, w: np.ndarray, starts: np.ndarray,
                     ids: np.ndarray) -> np.ndarray:
    """Weighted residuals sqrt(w) (R_w p + T_w - g) with per-window rigid (R_w, T_w), any dim."""
    sw = np.add.reduceat(w, starts)
    mu_p = np.add.reduceat(w[:, None] * p, starts) / sw[:, None]
    mu_g = np.add.reduceat(w[:, None] * g, starts) / sw[:, None]
    pc, gc = p - mu_p[ids], g - mu_g[ids]
    h = np.add.reduceat(w[:, None, None] * pc[:, :, None] * gc[:, None, :], starts)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)))
    d[d == 0] = 1.0
    fix = np.ones((h.shape[0], p.shape[1]))
    fix[:, -1] = d
    rot = np.swapaxes(vt, 1, 2) @ (fix[:, :, None] * np.swapaxes(u, 1, 2))
    res = np.einsum("kij,kj->ki", rot[ids], pc) - gc
    return res * np.sqrt(w)[:, None]


def _level(p: np.ndarray, g: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Global weighted Umeyama rotation of VO onto GPS (levels the VO for the yaw model)."""
    sw = w.sum()
    pc = p - (w[:, None] * p).sum(0) / sw
    gc = g - (w[:, None] * g).sum(0) / sw
    u, _, vt = np.linalg.svd((w[:, None] * pc).T @ gc)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def refine_clock_positions(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    offset0_s: float,
    rate0: float,
    window_s: float = 120.0,
    sigma_rel: np.ndarray | None = None,
    max_drift_ppm: float = 300.0,
    model: Literal["rigid", "yaw"] = "rigid",
) -> PositionClockFit:
    """(tau, rho) minimising the profiled per-window rigid position cost (see above).

    offset0_s, rate0: the Δs estimate (start point). sigma_rel: per-fix error relative
    to the median (HDOP or accuracy); None or NaN = 1. Raises SyncError when fewer than
    MIN_WINDOWS windows of at least 10 fixes lie inside the VO span.
    """
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    if not (np.isfinite(window_s) and window_s > 0):
        raise SyncError(f"the clock window must be a positive number of seconds, got {window_s}")
    rel = np.ones(g_t.size) if sigma_rel is None else np.asarray(sigma_rel, dtype=np.float64)
    if rel.shape != g_t.shape:
        raise SyncError(f"sigma_rel must have one value per fix ({g_t.size}), got {rel.shape}")
    rel = np.where(np.isfinite(rel) & (rel > 0), rel, 1.0)
    rho_lo = max(-1e-6 * max_drift_ppm, rate0 - 1e-6 * max_drift_ppm)
    rho_hi = min(1e-6 * max_drift_ppm, rate0 + 1e-6 * max_drift_ppm)
    span = float(vo_t[-1] - vo_t[0])
    margin = _A_BOUND_S + max(rate0 - rho_lo, rho_hi - rate0) * span + 0.1
    tc0 = (g_t - offset0_s) / (1.0 + rate0)
    inside = (tc0 >= vo_t[0] + margin) & (tc0 <= vo_t[-1] - margin)
    sel = np.flatnonzero(inside)
    if sel.size < MIN_WINDOWS * _MIN_FIXES_PER_WINDOW:
        raise SyncError(f"the position clock stage needs at least "
                        f"{MIN_WINDOWS * _MIN_FIXES_PER_WINDOW} fixes inside the VO span with a "
                        f"{margin:.2f} s margin, found {sel.size}")
    g_sel, gp = g_t[sel], g_p[sel]
    ids = window_ids(g_sel, window_s)
    n_win = int(ids[-1]) + 1
    if n_win < MIN_WINDOWS:
        raise SyncError(f"the position clock stage needs at least {MIN_WINDOWS} windows of "
                        f"{window_s:g} s with {_MIN_FIXES_PER_WINDOW} fixes each, the overlap "
                        f"gives {n_win}; use a shorter --clock-window or a longer drive")
    starts = np.flatnonzero(np.diff(np.concatenate([[-1], ids])))
    w = 1.0 / rel[sel] ** 2
    t_mid = float(np.sum(w * tc0[sel]) / np.sum(w))
    a0 = offset0_s + rate0 * t_mid

    def vo_at(a: float, rho: float) -> np.ndarray:
        tc = (g_sel - (a - rho * t_mid)) / (1.0 + rho)
        p, _ = _interp(tc, vo_t, vo_c, np.inf)
        return p.T

    level = _level(vo_at(a0, rate0), gp, w) if model == "yaw" else None

    def residuals(x: np.ndarray) -> np.ndarray:
        p = vo_at(x[0], 1e-6 * x[1])
        if level is None:
            return _umeyama_batched(p, gp, w, starts, ids).ravel()
        p = p @ level.T
        xy = _umeyama_batched(p[:, :2], gp[:, :2], w, starts, ids)
        z = _umeyama_batched(p[:, 2:], gp[:, 2:], w, starts, ids)  # 1-D: a shift only
        return np.column_stack([xy, z]).ravel()

    steps = np.array([_STEP_A_S, 1e6 * _STEP_RHO])

    def jac(x: np.ndarray) -> np.ndarray:
        cols = []
        for k in range(2):
            e = np.zeros(2)
            e[k] = steps[k]
            cols.append((residuals(x + e) - residuals(x - e)) / (2 * steps[k]))
        return np.column_stack(cols)

    x0 = np.array([a0, 1e6 * rate0])
    lo = np.array([a0 - _A_BOUND_S, 1e6 * rho_lo])
    hi = np.array([a0 + _A_BOUND_S, 1e6 * rho_hi])
    fit = least_squares(residuals, x0, jac=jac, bounds=(lo, hi), method="trf",
                        x_scale=np.array([0.01, 10.0]), xtol=1e-10, ftol=1e-12, gtol=1e-12)
    x = fit.x
    r = residuals(x)
    jm = jac(x)
    n_dim = r.size // sel.size
    cov = _jackknife_cov(jm.reshape(sel.size, n_dim, 2), r.reshape(sel.size, n_dim), starts)
    q = float(student_t.ppf(0.975, n_win - 1))
    a, ppm = float(x[0]), float(x[1])
    rho = 1e-6 * ppm
    tau = a - rho * t_mid
    grad = np.array([1.0, -1e-6 * t_mid])  # d tau / d (a, ppm)
    se_tau = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    se_ppm = float(np.sqrt(max(cov[1, 1], 0.0)))
    return PositionClockFit(
        offset_s=tau, rate=rho, offset_ci_s=(tau - q * se_tau, tau + q * se_tau),
        rate_ci_ppm=(ppm - q * se_ppm, ppm + q * se_ppm), offset_mid_s=a, t_mid_s=t_mid,
        cost_m2=float(np.sum(r * r) / np.sum(w)), n_fixes=int(sel.size), n_windows=n_win,
        window_s=float(window_s), model=model,
        at_bound=bool(np.any(np.isclose(x, lo, rtol=0, atol=1e-6 * np.abs(hi - lo))
                             | np.isclose(x, hi, rtol=0, atol=1e-6 * np.abs(hi - lo)))))


def _jackknife_cov(jac: np.ndarray, r: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Delete-one-window jackknife covariance of the clock parameters, linearised (see above).

    jac (K, d, 2), r (K, d): profiled weighted residuals and their Jacobian, fixes in window
    order. Leaving window g out moves the estimate by one Gauss-Newton step
    delta_g = (A - A_g)^-1 s_g (A = J'J, A_g and s_g = J_g' r_g the window's share), and
    Cov = (G-1)/G sum_g (delta_g - mean)(delta_g - mean)'.
    """
    a_i = np.einsum("kdi,kdj->kij", jac, jac)
    s_i = np.einsum("kdi,kd->ki", jac, r)
    a_g = np.add.reduceat(a_i, starts)
    s_g = np.add.reduceat(s_i, starts)
    full = a_g.sum(axis=0)
    delta = np.stack([np.linalg.lstsq(full - a, s, rcond=None)[0] for a, s in zip(a_g, s_g,
                                                                                  strict=True)])
    dc = delta - delta.mean(axis=0)
    n_g = delta.shape[0]
    return (n_g - 1.0) / n_g * (dc.T @ dc)


def choose_clock(ds: ClockFit, pos: PositionClockFit | None,
                 reason: str | None = None) -> tuple[ClockFit, list[str]]:
    """The affine ClockFit to report: the position stage unless it is ill-conditioned.

    ds: the Δs stage (coarse, fallback). pos: the position stage, None when it could not
    run (reason says why). Falls back to ds, with a warning, when the position interval of
    the rate is not narrower than the Δs one, or when the two disagree (rate, or offset at
    the drive's middle) by more than their two half widths added.
    """
    if pos is None:
        return replace(ds, stage="ds"), [
            f"sync: clock rate from the Δs profile only (the position refinement could not run: "
            f"{reason}); its interval is wider"]
    hw_pos = 0.5 * (pos.rate_ci_ppm[1] - pos.rate_ci_ppm[0])
    hw_ds = 0.5 * (ds.rate_ci_ppm[1] - ds.rate_ci_ppm[0])
    why = None
    if pos.at_bound:
        why = (f"its minimum ({pos.drift_ppm:+.1f} ppm, offset {pos.offset_s:.4f} s) lies on "
               f"the edge of its search range (+-{1e3 * _A_BOUND_S:.0f} ms, the rate range): "
               "VO drift or a wrong coarse stage")
    elif not hw_pos < hw_ds:
        why = (f"its rate interval (+-{hw_pos:.1f} ppm) is not narrower than the Δs one "
               f"(+-{hw_ds:.1f} ppm): too little timing information in the windows (a short "
               "drive, little speed variation or VO drift)")
    elif abs(pos.drift_ppm - ds.drift_ppm) > hw_pos + hw_ds:
        why = (f"it disagrees with the Δs stage: {pos.drift_ppm:+.1f} vs {ds.drift_ppm:+.1f} ppm, "
               f"more than the intervals allow (+-{hw_pos:.1f}, +-{hw_ds:.1f})")
    else:
        ds_mid = ds.offset_s + ds.rate * pos.t_mid_s
        hw_ds_tau = 0.5 * (ds.offset_ci_s[1] - ds.offset_ci_s[0])
        hw_pos_tau = 0.5 * (pos.offset_ci_s[1] - pos.offset_ci_s[0])
        if abs(pos.offset_mid_s - ds_mid) > hw_ds_tau + hw_pos_tau:
            why = (f"its offset at the drive's middle disagrees with the Δs stage by "
                   f"{1e3 * abs(pos.offset_mid_s - ds_mid):.0f} ms, more than the intervals "
                   "allow")
    if why is not None:
        return replace(ds, stage="ds"), [
            f"sync: clock rate from the Δs profile only; the position refinement was not used: "
            f"{why}"]
    return replace(ds, offset_s=pos.offset_s, rate=pos.rate, offset_ci_s=pos.offset_ci_s,
                   rate_ci_ppm=pos.rate_ci_ppm, stage="positions",
                   n_windows=pos.n_windows), []
