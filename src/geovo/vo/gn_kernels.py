"""Compiled Gauss-Newton / RANSAC kernels for stereo motion from triangulated matches.

Model: points X_prev (previous left-camera coordinates) move into the current
camera as X_cur = R X_prev + t and project into the current left and right
images (rectified, right camera shifted by the baseline along +x). Points are
homogeneous, (X, w): the current camera sees R X + w t and the right camera
that minus (w b, 0, 0). w = 1 is the Cartesian point; w = d / max(|d|, floor)
with X at depth f b / max(|d|, floor) carries a signed disparity d (the
"signed" floor policy): a far point whose noisy disparity came out negative
stays on its side of infinity instead of being clamped to a finite depth. The
unknown [R|t] is updated by a left perturbation (rotation vector w, shift dt):
R <- Exp(w) R, t <- Exp(w) t + dt, so no Euler-angle singularities occur.
Loops stay in numba because RANSAC solves hundreds of tiny 6x6 systems.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64


@njit(cache=True, nogil=True, inline="always")
def _so3_exp_into(w0, w1, w2, R):
    """Rotation matrix of rotation vector (w0, w1, w2) (Rodrigues) into R (3x3)."""
    theta = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    if theta < 1e-12:
        R[0, 0] = 1.0
        R[1, 1] = 1.0
        R[2, 2] = 1.0
        R[0, 1] = -w2
        R[0, 2] = w1
        R[1, 0] = w2
        R[1, 2] = -w0
        R[2, 0] = -w1
        R[2, 1] = w0
        return
    k0, k1, k2 = w0 / theta, w1 / theta, w2 / theta
    s = np.sin(theta)
    c = 1.0 - np.cos(theta)
    R[0, 0] = 1.0 - c * (k1 * k1 + k2 * k2)
    R[1, 1] = 1.0 - c * (k0 * k0 + k2 * k2)
    R[2, 2] = 1.0 - c * (k0 * k0 + k1 * k1)
    R[0, 1] = -s * k2 + c * k0 * k1
    R[1, 0] = s * k2 + c * k0 * k1
    R[0, 2] = s * k1 + c * k0 * k2
    R[2, 0] = -s * k1 + c * k0 * k2
    R[1, 2] = -s * k0 + c * k1 * k2
    R[2, 1] = s * k0 + c * k1 * k2


@njit(cache=True)
def so3_exp(w):
    """Rotation matrix of rotation vector w (Rodrigues)."""
    R = np.empty((3, 3))
    _so3_exp_into(w[0], w[1], w[2], R)
    return R


@njit(cache=True, nogil=True, inline="always")
def _solve6_into(A, b, M, x):
    """Gaussian elimination with partial pivoting of A x = b, with M (6x6) and x (6,) the
    caller's scratch (A and b untouched); returns ok."""
    n = 6
    for r in range(n):
        x[r] = b[r]
        for c in range(n):
            M[r, c] = A[r, c]
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                piv = r
        if best < 1e-12:
            return False
        if piv != col:
            for c in range(n):
                tmp = M[col, c]
                M[col, c] = M[piv, c]
                M[piv, c] = tmp
            tmp = x[col]
            x[col] = x[piv]
            x[piv] = tmp
        for r in range(col + 1, n):
            fct = M[r, col] / M[col, col]
            if fct != 0.0:
                for c in range(col, n):
                    M[r, c] -= fct * M[col, c]
                x[r] -= fct * x[col]
    for col in range(n - 1, -1, -1):
        s = x[col]
        for c in range(col + 1, n):
            s -= M[col, c] * x[c]
        x[col] = s / M[col, col]
    return True


@njit(cache=True)
def _solve6(A, b):
    """Gaussian elimination with partial pivoting; returns (x, ok)."""
    M = np.empty((6, 6))
    x = np.empty(6)
    ok = _solve6_into(A, b, M, x)
    return x, ok


@njit(cache=True, nogil=True, inline="always")
def _left_update_into(dR, R, t, dx, R2, t2):
    """(dR R, dR t + dx[3:]) into R2, t2 with plain loops: numba's @ on 3x3 calls BLAS."""
    for i in range(3):
        for j in range(3):
            R2[i, j] = dR[i, 0] * R[0, j] + dR[i, 1] * R[1, j] + dR[i, 2] * R[2, j]
        t2[i] = dR[i, 0] * t[0] + dR[i, 1] * t[1] + dR[i, 2] * t[2] + dx[3 + i]


@njit(cache=True)
def _left_update(dR, R, t, dx):
    """(dR R, dR t + dx[3:])."""
    R2 = np.empty((3, 3))
    t2 = np.empty(3)
    _left_update_into(dR, R, t, dx, R2, t2)
    return R2, t2


@njit(cache=True, nogil=True, inline="always")
def _residual_sq_one(X, hw, obs, R, t, f, cu, cv, b, i):
    """Squared norm of point i's 4 stereo residuals (inf when behind the camera)."""
    wi = hw[i]
    x = R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + wi * t[0]
    y = R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + wi * t[1]
    z = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + wi * t[2]
    if z <= 1e-9:
        return np.inf
    ul = f * x / z + cu
    vv = f * y / z + cv
    ur = f * (x - wi * b) / z + cu
    e0 = obs[i, 0] - ul
    e1 = obs[i, 1] - vv
    e2 = obs[i, 2] - ur
    e3 = obs[i, 3] - vv
    return e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3


@njit(cache=True, nogil=True)
def residual_sq(X, hw, obs, R, t, f, cu, cv, b, out):
    """Squared norm of the 4 stereo residuals per point (inf when behind the camera).

    hw: the homogeneous weight of each point (1 for a Cartesian point)."""
    for i in range(X.shape[0]):
        out[i] = _residual_sq_one(X, hw, obs, R, t, f, cu, cv, b, i)


@njit(cache=True, nogil=True, inline="always")
def _pose_rows(J, x, y, z, xr, iz, f, h):
    """J (4x6): d(left u, v, right u, v)/d(rotation, translation) of the point X' = (x, y, z).

    dX'/d(w, dt) = [-[X']x | h I] (X' = R X + h t, the left perturbation turns h t with
    it); -[X']x = [[0, z, -y], [-z, 0, x], [y, -x, 0]]. The right camera's point is
    X' - (h b, 0, 0) with x-coordinate xr, whose rotation part uses X' itself.
    """
    a_u = f * iz
    pzl = -f * x * iz * iz
    pzv = -f * y * iz * iz
    pzr = -f * xr * iz * iz
    J[0, 0] = pzl * y
    J[0, 1] = a_u * z - pzl * x
    J[0, 2] = -a_u * y
    J[0, 3] = a_u * h
    J[0, 4] = 0.0
    J[0, 5] = pzl * h
    J[1, 0] = -a_u * z + pzv * y
    J[1, 1] = -pzv * x
    J[1, 2] = a_u * x
    J[1, 3] = 0.0
    J[1, 4] = a_u * h
    J[1, 5] = pzv * h
    J[2, 0] = pzr * y
    J[2, 1] = a_u * z - pzr * x
    J[2, 2] = -a_u * y
    J[2, 3] = a_u * h
    J[2, 4] = 0.0
    J[2, 5] = pzr * h
    for c in range(6):
        J[3, c] = J[1, c]


@njit(cache=True, nogil=True)
def _gn_into(X, hw, obs, w, idx, R, t, f, cu, cv, b, max_iter, tol, R2, t2, dR, JtJ, Jtr, J,
             r, M, dx):
    """gauss_newton's iterations from (R, t) in place, with the caller's scratch arrays.

    RANSAC runs this for each of its hundreds of minimal samples: without the ~10 small
    allocations per sample and iteration it is ~20 % faster, with the same arithmetic.
    Returns ok.
    """
    for _ in range(max_iter):
        JtJ[:] = 0.0
        Jtr[:] = 0.0
        used = 0
        for k in range(idx.shape[0]):
            i = uint64(idx[k])  # unsigned: no wrap-around test per read
            h = hw[i]
            x = R[0, 0] * X[i, 0] + R[0, 1] * X[i, 1] + R[0, 2] * X[i, 2] + h * t[0]
            y = R[1, 0] * X[i, 0] + R[1, 1] * X[i, 1] + R[1, 2] * X[i, 2] + h * t[1]
            z = R[2, 0] * X[i, 0] + R[2, 1] * X[i, 1] + R[2, 2] * X[i, 2] + h * t[2]
            if z <= 1e-9:
                continue
            used += 1
            iz = 1.0 / z
            wi = w[i]
            xr = x - h * b
            r[0] = (obs[i, 0] - (f * x * iz + cu)) * wi
            r[1] = (obs[i, 1] - (f * y * iz + cv)) * wi
            r[2] = (obs[i, 2] - (f * xr * iz + cu)) * wi
            r[3] = r[1]
            # d(proj)/dX' rows (left u, v, right u, right v)
            _pose_rows(J, x, y, z, xr, iz, f, h)
            for rr in range(4):
                for c in range(6):
                    J[rr, c] *= wi
            for a in range(6):
                s = 0.0
                for rr in range(4):
                    s += J[rr, a] * r[rr]
                Jtr[a] += s
                for c in range(a, 6):
                    s2 = 0.0
                    for rr in range(4):
                        s2 += J[rr, a] * J[rr, c]
                    JtJ[a, c] += s2
        if used < 3:
            return False
        for a in range(6):
            for c in range(a):
                JtJ[a, c] = JtJ[c, a]
        if not _solve6_into(JtJ, Jtr, M, dx):
            return False
        _so3_exp_into(dx[0], dx[1], dx[2], dR)
        _left_update_into(dR, R, t, dx, R2, t2)
        for i in range(3):
            t[i] = t2[i]
            for j in range(3):
                R[i, j] = R2[i, j]
        step = 0.0
        for a in range(6):
            step += dx[a] * dx[a]
        if not np.isfinite(step) or step > 1e6:
            return False
        if step < tol * tol:
            break
    return True


@njit(cache=True, nogil=True)
def gauss_newton(X, hw, obs, w, idx, R0, t0, f, cu, cv, b, max_iter, tol):
    """Minimise sum_i w_i^2 |obs_i - proj(R X_i + hw_i t)|^2 over the points idx.

    obs columns: u_left, v_left, u_right, v_right in the current images.
    Returns (R, t, ok); ok is False when the system is singular or diverges.
    """
    R = R0.copy()
    t = t0.copy()
    ok = _gn_into(X, hw, obs, w, idx, R, t, f, cu, cv, b, max_iter, tol, np.empty((3, 3)),
                  np.empty(3), np.empty((3, 3)), np.zeros((6, 6)), np.zeros(6),
                  np.zeros((4, 6)), np.zeros(4), np.empty((6, 6)), np.empty(6))
    return R, t, ok


@njit(cache=True, nogil=True)  # no GIL: the simulated VO estimates key-frames on threads
def ransac(X, hw, obs, samples, f, cu, cv, b, thr_sq, max_iter, tol, confidence=0.0,
           min_samples=0):
    """Best [R|t] over minimal samples (rows of `samples`) by inlier count.

    Samples with repeated indices are skipped. Returns (R, t, n_inliers). Each sample's
    Gauss-Newton starts from the identity with unit weights.

    confidence > 0: stop once, with the best inlier fraction w so far, the samples tried
    (at least min_samples) make an all-inlier sample at least that likely: after
    k samples P(none all-inlier) = (1 - w^m)^k (Fischler & Bolles; Hartley & Zisserman
    4.7.1), so k >= log(1 - confidence) / log(1 - w^m). w counts the best hypothesis'
    inliers, a lower bound on the true fraction, so the stop is conservative.
    confidence 0: every row of `samples` (libviso2's fixed count).
    """
    n = X.shape[0]
    ones = np.ones(n)
    best_R = np.eye(3)
    best_t = np.zeros(3)
    best_n = -1
    best_err = np.inf
    m = samples.shape[1]
    R = np.empty((3, 3))
    t = np.empty(3)
    R2 = np.empty((3, 3))
    t2 = np.empty(3)
    dR = np.empty((3, 3))
    JtJ = np.zeros((6, 6))
    Jtr = np.zeros(6)
    J = np.zeros((4, 6))
    r = np.zeros(4)
    M = np.empty((6, 6))
    dx = np.empty(6)
    stop_after = np.inf
    for it in range(samples.shape[0]):
        s = samples[it]
        dup = False
        for a in range(m):
            for c in range(a + 1, m):
                if s[a] == s[c]:
                    dup = True
        if dup:
            continue
        for i in range(3):
            t[i] = 0.0
            for j in range(3):
                R[i, j] = 1.0 if i == j else 0.0
        if not _gn_into(X, hw, obs, ones, s, R, t, f, cu, cv, b, max_iter, tol, R2, t2, dR,
                        JtJ, Jtr, J, r, M, dx):
            continue
        cnt = 0
        err = 0.0
        for i in range(n):  # residual_sq's residuals, counted as they come
            ri = _residual_sq_one(X, hw, obs, R, t, f, cu, cv, b, i)
            if ri < thr_sq:
                cnt += 1
                err += ri
        if cnt > best_n or (cnt == best_n and err < best_err):
            best_n = cnt
            best_err = err
            best_R = R.copy()
            best_t = t.copy()
            if confidence > 0.0 and n > 0:
                p_good = (best_n / n) ** m
                if p_good >= 1.0:
                    need = 1.0
                elif p_good <= 0.0:
                    need = np.inf
                else:
                    need = math.log(1.0 - confidence) / math.log(1.0 - p_good)
                stop_after = max(float(min_samples), need)
        if confidence > 0.0 and best_n > 0 and it + 1 >= stop_after:
            break
    return best_R, best_t, best_n


@njit(cache=True, nogil=True)
def _inv3_sym(A, out):
    """Inverse of a symmetric 3x3 matrix into out; False when (near) singular."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if not abs(det) > 1e-300:
        return False
    inv = 1.0 / det
    out[0, 0] = c00 * inv
    out[0, 1] = (A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]) * inv
    out[0, 2] = (A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]) * inv
    out[1, 0] = c01 * inv
    out[1, 1] = (A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]) * inv
    out[1, 2] = (A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]) * inv
    out[2, 0] = c02 * inv
    out[2, 1] = (A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]) * inv
    out[2, 2] = (A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]) * inv
    return True


@njit(cache=True, nogil=True)
def gauss_newton_points(prev, obs, w, idx, R0, t0, f, cu, cv, b, max_iter, tol):
    """Two-frame bundle adjustment: [R|t] and every point's (u, v, d) of the previous frame.

    Why: with the points triangulated once and held exact (gauss_newton), the noise of
    the previous disparity d is an error in the regressor: a point's translation flow
    is proportional to d, so the fit of t on noisy d attenuates it by about
    sum(d^2) / sum(d^2 + var d) (regression dilution; a rendered drive came out 0.3 %
    short, simulated matches with 0.25 px noise 4 %). Here each point is a parameter
    (u, v, d): the previous left pixel and the disparity, i.e. the homogeneous point
    ((u - cu) b, (v - cv) b, f b, d) in the previous camera, which the current camera
    sees as R X + d t (any sign of d: the "signed" policy's far points cross infinity
    freely). Its 4 previous-frame residuals (u_l - u, v_l - v, u_r - (u - d), v_r - v)
    and 4 current ones are all measurements with the same pixel noise, so the fit is
    the maximum-likelihood one and its scale has no attenuation. Each point's 3x3 block
    is eliminated (Schur complement), leaving the 6x6 pose system of gauss_newton.

    prev, obs: (N, 4) u_left, v_left, u_right, v_right in the previous / current images;
    w: per-point weight of all 8 residuals; idx: the points used.
    Returns (R, t, ok) like gauss_newton.
    """
    R = R0.copy()
    t = t0.copy()
    m = idx.shape[0]
    P = np.empty((m, 3))  # (u, v, d) per used point
    for k in range(m):
        i = idx[k]
        P[k, 0] = prev[i, 0]
        P[k, 1] = 0.5 * (prev[i, 1] + prev[i, 3])
        P[k, 2] = prev[i, 0] - prev[i, 2]
    Hinv = np.zeros((m, 3, 3))
    Hcp = np.zeros((m, 6, 3))
    bp = np.zeros((m, 3))
    use = np.zeros(m, np.bool_)
    S = np.zeros((6, 6))
    g = np.zeros(6)
    Jc = np.zeros((4, 6))
    Jq = np.zeros((4, 3))
    rc = np.zeros(4)
    rp = np.zeros(4)
    Hpp = np.zeros((3, 3))
    Hi = np.zeros((3, 3))
    W = np.zeros((6, 3))
    fb = f * b
    for _ in range(max_iter):
        S[:] = 0.0
        g[:] = 0.0
        used = 0
        for k in range(m):
            i = idx[k]
            u, v, d = P[k, 0], P[k, 1], P[k, 2]
            X0 = (u - cu) * b
            X1 = (v - cv) * b
            x = R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * fb + d * t[0]
            y = R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * fb + d * t[1]
            z = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * fb + d * t[2]
            use[k] = False
            if z <= 1e-9:
                continue
            iz = 1.0 / z
            wi = w[i]
            wi2 = wi * wi
            xr = x - d * b
            rc[0] = obs[i, 0] - (f * x * iz + cu)
            rc[1] = obs[i, 1] - (f * y * iz + cv)
            rc[2] = obs[i, 2] - (f * xr * iz + cu)
            rc[3] = obs[i, 3] - (f * y * iz + cv)
            rp[0] = prev[i, 0] - u
            rp[1] = prev[i, 1] - v
            rp[2] = prev[i, 2] - (u - d)
            rp[3] = prev[i, 3] - v
            a_u = f * iz
            pzl = -f * x * iz * iz
            pzv = -f * y * iz * iz
            pzr = -f * xr * iz * iz
            _pose_rows(Jc, x, y, z, xr, iz, f, d)  # pose columns as gauss_newton, h = d
            # point columns: dX'/du = b R[:, 0], dX'/dv = b R[:, 1], dX'/dd = t; the right
            # camera's x is x - d b (its d column has t[0] - b)
            for c in range(3):
                if c < 2:
                    dx_ = b * R[0, c]
                    dy_ = b * R[1, c]
                    dz_ = b * R[2, c]
                    dxr = dx_
                else:
                    dx_ = t[0]
                    dy_ = t[1]
                    dz_ = t[2]
                    dxr = t[0] - b
                Jq[0, c] = a_u * dx_ + pzl * dz_
                Jq[1, c] = a_u * dy_ + pzv * dz_
                Jq[2, c] = a_u * dxr + pzr * dz_
                Jq[3, c] = Jq[1, c]
            # point block: current rows plus the previous rows, whose Jacobian is
            # [[1,0,0],[0,1,0],[1,0,-1],[0,1,0]] (J^T J = [[2,0,-1],[0,2,0],[-1,0,1]])
            for a in range(3):
                s = 0.0
                for r in range(4):
                    s += Jq[r, a] * rc[r]
                bp[k, a] = s
                for c in range(3):
                    s = 0.0
                    for r in range(4):
                        s += Jq[r, a] * Jq[r, c]
                    Hpp[a, c] = s
            bp[k, 0] += rp[0] + rp[2]
            bp[k, 1] += rp[1] + rp[3]
            bp[k, 2] -= rp[2]
            Hpp[0, 0] += 2.0
            Hpp[1, 1] += 2.0
            Hpp[0, 2] -= 1.0
            Hpp[2, 0] -= 1.0
            Hpp[2, 2] += 1.0
            # the common weight wi^2 scales every block alike: Hinv carries 1 / wi^2
            if not _inv3_sym(Hpp, Hi):
                continue
            use[k] = True
            used += 1
            for a in range(3):
                for c in range(3):
                    Hinv[k, a, c] = Hi[a, c] / wi2
                bp[k, a] *= wi2
            for a in range(6):
                s = 0.0
                for r in range(4):
                    s += Jc[r, a] * rc[r]
                g[a] += wi2 * s
                for c in range(a, 6):
                    s = 0.0
                    for r in range(4):
                        s += Jc[r, a] * Jc[r, c]
                    S[a, c] += wi2 * s
                for c in range(3):
                    s = 0.0
                    for r in range(4):
                        s += Jc[r, a] * Jq[r, c]
                    Hcp[k, a, c] = wi2 * s
            # S -= Hcp Hinv Hcp^T, g -= Hcp Hinv bp
            for a in range(6):
                for c in range(3):
                    W[a, c] = (Hcp[k, a, 0] * Hinv[k, 0, c] + Hcp[k, a, 1] * Hinv[k, 1, c]
                               + Hcp[k, a, 2] * Hinv[k, 2, c])
            for a in range(6):
                g[a] -= W[a, 0] * bp[k, 0] + W[a, 1] * bp[k, 1] + W[a, 2] * bp[k, 2]
                for c in range(a, 6):
                    S[a, c] -= (W[a, 0] * Hcp[k, c, 0] + W[a, 1] * Hcp[k, c, 1]
                                + W[a, 2] * Hcp[k, c, 2])
        if used < 3:
            return R, t, False
        for a in range(6):
            for c in range(a):
                S[a, c] = S[c, a]
        dx, ok = _solve6(S, g)
        if not ok:
            return R, t, False
        # back-substitution: dP = Hinv (bp - Hcp^T dx)
        for k in range(m):
            if not use[k]:
                continue
            r0 = bp[k, 0]
            r1 = bp[k, 1]
            r2 = bp[k, 2]
            for a in range(6):
                r0 -= Hcp[k, a, 0] * dx[a]
                r1 -= Hcp[k, a, 1] * dx[a]
                r2 -= Hcp[k, a, 2] * dx[a]
            for c in range(3):
                P[k, c] += Hinv[k, c, 0] * r0 + Hinv[k, c, 1] * r1 + Hinv[k, c, 2] * r2
        dR = so3_exp(dx[:3])
        R, t = _left_update(dR, R, t, dx)
        step = 0.0
        for a in range(6):
            step += dx[a] * dx[a]
        if not np.isfinite(step) or step > 1e6:
            return R, t, False
        if step < tol * tol:
            break
    return R, t, True
