"""Time synchronisation of a VO trajectory with a GPS log (METHOD §3).

The unknown is tau, the GPS time of camera frame 0: the VO position at GPS time
t is ``p_vo(t - tau)``. Travelled distances over GPS intervals do not depend on
how the two frames are rotated, so tau is found before any spatial alignment by
minimising the mean squared difference of the per-interval distances,
``J(tau) = mean_j (||p_vo(g_{j+1} - tau) - p_vo(g_j - tau)|| - ds_gps_j)^2`` over
the GPS intervals that lie fully inside the shifted VO time span.

How the coarse scan stays fast and exact
----------------------------------------
A million VO poses against 100,000 fixes gives a default range of ~10^5 s, i.e.
~2 million grid offsets of half a frame; a per-offset loop would cost ~10^11
interpolations. The scan therefore works on a uniform offset grid
``tau_k = k h`` whose step h divides the median GPS interval (h is the requested
step rounded down to ``median_gps_dt / integer``). Each GPS time is written as
``g = n h + r`` (integer n, phase r in [0, h)). For a fixed phase r the VO is
sampled once at ``m h + r`` for every integer m; the VO position at ``g_j - tau_k``
is then exactly the sample ``m = n_j - k``, so no approximation is made - the
samples *are* the linear interpolation sync_cost uses. Intervals with the same
(start phase, end phase, length in steps, start index mod P) form a group, P being
the number of steps per median GPS interval. For a group, J's numerator splits
into ``sum d^2 - 2 sum a d + sum a^2`` over the overlapping intervals, with
``a(m)`` the distance between VO samples m and m + length (0 where invalid):
- which intervals overlap at offset k is a contiguous block of start indices
  (the VO span is an interval), so the count and ``sum d^2`` are range sums over
  a cumulative histogram, O(K);
- ``sum a^2`` and ``sum a d`` are cross-correlations of the GPS impulse trains
  (1 and d at each start index) with ``a^2`` and ``a``. Start indices of a group
  are P apart, so the correlation is done polyphase: the GPS train at the coarse
  index n // P against the P sub-sequences ``a[P w + sigma]``, with real FFTs of
  length ~ (GPS span + VO span) / median GPS interval (P times shorter than on
  the fine grid), summed in the frequency domain; lags without overlap are
  masked so the circular FFT cannot alias them.
GPS logged at whole seconds (the normal case) has one phase and one group per
distinct gap length. Groups too small to pay for their FFTs (e.g. a few gaps) are
summed directly (one reversed slice of the same samples per interval), and intervals touching a
phase that only one fix has are evaluated by plain interpolation. Grid values
equal ``sync_cost`` up to FFT round-off (measured 1e-14..1e-12 relative on 10^6
poses x 10^5 fixes; tested to 1e-9). Irregular GPS times (every fix its own
phase) fall back to the direct scan: exact and fine for ordinary logs, but slow
for 10^5 jittered fixes over a huge range; narrow ``offset_range_s`` then.

What the scan covers, and clocks
--------------------------------
Only offsets where some GPS interval can lie inside the shifted VO span are scanned:
interval j fits for tau in [g_{j+1} - t_N, g_j - t_0], and the union of those ranges is at
most (fixes x VO span) long, whatever the requested range or the gaps in the log. It is
scanned in blocks (ranges closer than the VO span merged), each with only the fixes that
can overlap inside it, so a one-year gap or a range of +-1e9 s costs what the data cost.
Scans that would still exceed 10^7 offsets (or VO samples) are refused in words. All of it
runs in times relative to the first VO and GPS time: phase keys, the grid and the
refinement's tolerance would otherwise degrade at epoch magnitudes (~1.7e9 s).

Refinement: bounded scalar search within one grid step of the coarse minimum, on
the intervals that stay inside over that whole bracket. The mean over a set that
changes with tau jumps wherever an interval enters or leaves the VO span (at
whole-second offsets for whole-second GPS); such a jump must not pose as the
minimum. The reported cost is J at the refined tau, by the definition above.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import scipy.fft
from scipy.optimize import minimize_scalar

from geovo.config import SyncConfig
from geovo.errors import SyncError

# Query times within this distance of the VO span still count as inside: the fast
# scan and the direct formula compute the same time in two float orders.
_TIME_TOL_S = 1e-9
# Below this many (offset x interval) evaluations the plain direct scan is used.
_DIRECT_MAX_EVALS = 200_000
# Chunk size (query points) for vectorised direct evaluation, bounds memory.
_CHUNK_POINTS = 4_000_000
# Gaps longer than this multiple of the median GPS interval are reported.
_GAP_FACTOR = 1.5
# Most grid offsets (and VO samples per phase) one scan may use: ~100 B each at the peak,
# so ~1 GB; the default range of 10^6 poses vs 10^5 fixes needs ~3 * 10^6.
_MAX_GRID_OFFSETS = 10_000_000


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


# --------------------------------------------------------------------------- basics


def _interp(
    t_query_s: np.ndarray, t_s: np.ndarray, cols_m: np.ndarray, tol_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of (3, N) position columns: ((3, *Q) positions, inside mask).

    NaN outside [t0 - tol, tN + tol]. np.interp per axis (a binary search per
    query, like searchsorted: O((N + Q) log N)) on contiguous columns is ~4x faster
    than gathering (N, 3) rows with searchsorted indices.
    """
    tq = np.asarray(t_query_s, dtype=np.float64)
    inside = (tq >= t_s[0] - tol_s) & (tq <= t_s[-1] + tol_s)
    flat = tq.ravel()
    out = np.empty((3, flat.size))
    for axis in range(3):
        out[axis] = np.interp(flat, t_s, cols_m[axis])
    out = out.reshape((3,) + tq.shape)
    out[:, ~inside] = np.nan
    return out, inside


def _norm0(d: np.ndarray) -> np.ndarray:
    """Euclidean norm over axis 0 of (3, ...) columns."""
    return np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


def interpolate_positions(
    t_query_s: np.ndarray, t_s: np.ndarray, positions_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (Q,3) linearly interpolated at t_query_s and an inside mask (Q,).

    O((N + Q) log N) via searchsorted; NaN rows outside [t_s[0], t_s[-1]].
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    p = np.asarray(positions_m, dtype=np.float64)
    if t_s.shape[0] < 2:
        raise SyncError(f"need at least 2 timed positions to interpolate, got {t_s.shape[0]}")
    out, inside = _interp(t_query_s, t_s, np.ascontiguousarray(p.T), 0.0)
    return np.moveaxis(out, 0, -1).copy(), inside


def increments(p: np.ndarray) -> np.ndarray:
    """Displacements between consecutive positions, (K-1, 3)."""
    return np.diff(np.asarray(p, dtype=np.float64), axis=0)


def step_lengths_m(p: np.ndarray) -> np.ndarray:
    """Travelled distance per interval, ||Δp||, (K-1,)."""
    return np.linalg.norm(increments(p), axis=1)


def turn_angles_deg(p: np.ndarray) -> np.ndarray:
    """Angle between Δp(t) and Δp(t+1) in degrees, (K-2,); NaN if a step has zero length."""
    d = increments(p)
    a, b = d[:-1], d[1:]
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    denom = na * nb
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.einsum("ij,ij->i", a, b) / denom
    ang = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
    ang[denom == 0] = np.nan
    return ang


def _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m):
    vo_t = np.asarray(vo_t_s, dtype=np.float64)
    vo_p = np.asarray(vo_p_m, dtype=np.float64)
    g_t = np.asarray(gps_t_s, dtype=np.float64)
    g_p = np.asarray(gps_p_m, dtype=np.float64)
    if vo_t.ndim != 1 or vo_p.shape != (vo_t.shape[0], 3):
        raise SyncError(
            f"VO times (N,) and positions (N,3) expected, got {vo_t.shape}, {vo_p.shape}"
        )
    if g_t.ndim != 1 or g_p.shape != (g_t.shape[0], 3):
        raise SyncError(
            f"GPS times (M,) and positions (M,3) expected, got {g_t.shape}, {g_p.shape}"
        )
    if vo_t.shape[0] < 2:
        raise SyncError(f"VO has {vo_t.shape[0]} poses; at least 2 are needed to synchronise")
    if g_t.shape[0] < 2:
        raise SyncError(f"GPS has {g_t.shape[0]} fixes; at least 2 are needed to synchronise")
    for name, t in (("VO", vo_t), ("GPS", g_t)):
        if not np.all(np.isfinite(t)):
            i = int(np.argmin(np.isfinite(t)))
            raise SyncError(f"{name} times contain NaN/inf at index {i}")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            i = int(bad[0])
            raise SyncError(
                f"{name} times must be strictly increasing; index {i + 1} has {float(t[i + 1])!r} "
                f"after {float(t[i])!r}"
            )
    for name, p in (("VO", vo_p), ("GPS", g_p)):
        if not np.all(np.isfinite(p)):
            row = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
            raise SyncError(f"{name} positions contain NaN/inf at index {row}")
    return vo_t, np.ascontiguousarray(vo_p.T), g_t, g_p


# ------------------------------------------------------------------------ cost


def _direct_costs(
    offsets_s: np.ndarray,
    vo_t: np.ndarray,
    vo_c: np.ndarray,
    g_start: np.ndarray,
    g_end: np.ndarray,
    d_gps: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Sum of squared residuals and count per offset, by direct interpolation."""
    offsets_s = np.asarray(offsets_s, dtype=np.float64)
    sq = np.zeros(offsets_s.shape[0])
    cnt = np.zeros(offsets_s.shape[0], dtype=np.int64)
    n_int = g_start.shape[0]
    if n_int == 0:
        return sq, cnt
    per = max(1, _CHUNK_POINTS // n_int)
    for lo in range(0, offsets_s.shape[0], per):
        tau = offsets_s[lo : lo + per, None]
        ps, ins = _interp(g_start[None, :] - tau, vo_t, vo_c, _TIME_TOL_S)
        pe, ine = _interp(g_end[None, :] - tau, vo_t, vo_c, _TIME_TOL_S)
        ok = ins & ine
        a = _norm0(pe - ps)
        r2 = np.where(ok, (a - d_gps[None, :]) ** 2, 0.0)
        sq[lo : lo + per] = r2.sum(axis=1)
        cnt[lo : lo + per] = ok.sum(axis=1)
    return sq, cnt


def _cost_one(
    offset_s: float, vo_t: np.ndarray, vo_c: np.ndarray, g_t: np.ndarray, d_gps: np.ndarray
) -> tuple[float, int]:
    """(sum of squared residuals, count) at one offset; each fix is interpolated once."""
    p, ins = _interp(g_t - offset_s, vo_t, vo_c, _TIME_TOL_S)
    ok = ins[:-1] & ins[1:]
    a = _norm0(p[:, 1:] - p[:, :-1])
    return float(np.sum((a[ok] - d_gps[ok]) ** 2)), int(np.count_nonzero(ok))


def sync_cost(
    offset_s: float,
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
) -> tuple[float, int]:
    """J(tau) [m^2] and the number of GPS intervals fully inside the shifted VO span.

    Mean over those intervals of (Δs_vo' - Δs_gps)^2 with p_vo'(t) = p_vo(t - tau);
    NaN when no interval overlaps.
    """
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    sq, n = _cost_one(float(offset_s), vo_t, vo_c, g_t, step_lengths_m(g_p))
    return (sq / n if n else float("nan")), n


# ------------------------------------------------------------------ fast scan


def _fmt_s(t_s: float) -> str:
    """Seconds for messages: microseconds at any clock magnitude, exponent beyond 1e12 s."""
    return f"{t_s:.6f}" if abs(t_s) < 1e12 else f"{t_s:.6g}"


def _grid_step(h_target_s: float, gps_t: np.ndarray) -> float:
    """Largest step <= h_target that divides the median GPS interval a whole number of times."""
    med = float(np.median(np.diff(gps_t)))
    return med / max(1, int(np.ceil(med / h_target_s - 1e-9)))


def _range_sums(
    values: np.ndarray, weights: np.ndarray, lo: np.ndarray, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """For each lo[k]: count and weight sum of integer values in [lo[k], lo[k] + width]."""
    v0 = int(values.min())
    span = int(values.max()) - v0 + 1
    c_cum = np.concatenate([[0], np.cumsum(np.bincount(values - v0, minlength=span))])
    w_cum = np.concatenate([[0.0], np.cumsum(np.bincount(values - v0, weights, span))])
    i_a = np.clip(lo - v0, 0, span)
    i_b = np.clip(lo + width - v0 + 1, 0, span)
    return c_cum[i_b] - c_cum[i_a], w_cum[i_b] - w_cum[i_a]


def _accumulate_members(a: np.ndarray, base: np.ndarray, d: np.ndarray, out: np.ndarray) -> None:
    """out[k] += a[i] (a[i] - 2 d_j) with i = base_j - k, for each member j (a = 0 if invalid).

    i falls by one per k, so each member is one reversed slice: O(K) numpy per member,
    used only for groups too small to pay for FFTs (numba would add seconds of JIT on a
    first run for no gain here).
    """
    n_a, n_k = a.shape[0], out.shape[0]
    for b, dj in zip(base.tolist(), d.tolist(), strict=True):
        k_a, k_b = max(0, b - n_a + 1), min(n_k, b + 1)
        if k_b <= k_a:
            continue
        seg = a[b - k_b + 1 : b - k_a + 1][::-1]
        out[k_a:k_b] += seg * (seg - 2.0 * dj)


def _fast_costs(
    k_lo: int,
    n_k: int,
    h: float,
    vo_t: np.ndarray,
    vo_c: np.ndarray,
    g_t: np.ndarray,
    d_gps: np.ndarray,
    force: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(sum of squared residuals, count) at tau_k = (k_lo + k) h, k = 0..n_k-1; exact.

    ``force`` (tests): "fft" puts every interval through the FFT path, "loop" through the
    per-member loop over the same samples, "direct" through plain interpolation.
    """
    offsets = (k_lo + np.arange(n_k)) * h
    n_int = d_gps.shape[0]
    if force == "direct" or (force is None and n_k * n_int <= _DIRECT_MAX_EVALS):
        return _direct_costs(offsets, vo_t, vo_c, g_t[:-1], g_t[1:], d_gps)

    # g = n h + r with phase r in about [0, h); keys group equal phases to 0.1 ns.
    n_idx = np.floor(g_t / h + 1e-7).astype(np.int64)
    r = g_t - n_idx * h
    r_key = np.round(r * 1e10).astype(np.int64)
    s_key, e_key = r_key[:-1], r_key[1:]
    dn = n_idx[1:] - n_idx[:-1]

    phase_keys, phase_counts = np.unique(np.concatenate([s_key, e_key]), return_counts=True)
    gridded = phase_keys[phase_counts >= (2 if force is None else 1)]
    on_grid = np.isin(s_key, gridded) & np.isin(e_key, gridded)

    sq = np.zeros(n_k)
    cnt = np.zeros(n_k, dtype=np.int64)

    off_grid = np.flatnonzero(~on_grid)
    if off_grid.size:
        s2, c2 = _direct_costs(
            offsets, vo_t, vo_c, g_t[:-1][off_grid], g_t[1:][off_grid], d_gps[off_grid]
        )
        sq += s2
        cnt += c2
    on = np.flatnonzero(on_grid)
    if on.size == 0:
        return sq, cnt

    # VO samples m h + r for m in [m_lo, m_lo + n_m): covers the VO span for every phase.
    m_lo = int(np.floor(vo_t[0] / h)) - 2
    n_m = int(np.ceil(vo_t[-1] / h)) + 2 - m_lo + 1
    m_times = (m_lo + np.arange(n_m)) * h
    # One representative phase per key (members differ by < 0.1 ns).
    all_keys = np.concatenate([s_key[on], e_key[on]])
    all_r = np.concatenate([r[:-1][on], r[1:][on]])
    uk, first = np.unique(all_keys, return_index=True)
    samples = {
        int(k): _interp(m_times + all_r[i], vo_t, vo_c, _TIME_TOL_S)
        for k, i in zip(uk, first, strict=True)
    }

    # Polyphase layout: start indices of a group share n mod P (P steps per median
    # GPS interval), so the GPS side is a train at the coarse index u = n // P and the
    # VO side splits into P sub-sequences Y_sigma[w] = Y[P w + sigma]; each lag k maps to
    # one (sigma, coarse lag). This shrinks the FFTs by P versus the fine grid.
    p_steps = max(1, int(round(float(np.median(np.diff(g_t))) / h)))
    n_w = -(-n_m // p_steps)
    starts = n_idx[:-1]
    resid = np.mod(starts, p_steps)
    u_abs = (starts - resid) // p_steps
    u0 = int(u_abs[on].min())
    n_x = int(u_abs[on].max()) - u0 + 1
    n_fft = scipy.fft.next_fast_len(n_x + n_w - 1, real=True)

    # One int64 key per (start phase, end phase, length in steps, residue mod P).
    _, ph = np.unique(np.concatenate([s_key[on], e_key[on]]), return_inverse=True)
    ph = ph.ravel()
    n_ph = int(ph.max()) + 1
    ph_s, ph_e = ph[: on.size], ph[on.size :]
    dn_on = dn[on] - int(dn[on].min())
    combo = ((ph_s * n_ph + ph_e) * (int(dn_on.max()) + 1) + dn_on) * p_steps + resid[on]
    order = np.argsort(combo, kind="stable")
    uniq, first_at = np.unique(combo[order], return_index=True)
    bounds = np.append(first_at, on.size)
    groups = {}
    for g in range(uniq.size):
        j0 = on[order[first_at[g]]]
        key = (int(s_key[j0]), int(e_key[j0]), int(dn[j0]), int(resid[j0]))
        groups[key] = on[order[bounds[g] : bounds[g + 1]]]

    # Rough costs in element-ops: an FFT group ~ n_fft P log2(n_fft), a member ~ 4 n_k.
    fft_cost = 0.25 * n_fft * p_steps * np.log2(n_fft)
    ks = np.arange(n_k)
    spec_sq: dict[int, np.ndarray] = {}
    workers = os.cpu_count() or 1
    for (sk, ek, step, c), members in groups.items():
        ps, ins = samples[sk]
        pe, ine = samples[ek]
        a = np.zeros(n_w * p_steps)
        valid = np.zeros(n_w * p_steps)
        if step < n_m:
            ok = ins[: n_m - step] & ine[step:]
            a_part = _norm0(pe[:, step:] - ps[:, : n_m - step])
            a[: n_m - step] = np.where(ok, a_part, 0.0)
            valid[: n_m - step] = ok
        # Validity is one block [m_a, m_b] of VO indices (the VO span is an interval),
        # so count and sum d^2 per offset are range counts over the start indices.
        ok_idx = np.flatnonzero(valid)
        if ok_idx.size == 0:
            continue
        n_mem = n_idx[members]
        lo_k = m_lo + k_lo + ks + ok_idx[0]
        width = int(ok_idx[-1] - ok_idx[0])
        c_k, d2_k = _range_sums(n_mem, d_gps[members] ** 2, lo_k, width)
        cnt += c_k
        sq += d2_k
        use_fft = force == "fft" or (force is None and members.size * n_k > fft_cost)
        if not use_fft:
            # sum over members of a^2 - 2 a d at Y index n_j - (k_lo + k) - m_lo
            _accumulate_members(a, n_mem - m_lo - k_lo, d_gps[members], sq)
            continue
        xi = u_abs[members] - u0
        x_imp = np.bincount(xi, minlength=n_x).astype(np.float64)
        x_d = np.bincount(xi, weights=d_gps[members], minlength=n_x)
        fx = scipy.fft.rfft(np.stack([x_imp, x_d]), n_fft, axis=1, workers=workers)
        y = np.stack([a * a, a]).reshape(2, n_w, p_steps)
        fy = scipy.fft.rfft(y, n_fft, axis=1, workers=workers)
        # sum a^2 - 2 sum a d, as one spectrum: X * conj(Y) is the cross-correlation
        f_sq = fx[0][:, None] * np.conj(fy[0])
        f_sq -= 2.0 * fx[1][:, None] * np.conj(fy[1])
        spec_sq[c] = spec_sq[c] + f_sq if c in spec_sq else f_sq

    for c, spec in spec_sq.items():
        # Fine Y index of lag k: n - (k_lo + k) - m_lo with n = c + P u; split into
        # P w + sigma to find the sub-sequence sigma and the coarse lag u - w.
        dk = ks + k_lo + m_lo - c
        sigma = np.mod(-dk, p_steps)
        lag = (dk + sigma) // p_steps - u0
        # Lags outside [-(n_w - 1), n_x - 1] have no overlapping terms; without this
        # mask they would alias (mod n_fft) onto real lags.
        real = (lag > -n_w) & (lag < n_x)
        rows = np.mod(lag, n_fft)
        out = scipy.fft.irfft(spec, n_fft, axis=0, workers=workers)[rows, sigma]
        sq += np.where(real, out, 0.0)
    sq = np.where(cnt > 0, np.maximum(sq, 0.0), 0.0)
    return sq, cnt


# -------------------------------------------------------------------- search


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


def scan_curve(
    range_s: tuple[float, float],
    step_s: float,
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    min_intervals: int = 1,
    force: str | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """J on the grid k*h over range_s: (offsets_s, cost_m2, n_intervals, h).

    h is step_s rounded down to divide the median GPS interval. Cost is NaN where
    fewer than min_intervals intervals overlap; offsets where no interval can overlap
    are left out (see `_scan_segments`). Times are taken relative to the first VO and
    GPS time, so the grid is exact at any clock magnitude.
    """
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    shift = float(g_t[0] - vo_t[0])
    rng = (range_s[0] - shift, range_s[1] - shift)
    off, cost, cnt, h = _scan(rng, step_s, vo_t - vo_t[0], vo_c, g_t - g_t[0],
                              step_lengths_m(g_p), min_intervals, force)
    return off + shift, cost, cnt, h


def _scan_segments(range_s, h, vo_t, g_t) -> list[tuple[int, int, int, int]]:
    """(k_lo, n_k, j0, j1) per block of grid offsets where some GPS interval can overlap.

    Interval j fits inside the shifted VO span for tau in [g_{j+1} - t_N, g_j - t_0]; the
    union of those ranges (clipped to range_s) is all the scan needs, so its size follows
    the data (at most fixes x VO span), never the requested range or a gap in the log.
    Ranges closer than the VO span are merged into one block; j0..j1 are the only
    intervals that can overlap inside a block, so each block's FFTs span only its fixes.
    """
    t_lo, t_hi = vo_t[0] - _TIME_TOL_S, vo_t[-1] + _TIME_TOL_S
    lo = g_t[1:] - t_hi  # both increase with j
    hi = g_t[:-1] - t_lo
    fits = np.flatnonzero(lo <= hi)
    if fits.size == 0:
        return []
    join_s = max(vo_t[-1] - vo_t[0], 4.0 * h)
    breaks = np.flatnonzero(lo[fits[1:]] > hi[fits[:-1]] + join_s)
    firsts = np.concatenate([[0], breaks + 1])
    lasts = np.concatenate([breaks, [fits.size - 1]])
    out = []
    for f, la in zip(fits[firsts], fits[lasts], strict=True):
        # two grid steps of margin show where the overlap ends
        a = max(float(lo[f]) - 2.0 * h, range_s[0])
        b = min(float(hi[la]) + 2.0 * h, range_s[1])
        if a > b:
            continue
        j0 = int(np.searchsorted(hi, a - h, side="left"))
        j1 = int(np.searchsorted(lo, b + h, side="right")) - 1
        if j1 < j0:
            continue
        k_lo, k_hi = int(np.floor(a / h)), int(np.ceil(b / h))
        out.append((k_lo, k_hi - k_lo + 1, j0, j1))
    return out


def _check_scan_size(n_offsets: int, h: float, vo_t: np.ndarray) -> None:
    """Refuse scans whose memory would not follow the data (one line saying why)."""
    n_samples = (vo_t[-1] - vo_t[0]) / h
    if n_samples > _MAX_GRID_OFFSETS:
        dt = np.diff(vo_t)
        i = int(np.argmax(dt))
        raise SyncError(
            f"VO times span {vo_t[-1] - vo_t[0]:.6g} s, {n_samples:,.0f} scan steps of "
            f"{h * 1000:.3g} ms (at most {_MAX_GRID_OFFSETS:,}); the largest gap is "
            f"{dt[i]:.6g} s after pose {i}: split the trajectory at its gaps"
        )
    if n_offsets > _MAX_GRID_OFFSETS:
        raise SyncError(
            f"the offset scan would need {n_offsets:,} grid offsets at a {h * 1000:.3g} ms step "
            f"(at most {_MAX_GRID_OFFSETS:,}): that many offsets let GPS and VO overlap; "
            "narrow --offset-range or give --offset"
        )


def _scan(range_s, step_s, vo_t, vo_c, g_t, d_gps, min_intervals, force=None):
    """scan_curve on already checked inputs (VO as (3, N) columns).

    Only the blocks of `_scan_segments` are evaluated; between two blocks the curve gets
    one point at the middle of the gap with NaN cost (no interval overlaps there).
    """
    h = _grid_step(step_s, g_t)
    segments = _scan_segments(range_s, h, vo_t, g_t)
    _check_scan_size(sum(s[1] for s in segments), h, vo_t)
    offs, sqs, cnts = [], [], []
    for i, (k_lo, n_k, j0, j1) in enumerate(segments):
        if i:
            prev_end = offs[-1][-1]
            offs.append(np.array([0.5 * (prev_end + k_lo * h)]))
            sqs.append(np.zeros(1))
            cnts.append(np.zeros(1, dtype=np.int64))
        sq, cnt = _fast_costs(k_lo, n_k, h, vo_t, vo_c, g_t[j0 : j1 + 2], d_gps[j0 : j1 + 1],
                              force)
        offs.append((k_lo + np.arange(n_k)) * h)
        sqs.append(sq)
        cnts.append(cnt)
    if not segments:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64), h
    sq, cnt = np.concatenate(sqs), np.concatenate(cnts)
    with np.errstate(invalid="ignore", divide="ignore"):
        cost = np.where(cnt >= max(1, min_intervals), sq / np.maximum(cnt, 1), np.nan)
    return np.concatenate(offs), cost, cnt, h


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
# GPS noise). geovo.sync_positions refines (tau, rho) on positions, where the
# sensitivity is the speed v (a position moves by v delta):
#   min over (tau, rho) of sum_w min over (R_w, T_w) of
#       sum_{i in w} w_i |R_w p_vo((g_i - tau) / (1 + rho)) + T_w - g_i|^2,
# one closed-form rigid fit per window of GPS time, the windows sharing the clock;
# 95 % intervals by a jackknife over the windows; measured at the Cramér-Rao bound
# of that model (benchmarks/bench_alignment.py). The offset-only model keeps the
# Δs offset (METHOD §3: Table I's number, and no alignment model is needed for it).
#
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

_CLOCK_TAU_HALF_S = 0.25  # tau bracket around tau0 - rho t_mid per profile point
_CLOCK_TAU_STEP_S = 0.05
_DERIV_TAU_S = 0.02
_DERIV_RHO = 2e-5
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
    # which stage gave offset_s and rate in the affine model: "positions" (sync_positions,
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


def offset_confidence(
    vo_t_s: np.ndarray,
    vo_p_m: np.ndarray,
    gps_t_s: np.ndarray,
    gps_p_m: np.ndarray,
    offset_s: float,
    rate: float = 0.0,
    fit_rate: bool = False,
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """95 % intervals of tau [s] (and rho [ppm] when fit_rate): HAC sandwich (see above)."""
    vo_t, vo_c, g_t, g_p = _check_inputs(vo_t_s, vo_p_m, gps_t_s, gps_p_m)
    d_gps = step_lengths_m(g_p)
    idx = _fixed_intervals(vo_t, g_t, offset_s, rate, _DERIV_TAU_S + abs(_DERIV_RHO) * vo_t[-1])
    n_par = 2 if fit_rate else 1
    if idx.size < n_par + 3:
        raise SyncError(f"offset confidence needs at least {n_par + 3} GPS intervals inside the "
                        f"VO span, found {idx.size}")

    def r_at(tau: float, rho: float) -> np.ndarray:
        return _residuals(tau, rho, vo_t, vo_c, g_t, d_gps, idx)

    r = r_at(offset_s, rate)
    cols = [(r_at(offset_s + _DERIV_TAU_S, rate) - r_at(offset_s - _DERIV_TAU_S, rate))
            / (2 * _DERIV_TAU_S)]
    if fit_rate:
        cols.append((r_at(offset_s, rate + _DERIV_RHO) - r_at(offset_s, rate - _DERIV_RHO))
                    / (2 * _DERIV_RHO))
    g = np.column_stack(cols)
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
