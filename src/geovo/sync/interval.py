"""95 % interval of the offset (and rate): a HAC sandwich on the Δs residuals."""

from __future__ import annotations

import numpy as np

from geovo.errors import SyncError
from geovo.sync.basics import _check_inputs, _interp, _norm0, step_lengths_m

# Confidence (`offset_confidence`): a sandwich (Gauss-Newton) covariance of the
# least-squares estimate with a heteroscedasticity- and autocorrelation-consistent
# (Newey-West, Bartlett weights) middle term. With residuals r_j (Δs_vo - Δs_gps)
# and their derivatives G_j = d r_j / d(tau[, rho]) (central differences),
#   Cov = (G'G)^-1 [sum_l w_l sum_j (G_j r_j)(G_{j+l} r_{j+l})' + transpose] (G'G)^-1,
# w_l = 1 - l / (L + 1), L = max(5, ceil(4 (n/100)^(2/9))). The noise level is the
# residuals' own (no assumed GPS sigma), and correlation between neighbouring
# intervals (a GPS fix shared by two intervals, a wandering bias) enters through the
# lags. On short drives (n ~ 25 intervals) the HAC middle term is itself noisy and
# biased low, so the interval is estimate +- c(b) sqrt(Cov) with the fixed-b critical
# value of the Bartlett kernel, b = L / n (Kiefer & Vogelsang 2005, Econometric
# Theory 21: c(b) = 1.96 + 2.9694 b + 0.4160 b^2 - 0.5324 b^3 for a two-sided 95 %
# interval); c -> 1.96 on long drives. Calibration was checked on 50 simulated seeds
# (benchmarks/bench_alignment.py).


_DERIV_TAU_S = 0.02
_DERIV_RHO = 2e-5


def _fixed_intervals(vo_t, g_t, tau, rho, margin_s) -> np.ndarray:
    """Indices of intervals whose both fixes map inside the VO span with a margin."""
    tc = (g_t - tau) / (1.0 + rho)
    ins = (tc >= vo_t[0] + margin_s) & (tc <= vo_t[-1] - margin_s)
    return np.flatnonzero(ins[:-1] & ins[1:])


def _residuals(tau, rho, vo_t, vo_c, g_t, d_gps, idx) -> np.ndarray:
    """Δs_vo - Δs_gps on intervals idx at clock (tau, rho); VO clamped at its ends.

    Only the fixes of idx are interpolated (one query array of starts then ends).
    """
    ends = np.concatenate([g_t[idx], g_t[idx + 1]])
    p, _ = _interp((ends - tau) / (1.0 + rho), vo_t, vo_c, np.inf)
    a = _norm0(p[:, idx.size:] - p[:, :idx.size])
    return a - d_gps[idx]



def offset_confidence(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    offset_s: float,
    rate: float = 0.0,
    fit_rate: bool = False,
    interval_weights: np.ndarray | None = None,
    scale: float | None = None,
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """95 % intervals of tau [s] (and rho [ppm] when fit_rate): HAC sandwich (see above).

    interval_weights (one per GPS interval, e.g. 1 / (s_j^2 + s_{j+1}^2) from fix quality):
    the interval of the weighted least-squares offset; residuals and derivatives are scaled
    by sqrt(w), so the sandwich is (G'WG)^-1 [HAC of G_j w_j r_j] (G'WG)^-1.
    scale (the fitted VO scale s of the scale-free cost J_s): the interval of the offset
    that minimises J_s; residuals are s a_j - d_j and s is one more parameter of the
    sandwich (column a_j), so the interval of tau accounts for s being estimated too.
    """
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    d_gps = step_lengths_m(g_p)
    idx = _fixed_intervals(vo_t, g_t, offset_s, rate, _DERIV_TAU_S + abs(_DERIV_RHO) * vo_t[-1])
    n_par = (2 if fit_rate else 1) + (scale is not None)
    if idx.size < n_par + 3:
        raise SyncError(f"offset confidence needs at least {n_par + 3} GPS intervals inside the "
                        f"VO span, found {idx.size}")

    s_vo = 1.0 if scale is None else float(scale)
    d_idx = d_gps[idx]

    def r_at(tau: float, rho: float) -> np.ndarray:
        r0 = _residuals(tau, rho, vo_t, vo_c, g_t, d_gps, idx)
        return r0 if scale is None else s_vo * (r0 + d_idx) - d_idx

    r = r_at(offset_s, rate)
    cols = [(r_at(offset_s + _DERIV_TAU_S, rate) - r_at(offset_s - _DERIV_TAU_S, rate))
            / (2 * _DERIV_TAU_S)]
    if fit_rate:
        cols.append((r_at(offset_s, rate + _DERIV_RHO) - r_at(offset_s, rate - _DERIV_RHO))
                    / (2 * _DERIV_RHO))
    if scale is not None:
        cols.append((r + d_idx) / s_vo)  # d r / d s = a_j
    g = np.column_stack(cols)
    if interval_weights is not None:
        sw = np.sqrt(np.asarray(interval_weights, dtype=np.float64)[idx])
        r, g = r * sw, g * sw[:, None]
    n = r.size
    score = g * r[:, None]
    lags = max(5, int(np.ceil(4.0 * (n / 100.0) ** (2.0 / 9.0))))
    meat = score.T @ score
    for lag in range(1, min(lags, n - 1) + 1):
        c = score[lag:].T @ score[:-lag]
        meat += (1.0 - lag / (lags + 1.0)) * (c + c.T)
    bread = np.linalg.pinv(g.T @ g)
    cov = bread @ meat @ bread
    b = lags / n
    q = 1.96 + 2.9694 * b + 0.4160 * b**2 - 0.5324 * b**3  # fixed-b, Bartlett, 95 %
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    tau_ci = (float(offset_s - q * se[0]), float(offset_s + q * se[0]))
    rho_ci = None
    if fit_rate:
        rho_ci = (float(1e6 * (rate - q * se[1])), float(1e6 * (rate + q * se[1])))
    return tau_ci, rho_ci

