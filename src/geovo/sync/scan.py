"""The Δs cost J(tau) and its exact fast scan on an offset grid (see the package docstring)."""

from __future__ import annotations

import os

import numpy as np
import scipy.fft
from scipy.ndimage import minimum_filter1d

from geovo.errors import SyncError
from geovo.sync.basics import (
    _TIME_TOL_S,
    _check_inputs,
    _interp,
    _norm0,
    step_lengths_m,
)

# Below this many (offset x interval) evaluations the plain direct scan is used.
_DIRECT_MAX_EVALS = 200_000
# Chunk size (query points) for vectorised direct evaluation, bounds memory.
_CHUNK_POINTS = 4_000_000
# Most grid offsets (and VO samples per phase) one scan may use: ~100 B each at the peak,
# so ~1 GB; the default range of 10^6 poses vs 10^5 fixes needs ~3 * 10^6.
_MAX_GRID_OFFSETS = 10_000_000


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



def _scan_size(range_s, step_s, vo_t, g_t) -> tuple[int, float]:
    """(grid offsets the scan of range_s would evaluate, its step h), without scanning."""
    h = _grid_step(step_s, g_t)
    return sum(s[1] for s in _scan_segments(range_s, h, vo_t, g_t)), h


def local_minima(off: np.ndarray, cost: np.ndarray, radius_s: float,
                 eligible: np.ndarray | None = None, k_max: int = 16) -> np.ndarray:
    """Indices of the (at most k_max) points lowest within +-radius_s of themselves,
    lowest first.

    The curve is uniform in pieces (a step h, NaN points or jumps where the scan skipped
    offsets); each piece is filtered on its own, so a point across a skipped stretch never
    suppresses another. Of equal neighbours (a flat bottom) the first is kept.
    """
    if eligible is not None:  # only eligible points compete (the fine windows' pieces)
        sub = np.flatnonzero(eligible)
        return sub[local_minima(off[sub], cost[sub], radius_s, None, k_max)]
    c = np.where(np.isfinite(cost), cost, np.inf)
    if c.size == 0:
        return np.zeros(0, dtype=np.int64)
    d = np.diff(off)
    h = float(np.min(d)) if d.size else 1.0
    cuts = np.flatnonzero(d > 1.5 * h) + 1
    n_w = max(1, int(np.ceil(radius_s / h - 1e-9)))
    # one filter over the pieces with n_w inf between neighbours (no piece sees another)
    padded = np.insert(c, np.repeat(cuts, n_w), np.inf)
    mf = minimum_filter1d(padded, size=2 * n_w + 1, mode="constant", cval=np.inf)
    i = np.arange(c.size)
    mf = mf[i + n_w * np.searchsorted(cuts, i, side="right")]  # back to the points
    idx = np.flatnonzero(np.isfinite(c) & (c == mf))
    idx = idx[np.argsort(c[idx], kind="stable")]
    kept: list[int] = []
    for i in idx.tolist():  # flat bottoms give several equal points: one per radius
        if all(abs(off[i] - off[k]) > radius_s for k in kept):
            kept.append(i)
            if len(kept) == k_max:
                break
    return np.array(kept, dtype=np.int64)


# The coarse first pass keeps this many basins for the exact fine scan, each scanned over
# +- this many coarse steps.
COARSE_BASINS = 8
_COARSE_HALF_STEPS = 2


def _scan_coarse_fine(range_s, step_s, vo_t, vo_c, g_t, d_gps, min_intervals):
    """J on a coarse grid (step = the median GPS interval), then exactly on the fine grid of
    `_scan` around the COARSE_BASINS lowest coarse minima: (offsets, cost, count, h, fine).

    For logs whose fine grid exceeds _MAX_GRID_OFFSETS (a week of fixes against a short
    clip). The coarse grid is a grid of the same exact scan (P = 1 step per median GPS
    interval): its values are J itself at those offsets, no approximation. What it can
    miss is a basin narrower than one GPS interval, i.e. a Δs pattern that changes faster
    than the fixes sample it; a basin of J is as wide as the speed's correlation time
    (seconds for a vehicle), and 8 basins are kept, not one. `fine` marks the points of
    the fine windows (the only ones the offset may be chosen from); the coarse points
    elsewhere stay in the curve for the J(tau) figure.
    """
    med = float(np.median(np.diff(g_t)))
    off_c, cost_c, cnt_c, hc = _scan(range_s, med, vo_t, vo_c, g_t, d_gps, min_intervals)
    picks = local_minima(off_c, cost_c, _COARSE_HALF_STEPS * hc, k_max=COARSE_BASINS)
    if picks.size == 0:
        return off_c, cost_c, cnt_c, _grid_step(step_s, g_t), np.zeros(off_c.size, bool)
    half = _COARSE_HALF_STEPS * hc
    wins = sorted((max(range_s[0], off_c[i] - half), min(range_s[1], off_c[i] + half))
                  for i in picks.tolist())
    merged = [list(wins[0])]
    for a, b in wins[1:]:
        if a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    offs, costs, cnts, fine = [], [], [], []
    h = _grid_step(step_s, g_t)
    for a, b in merged:
        o, c, n, h = _scan((a, b), step_s, vo_t, vo_c, g_t, d_gps, min_intervals)
        offs.append(o)
        costs.append(c)
        cnts.append(n)
        fine.append(np.ones(o.size, dtype=bool))
    inside = np.zeros(off_c.size, dtype=bool)
    for a, b in merged:
        inside |= (off_c >= a) & (off_c <= b)
    offs.append(off_c[~inside])
    costs.append(cost_c[~inside])
    cnts.append(cnt_c[~inside])
    fine.append(np.zeros(int(np.count_nonzero(~inside)), dtype=bool))
    off = np.concatenate(offs)
    order = np.argsort(off, kind="stable")
    return (off[order], np.concatenate(costs)[order], np.concatenate(cnts)[order], h,
            np.concatenate(fine)[order])
