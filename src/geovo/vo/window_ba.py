"""Windowed bundle adjustment: refine the last k key-frames and their tracked points together.

Why: frame-to-frame estimation triangulates every point from one stereo pair
and forgets it; its errors (mostly depth noise of far points) add up as a
random walk. Tracks seen in several key-frames constrain each point by several
stereo pairs, and the poses of the window by all of them at once, which is how
sliding-window systems reach about half of libviso2's drift.

The window holds at most `BAConfig.window` key-frames with their poses and
track observations (u_l, v_l, u_r, v_r), never more, so memory is flat. Each
solve re-triangulates the points from their first observation in the window
(with the zero-disparity floor and its policy, as the estimator does; points are
homogeneous (x, y, z, w) with w fixed, so the "signed" policy's far points stay
on their side of infinity and can still move as far as the data say), holds
the oldest pose fixed (gauge; scale is fixed by the stereo baseline) and runs a
few Levenberg-Marquardt steps of a Huber-robust reprojection cost. The normal
equations are solved by the Schur complement (points eliminated, a dense
<= 6(k-1) square system for the poses) in numba; `solver="scipy"` does the same
with scipy.optimize.least_squares and a jac_sparsity pattern, as a reference
(benchmarks/bench_vo.py --issue13, variant ba5-scipy: ~80x slower per solve).
The pose output for a key-frame is the one of the solve at that key-frame
(causal); the smoothed pose is the one it has when it leaves the window.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit, uint64

from geovo.types import StereoCamera
from geovo.vo.config import BAConfig, EstimatorConfig
from geovo.vo.gn_kernels import so3_exp


@njit(cache=True, nogil=True, inline="always")
def _project_jac(R, t, X, fr, p, f, cu, cv, b, obs, m, res, Jx):
    """Residuals obs[m] - proj of point p in frame fr and d proj / d X_cam (4x3 into Jx);
    returns (ok, X_cam).

    X[p] = (x, y, z, w) homogeneous (w fixed; see WindowBA.problem): X_cam = R X + w t.
    Indexed rather than given row views: a view per observation costs reference counting
    in the innermost loop."""
    w = X[p, 3]
    xc = R[fr, 0, 0] * X[p, 0] + R[fr, 0, 1] * X[p, 1] + R[fr, 0, 2] * X[p, 2] + w * t[fr, 0]
    yc = R[fr, 1, 0] * X[p, 0] + R[fr, 1, 1] * X[p, 1] + R[fr, 1, 2] * X[p, 2] + w * t[fr, 1]
    zc = R[fr, 2, 0] * X[p, 0] + R[fr, 2, 1] * X[p, 1] + R[fr, 2, 2] * X[p, 2] + w * t[fr, 2]
    if zc <= 1e-6:
        return False, xc, yc, zc
    iz = 1.0 / zc
    xr = xc - w * b
    res[0] = obs[m, 0] - (f * xc * iz + cu)
    res[1] = obs[m, 1] - (f * yc * iz + cv)
    res[2] = obs[m, 2] - (f * xr * iz + cu)
    res[3] = obs[m, 3] - (f * yc * iz + cv)
    a = f * iz
    Jx[0, 0] = a
    Jx[0, 1] = 0.0
    Jx[0, 2] = -f * xc * iz * iz
    Jx[1, 0] = 0.0
    Jx[1, 1] = a
    Jx[1, 2] = -f * yc * iz * iz
    Jx[2, 0] = a
    Jx[2, 1] = 0.0
    Jx[2, 2] = -f * xr * iz * iz
    Jx[3, 0] = 0.0
    Jx[3, 1] = a
    Jx[3, 2] = Jx[1, 2]
    return True, xc, yc, zc


@njit(cache=True)
def _huber(e, delta):
    """(robust cost, IRLS weight) of a residual norm e."""
    if e <= delta:
        return 0.5 * e * e, 1.0
    return delta * (e - 0.5 * delta), delta / e


@njit(cache=True, nogil=True)
def robust_cost(R, t, X, obs_p, obs_f, obs, wt, f, cu, cv, b, delta):
    """Sum of Huber costs of the weighted residuals; behind-camera ones cost as outliers."""
    res = np.zeros(4)
    Jx = np.zeros((3 + 1, 3))
    total = 0.0
    for m in range(obs.shape[0]):
        ok, _, _, _ = _project_jac(R, t, X, uint64(obs_f[m]), uint64(obs_p[m]), f, cu, cv, b,
                                   obs, m, res, Jx)
        if not ok:
            total += delta * 1e3
            continue
        e = wt[m] * np.sqrt(res[0] ** 2 + res[1] ** 2 + res[2] ** 2 + res[3] ** 2)
        total += _huber(e, delta)[0]
    return total


@njit(cache=True, inline="always")
def _inv3(A, out):
    """Inverse of a 3x3 matrix into out (no allocation per point); False when singular."""
    a, b_, c = A[0, 0], A[0, 1], A[0, 2]
    d, e, f = A[1, 0], A[1, 1], A[1, 2]
    g, h, i = A[2, 0], A[2, 1], A[2, 2]
    det = a * (e * i - f * h) - b_ * (d * i - f * g) + c * (d * h - e * g)
    if abs(det) < 1e-300:
        return False
    inv = 1.0 / det
    out[0, 0] = (e * i - f * h) * inv
    out[0, 1] = (c * h - b_ * i) * inv
    out[0, 2] = (b_ * f - c * e) * inv
    out[1, 0] = (f * g - d * i) * inv
    out[1, 1] = (a * i - c * g) * inv
    out[1, 2] = (c * d - a * f) * inv
    out[2, 0] = (d * h - e * g) * inv
    out[2, 1] = (b_ * g - a * h) * inv
    out[2, 2] = (a * e - b_ * d) * inv
    return True


@njit(cache=True, nogil=True)
def _tangent_basis(X, B):
    """B (4x3): an orthonormal basis of the complement of the unit 4-vector X (Householder).

    The point's update X + B delta moves it in all three directions its projections see,
    its homogeneous w included: a far point can go to, or beyond, infinity in a step.
    """
    k = 0
    for c in range(1, 4):
        if abs(X[c]) > abs(X[k]):
            k = c
    s = 1.0 if X[k] >= 0 else -1.0
    # v = X + s e_k: the reflection H = I - 2 v v^T / |v|^2 maps X to -s e_k (scalars, not
    # a scratch array: this runs for every point in every iteration)
    v0 = X[0] + s if k == 0 else X[0]
    v1 = X[1] + s if k == 1 else X[1]
    v2 = X[2] + s if k == 2 else X[2]
    v3 = X[3] + s if k == 3 else X[3]
    vv = v0 * v0 + v1 * v1 + v2 * v2 + v3 * v3
    j = 0
    for c in range(4):
        if c == k:
            continue
        vc = v0 if c == 0 else (v1 if c == 1 else (v2 if c == 2 else v3))
        B[0, j] = (1.0 if c == 0 else 0.0) - 2.0 * v0 * vc / vv
        B[1, j] = (1.0 if c == 1 else 0.0) - 2.0 * v1 * vc / vv
        B[2, j] = (1.0 if c == 2 else 0.0) - 2.0 * v2 * vc / vv
        B[3, j] = (1.0 if c == 3 else 0.0) - 2.0 * v3 * vc / vv
        j += 1


@njit(cache=True, nogil=True)
def schur_lm(R0, t0, X0, pt_start, obs_f, obs, wt, f, cu, cv, b, delta, max_iter,
             free_w=True):
    """Levenberg-Marquardt on the Huber reprojection cost; pose 0 fixed.

    R0, t0: (F, 3, 3), (F, 3) world-to-camera; X0: (P, 4) homogeneous world points (w = 1
    for a Cartesian point). free_w: each point is normalised to unit length and updated in
    the 3-D tangent space of its 4-vector (_tangent_basis), so its inverse depth w is free
    (else x, y, z move and w stays, the clamp/drop way). With (x, y, z) free and w fixed, a
    far point moves along its ray by changing a large depth, where the projections are far
    from linear, and cannot cross infinity; the few iterations of a window then leave its
    noisy first disparity almost in place, and that noise shortens the translation
    (regression dilution, issue 23). The
    observations of point p are rows pt_start[p]:pt_start[p+1] of obs_f (frame),
    obs (u_l, v_l, u_r, v_r) and wt (residual weight: the cost of an observation
    is Huber(wt * |r|)). Poses are updated by a left perturbation
    (w, dt) as in gn_kernels. Returns (R, t, X, cost_before, cost_after).
    """
    n_f = R0.shape[0]
    n_p = X0.shape[0]
    n_o = obs.shape[0]
    R = R0.copy()
    t = t0.copy()
    X = X0.copy()
    for p in range(n_p):  # positive scale: the same projections
        if not free_w:
            break
        nrm = np.sqrt(X[p, 0] ** 2 + X[p, 1] ** 2 + X[p, 2] ** 2 + X[p, 3] ** 2)
        for c in range(4):
            X[p, c] /= nrm
    Bt = np.zeros((n_p, 4, 3))
    J4 = np.zeros((4, 4))
    obs_p = np.empty(n_o, np.int64)
    for p in range(n_p):
        for m in range(pt_start[p], pt_start[p + 1]):
            obs_p[m] = p
    cost = robust_cost(R, t, X, obs_p, obs_f, obs, wt, f, cu, cv, b, delta)
    cost0 = cost
    nv = 6 * (n_f - 1)
    if nv == 0 or n_o == 0:
        return R, t, X, cost0, cost
    lam = 1e-3
    res = np.zeros(4)
    Jx = np.zeros((4, 3))
    Jc = np.zeros((4, 6))
    Jp = np.zeros((4, 3))
    Hcp = np.zeros((n_o, 6, 3))
    W1 = np.zeros((6, 3))
    Hcc = np.zeros((n_f, 6, 6))
    bc = np.zeros((n_f, 6))
    Hpp = np.zeros((n_p, 3, 3))
    bp = np.zeros((n_p, 3))
    S = np.zeros((nv, nv))
    g = np.zeros(nv)
    Hinv = np.zeros((n_p, 3, 3))
    good = np.zeros(n_p, np.bool_)
    A3 = np.empty((3, 3))
    rhs = np.empty(3)
    dl = np.empty(3)
    moved = True
    for _ in range(max_iter):
        Hcc[:] = 0.0
        bc[:] = 0.0
        Hpp[:] = 0.0
        bp[:] = 0.0
        if moved:  # the bases only change with the points (not after a rejected step)
            for p in range(n_p):
                if free_w:
                    _tangent_basis(X[p], Bt[p])
                else:
                    Bt[p, 0, 0] = 1.0
                    Bt[p, 1, 1] = 1.0
                    Bt[p, 2, 2] = 1.0
            moved = False
        for m in range(n_o):
            # unsigned frame/point indices: no wrap-around test on each of the many reads
            fr = uint64(obs_f[m])
            p = uint64(obs_p[m])
            ok, xc, yc, zc = _project_jac(R, t, X, fr, p, f, cu, cv, b, obs, m, res, Jx)
            if not ok:  # no terms (Hcp of frame 0 is never read; the others are set below)
                for a in range(6):
                    for c in range(3):
                        Hcp[m, a, c] = 0.0
                continue
            e = wt[m] * np.sqrt(res[0] ** 2 + res[1] ** 2 + res[2] ** 2 + res[3] ** 2)
            w = _huber(e, delta)[1] * wt[m] * wt[m]
            hw = X[p, 3]
            # point: d proj / d X (4 homogeneous coordinates) = Jx [R | t] (the right
            # camera's x is x - w b, so its w column has t[0] - b), in the tangent basis.
            # Rows 1 and 3 (the two v's) have the same Jx, so the same Jacobian rows: row 3
            # is a copy (the values are the same bit for bit)
            for r in range(3):
                for c in range(3):
                    J4[r, c] = (Jx[r, 0] * R[fr, 0, c] + Jx[r, 1] * R[fr, 1, c]
                                + Jx[r, 2] * R[fr, 2, c])
                tx = t[fr, 0] - b if r == 2 else t[fr, 0]
                J4[r, 3] = Jx[r, 0] * tx + Jx[r, 1] * t[fr, 1] + Jx[r, 2] * t[fr, 2]
                for c in range(3):
                    Jp[r, c] = (J4[r, 0] * Bt[p, 0, c] + J4[r, 1] * Bt[p, 1, c]
                                + J4[r, 2] * Bt[p, 2, c] + J4[r, 3] * Bt[p, 3, c])
            for c in range(3):
                Jp[3, c] = Jp[1, c]
            for a in range(3):
                s = 0.0
                for r in range(4):
                    s += Jp[r, a] * res[r]
                bp[p, a] += w * s
                for c in range(a, 3):  # upper triangle; read mirrored below (same sums)
                    s = 0.0
                    for r in range(4):
                        s += Jp[r, a] * Jp[r, c]
                    Hpp[p, a, c] += w * s
            if fr == 0:  # the fixed frame: no pose terms
                continue
            # pose: d X_cam / d(w, dt) = [-[X_cam]x | hw I]
            for r in range(3):
                Jc[r, 0] = Jx[r, 1] * (-zc) + Jx[r, 2] * yc
                Jc[r, 1] = Jx[r, 0] * zc - Jx[r, 2] * xc
                Jc[r, 2] = -Jx[r, 0] * yc + Jx[r, 1] * xc
                Jc[r, 3] = Jx[r, 0] * hw
                Jc[r, 4] = Jx[r, 1] * hw
                Jc[r, 5] = Jx[r, 2] * hw
            for c in range(6):
                Jc[3, c] = Jc[1, c]
            for a in range(6):
                s = 0.0
                for r in range(4):
                    s += Jc[r, a] * res[r]
                bc[fr, a] += w * s
                for c in range(a, 6):  # upper triangle; mirrored below (same sums)
                    s = 0.0
                    for r in range(4):
                        s += Jc[r, a] * Jc[r, c]
                    Hcc[fr, a, c] += w * s
                for c in range(3):
                    s = 0.0
                    for r in range(4):
                        s += Jc[r, a] * Jp[r, c]
                    Hcp[m, a, c] = w * s
        for fr in range(1, n_f):  # Jc_a Jc_c == Jc_c Jc_a term by term: the same values
            for a in range(6):
                for c in range(a):
                    Hcc[fr, a, c] = Hcc[fr, c, a]
        # reduced camera system S dxi = g
        S[:] = 0.0
        g[:] = 0.0
        for fr in range(1, n_f):
            o = 6 * (fr - 1)
            for a in range(6):
                g[o + a] = bc[fr, a]
                for c in range(6):
                    S[o + a, o + c] = Hcc[fr, a, c]
                S[o + a, o + a] += lam * Hcc[fr, a, a] + 1e-9
        good[:] = False
        for p in range(n_p):
            for a in range(3):
                for c in range(3):
                    A3[a, c] = Hpp[p, a, c] if c >= a else Hpp[p, c, a]
            for a in range(3):
                A3[a, a] += lam * A3[a, a] + 1e-9
            ok = _inv3(A3, Hinv[p])
            if not ok:
                continue
            good[p] = True
            Hi = Hinv[p]
            lo, hi = pt_start[p], pt_start[p + 1]
            for mm1 in range(lo, hi):
                m1 = uint64(mm1)  # unsigned indices below: no wrap-around tests
                f1 = obs_f[m1]
                if f1 == 0:
                    continue
                for a in range(6):  # W1 = Hcp[m1] Hi (loops: numba's @ calls BLAS)
                    for c in range(3):
                        W1[a, c] = (Hcp[m1, a, 0] * Hi[0, c] + Hcp[m1, a, 1] * Hi[1, c]
                                    + Hcp[m1, a, 2] * Hi[2, c])
                o1 = uint64(6 * (f1 - 1))
                for a in range(6):
                    s = 0.0
                    for c in range(3):
                        s += W1[a, c] * bp[p, c]
                    g[o1 + uint64(a)] -= s
                for mm2 in range(lo, hi):
                    m2 = uint64(mm2)
                    f2 = obs_f[m2]
                    if f2 == 0:
                        continue
                    o2 = uint64(6 * (f2 - 1))
                    # the block -= W1 Hcp[m2]^T, each entry summed over k = 0..2 from 0.0 as
                    # before; written out in scalars, all loads before the stores, so the
                    # compiler keeps Hcp[m2] in registers and vectorises across a row
                    h00, h01, h02 = Hcp[m2, 0, 0], Hcp[m2, 0, 1], Hcp[m2, 0, 2]
                    h10, h11, h12 = Hcp[m2, 1, 0], Hcp[m2, 1, 1], Hcp[m2, 1, 2]
                    h20, h21, h22 = Hcp[m2, 2, 0], Hcp[m2, 2, 1], Hcp[m2, 2, 2]
                    h30, h31, h32 = Hcp[m2, 3, 0], Hcp[m2, 3, 1], Hcp[m2, 3, 2]
                    h40, h41, h42 = Hcp[m2, 4, 0], Hcp[m2, 4, 1], Hcp[m2, 4, 2]
                    h50, h51, h52 = Hcp[m2, 5, 0], Hcp[m2, 5, 1], Hcp[m2, 5, 2]
                    for a in range(6):
                        w0, w1, w2 = W1[a, 0], W1[a, 1], W1[a, 2]
                        ra = o1 + uint64(a)
                        s0, s1, s2 = S[ra, o2], S[ra, o2 + 1], S[ra, o2 + 2]
                        s3, s4, s5 = S[ra, o2 + 3], S[ra, o2 + 4], S[ra, o2 + 5]
                        S[ra, o2] = s0 - (0.0 + w0 * h00 + w1 * h01 + w2 * h02)
                        S[ra, o2 + 1] = s1 - (0.0 + w0 * h10 + w1 * h11 + w2 * h12)
                        S[ra, o2 + 2] = s2 - (0.0 + w0 * h20 + w1 * h21 + w2 * h22)
                        S[ra, o2 + 3] = s3 - (0.0 + w0 * h30 + w1 * h31 + w2 * h32)
                        S[ra, o2 + 4] = s4 - (0.0 + w0 * h40 + w1 * h41 + w2 * h42)
                        S[ra, o2 + 5] = s5 - (0.0 + w0 * h50 + w1 * h51 + w2 * h52)
        dxi = np.linalg.solve(S, g)
        if not np.all(np.isfinite(dxi)):
            lam *= 10.0
            continue
        R2 = R.copy()
        t2 = t.copy()
        for fr in range(1, n_f):
            o = 6 * (fr - 1)
            dR = so3_exp(dxi[o:o + 3])
            R2[fr] = dR @ R[fr]
            t2[fr] = dR @ t[fr] + dxi[o + 3:o + 6]
        X2 = X.copy()
        for p in range(n_p):
            if not good[p]:
                continue
            for c in range(3):
                rhs[c] = bp[p, c]
            for mm in range(pt_start[p], pt_start[p + 1]):
                m = uint64(mm)
                fr = obs_f[m]
                if fr == 0:
                    continue
                o = uint64(6 * (fr - 1))
                for c in range(3):
                    s = 0.0
                    for a in range(6):
                        s += Hcp[m, a, c] * dxi[o + uint64(a)]
                    rhs[c] -= s
            for c in range(3):
                dl[c] = Hinv[p, c, 0] * rhs[0] + Hinv[p, c, 1] * rhs[1] + Hinv[p, c, 2] * rhs[2]
            nrm = 0.0
            for c in range(4):
                X2[p, c] += Bt[p, c, 0] * dl[0] + Bt[p, c, 1] * dl[1] + Bt[p, c, 2] * dl[2]
                nrm += X2[p, c] ** 2
            if free_w:
                nrm = np.sqrt(nrm)
                for c in range(4):
                    X2[p, c] /= nrm
        new_cost = robust_cost(R2, t2, X2, obs_p, obs_f, obs, wt, f, cu, cv, b, delta)
        if new_cost < cost:
            step_small = cost - new_cost < 1e-4 * cost  # converged: 0.01 % of the cost
            R, t, X, cost = R2, t2, X2, new_cost
            moved = True
            lam = max(lam * 0.1, 1e-7)
            if step_small:
                break
        else:
            lam *= 10.0
            if lam > 1e6:
                break
    return R, t, X, cost0, cost


@njit(cache=True, nogil=True)
def _new_ids(ids, known):
    """Mask of ids not in known (np.isin's complement, without numpy's per-call overhead)."""
    seen = set(known)
    out = np.empty(ids.size, np.bool_)
    for i in range(ids.size):
        out[i] = ids[i] not in seen
    return out


@njit(cache=True, nogil=True)
def _select_tracks(ids, obs, sizes, drop, floor_px, max_points):
    """The window's observations grouped by track: (obs, fidx, pt_start), tracks seen >= 2x.

    ids, obs: the key-frames' rows one after the other (sizes[j] rows of frame j). Rows
    with a non-finite value go, under drop those below the disparity floor too; the rows
    of a track are in frame order and tracks in id order (a stable sort by id, as the
    rows already come in frame order). More than max_points tracks: round-robin over the
    frame a track starts in, longest tracks first within each: a plain "longest first"
    cap can drop every track linking the fixed oldest frame to the next, which leaves the
    whole window free to slide (seen as 1 m jumps on the rendered drive with window 8).
    """
    n = ids.size
    fidx = np.empty(n, np.int64)
    r = 0
    for j in range(sizes.size):
        for _ in range(sizes[j]):
            fidx[r] = j
            r += 1
    keep = np.empty(n, np.int64)
    n_k = 0
    for i in range(n):
        ok = (np.isfinite(obs[i, 0]) and np.isfinite(obs[i, 1]) and np.isfinite(obs[i, 2])
              and np.isfinite(obs[i, 3]))
        if drop and not obs[i, 0] - obs[i, 2] >= floor_px:
            ok = False
        if ok:
            keep[n_k] = i
            n_k += 1
    keep = keep[:n_k]
    order = keep[np.argsort(ids[keep], kind="mergesort")]
    # runs of equal ids: start (into order) and count
    start = np.empty(n_k, np.int64)
    count = np.empty(n_k, np.int64)
    n_u = 0
    for i in range(n_k):
        if i == 0 or ids[order[i]] != ids[order[i - 1]]:
            start[n_u] = i
            count[n_u] = 0
            n_u += 1
        count[n_u - 1] += 1
    multi = np.zeros(n_u, np.bool_)
    n_multi = 0
    for u in range(n_u):
        if count[u] >= 2:
            multi[u] = True
            n_multi += 1
    if n_multi > max_points:
        cand = np.flatnonzero(multi)
        max_c = 0
        for u in cand:
            max_c = max(max_c, count[u])
        # stable sort by (first frame, -count): np.lexsort((-count, first_f))
        key = np.empty(cand.size, np.int64)
        for i in range(cand.size):
            key[i] = fidx[order[start[cand[i]]]] * (max_c + 1) + (max_c - count[cand[i]])
        o = np.argsort(key, kind="mergesort")
        within = np.empty(o.size, np.int64)  # rank within its first-frame group
        g0 = 0
        for i in range(o.size):
            if i > 0 and (key[o[i]] // (max_c + 1)) != (key[o[i - 1]] // (max_c + 1)):
                g0 = i
            within[i] = i - g0
        pick = o[np.argsort(within, kind="mergesort")[:max_points]]
        multi[:] = False
        for i in pick:
            multi[cand[i]] = True
    n_p = 0
    n_o = 0
    for u in range(n_u):
        if multi[u]:
            n_p += 1
            n_o += count[u]
    pt_start = np.empty(n_p + 1, np.int64)
    obs_o = np.empty((n_o, 4))
    fidx_o = np.empty(n_o, np.int64)
    pt_start[0] = 0
    p = 0
    m = 0
    for u in range(n_u):
        if not multi[u]:
            continue
        for i in range(start[u], start[u] + count[u]):
            row = order[i]
            for c in range(4):
                obs_o[m, c] = obs[row, c]
            fidx_o[m] = fidx[row]
            m += 1
        p += 1
        pt_start[p] = m
    return obs_o, fidx_o, pt_start


@njit(cache=True, nogil=True)
def _first_points(obs, fidx, pt_start, T_wc, f, cu, cv, b, floor_px, signed):
    """Homogeneous world points (P, 4) from each track's first observation.

    As estimate.triangulate_h (signed: depth f b / max(|d|, floor), w = d / max(|d|,
    floor); clamp/drop: d <- max(d, floor), w = 1; drop's rows under the floor are gone),
    then moved into the window's frame 0 by T_wc of the observing frame; the same
    operations in the same order as the numpy expressions this replaced (bit for bit).
    """
    n_p = pt_start.size - 1
    X = np.empty((n_p, 4))
    for p in range(n_p):
        m = pt_start[p]
        d = obs[m, 0] - obs[m, 2]
        if signed:
            a = max(abs(d), floor_px)
            w = d / a
        else:
            a = max(d, floor_px)
            w = 1.0
        scale = b / a
        xc0 = (obs[m, 0] - cu) * scale
        xc1 = (obs[m, 1] - cv) * scale
        xc2 = f * scale
        T = T_wc[fidx[m]]
        for i in range(3):
            # numpy einsum("pij,pj->pi")'s order of the sum (checked bit for bit)
            X[p, i] = (T[i, 0] * xc0 + T[i, 2] * xc2 + T[i, 1] * xc1) + w * T[i, 3]
        X[p, 3] = w
    return X


def scipy_lm(R0, t0, X0, pt_start, obs_f, obs, wt, camera: StereoCamera, delta, max_iter,
             free_w: bool = True):
    """The same problem with scipy.optimize.least_squares (trf, huber, jac_sparsity).

    Residuals are the 4 stereo components (scipy's Huber acts per component,
    not on the 4-norm); poses are Exp(w) (R0, t0) + dt offsets from the start; points
    are the unit 4-vectors X0 / |X0| plus offsets in their tangent basis at the start
    (free_w, as schur_lm's; else x, y, z offsets with w fixed).
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix
    from scipy.spatial.transform import Rotation

    n_f, n_p, n_o = R0.shape[0], X0.shape[0], obs.shape[0]
    obs_p = np.repeat(np.arange(n_p), np.diff(pt_start))
    f, cu, cv, b = camera.f_px, camera.cx_px, camera.cy_px, camera.baseline_m
    nv = 6 * (n_f - 1)

    def unpack(x):
        xi = x[:nv].reshape(-1, 6)
        dR = Rotation.from_rotvec(xi[:, :3]).as_matrix()
        R = R0.copy()
        t = t0.copy()
        R[1:] = dR @ R0[1:]
        t[1:] = np.einsum("fij,fj->fi", dR, t0[1:]) + xi[:, 3:]
        X = Xn + np.einsum("pij,pj->pi", B0, x[nv:].reshape(-1, 3))
        return R, t, X / np.linalg.norm(X, axis=1, keepdims=True) if free_w else X

    Xn = X0 / np.linalg.norm(X0, axis=1, keepdims=True) if free_w else X0
    B0 = np.zeros((n_p, 4, 3))
    B0[:, :3, :] = np.eye(3)
    for p in range(n_p if free_w else 0):
        _tangent_basis(Xn[p], B0[p])

    def fun(x):
        R, t, X = unpack(x)
        wo = X[obs_p, 3]
        Xc = np.einsum("mij,mj->mi", R[obs_f], X[obs_p, :3]) + wo[:, None] * t[obs_f]
        z = np.maximum(Xc[:, 2], 1e-6)
        pred = np.column_stack([f * Xc[:, 0] / z + cu, f * Xc[:, 1] / z + cv,
                                f * (Xc[:, 0] - wo * b) / z + cu, f * Xc[:, 1] / z + cv])
        return ((obs - pred) * wt[:, None]).ravel()

    A = lil_matrix((4 * n_o, nv + 3 * n_p), dtype=np.int8)
    rows = np.arange(n_o)
    for r in range(4):
        for c in range(3):
            A[4 * rows + r, nv + 3 * obs_p + c] = 1
        moving = obs_f > 0
        for c in range(6):
            A[4 * rows[moving] + r, 6 * (obs_f[moving] - 1) + c] = 1
    x0 = np.zeros(nv + 3 * n_p)
    sol = least_squares(fun, x0, jac_sparsity=A, loss="huber", f_scale=delta, method="trf",
                        max_nfev=max_iter * 5, x_scale="jac")
    R, t, X = unpack(sol.x)
    return R, t, X


@dataclass
class _Frame:
    key: int  # caller's index of the key-frame
    pose: np.ndarray  # (4, 4) camera-to-world
    ids: np.ndarray  # int64 (M,) track ids observed
    obs: np.ndarray  # (M, 4)


class WindowBA:
    """The last k key-frames, their poses and track observations; `add` solves the window."""

    def __init__(self, cfg: BAConfig, camera: StereoCamera, est: EstimatorConfig) -> None:
        self.cfg = cfg
        self.camera = camera
        self.est = est
        self.frames: deque[_Frame] = deque()
        self.last_cost = (0.0, 0.0)

    def reset(self) -> None:
        self.frames.clear()

    def add(
        self,
        key: int,
        pose: np.ndarray,
        ids: np.ndarray,
        obs_prev: np.ndarray,
        obs_cur: np.ndarray,
    ) -> tuple[np.ndarray, list[tuple[int, np.ndarray]]]:
        """Add key-frame `key` (pose from the frame-to-frame chain) and its inlier tracks.

        Returns the refined pose of this key-frame and the (key, pose) of the frames
        that left the window (their smoothed poses).
        """
        if self.frames and ids.size:
            last = self.frames[-1]
            new = _new_ids(ids.astype(np.int64, copy=False), last.ids.astype(np.int64, copy=False))
            last.ids = np.concatenate([last.ids, ids[new]])
            last.obs = np.vstack([last.obs, obs_prev[new]])
        self.frames.append(_Frame(key, pose.copy(), ids.copy(), obs_cur.copy()))
        left: list[tuple[int, np.ndarray]] = []
        while len(self.frames) > self.cfg.window:
            old = self.frames.popleft()
            left.append((old.key, old.pose))
        if len(self.frames) >= 3:
            self._solve()
        return self.frames[-1].pose.copy(), left

    def flush(self) -> list[tuple[int, np.ndarray]]:
        """(key, pose) of every frame still in the window (end of the sequence)."""
        out = [(fr.key, fr.pose.copy()) for fr in self.frames]
        self.frames.clear()
        return out

    def problem(self):
        """(R, t, X, pt_start, obs_f, obs, wt) of the window in frame-0 coordinates, or None."""
        frames = list(self.frames)
        ids = np.concatenate([fr.ids for fr in frames])
        obs = np.concatenate([fr.obs for fr in frames])
        sizes = np.array([fr.ids.size for fr in frames], np.int64)
        est = self.est
        obs, fidx, pt_start = _select_tracks(ids.astype(np.int64, copy=False),
                                             obs.astype(np.float64, copy=False), sizes,
                                             est.floor_policy == "drop",
                                             float(est.disparity_floor_px), self.cfg.max_points)
        if pt_start.size == 1:
            return None
        # poses relative to the oldest frame: small numbers, frame 0 = identity (fixed)
        P0_inv = np.linalg.inv(frames[0].pose)
        T_cw = np.linalg.inv(P0_inv @ np.stack([fr.pose for fr in frames]))  # batch: same bits
        # homogeneous (x, y, z, w) as the estimator's triangulate_h (the signed policy keeps
        # w < 0 for a far point whose first disparity came out negative), from each track's
        # first observation, in frame-0 coordinates (one inverse per frame, the same
        # matrices, bit for bit, as inverting a copy per point, which cost ~1 ms a frame)
        c = self.camera
        X = _first_points(obs, fidx, pt_start, np.linalg.inv(T_cw), c.f_px, c.cx_px, c.cy_px,
                          c.baseline_m, float(est.disparity_floor_px),
                          est.floor_policy == "signed")
        return (np.ascontiguousarray(T_cw[:, :3, :3]), np.ascontiguousarray(T_cw[:, :3, 3]),
                X, pt_start, fidx, obs, self._weights(obs))

    def _weights(self, obs: np.ndarray) -> np.ndarray:
        """The estimator's centre-column weights (libviso2's), normalised to mean 1.

        Without them the window undoes what they buy the frame-to-frame estimate
        (KITTI 06 0-50: RPE 0.57 % with, 1.27 % without): points far from the
        centre column carry larger calibration and depth errors.
        """
        if not self.est.center_weighting:
            return np.ones(obs.shape[0])
        cu = self.camera.cx_px
        w = 1.0 / (np.abs(obs[:, 0] - cu) / abs(cu) + 0.05)
        return w / w.mean()

    def _solve(self) -> None:
        prob = self.problem()
        if prob is None:
            return
        R, t, X, pt_start, obs_f, obs, wt = prob
        c = self.camera
        # the points' inverse depth estimated too (the estimator's refine_disparity)
        free_w = self.est.floor_policy == "signed" and self.est.refine_disparity
        if self.cfg.solver == "scipy":
            R2, t2, _ = scipy_lm(R, t, X, pt_start, obs_f, obs, wt, c, self.cfg.huber_px,
                                 self.cfg.max_iterations, free_w)
            self.last_cost = (0.0, 0.0)
        else:
            R2, t2, _, c0, c1 = schur_lm(R, t, X, pt_start, obs_f, obs, wt, c.f_px, c.cx_px,
                                         c.cy_px, c.baseline_m, self.cfg.huber_px,
                                         self.cfg.max_iterations, free_w)
            self.last_cost = (float(c0), float(c1))
        if not (np.all(np.isfinite(R2)) and np.all(np.isfinite(t2))):
            return
        # camera-to-world of frames 1.. in one batch (the same BLAS calls, bit for bit, as
        # one matrix at a time, at a fraction of the numpy overhead)
        Rt = R2[1:].transpose(0, 2, 1)
        T = np.zeros((Rt.shape[0], 4, 4))
        T[:, :3, :3] = Rt
        T[:, :3, 3] = -(Rt @ t2[1:, :, None])[..., 0]
        T[:, 3, 3] = 1.0
        P = self.frames[0].pose @ T
        for j in range(1, len(self.frames)):
            self.frames[j].pose = P[j - 1]
