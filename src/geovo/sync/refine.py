"""The offset search: range, scan, candidates and their second opinion, refinement, warnings.

Choosing the offset (README "Choosing the offset", METHOD §3)
-------------------------------------------------------------
1. The range is the user's --offset-range (else the default) intersected with the
   offsets that keep ``min_overlap_fraction`` of the VO span inside the GPS span (of the
   GPS span when the log is the shorter): no minimum with less overlap can be chosen.
2. The exact scan of J (unweighted, METHOD §3) gives the candidates: its global minimum
   and the other basins (lowest point within one median GPS interval, outside the global
   minimum's region below ``ambiguity_ratio`` x its cost) cheaper than that ratio x the
   best, at most _MAX_CANDIDATES in all. Each is refined as before (bounded search
   within one grid step, on the intervals inside over that bracket).
3. With fix quality (per-fix sigma relative to the median: accuracy_m, else HDOP) that
   is not uniform, each candidate is also refined on the weighted J, each interval
   weighted by 1 / sigma_interval^2 = 1 / (s_j^2 + s_{j+1}^2) (the variance of a
   difference of two independent fixes), within +-max(1 s, one GPS interval) (a bias
   cluster moves the minimum inside its basin) and the way the unweighted one is found:
   on the scan's grid over every interval inside, then the bounded refinement. The
   weighted J ranks the candidates.
   With the receiver's accuracy (a sigma in metres) the weighted offset is the
   estimate. HDOP is a geometry factor that only scales a sigma, so with HDOP alone
   the weighted offset replaces the unweighted one only when the two differ by more
   than the half width of the weighted offset's 95 % interval (HAC, as
   offset_confidence); otherwise the unweighted offset, the definition Table I
   reproduces, stands (on fer-bumble the HDOP-weighted minimum sits 45 ms away, inside
   its +-70 ms interval). A weighted choice is ``decided_by`` "ds_weighted".
4. The position stage: for each candidate whose Δs cost is within ``ambiguity_ratio``
   of the Δs choice, one rigid (SE(3), no scale) fit of the VO at the GPS times onto
   the GPS positions over the whole overlap, weighted 1 / s^2; its residual RMS [m].
   Another candidate wins when its RMS is below _POSITION_RATIO (1/2) x the Δs choice's
   (``decided_by`` "positions", a warning first in the report): Δs matches step lengths
   only, so equal straights (or a repeated speed profile) give equal Δs costs, but
   placing the VO on the wrong stretch bends its shape away from the GPS track by
   metres; within a factor 2 the RMS difference may be VO drift or a shorter overlap,
   and Δs (ties -> Δs) decides. Measured: the repeated-pattern case of
   tests/test_sync_second_opinion.py.
5. The scale-free refinement of the chosen basin: J matches (1 + e) v(t - tau) to v(t)
   for a VO scale error e, which moves its minimum by about -e v / a where the speed
   trends (KITTI OXTS, 5 s: 54 ms per 0.5 %), a bias J's interval does not see. Within
   the weighted window (+-max(1 s, one GPS interval)) of the chosen offset,
   J_s(tau) = min_s mean (s a_j - d_j)^2 = (sum d^2 - (sum a d)^2 / sum a^2) / n is
   minimised the way the weighted J is (grid, then bounded search), weighted when the
   chosen offset was. J_s's offset replaces it (``cost_kind`` "scale_free") when the two
   lie more than J_s's 95 % half width apart (as the HDOP rule: Table I's 3.054 s on
   fer-bumble, J_s 0.8 ms away inside +-51 ms, stands). J_s is undefined where the
   fitted s leaves SCALE_RANGE (the VO barely moves there: sum a^2 tiny, any s fits);
   then, or when J_s has no minimum inside the window, J stands with a warning. J still
   scans and chooses the basin: a scale error moves the minimum by far less than a
   basin's width, and J_s over the whole range would need a second spectrum per scan.
The runner-up (metrics.json ``offset_runner_up_*``) is the best candidate not chosen,
else the lowest other basin even above the ratio; its cost ratio is
J(runner-up) / J(chosen) on the cost that ranked them (weighted when used).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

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
from geovo.sync.interval import offset_confidence
from geovo.sync.positions import _umeyama_batched
from geovo.sync.scan import (
    _MAX_GRID_OFFSETS,
    _cost_one,
    _scan,
    _scan_coarse_fine,
    _scan_size,
    local_minima,
)

# Gaps longer than this multiple of the median GPS interval are reported.
_GAP_FACTOR = 1.5
# The Δs minimum and up to this many minus one other basins get a second opinion (a
# repeated pattern, equal straights, gives one basin per repetition: all must be seen).
_MAX_CANDIDATES = 32
# Another candidate overturns the Δs choice when its position RMS is below this ratio of it.
_POSITION_RATIO = 0.5
# The weighted refinement searches +- max(this, one GPS interval) around a candidate.
_WEIGHTED_HALF_S = 1.0
# The scale-free refinement (module docstring, 5.): fitted VO scales outside this range
# mean the VO barely moves over those intervals (sum a^2 tiny), not a scale error.
SCALE_RANGE = (0.5, 2.0)
_CHI2_1_95 = 3.84  # chi-square, 1 degree of freedom, 95 %: J_s's offset must beat J's by this


@dataclass(frozen=True)
class OffsetCandidate:
    """One minimum of J with its second opinion (see the module docstring)."""

    offset_s: float
    cost_m2: float  # J (unweighted, METHOD §3) at offset_s
    cost_weighted_m2: float | None  # min of the fix-quality-weighted J; None: no weights
    position_rms_m: float  # residual RMS of the whole-overlap rigid fit; NaN if < 3 fixes
    n_fixes: int  # fixes in that fit

    @property
    def rank_cost_m2(self) -> float:
        return self.cost_m2 if self.cost_weighted_m2 is None else self.cost_weighted_m2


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
    # which stage chose offset_s: "ds" (J's minimum), "ds_weighted" (the fix-quality
    # weighted J moved it or chose another basin), "positions" (the rigid fit overturned
    # Δs; then warnings[0] says so) or "given" (--offset)
    decided_by: str = "ds"
    chosen: OffsetCandidate | None = None
    runner_up: OffsetCandidate | None = None
    # which cost placed offset_s within its basin: "scale_free" (J_s, module docstring 5.)
    # or "ds" (J, weighted where decided_by says so; also when J_s fell back: see
    # scale_fallback); vo_scale is J_s's fitted VO scale s at offset_s (None if undefined)
    cost_kind: str = "ds"
    vo_scale: float | None = None
    cost_scale_free_m2: float | None = None
    scale_fallback: str | None = None

    @property
    def runner_up_cost_ratio(self) -> float | None:
        """J(runner-up) / J(chosen) on the ranking cost (weighted when fix quality is used)."""
        if self.runner_up is None or self.chosen is None or not self.chosen.rank_cost_m2 > 0:
            return None
        return self.runner_up.rank_cost_m2 / self.chosen.rank_cost_m2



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


def _overlap_fraction(offset_s, vo_t, g_t) -> float:
    lo = max(vo_t[0] + offset_s, g_t[0])
    hi = min(vo_t[-1] + offset_s, g_t[-1])
    return max(0.0, hi - lo) / (vo_t[-1] - vo_t[0])




def _fix_weights(sigma_rel, n_fix: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(per-fix weights 1/s^2, per-interval weights 1/(s_j^2 + s_{j+1}^2) or None).

    sigma_rel: per-fix sigma relative to the median (accuracy_m, else HDOP); unknown (NaN)
    counts as the median. The interval weights are None when every fix is alike: then the
    weighted J is J and nothing changes.
    """
    if sigma_rel is None:
        return np.ones(n_fix), None
    s = np.asarray(sigma_rel, dtype=np.float64)
    if s.shape != (n_fix,):
        raise SyncError(f"fix quality must have one value per fix ({n_fix}), got {s.shape}")
    s = np.where(np.isfinite(s) & (s > 0), s, 1.0)
    if np.ptp(s) == 0:
        return np.ones(n_fix), None
    return 1.0 / s**2, 1.0 / (s[:-1] ** 2 + s[1:] ** 2)


def _fixed_objective(lo, hi, vo_t, vo_c, g_t, g_p, w_int, scale_free: bool = False):
    """J (weighted by w_int when given; J_s when scale_free, inf where s is out of range)
    on the intervals inside for every tau in [lo, hi].

    The mean over a set that changes with tau jumps where an interval enters or leaves the
    VO span, and such a jump must not pose as the minimum (seen on real data at
    whole-second offsets). Returns (objective, number of such intervals).
    """
    t_lo, t_hi = vo_t[0] - _TIME_TOL_S, vo_t[-1] + _TIME_TOL_S
    fixed = (g_t[:-1] - hi >= t_lo) & (g_t[1:] - lo <= t_hi)
    n_fixed = int(np.count_nonzero(fixed))
    keep = np.flatnonzero(np.concatenate([fixed, [False]]) | np.concatenate([[False], fixed]))
    g_fix, d_fix = g_t[keep], step_lengths_m(g_p[keep])
    pair_ok = np.diff(keep) == 1  # consecutive kept fixes that form one original interval
    w = None if w_int is None or keep.size < 2 else w_int[keep[:-1][pair_ok]]

    def objective(tau: float) -> float:
        p, _ = _interp(g_fix - tau, vo_t, vo_c, np.inf)
        a = _norm0(p[:, 1:] - p[:, :-1])
        if scale_free:
            j_s, _ = _scale_free_sums(a[pair_ok], d_fix[pair_ok], w)
            return j_s if np.isfinite(j_s) else np.inf
        r2 = (a[pair_ok] - d_fix[pair_ok]) ** 2
        return float(np.mean(r2)) if w is None else float(np.sum(w * r2) / np.sum(w))

    return objective, n_fixed


def _refine(c, h, rng, vo_t, vo_c, g_t, g_p, min_intervals) -> float:
    """Bounded search of J within one grid step of the grid offset c (METHOD §3)."""
    lo, hi = max(c - h, rng[0]), min(c + h, rng[1])
    objective, n_fixed = _fixed_objective(lo, hi, vo_t, vo_c, g_t, g_p, None)
    tau = float(c)
    if hi > lo and n_fixed >= min_intervals:
        res = minimize_scalar(objective, bounds=(lo, hi), method="bounded",
                              options={"xatol": min(1e-4, h * 1e-2)})
        if np.isfinite(res.fun) and res.fun <= objective(tau):
            tau = float(res.x)
    return tau


def _refine_weighted(c, half_s, h, rng, vo_t, vo_c, g_t, g_p, w_int,
                     min_intervals) -> float | None:
    """Minimum of the weighted J within +-half_s of c, the way the unweighted one is found:
    the weighted J on the grid c + k h over every interval inside (as the scan), then a
    bounded search within one step on the intervals inside over that bracket (_refine);
    None if no grid offset has min_intervals intervals. With equal weights this is the
    unweighted procedure, so only the weights can move the result."""
    lo, hi = max(c - half_s, rng[0]), min(c + half_s, rng[1])
    d_gps = step_lengths_m(g_p)
    n_half = int(np.floor(half_s / h + 1e-9))
    grid = c + h * np.arange(-n_half, n_half + 1)
    grid = grid[(grid >= lo) & (grid <= hi)]
    costs = np.array([_weighted_cost(t, vo_t, vo_c, g_t, d_gps, w_int, min_intervals)
                      for t in grid])
    if grid.size == 0 or not np.isfinite(costs).any():
        return None
    b = int(np.nanargmin(costs))
    tau = float(grid[b])
    blo, bhi = max(tau - h, lo), min(tau + h, hi)
    objective, n_fixed = _fixed_objective(blo, bhi, vo_t, vo_c, g_t, g_p, w_int)
    if bhi > blo and n_fixed >= min_intervals:
        res = minimize_scalar(objective, bounds=(blo, bhi), method="bounded",
                              options={"xatol": min(1e-4, h * 1e-2)})
        if np.isfinite(res.fun) and res.fun <= objective(tau):
            tau = float(res.x)
    return tau


def _weighted_cost(tau, vo_t, vo_c, g_t, d_gps, w_int, min_intervals: int = 1) -> float:
    """The weighted J at tau over every interval inside (the full set, like _cost_one);
    NaN with fewer than min_intervals."""
    p, ins = _interp(g_t - tau, vo_t, vo_c, _TIME_TOL_S)
    ok = ins[:-1] & ins[1:]
    if np.count_nonzero(ok) < max(1, min_intervals):
        return float("nan")
    a = _norm0(p[:, 1:] - p[:, :-1])
    return float(np.sum(w_int[ok] * (a[ok] - d_gps[ok]) ** 2) / np.sum(w_int[ok]))


def _scale_free_sums(a, d, w) -> tuple[float, float | None]:
    """(J_s, s) = (min_s mean_w (s a - d)^2, its argmin) from sum w d^2, sum w a d,
    sum w a^2; (NaN, None) when s is undefined (sum a^2 = 0) or outside SCALE_RANGE."""
    sw = float(np.sum(w)) if w is not None else float(a.size)
    wa = a if w is None else w * a
    s_aa, s_ad = float(np.dot(wa, a)), float(np.dot(wa, d))
    s_dd = float(np.sum(d * d)) if w is None else float(np.dot(w * d, d))
    if not s_aa > 0 or sw <= 0:
        return float("nan"), None
    scale = s_ad / s_aa
    if not SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]:
        return float("nan"), None
    return max(s_dd - s_ad * s_ad / s_aa, 0.0) / sw, scale


def scale_free_cost(tau, vo_t, vo_c, g_t, d_gps, w_int=None,
                    min_intervals: int = 1) -> tuple[float, float | None]:
    """(J_s(tau) [m^2], fitted VO scale s) over every interval inside (the set of J):
    J_s = (sum d^2 - (sum a d)^2 / sum a^2) / n, weighted by w_int when given; NaN and
    None with fewer than min_intervals or s outside SCALE_RANGE."""
    p, ins = _interp(g_t - tau, vo_t, vo_c, _TIME_TOL_S)
    ok = ins[:-1] & ins[1:]
    if np.count_nonzero(ok) < max(1, min_intervals):
        return float("nan"), None
    a = _norm0(p[:, 1:] - p[:, :-1])
    return _scale_free_sums(a[ok], d_gps[ok], None if w_int is None else w_int[ok])


def _refine_scale_free(c, half_s, h, rng, vo_t, vo_c, g_t, g_p, w_int, min_intervals):
    """Minimum of J_s within +-half_s of c, found the way _refine_weighted finds its own:
    J_s on the grid c + k h over every interval inside, then a bounded search within one
    step on the intervals inside over that bracket. Returns (tau, None) or (None, reason)
    when J_s must not decide: undefined at c, or its grid minimum on the window's edge
    (J_s still falling there: no basin of its own near J's)."""
    lo, hi = max(c - half_s, rng[0]), min(c + half_s, rng[1])
    # only fixes that can be inside for some tau in [lo, hi] (a contiguous run: a long log
    # would otherwise cost every grid point an interpolation of all its fixes)
    i0 = int(np.searchsorted(g_t, vo_t[0] + lo - 2 * _TIME_TOL_S, side="left"))
    i1 = int(np.searchsorted(g_t, vo_t[-1] + hi + 2 * _TIME_TOL_S, side="right"))
    g_t, g_p = g_t[i0:i1], g_p[i0:i1]
    w_int = None if w_int is None else w_int[i0 : max(i0, i1 - 1)]
    if g_t.size < 2:
        return None, "no GPS interval inside the VO span near J's minimum"
    d_gps = step_lengths_m(g_p)
    if not np.isfinite(scale_free_cost(c, vo_t, vo_c, g_t, d_gps, w_int, min_intervals)[0]):
        return None, (f"the fitted VO scale at J's minimum is outside "
                      f"{SCALE_RANGE[0]:g}..{SCALE_RANGE[1]:g} or undefined")
    n_half = int(np.floor(half_s / h + 1e-9))
    grid = c + h * np.arange(-n_half, n_half + 1)
    grid = grid[(grid >= lo) & (grid <= hi)]
    costs = np.array([scale_free_cost(t, vo_t, vo_c, g_t, d_gps, w_int, min_intervals)[0]
                      for t in grid])
    b = int(np.nanargmin(costs))
    if grid.size > 2 and (b == 0 or b == grid.size - 1):
        return None, (f"J_s has no minimum within +-{half_s:g} s of J's minimum (lowest on "
                      "the window's edge)")
    tau = float(grid[b])
    blo, bhi = max(tau - h, lo), min(tau + h, hi)
    objective, n_fixed = _fixed_objective(blo, bhi, vo_t, vo_c, g_t, g_p, w_int,
                                          scale_free=True)
    if bhi > blo and n_fixed >= min_intervals:
        res = minimize_scalar(objective, bounds=(blo, bhi), method="bounded",
                              options={"xatol": min(1e-4, h * 1e-2)})
        if np.isfinite(res.fun) and res.fun <= objective(tau):
            tau = float(res.x)
    return tau, None


def _position_rms(tau, vo_t, vo_c, g_t, g_p, w_fix) -> tuple[float, int]:
    """(weighted RMS [m] of one rigid SE(3) fit of the VO at the GPS times onto the fixes
    inside the VO span, number of those fixes); NaN with fewer than 3."""
    tc = g_t - tau
    idx = np.flatnonzero((tc >= vo_t[0] - _TIME_TOL_S) & (tc <= vo_t[-1] + _TIME_TOL_S))
    if idx.size < 3:
        return float("nan"), int(idx.size)
    p, _ = _interp(tc[idx], vo_t, vo_c, np.inf)
    w = w_fix[idx]
    r = _umeyama_batched(p.T, g_p[idx], w, np.array([0]), np.zeros(idx.size, dtype=np.int64))
    return float(np.sqrt(np.sum(r * r) / np.sum(w))), int(idx.size)


def _overlap_error(user, allowed, vo_t, g_t, fraction, shift) -> SyncError:
    best = max(_overlap_fraction(user[0], vo_t, g_t), _overlap_fraction(user[1], vo_t, g_t))
    return SyncError(
        f"no offset in the offset range [{user[0] + shift:.3f}, {user[1] + shift:.3f}] s keeps "
        f"{fraction:.0%} of the VO span ({vo_t[-1] - vo_t[0]:.1f} s) inside the GPS span "
        f"(min_overlap_fraction): the range's best overlap is {best:.0%}; offsets with "
        f"enough overlap are [{allowed[0] + shift:.3f}, {allowed[1] + shift:.3f}] s"
    )


def estimate_offset(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    cfg: SyncConfig | None = None,
    sigma_rel: np.ndarray | None = None,
    sigma_kind: Literal["accuracy", "hdop"] = "accuracy",
) -> SyncResult:
    """Find tau (GPS time of VO time 0): exact scan of J, candidates, second opinion.

    sigma_rel: per-fix sigma relative to the median (accuracy_m, else HDOP; NaN =
    unknown) or None; it weights the Δs cost and the position stage (module docstring).
    sigma_kind: "accuracy" (a sigma: the weighted offset is taken) or "hdop" (a geometry
    factor that only scales one: taken only beyond its 95 % interval from the unweighted).
    """
    cfg = cfg or SyncConfig()
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    w_fix, w_int = _fix_weights(sigma_rel, g_t.size)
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
        rms, n_fix = _position_rms(tau, vo_t, vo_c, g_t, g_p, w_fix)
        chosen = OffsetCandidate(
            tau + shift, cost,
            None if w_int is None else _weighted_cost(tau, vo_t, vo_c, g_t, d_gps, w_int),
            rms, n_fix)
        cost_s, vo_scale = scale_free_cost(tau, vo_t, vo_c, g_t, d_gps)
        return SyncResult(tau + shift, cost, n, off + shift, curve,
                          (rng[0] + shift, rng[1] + shift), h, warnings, gaps, "given", chosen,
                          None, "given", vo_scale, cost_s if np.isfinite(cost_s) else None)

    # The minimum-overlap rule holds for any range (METHOD §3): offsets with less overlap
    # are not scanned, so no minimum there can be chosen.
    allowed, w = _default_range(vo_t, g_t, cfg.min_overlap_fraction)
    warnings += w
    if cfg.offset_range_s is not None:
        user = (float(cfg.offset_range_s[0]) - shift, float(cfg.offset_range_s[1]) - shift)
        rng = (max(user[0], allowed[0]), min(user[1], allowed[1]))
        if rng[0] > rng[1]:
            raise _overlap_error(user, allowed, vo_t, g_t, cfg.min_overlap_fraction, shift)
    else:
        rng = allowed
    n_fine, h = _scan_size(rng, step_target, vo_t, g_t)
    med_dt = float(np.median(np.diff(g_t)))
    if n_fine > _MAX_GRID_OFFSETS and h < med_dt / 1.5:
        # a week of fixes against a short clip: coarse pass, fine scan around its basins
        off, curve, _, h, fine = _scan_coarse_fine(rng, step_target, vo_t, vo_c, g_t, d_gps,
                                                   cfg.min_intervals)
    else:
        off, curve, _, h = _scan(rng, step_target, vo_t, vo_c, g_t, d_gps, cfg.min_intervals)
        fine = np.ones(off.size, dtype=bool)
    finite = np.flatnonzero(np.isfinite(curve) & fine)
    if finite.size == 0:
        raise SyncError(
            f"no offset in [{rng[0] + shift:.3f}, {rng[1] + shift:.3f}] s puts at least "
            f"{cfg.min_intervals} GPS intervals inside the VO time span ({spans})"
        )
    best = int(finite[np.argmin(curve[finite])])

    # Candidates (module docstring, 2.): the global minimum, then the other basins; a
    # basin is the lowest point within one GPS interval, outside the best's region below
    # ambiguity_ratio x its cost (wiggles of that region are not a second minimum).
    merge_s = max(med_dt, h)
    level = cfg.ambiguity_ratio * curve[best]
    low = finite[curve[finite] < level]
    cut = np.flatnonzero(np.diff(off[low]) > merge_s)
    r_lo = np.searchsorted(cut, int(np.searchsorted(low, best)), side="left")
    reg_a = off[low[0 if r_lo == 0 else cut[r_lo - 1] + 1]]
    reg_b = off[low[cut[r_lo] if r_lo < cut.size else low.size - 1]]
    mins = local_minima(off, curve, merge_s, None if fine.all() else fine,
                        k_max=2 * _MAX_CANDIDATES)
    others = [int(i) for i in mins
              if off[i] < reg_a - merge_s or off[i] > reg_b + merge_s]
    below_all = [i for i in others if curve[i] < level]
    below = below_all[: _MAX_CANDIDATES - 1]
    if len(below_all) > len(below) or (len(mins) == 2 * _MAX_CANDIDATES
                                        and curve[mins[-1]] < level):
        warnings.append(
            f"sync: J has more than {_MAX_CANDIDATES} minima below {cfg.ambiguity_ratio}x the "
            f"best; only the {_MAX_CANDIDATES} lowest got the position stage's opinion: "
            "narrow the offset range"
        )
    grid_idx = [best] + below

    half_w = max(_WEIGHTED_HALF_S, med_dt)

    def assess(i: int) -> tuple[OffsetCandidate, float, bool, bool]:
        """(candidate of grid point i, its unweighted offset, whether the weighted offset
        was taken, whether it lies beyond the weighted 95 % half width from the unweighted)."""
        tau_u = _refine(off[i], h, rng, vo_t, vo_c, g_t, g_p, cfg.min_intervals)
        tau, cost_w, taken, material = tau_u, None, False, False
        if w_int is not None:
            tau_w = _refine_weighted(tau_u, half_w, h, rng, vo_t, vo_c, g_t, g_p, w_int,
                                     cfg.min_intervals)
            if tau_w is not None:
                try:
                    ci, _ = offset_confidence(vo_t, vo_c.T, g_t, g_p, tau_w,
                                              interval_weights=w_int)
                    hw = 0.5 * (ci[1] - ci[0])
                except SyncError:
                    hw = np.inf
                material = abs(tau_w - tau_u) > hw
                if material or sigma_kind == "accuracy":
                    tau, taken = tau_w, tau_w != tau_u
            cost_w = _weighted_cost(tau, vo_t, vo_c, g_t, d_gps, w_int)
        sq, n = _cost_one(tau, vo_t, vo_c, g_t, d_gps)
        rms, n_fix = _position_rms(tau, vo_t, vo_c, g_t, g_p, w_fix)
        cand = OffsetCandidate(tau, sq / n if n else float("nan"), cost_w, rms, n_fix)
        return cand, tau_u, taken, material

    assessed = [assess(i) for i in grid_idx]
    cands = [a[0] for a in assessed]
    # Δs choice: the lowest J (weighted where the fix quality varies) after refinement
    k_ds = min(range(len(cands)), key=lambda k: (cands[k].rank_cost_m2, k))
    decided_by = "ds_weighted" if (k_ds != 0 and w_int is not None) or assessed[k_ds][2] \
        else "ds"
    pick = cands[k_ds]
    pool = [k for k in range(len(cands))
            if cands[k].rank_cost_m2 <= cfg.ambiguity_ratio * pick.rank_cost_m2]
    k_pos = min(pool, key=lambda k: (np.nan_to_num(cands[k].position_rms_m, nan=np.inf), k))
    k_chosen = k_ds
    lead: list[str] = []
    if k_pos != k_ds and cands[k_pos].position_rms_m < _POSITION_RATIO * pick.position_rms_m:
        k_chosen, decided_by = k_pos, "positions"
        c = cands[k_pos]
        lead.append(
            f"sync: the position stage overturned the Δs minimum: offset "
            f"{c.offset_s + shift:.3f} s (J {c.rank_cost_m2:.4g} m^2, rigid-fit RMS "
            f"{c.position_rms_m:.3g} m) instead of "
            f"{pick.offset_s + shift:.3f} s (J {pick.rank_cost_m2:.4g} m^2, RMS "
            f"{pick.position_rms_m:.3g} m); Δs alone was ambiguous: check the J(tau) curve"
        )
    chosen = cands[k_chosen]
    # 5. the scale-free refinement of the chosen basin (module docstring)
    w_used = w_int if assessed[k_chosen][2] else None
    tau_s, fallback = _refine_scale_free(chosen.offset_s, half_w, h, rng, vo_t, vo_c, g_t,
                                         g_p, w_used, cfg.min_intervals)
    cost_kind = "ds"
    if tau_s is not None:
        # material only beyond J_s's 95 % half width from J's offset (as the HDOP weights)
        _, s_at = scale_free_cost(tau_s, vo_t, vo_c, g_t, d_gps, w_used)
        try:
            ci, _ = offset_confidence(vo_t, vo_c.T, g_t, g_p, tau_s, interval_weights=w_used,
                                      scale=s_at)
            hw_s = 0.5 * (ci[1] - ci[0])
        except SyncError:
            hw_s = np.inf
        # ... and only where J_s prefers its own minimum by more than its noise: a likelihood
        # ratio n (J_s(J's tau) - J_s(tau_s)) / J_s(tau_s) above chi2(1) 95 %. A real VO's
        # J_s can be nearly flat along the offset (a recorded KITTI raw drive: 1 % apart at
        # 105 ms), where the local interval alone claims +-18 ms for a wrong minimum.
        js_s, _ = scale_free_cost(tau_s, vo_t, vo_c, g_t, d_gps, w_used)
        js_j, _ = scale_free_cost(chosen.offset_s, vo_t, vo_c, g_t, d_gps, w_used)
        _, n_s = _cost_one(tau_s, vo_t, vo_c, g_t, d_gps)
        lr = (n_s * (js_j - js_s) / js_s if np.isfinite(js_j) and np.isfinite(js_s)
              and js_s > 0 else np.inf)
        if not abs(tau_s - chosen.offset_s) > hw_s:
            fallback = (f"J_s's minimum is {1e3 * abs(tau_s - chosen.offset_s):.1f} ms from "
                        f"J's, within its 95 % half width {1e3 * hw_s:.1f} ms")
            tau_s = None
        elif not lr > _CHI2_1_95:
            fallback = (f"J_s's minimum is {1e3 * abs(tau_s - chosen.offset_s):.1f} ms from "
                        f"J's, but J_s prefers it by a likelihood ratio of only {lr:.2f} "
                        f"(<= {_CHI2_1_95}, chi2(1) 95 %)")
            tau_s = None
    if tau_s is not None:
        cost_kind = "scale_free"
        sq, n = _cost_one(tau_s, vo_t, vo_c, g_t, d_gps)
        rms, n_fix = _position_rms(tau_s, vo_t, vo_c, g_t, g_p, w_fix)
        chosen = replace(
            chosen, offset_s=tau_s, cost_m2=sq / n if n else float("nan"),
            cost_weighted_m2=(None if w_int is None
                              else _weighted_cost(tau_s, vo_t, vo_c, g_t, d_gps, w_int)),
            position_rms_m=rms, n_fixes=n_fix)
        cands[k_chosen] = chosen
    elif not fallback.startswith("J_s's minimum is"):
        warnings.append(f"sync: the offset is J's minimum, not the scale-free J_s's: {fallback}")
    cost_s, vo_scale = scale_free_cost(chosen.offset_s, vo_t, vo_c, g_t, d_gps, w_used)
    tau = chosen.offset_s
    rest = [k for k in range(len(cands)) if k != k_chosen]
    if rest:
        runner_up = cands[min(rest, key=lambda k: (cands[k].rank_cost_m2, k))]
    elif others:
        runner_up = assess(others[0])[0]
    else:
        runner_up = None
    # unresolved: another pooled basin whose rigid fit is not clearly worse than the chosen
    unresolved = [k for k in pool if k != k_chosen
                  and not cands[k].position_rms_m * _POSITION_RATIO > chosen.position_rms_m]

    i_chosen = grid_idx[k_chosen]
    if i_chosen in (int(finite[0]), int(finite[-1])):
        warnings.append(
            f"sync: the minimum of J at offset {tau + shift:.3f} s is on the edge of the search "
            f"range [{off[finite[0]] + shift:.3f}, {off[finite[-1]] + shift:.3f}] s; the true "
            "offset may lie outside it: widen the offset range"
        )
    if unresolved:
        o = cands[min(unresolved, key=lambda k: (cands[k].rank_cost_m2, k))]
        warnings.append(
            f"sync: ambiguous offset: another minimum at {o.offset_s + shift:.3f} s has cost "
            f"{o.rank_cost_m2:.4g} m^2, less than {cfg.ambiguity_ratio}x the best "
            f"{chosen.rank_cost_m2:.4g} m^2 at {tau + shift:.3f} s, and the position stage "
            "cannot tell them apart (rigid-fit RMS "
            f"{o.position_rms_m:.3g} vs {chosen.position_rms_m:.3g} m); check the J(tau) curve "
            "or narrow the offset range"
        )
    if decided_by == "ds_weighted" and (k_ds != 0 or assessed[k_ds][3]):
        warnings.append(
            f"sync: weighting the Δs cost by fix quality moved the offset to {tau + shift:.3f} s "
            f"from the unweighted J's minimum {assessed[0][1] + shift:.3f} s, beyond the "
            "weighted offset's 95 % interval: some fixes are reported much worse than others"
            if k_ds == 0 else
            f"sync: weighting the Δs cost by fix quality chose the minimum at {tau + shift:.3f} s "
            f"over the unweighted J's at {assessed[0][1] + shift:.3f} s"
        )
    frac = _overlap_fraction(tau, vo_t, g_t)
    if frac < cfg.min_overlap_fraction:
        warnings.append(
            f"sync: too little overlap: at offset {tau + shift:.3f} s only {frac:.0%} of the VO "
            f"span is inside the GPS span (min {cfg.min_overlap_fraction:.0%})"
        )
    _, n_best = _cost_one(tau, vo_t, vo_c, g_t, d_gps)

    def out(c: OffsetCandidate | None) -> OffsetCandidate | None:
        return None if c is None else replace(c, offset_s=c.offset_s + shift)

    return SyncResult(tau + shift, chosen.cost_m2, n_best, off + shift, curve,
                      (rng[0] + shift, rng[1] + shift), h, lead + warnings, gaps, decided_by,
                      out(chosen), out(runner_up), cost_kind, vo_scale,
                      cost_s if np.isfinite(cost_s) else None, fallback)
