"""The offset search: default range, scan, bounded refinement and its warnings."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize_scalar

from geovo.config import SyncConfig
from geovo.errors import SyncError
from geovo.sync.basics import (
    _TIME_TOL_S,
    _check_inputs,
    _fmt_s,
    _interp,
    _norm0,
    step_lengths_m,
)
from geovo.sync.scan import _cost_one, _scan

# Gaps longer than this multiple of the median GPS interval are reported.
_GAP_FACTOR = 1.5


@dataclass(frozen=True)
class SyncResult:
    """Outcome of the offset search; the curve is what the J(tau) figure shows."""

    offset_s: float
    cost_m2: float
    n_intervals: int
    curve_offset_s: np.ndarray
    curve_cost_m2: np.ndarray  # NaN where fewer than min_intervals overlap
    range_s: tuple[float, float]
    step_s: float
    warnings: list[str] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)  # (t_start_s, duration_s)



def _default_range(vo_t, g_t, fraction) -> tuple[tuple[float, float], list[str]]:
    """Offsets keeping at least `fraction` of the shorter span overlapping (METHOD §3)."""
    warnings = []
    d_vo = vo_t[-1] - vo_t[0]
    d_gps = g_t[-1] - g_t[0]
    need = fraction * d_vo
    if need > d_gps:
        warnings.append(
            f"sync: too little overlap possible: the GPS log spans {d_gps:.1f} s, less than "
            f"{fraction:.0%} of the VO span {d_vo:.1f} s; searching offsets that overlap "
            f"{fraction:.0%} of the GPS span instead"
        )
        need = fraction * d_gps
    return (float(g_t[0] + need - vo_t[-1]), float(g_t[-1] - need - vo_t[0])), warnings


def _gaps(g_t: np.ndarray) -> list[tuple[float, float]]:
    dt = np.diff(g_t)
    med = float(np.median(dt))
    idx = np.flatnonzero(dt > _GAP_FACTOR * med)
    return [(float(g_t[i]), float(dt[i])) for i in idx]


def _other_minima(curve: np.ndarray, best: int, ratio: float, merge_n: int) -> list[int]:
    """Indices of the lowest point of every region with J < ratio*best apart from best's.

    Regions closer than merge_n grid steps are one basin (noise wiggles near the
    threshold must not count as a separate minimum).
    """
    level = ratio * curve[best]
    low = np.isfinite(curve) & (curve < level)
    idx = np.flatnonzero(low)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > merge_n)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [idx.size]])
    out = []
    for s, e in zip(starts, ends, strict=True):
        region = idx[s:e]
        if region[0] <= best <= region[-1]:
            continue
        out.append(int(region[np.argmin(curve[region])]))
    return out


def _overlap_fraction(offset_s, vo_t, g_t) -> float:
    lo = max(vo_t[0] + offset_s, g_t[0])
    hi = min(vo_t[-1] + offset_s, g_t[-1])
    return max(0.0, hi - lo) / (vo_t[-1] - vo_t[0])




def estimate_offset(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    cfg: SyncConfig | None = None,
) -> SyncResult:
    """Find tau (GPS time of VO time 0) minimising J; coarse exact scan + bounded refinement."""
    cfg = cfg or SyncConfig()
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    d_gps = step_lengths_m(g_p)
    warnings: list[str] = []
    gaps = _gaps(g_t)
    # Work in times relative to the first VO and GPS time: at epoch magnitudes (~1.7e9 s)
    # the phase keys, the grid and the refinement's tolerance (relative to |tau|) break.
    # Every tau below is relative; `shift` turns it back into the caller's clocks.
    shift = float(g_t[0] - vo_t[0])
    spans = f"VO {vo_t[0]:.3f}..{vo_t[-1]:.3f} s, GPS {g_t[0]:.3f}..{g_t[-1]:.3f} s"
    vo_t, g_t = vo_t - vo_t[0], g_t - g_t[0]
    if gaps:
        longest = max(gaps, key=lambda g: g[1])
        warnings.append(
            f"gps: {len(gaps)} gap(s) longer than {_GAP_FACTOR}x the median fix interval "
            f"(longest {longest[1]:.1f} s at t={longest[0]:.1f} s); each gap is one interval"
        )
    step_target = cfg.coarse_step_s or 0.5 * float(np.median(np.diff(vo_t)))

    if cfg.offset_s is not None:
        if not np.isfinite(cfg.offset_s):
            raise SyncError(f"the given offset must be a finite number of seconds, got "
                            f"{cfg.offset_s}")
        tau = float(cfg.offset_s) - shift
        sq, n = _cost_one(tau, vo_t, vo_c, g_t, d_gps)
        cost = sq / n if n else float("nan")
        if n < cfg.min_intervals:
            raise SyncError(
                f"offset {_fmt_s(tau + shift)} s leaves {n} GPS intervals inside the VO span; "
                f"at least {cfg.min_intervals} are needed"
            )
        rng = (tau - 5.0, tau + 5.0)
        off, curve, _, h = _scan(rng, step_target, vo_t, vo_c, g_t, d_gps, cfg.min_intervals)
        frac = _overlap_fraction(tau, vo_t, g_t)
        if frac < cfg.min_overlap_fraction:
            warnings.append(
                f"sync: too little overlap: at offset {tau + shift:.3f} s only {frac:.0%} of the "
                f"VO span is inside the GPS span (min {cfg.min_overlap_fraction:.0%})"
            )
        return SyncResult(tau + shift, cost, n, off + shift, curve,
                          (rng[0] + shift, rng[1] + shift), h, warnings, gaps)

    if cfg.offset_range_s is not None:
        rng = (float(cfg.offset_range_s[0]) - shift, float(cfg.offset_range_s[1]) - shift)
    else:
        rng, w = _default_range(vo_t, g_t, cfg.min_overlap_fraction)
        warnings += w
    off, curve, cnt, h = _scan(rng, step_target, vo_t, vo_c, g_t, d_gps, cfg.min_intervals)
    finite = np.flatnonzero(np.isfinite(curve))
    if finite.size == 0:
        raise SyncError(
            f"no offset in [{rng[0] + shift:.3f}, {rng[1] + shift:.3f}] s puts at least "
            f"{cfg.min_intervals} GPS intervals inside the VO time span ({spans})"
        )
    best = int(finite[np.argmin(curve[finite])])

    # Refine on the intervals inside over the whole bracket: the mean over a set that
    # changes with tau jumps where an interval enters or leaves the VO span, and such a
    # jump must not pose as the minimum (seen on real data at whole-second offsets).
    lo = max(off[best] - h, rng[0])
    hi = min(off[best] + h, rng[1])
    t_lo, t_hi = vo_t[0] - _TIME_TOL_S, vo_t[-1] + _TIME_TOL_S
    fixed = (g_t[:-1] - hi >= t_lo) & (g_t[1:] - lo <= t_hi)
    keep = np.flatnonzero(np.concatenate([fixed, [False]]) | np.concatenate([[False], fixed]))
    g_fix, d_fix = g_t[keep], step_lengths_m(g_p[keep])
    pair_ok = np.diff(keep) == 1  # consecutive kept fixes that form one original interval

    def objective(tau: float) -> float:
        p, _ = _interp(g_fix - tau, vo_t, vo_c, np.inf)
        a = _norm0(p[:, 1:] - p[:, :-1])
        return float(np.mean((a[pair_ok] - d_fix[pair_ok]) ** 2))

    tau = float(off[best])
    if hi > lo and np.count_nonzero(fixed) >= cfg.min_intervals:
        res = minimize_scalar(objective, bounds=(lo, hi), method="bounded",
                              options={"xatol": min(1e-4, h * 1e-2)})
        if np.isfinite(res.fun) and res.fun <= objective(tau):
            tau = float(res.x)
    sq_best, n_best = _cost_one(tau, vo_t, vo_c, g_t, d_gps)
    cost = sq_best / n_best if n_best else float("nan")

    if best in (int(finite[0]), int(finite[-1])):
        warnings.append(
            f"sync: the minimum of J at offset {tau + shift:.3f} s is on the edge of the search "
            f"range [{off[finite[0]] + shift:.3f}, {off[finite[-1]] + shift:.3f}] s; the true "
            "offset may lie outside it: widen the offset range"
        )
    merge_n = int(np.ceil(float(np.median(np.diff(g_t))) / h))
    others = _other_minima(curve, best, cfg.ambiguity_ratio, merge_n)
    if others:
        o = min(others, key=lambda i: curve[i])
        warnings.append(
            f"sync: ambiguous offset: another minimum at {off[o] + shift:.3f} s has cost "
            f"{curve[o]:.4g} m^2, less than {cfg.ambiguity_ratio}x the best {cost:.4g} m^2 at "
            f"{tau + shift:.3f} s; check the J(tau) curve or narrow the offset range"
        )
    frac = _overlap_fraction(tau, vo_t, g_t)
    if frac < cfg.min_overlap_fraction:
        warnings.append(
            f"sync: too little overlap: at offset {tau + shift:.3f} s only {frac:.0%} of the VO "
            f"span is inside the GPS span (min {cfg.min_overlap_fraction:.0%})"
        )
    return SyncResult(tau + shift, cost, n_best, off + shift, curve,
                      (rng[0] + shift, rng[1] + shift), h, warnings, gaps)
