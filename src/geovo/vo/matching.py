"""Circular (quad) matching, sub-pixel refinement, outlier removal, bucketing (METHOD §6.3-4).

A match is a cycle left(t-1) -> right(t-1) -> right(t) -> left(t) -> left(t-1)
that closes on its start feature; stereo legs stay on the same row (+- a
tolerance) with non-negative disparity, temporal legs search a box
around the position predicted from the previous motion and the feature's
stereo depth (or, without a prediction, around the feature itself with the
large radius). Candidates come from a per-class grid of small bins (see
BinnedFeatures), so a query only visits the bins its search box covers. libviso2 gets its temporal
prior from a sparse first matching pass; the constant-velocity prediction
plays the same role here and the matcher falls back to the wide search when
it finds too few cycles. Too few is not enough: a prediction off by more than
the radius (a turn starting between key-frames) still closes ~100 wrong
cycles, so the frame loop also re-matches wide when the motion explains few
of the matches (VisoFrontEnd.rematch, MatcherConfig.retry_min_inlier_ratio).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit, uint64

from geovo.vo.config import MatcherConfig
from geovo.vo.features import DESCRIPTOR_BYTES, Features

COL_BIN_PX = 16


@dataclass(frozen=True)
class BinnedFeatures:
    """Features sorted into a per-class grid of small bins (row_bin_px x 16 px).

    Bins of one bin row are consecutive in memory, so a search box maps to one
    contiguous span of features per bin row: no bisection, no per-bin jumps.
    row_bin_px is 2 when features come from the half-resolution image (even rows).
    """

    feats: Features
    # int32 (4 * n_rows * n_cols + 1,): first feature of each bin (int32: the matcher
    # reads two of these per bin row it visits; half the bytes, fewer cache misses)
    starts: np.ndarray
    n_rows: int
    n_cols: int
    row_bin_px: int
    # left images only (stereo_leg): each feature's best right-image match of the same pair
    # and its SAD cost (-1: none), the quad cycle's first leg; None: found while matching
    right_match: np.ndarray | None = None
    right_cost: np.ndarray | None = None


@njit(cache=True, nogil=True)
def _bin_order(key, u, n_bins):
    """Stable order by (key, u) and the first index of each key: a counting sort by key,
    then an insertion sort by u inside each bin (features arrive row by row, so a bin is
    nearly sorted already); the order of np.argsort(key * 65536 + u, kind="stable").
    Indices are unsigned (keys are >= 0): no wrap-around test per access."""
    n = key.shape[0]
    starts = np.zeros(n_bins + 1, np.int32)
    for i in range(n):
        starts[uint64(key[i] + 1)] += 1
    for b in range(n_bins):
        starts[uint64(b + 1)] += starts[uint64(b)]
    # scatter with starts[k] as bin k's fill pointer (no second bin-sized array); it ends
    # at the start of bin k + 1, so a shift by one restores the starts
    o = np.empty(n, np.int64)
    for i in range(n):
        k = uint64(key[i])
        o[uint64(starts[k])] = i
        starts[k] += 1
    for b in range(n_bins, 0, -1):
        starts[uint64(b)] = starts[uint64(b - 1)]
    starts[0] = 0
    for b in range(n_bins):
        lo = starts[uint64(b)]
        for j in range(lo + 1, starts[uint64(b + 1)]):
            x = o[uint64(j)]
            m = j
            while m > lo and u[uint64(o[uint64(m - 1)])] > u[uint64(x)]:
                o[uint64(m)] = o[uint64(m - 1)]
                m -= 1
            o[uint64(m)] = x
    return o, starts


@njit(cache=True, nogil=True)
def _sorted_starts(cls, v, u, n_rows, n_cols, row_bin_px):
    """The bin starts of features already in (class, bin row, bin column, column) order,
    or an empty array if they are not in that order. One pass, no key array."""
    n = cls.shape[0]
    n_bins = 4 * n_rows * n_cols
    starts = np.zeros(n_bins + 1, np.int32)
    prev_key = -1
    prev_u = -1
    for i in range(n):
        k = (cls[i] * n_rows + v[i] // row_bin_px) * n_cols + u[i] // COL_BIN_PX
        if k < prev_key or (k == prev_key and u[i] <= prev_u) or k >= n_bins:
            return np.zeros(0, np.int32)
        starts[uint64(k + 1)] += 1
        prev_key = k
        prev_u = u[i]
    for b in range(n_bins):
        starts[uint64(b + 1)] += starts[uint64(b)]
    return starts


def bin_features(
    feats: Features, height_px: int, width_px: int, row_bin_px: int = 1
) -> BinnedFeatures:
    """Reorder features by (class, bin row, bin column, column) and index the bins.

    Features straight from `detect` come class by class, row-major: already in that order
    whenever a bin row is one image row of features (row_bin_px 1, or 2 on the even rows of
    half-resolution detection), so only the bin starts are computed (no copy)."""
    n_rows = -(-height_px // row_bin_px)
    n_cols = -(-width_px // COL_BIN_PX)
    starts = _sorted_starts(feats.cls, feats.v_px, feats.u_px, n_rows, n_cols, row_bin_px)
    if starts.shape[0]:
        return BinnedFeatures(feats, starts, n_rows, n_cols, row_bin_px)
    key = (feats.cls.astype(np.int64) * n_rows + feats.v_px // row_bin_px) * n_cols + (
        feats.u_px // COL_BIN_PX
    )
    o, starts = _bin_order(key, feats.u_px, 4 * n_rows * n_cols)
    f = Features(feats.u_px[o], feats.v_px[o], feats.cls[o], feats.desc[o], feats.du, feats.dv)
    return BinnedFeatures(f, starts, n_rows, n_cols, row_bin_px)


@njit(cache=True, inline="always")
def _best(qd, qi, c, u_lo, u_hi, v_lo, v_hi, U, V, D, starts, nr, nc, rb, max_cost):
    """Index of the lowest-SAD candidate of class c inside the box, or -1.

    Inlined into its callers (numba IR): a call per search leg with 15 arguments cost
    about a fifth of the quad matching."""
    best = -1
    best_cost = max_cost + 1
    if u_hi < u_lo or v_hi < v_lo:
        return best, best_cost
    b_lo = max(v_lo, 0) // rb
    b_hi = min(v_hi // rb, nr - 1)
    c_lo = max(u_lo, 0) // COL_BIN_PX
    c_hi = min(u_hi // COL_BIN_PX, nc - 1)
    if c_hi < c_lo:
        return best, best_cost
    uqi = uint64(qi)
    for rbin in range(b_lo, b_hi + 1):
        base = uint64((c * nr + rbin) * nc)
        for j in range(starts[base + uint64(c_lo)], starts[base + uint64(c_hi + 1)]):
            # unsigned indices everywhere here: no wrap-around test per read, and the
            # int16 lanes of the SAD vectorise
            uj = uint64(j)
            if U[uj] < u_lo or U[uj] > u_hi or V[uj] < v_lo or V[uj] > v_hi:
                continue
            cost = np.int16(0)
            for x in range(DESCRIPTOR_BYTES):  # a compile-time constant: fully unrolled
                ux = uint64(x)
                cost += np.int16(abs(qd[uqi, ux] - D[uj, ux]))
            if cost < best_cost:
                best_cost = cost
                best = j
    return best, best_cost


@njit(cache=True, inline="always")
def _closes(qd, qi, c, u_lo, u_hi, v_lo, v_hi, U, V, D, starts, nr, nc, rb, max_cost, target):
    """(_best(...) == target, the target's cost), with an early exit.

    The last leg of a quad cycle only asks whether it returns to its start feature. The
    search visits candidates in increasing index order (features are sorted by bin), and
    _best keeps the first of equal costs, so the target wins exactly when every candidate
    before it costs more and every one after it no less: the scan stops at the first
    that breaks this (most cycles that fail, fail early)."""
    ut = uint64(target)
    uqi = uint64(qi)
    if U[ut] < u_lo or U[ut] > u_hi or V[ut] < v_lo or V[ut] > v_hi:
        return False, 0
    ct = np.int16(0)
    for x in range(DESCRIPTOR_BYTES):
        ux = uint64(x)
        ct += np.int16(abs(qd[uqi, ux] - D[ut, ux]))
    if ct > max_cost:
        return False, 0
    b_lo = max(v_lo, 0) // rb
    b_hi = min(v_hi // rb, nr - 1)
    c_lo = max(u_lo, 0) // COL_BIN_PX
    c_hi = min(u_hi // COL_BIN_PX, nc - 1)
    for rbin in range(b_lo, b_hi + 1):
        base = uint64((c * nr + rbin) * nc)
        for j in range(starts[base + uint64(c_lo)], starts[base + uint64(c_hi + 1)]):
            uj = uint64(j)
            if j == target or U[uj] < u_lo or U[uj] > u_hi or V[uj] < v_lo or V[uj] > v_hi:
                continue
            cost = np.int16(0)
            for x in range(DESCRIPTOR_BYTES):
                ux = uint64(x)
                cost += np.int16(abs(qd[uqi, ux] - D[uj, ux]))
            if cost < ct or (cost == ct and j < target):
                return False, 0
    return True, ct


@njit(cache=True, nogil=True)
def _stereo_leg(Ul, Vl, Cl, Dl, Ur, Vr, Dr, Sr, nr, nc, rb, row_tol, max_disp, max_cost):
    """Every left feature's best right match of the same pair (the quad's first leg)."""
    n = Ul.shape[0]
    J = np.empty(n, np.int64)
    C = np.empty(n, np.int64)
    for i in range(n):
        u, v = Ul[i], Vl[i]
        j, c1 = _best(Dl, i, Cl[i], u - max_disp, u, v - row_tol, v + row_tol,
                      Ur, Vr, Dr, Sr, nr, nc, rb, max_cost)
        J[i] = j
        C[i] = c1
    return J, C


def stereo_leg(left: BinnedFeatures, right: BinnedFeatures, cfg: MatcherConfig) -> BinnedFeatures:
    """`left` with its features' right-image matches attached.

    Why: the leg left(t-1) -> right(t-1) of a quad cycle depends on that pair alone, so
    it can be found when the pair is detected (on a read-ahead thread, beside the
    matching of the frame before) instead of inside the next frame's in-order matching;
    the same call, so the same matches.
    """
    a, b_ = left.feats, right.feats
    J, C = _stereo_leg(a.u_px, a.v_px, a.cls, a.desc, b_.u_px, b_.v_px, b_.desc, right.starts,
                       left.n_rows, left.n_cols, left.row_bin_px, cfg.stereo_row_tolerance_px,
                       cfg.max_disparity_px, cfg.max_cost)
    return BinnedFeatures(left.feats, left.starts, left.n_rows, left.n_cols, left.row_bin_px,
                          J, C)


@njit(cache=True, nogil=True)
def _quad(
    Ulp, Vlp, Clp, Dlp, Slp,
    Urp, Vrp, Drp, Srp,
    Urc, Vrc, Drc, Src,
    Ulc, Vlc, Dlc, Slc,
    nr, nc, rb, T, has_pred, f, cu, cv, b,
    radius, row_tol, max_disp, max_cost, J1, C1, has_leg1,
):
    """Closed cycles lp -> rp -> rc -> lc -> lp as (M, 4) indices [lp, rp, rc, lc] + costs.

    has_leg1: J1, C1 hold every lp feature's first leg (stereo_leg), else it is searched."""
    n = Ulp.shape[0]
    out = np.empty((n, 4), np.int64)
    costs = np.empty(n, np.int64)
    J3 = np.full(Urc.shape[0], -2, np.int64)  # -2: leg 3 of this rc feature not searched yet
    C3 = np.empty(Urc.shape[0], np.int64)
    m = 0
    for i in range(n):
        c = Clp[i]
        u, v = Ulp[i], Vlp[i]
        if has_leg1:
            j = J1[i]
            c1 = C1[i]
        else:
            j, c1 = _best(Dlp, i, c, u - max_disp, u, v - row_tol, v + row_tol,
                          Urp, Vrp, Drp, Srp, nr, nc, rb, max_cost)
        if j < 0:
            continue
        # Centre of the temporal searches: predicted positions in the current images.
        cur = Urp[j]
        cvr = Vrp[j]
        fu = 0.0
        fv = 0.0
        if has_pred:
            d = max(float(u - Urp[j]), 1.0)
            z0 = f * b / d
            x0 = (u - cu) * z0 / f
            y0 = (v - cv) * z0 / f
            x = T[0, 0] * x0 + T[0, 1] * y0 + T[0, 2] * z0 + T[0, 3]
            y = T[1, 0] * x0 + T[1, 1] * y0 + T[1, 2] * z0 + T[1, 3]
            z = T[2, 0] * x0 + T[2, 1] * y0 + T[2, 2] * z0 + T[2, 3]
            if z > 0.1:
                pul = f * x / z + cu
                pv = f * y / z + cv
                pur = f * (x - b) / z + cu
                if abs(pul) < 1e6 and abs(pv) < 1e6 and abs(pur) < 1e6:
                    cur = int(np.round(pur))
                    cvr = int(np.round(pv))
                    fu = pul - u
                    fv = pv - v
        k, c2 = _best(Drp, j, c, cur - radius, cur + radius, cvr - radius, cvr + radius,
                      Urc, Vrc, Drc, Src, nr, nc, rb, max_cost)
        if k < 0:
            continue
        # the stereo leg of the current pair depends on k alone: searched once per k
        uk = uint64(k)
        if J3[uk] == -2:
            J3[uk], C3[uk] = _best(Drc, k, c, Urc[k], Urc[k] + max_disp, Vrc[k] - row_tol,
                                   Vrc[k] + row_tol, Ulc, Vlc, Dlc, Slc, nr, nc, rb, max_cost)
        l = J3[uk]
        c3 = C3[uk]
        if l < 0:
            continue
        bu = int(np.round(Ulc[l] - fu))
        bv = int(np.round(Vlc[l] - fv))
        ok, c4 = _closes(Dlc, l, c, bu - radius, bu + radius, bv - radius, bv + radius,
                         Ulp, Vlp, Dlp, Slp, nr, nc, rb, max_cost, i)
        if not ok:
            continue
        out[m, 0] = i
        out[m, 1] = j
        out[m, 2] = k
        out[m, 3] = l
        costs[m] = c1 + c2 + c3 + c4
        m += 1
    return out[:m].copy(), costs[:m].copy()


@njit(cache=True, inline="always")
def _ssd_r(rdu, rdv, ur, vr, du, dv, u, v, r):
    """Sum of squared du/dv differences of the (2r+1)^2 patches at (ur, vr) and (u, v)."""
    cost = 0
    for dy in range(-r, r + 1):
        ya = uint64(vr + dy)
        yb = uint64(v + dy)
        for dx in range(-r, r + 1):
            xa = uint64(ur + dx)
            xb = uint64(u + dx)
            a = np.int32(rdu[ya, xa]) - np.int32(du[yb, xb])
            b = np.int32(rdv[ya, xa]) - np.int32(dv[yb, xb])
            cost += a * a + b * b
    return cost


@njit(cache=True)
def _ssd_at(rdu, rdv, ur, vr, du, dv, u, v, r):
    """Sum of squared du/dv differences of the (2r+1)^2 patches at (ur, vr) and (u, v).

    The default radius 3 goes through a copy with the radius a compile-time constant: its
    7-px rows unroll and vectorise (an integer sum: the same value in any order)."""
    if r == 3:
        return float(_ssd_r(rdu, rdv, ur, vr, du, dv, u, v, 3))
    return float(_ssd_r(rdu, rdv, ur, vr, du, dv, u, v, r))


@njit(cache=True)
def _parabola(cm, c0, cp):
    den = cm - 2.0 * c0 + cp
    if den <= 0.0:
        return 0.0
    off = 0.5 * (cm - cp) / den
    return min(max(off, -0.5), 0.5)


@njit(cache=True)
def _refine_one(rdu, rdv, ur, vr, du, dv, u0, v0, r, h, w, steps):
    """Integer hill-climb on the SSD (<= steps moves of 1 px), then a parabola per axis."""
    lim = r + 2
    if u0 < lim or v0 < lim or u0 >= w - lim or v0 >= h - lim:
        return float(u0), float(v0)
    bu, bv = u0, v0
    bc = _ssd_at(rdu, rdv, ur, vr, du, dv, u0, v0, r)
    for _ in range(steps):
        cu, cv = bu, bv
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if dx == 0 and dy == 0:
                    continue
                uu, vv = cu + dx, cv + dy
                if uu < lim or vv < lim or uu >= w - lim or vv >= h - lim:
                    continue
                c = _ssd_at(rdu, rdv, ur, vr, du, dv, uu, vv, r)
                if c < bc:
                    bc, bu, bv = c, uu, vv
        if bu == cu and bv == cv:
            break
    if bu - 1 < lim or bv - 1 < lim or bu + 1 >= w - lim or bv + 1 >= h - lim:
        return float(bu), float(bv)
    cl = _ssd_at(rdu, rdv, ur, vr, du, dv, bu - 1, bv, r)
    cr = _ssd_at(rdu, rdv, ur, vr, du, dv, bu + 1, bv, r)
    ct = _ssd_at(rdu, rdv, ur, vr, du, dv, bu, bv - 1, r)
    cb = _ssd_at(rdu, rdv, ur, vr, du, dv, bu, bv + 1, r)
    return bu + _parabola(cl, bc, cr), bv + _parabola(ct, bc, cb)


_LANCZOS_A = 4  # taps per axis: 2 * a (_lk_one's sums are written out for these 8)


# sin and cos of the taps' phase offsets (k - a + 1) pi / a, k = 0 .. 2a-1 (a = 4)
_TAP_SIN = np.sin(np.arange(-(_LANCZOS_A - 1), _LANCZOS_A + 1) * np.pi / _LANCZOS_A)
_TAP_COS = np.cos(np.arange(-(_LANCZOS_A - 1), _LANCZOS_A + 1) * np.pi / _LANCZOS_A)


@njit(cache=True, inline="always")
def _lanczos_taps(frac, wts):
    """The 2a Lanczos-4 weights at frac - (k - a + 1), normalised to unit DC gain.

    Three sines and cosines per axis instead of two sines per tap: the taps sit whole
    pixels apart, so sin(pi x) only alternates in sign and sin(pi x / a) is a rotation
    of sin(pi frac / a) by the fixed offsets (the weights agree to ~1e-16)."""
    ta = _LANCZOS_A
    s1 = np.sin(np.pi * frac)
    th = np.pi * frac / ta
    st = np.sin(th)
    ct = np.cos(th)
    total = 0.0
    for k in range(2 * ta):
        x = frac - (k - ta + 1)
        if abs(x) < 1e-12:
            wk = 1.0
        else:
            sk = s1 if (k - ta + 1) % 2 == 0 else -s1
            px = np.pi * x
            wk = ta * sk * (st * _TAP_COS[k] - ct * _TAP_SIN[k]) / (px * px)
        wts[k] = wk
        total += wk
    for k in range(2 * ta):  # unit DC gain
        wts[k] /= total


@njit(cache=True)
def _lk_one(tg, gx, gy, hinv, du, dv, u0, v0, r, iters, tmp, win):
    """Inverse-compositional Lucas-Kanade from (u0, v0) against a prepared template.

    tg/gx/gy are the template's du/dv values and central-difference gradients on its
    (2r+1)^2 patch, hinv the inverse of their 2x2 Gauss-Newton matrix. The target is
    resampled separably (rows, then columns) with an 8-tap Lanczos kernel. The kernel
    matters: the Sobel images carry much of their energy near 1 rad/px, where bilinear
    and Keys-cubic samples lag the true position by ~12 % of the fraction (a 0.1 px
    shift reads ~0.113 px, a push away from whole pixels that mirrors the parabola's
    pull towards them); Lanczos-4 is within 0.004 px up to 2 rad/px.
    Returns (u, v); (u0, v0) when a step leaves the image or the estimate moves more
    than 1 px from the start (then the start was the better guess). tmp and win are
    scratch: the horizontal pass, and the pixels under the taps, read once per whole-pixel
    start (the steps after the first rarely cross a pixel).
    """
    h, w = du.shape
    n = 2 * r + 1
    ta = _LANCZOS_A
    nt = 2 * ta
    u = u0
    v = v0
    wx = np.empty(nt)
    wy = np.empty(nt)
    wx0 = -1  # start of the pixels in win (none yet)
    wy0 = -1
    for _ in range(iters):
        x0 = int(np.floor(u))
        y0 = int(np.floor(v))
        if x0 - r - ta + 1 < 0 or y0 - r - ta + 1 < 0 or x0 + r + ta >= w or y0 + r + ta >= h:
            return u0, v0
        _lanczos_taps(u - x0, wx)
        _lanczos_taps(v - y0, wy)
        if x0 != wx0 or y0 != wy0:  # the pixels under the taps, once per whole-pixel start
            wx0, wy0 = x0, y0
            for a in range(n + nt - 1):
                y = uint64(y0 - r - ta + 1 + a)
                for b in range(n + nt - 1):
                    x = uint64(x0 - r - ta + 1 + b)
                    win[0, a, b] = du[y, x]
                    win[1, a, b] = dv[y, x]
        # horizontal pass over the rows the patch needs, both images at once; the weights
        # in registers and each sum in the order 0..7 as a loop over them would add
        w0, w1, w2, w3, w4, w5, w6, w7 = wx[0], wx[1], wx[2], wx[3], wx[4], wx[5], wx[6], wx[7]
        for c in range(2):
            for a in range(n + nt - 1):
                for b in range(n):
                    tmp[c, a, b] = (0.0 + w0 * win[c, a, b] + w1 * win[c, a, b + 1]
                                    + w2 * win[c, a, b + 2] + w3 * win[c, a, b + 3]
                                    + w4 * win[c, a, b + 4] + w5 * win[c, a, b + 5]
                                    + w6 * win[c, a, b + 6] + w7 * win[c, a, b + 7])
        w0, w1, w2, w3, w4, w5, w6, w7 = wy[0], wy[1], wy[2], wy[3], wy[4], wy[5], wy[6], wy[7]
        b1 = 0.0
        b2 = 0.0
        for c in range(2):
            for a in range(n):
                for b in range(n):
                    val = (0.0 + w0 * tmp[c, a, b] + w1 * tmp[c, a + 1, b]
                           + w2 * tmp[c, a + 2, b] + w3 * tmp[c, a + 3, b]
                           + w4 * tmp[c, a + 4, b] + w5 * tmp[c, a + 5, b]
                           + w6 * tmp[c, a + 6, b] + w7 * tmp[c, a + 7, b])
                    e = val - tg[c, a, b]
                    b1 += gx[c, a, b] * e
                    b2 += gy[c, a, b] * e
        sx = hinv[0, 0] * b1 + hinv[0, 1] * b2
        sy = hinv[1, 0] * b1 + hinv[1, 1] * b2
        u -= sx
        v -= sy
        if abs(u - u0) > 1.0 or abs(v - v0) > 1.0:
            return u0, v0
        if sx * sx + sy * sy < 1e-4:
            break
    return u, v


@njit(cache=True)
def _template(rdu, rdv, ur, vr, r, tg, gx, gy, hinv) -> bool:
    """Fill the lk template of the (2r+1)^2 patch at (ur, vr); False if it has no texture."""
    n = 2 * r + 1
    h11 = 0.0
    h12 = 0.0
    h22 = 0.0
    for c in range(2):
        img = rdu if c == 0 else rdv
        for a in range(n):
            y = vr - r + a
            for b in range(n):
                x = ur - r + b
                tg[c, a, b] = img[y, x]
                g1 = 0.5 * (float(img[y, x + 1]) - float(img[y, x - 1]))
                g2 = 0.5 * (float(img[y + 1, x]) - float(img[y - 1, x]))
                gx[c, a, b] = g1
                gy[c, a, b] = g2
                h11 += g1 * g1
                h12 += g1 * g2
                h22 += g2 * g2
    det = h11 * h22 - h12 * h12
    if det <= 1e-6 * (h11 + h22) ** 2 or det <= 0.0:
        return False
    hinv[0, 0] = h22 / det
    hinv[0, 1] = -h12 / det
    hinv[1, 0] = -h12 / det
    hinv[1, 1] = h11 / det
    return True


@njit(cache=True, nogil=True)
def _refine(pos, du_lp, dv_lp, du_rp, dv_rp, du_lc, dv_lc, du_rc, dv_rc, r, steps, lk_iters,
            lk_max_flow_px):
    """Refine right(t-1), left(t), right(t) against the left(t-1) gradient patch.

    lk_iters > 0 adds the Lucas-Kanade stage after the parabola, to every match when the
    frame's median left temporal flow is below lk_max_flow_px (always when it is inf).
    """
    n = pos.shape[0]
    out = pos.copy()
    h, w = du_rp.shape
    m = 2 * r + 1
    tg = np.empty((2, m, m))
    gx = np.empty((2, m, m))
    gy = np.empty((2, m, m))
    hinv = np.empty((2, 2))
    tmp = np.empty((2, m + 2 * _LANCZOS_A - 1, m))
    win = np.empty((2, m + 2 * _LANCZOS_A - 1, m + 2 * _LANCZOS_A - 1))
    if lk_iters > 0 and n > 0 and lk_max_flow_px < np.inf:
        flows = np.empty(n)
        for i in range(n):
            flows[i] = math.hypot(pos[i, 4] - pos[i, 0], pos[i, 5] - pos[i, 1])
        if np.median(flows) >= lk_max_flow_px:
            lk_iters = 0  # a frame in motion: the parabola's locking is a small part of it
    for i in range(n):
        ur = int(pos[i, 0])
        vr = int(pos[i, 1])
        if ur < r + 1 or vr < r + 1 or ur >= w - r - 1 or vr >= h - r - 1:
            continue
        out[i, 2], out[i, 3] = _refine_one(du_lp, dv_lp, ur, vr, du_rp, dv_rp,
                                           int(pos[i, 2]), int(pos[i, 3]), r, h, w, steps)
        out[i, 4], out[i, 5] = _refine_one(du_lp, dv_lp, ur, vr, du_lc, dv_lc,
                                           int(pos[i, 4]), int(pos[i, 5]), r, h, w, steps)
        out[i, 6], out[i, 7] = _refine_one(du_lp, dv_lp, ur, vr, du_rc, dv_rc,
                                           int(pos[i, 6]), int(pos[i, 7]), r, h, w, steps)
        if lk_iters > 0 and _template(du_lp, dv_lp, ur, vr, r, tg, gx, gy, hinv):
            out[i, 2], out[i, 3] = _lk_one(tg, gx, gy, hinv, du_rp, dv_rp,
                                           out[i, 2], out[i, 3], r, lk_iters, tmp, win)
            out[i, 4], out[i, 5] = _lk_one(tg, gx, gy, hinv, du_lc, dv_lc,
                                           out[i, 4], out[i, 5], r, lk_iters, tmp, win)
            out[i, 6], out[i, 7] = _lk_one(tg, gx, gy, hinv, du_rc, dv_rc,
                                           out[i, 6], out[i, 7], r, lk_iters, tmp, win)
    return out


def quad_match(
    lp: BinnedFeatures,
    rp: BinnedFeatures,
    lc: BinnedFeatures,
    rc: BinnedFeatures,
    cfg: MatcherConfig,
    T_cur_prev: np.ndarray | None,
    f_px: float,
    cx_px: float,
    cy_px: float,
    baseline_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Closed cycles as (M, 4) feature indices [lp, rp, rc, lc] and their summed SAD costs."""
    has_pred = T_cur_prev is not None
    T = np.eye(4) if T_cur_prev is None else np.ascontiguousarray(T_cur_prev, dtype=np.float64)
    radius = cfg.predicted_radius_px if has_pred else cfg.match_radius_px
    a, b_, c, d = lp.feats, rp.feats, rc.feats, lc.feats
    if lp.right_match is not None:
        leg1 = (lp.right_match, lp.right_cost, True)
    else:
        leg1 = (np.zeros(0, np.int64), np.zeros(0, np.int64), False)
    return _quad(
        a.u_px, a.v_px, a.cls, a.desc, lp.starts,
        b_.u_px, b_.v_px, b_.desc, rp.starts,
        c.u_px, c.v_px, c.desc, rc.starts,
        d.u_px, d.v_px, d.desc, lc.starts,
        lp.n_rows, lp.n_cols, lp.row_bin_px, T, has_pred,
        float(f_px), float(cx_px), float(cy_px), float(baseline_m),
        int(radius), cfg.stereo_row_tolerance_px, cfg.max_disparity_px, cfg.max_cost,
        *leg1,
    )


def positions(idx: np.ndarray, lp: Features, rp: Features, lc: Features, rc: Features):
    """(M, 8) float64 [u_lp, v_lp, u_rp, v_rp, u_lc, v_lc, u_rc, v_rc] of index cycles."""
    i, j, k, m = idx[:, 0], idx[:, 1], idx[:, 2], idx[:, 3]
    return np.column_stack(
        [lp.u_px[i], lp.v_px[i], rp.u_px[j], rp.v_px[j],
         lc.u_px[m], lc.v_px[m], rc.u_px[k], rc.v_px[k]]
    ).astype(np.float64)


def refine(pos: np.ndarray, lp: Features, rp: Features, lc: Features, rc: Features,
           cfg: MatcherConfig) -> np.ndarray:
    """Sub-pixel positions: integer hill-climb, then a parabola through the patch SSD per axis,
    then (subpixel_method "lk") Lucas-Kanade on the same patch.

    The cost is the sum of squared Sobel differences over a dense (2r+1)^2 patch around
    the left(t-1) feature: denser than the sparse matching descriptor, and nearer to
    quadratic than a SAD cost (V-shaped, which pulls hard to integers). The parabola
    through three samples still pulls towards the whole pixel on sharp textures (pixel
    locking: ~-10 % of a 0.1-0.3 px shift on a KITTI image) and scatters ~0.03-0.06 px.
    That matters most where image motion is sub-pixel: slow driving, whose steps then
    come out short (on a rendered drive, -5.8 % scale over 10-frame windows under 0.5 m).
    The Lucas-Kanade stage minimises the same SSD over continuous shifts (cubic samples of
    the target), which scatters 3-5x less and leaves ~+0.01 px of bias.
    """
    if pos.shape[0] == 0 or not cfg.subpixel:
        return pos
    lk_iters = cfg.lk_iterations if cfg.subpixel_method != "parabola" else 0
    max_flow = cfg.lk_max_flow_px if cfg.subpixel_method == "lk-slow" else math.inf
    return _refine(np.ascontiguousarray(pos), lp.du, lp.dv, rp.du, rp.dv, lc.du, lc.dv,
                   rc.du, rc.dv, cfg.refine_radius_px, cfg.refine_max_steps_px, lk_iters,
                   max_flow)


def _delaunay_triangles(pts: np.ndarray) -> np.ndarray:
    """(T, 3) point indices of the Delaunay triangles of integer-valued points.

    cv2.Subdiv2D is ~3x faster than scipy's qhull here. It returns triangle
    corners as coordinates, which map back to indices exactly since the points
    are whole pixels; a point coinciding with another gets no triangle.
    """
    n = pts.shape[0]
    pts = np.rint(pts)
    lo = pts.min(axis=0) - 1.0
    hi = pts.max(axis=0) + 2.0
    sd = cv2.Subdiv2D((int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1])))
    sd.insert(pts.astype(np.float32))
    # an empty tuple when there is no triangle (collinear points)
    tri = np.asarray(sd.getTriangleList(), dtype=np.float32).reshape(-1, 3, 2)
    inside = np.all((tri >= lo) & (tri <= hi), axis=(1, 2))  # drop the virtual outer corners
    tri = np.rint(tri[inside]).astype(np.int64)
    key_pts = pts[:, 0].astype(np.int64) * 65536 + pts[:, 1].astype(np.int64)
    order = np.argsort(key_pts, kind="stable")
    sorted_keys = key_pts[order]
    k = tri[:, :, 0] * 65536 + tri[:, :, 1]
    at = np.clip(np.searchsorted(sorted_keys, k), 0, n - 1)
    found = np.all(sorted_keys[at] == k, axis=1)
    return order[at[found]]


@njit(cache=True, nogil=True)
def _support(tri, pos, n, flow_tol, disp_tol):
    """Per match, the number of Delaunay neighbours (each edge once) that agree."""
    m = tri.shape[0]
    keys = np.empty(3 * m, np.int64)
    for t in range(m):
        for e in range(3):
            a = tri[t, e]
            b = tri[t, (e + 1) % 3]
            if a > b:
                a, b = b, a
            keys[3 * t + e] = a * n + b
    keys.sort()
    support = np.zeros(n, np.int64)
    prev = -1
    for q in range(keys.shape[0]):
        k = keys[q]
        if k == prev:
            continue
        prev = k
        a = k // n
        b = k % n
        ok = True
        for c in range(2):  # flows of left (cols 4,5 - 0,1) and right (6,7 - 2,3)
            fa = pos[a, 4 + c] - pos[a, c]
            fb = pos[b, 4 + c] - pos[b, c]
            ga = pos[a, 6 + c] - pos[a, 2 + c]
            gb = pos[b, 6 + c] - pos[b, 2 + c]
            if abs(fa - fb) > flow_tol or abs(ga - gb) > flow_tol:
                ok = False
        dpa = pos[a, 0] - pos[a, 2]
        dpb = pos[b, 0] - pos[b, 2]
        dca = pos[a, 4] - pos[a, 6]
        dcb = pos[b, 4] - pos[b, 6]
        if abs(dpa - dpb) > disp_tol or abs(dca - dcb) > disp_tol:
            ok = False
        if ok:
            support[a] += 1
            support[b] += 1
    return support


def remove_outliers(pos: np.ndarray, cfg: MatcherConfig) -> np.ndarray:
    """Mask of matches whose flow and disparity agree with enough Delaunay neighbours.

    A neighbour agrees when both temporal flows (left and right) differ by at
    most the flow tolerance and both disparities (t-1 and t) by at most the
    disparity tolerance.
    """
    n = pos.shape[0]
    if n < 4 or cfg.outlier_min_support == 0:
        return np.ones(n, dtype=bool)
    tri = _delaunay_triangles(pos[:, 0:2])
    if tri.shape[0] == 0:
        return np.ones(n, dtype=bool)
    support = _support(np.ascontiguousarray(tri), np.ascontiguousarray(pos), n,
                       float(cfg.outlier_flow_tolerance_px), float(cfg.outlier_disp_tolerance_px))
    return support >= cfg.outlier_min_support


def bucket(
    pos: np.ndarray, cost: np.ndarray, cfg: MatcherConfig, age: np.ndarray | None = None
) -> np.ndarray:
    """Indices of at most bucket_max_features matches per cell of left(t-1).

    Within a cell the lowest cost wins; with `age` (track ages) the oldest track
    wins first and cost breaks ties.
    """
    n = pos.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    cu = (pos[:, 0] // cfg.bucket_width_px).astype(np.int64)
    cv = (pos[:, 1] // cfg.bucket_height_px).astype(np.int64)
    key = cv * (cu.max() + 1) + cu
    order = np.lexsort((cost, key)) if age is None else np.lexsort((cost, -age, key))
    ks = key[order]
    first = np.r_[0, np.flatnonzero(ks[1:] != ks[:-1]) + 1]
    group_start = np.repeat(first, np.diff(np.r_[first, n]))
    rank = np.arange(n) - group_start
    return np.sort(order[rank < cfg.bucket_max_features])
