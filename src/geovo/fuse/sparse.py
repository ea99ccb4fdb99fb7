"""The fusion graph's least squares in numpy/scipy: vectorised linearisation, sparse solve.

The same cost as the GTSAM graph of `geovo.fuse.graph` (its factors, whitening, Huber
kernel and Pose3 chart: T Exp(xi), xi = [omega, v], SE(3) Exp/Log), but every factor
of a kind is linearised at once with numpy, the damped normal equations are solved
with LAPACK's banded Cholesky (scipy's sparse LU when a long outage widens the band),
and the marginal covariances (the diagonal blocks of the inverse information matrix)
come from a block-tridiagonal selected inversion: with
the states ordered by time (each bias after its key-frame) the information matrix is
banded, so it is cut into consecutive blocks that only touch their neighbours, and
the blocks of the inverse follow from the Rauch-Tung-Striebel recursion. A GPS outage
makes one block as wide as the outage (6 numbers per key-frame inside it).

Why: GTSAM's linear solve and Marginals, and the per-call cost of the Python GPS
factor, made a 1 h drive (30,000 key-frames) take minutes.

BLAS runs on one thread here (threadpoolctl): LAPACK's banded Cholesky switches to its
blocked form at a band of 64 (a scale state or a denser key-frame rate gets there), whose
tiny multi-threaded BLAS calls took 2 s instead of 12 ms per solve on the loaded
2-core machine (a 20 s drive; measured with OPENBLAS_NUM_THREADS=1 against the default).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from geovo.io.gps.oxts import inv_rigid


@dataclass(frozen=True)
class Problem:
    """The factors as arrays (built by `geovo.fuse.graph.problem_arrays`)."""

    rel: np.ndarray  # (K-1, 4, 4) measured VO motion k -> k+1
    between_sigma: np.ndarray  # (K-1, 6) [rotation x3 rad, translation x3 m]
    prior_pose: np.ndarray  # (4, 4) prior of key-frame 0
    prior_sigma: np.ndarray  # (6,)
    fix_key: np.ndarray  # (J,) key-frame of each GPS factor
    fix_q_m: np.ndarray  # (J, 3) antenna in that key-frame's camera frame
    fix_z_m: np.ndarray  # (J, 3)
    fix_sigma_m: np.ndarray  # (J, 3)
    huber_k: float | None
    has_bias: bool
    bias_prior_sigma_m: np.ndarray  # (3,)
    bias_phi: np.ndarray  # (J-1,)
    bias_q_m: np.ndarray  # (J-1, 3)
    # the VO scale s_k per key-frame (true step k = s_k x the VO's translation): a prior on
    # s_0 around 1 and a random walk s_{k+1} - s_k ~ N(0, scale_walk_sigma_k^2)
    vo_huber_k: float | None = None  # Huber threshold of the VO factors (None: quadratic)
    has_scale: bool = False
    scale_prior_sigma: float = 1.0
    scale_walk_sigma: np.ndarray | None = None  # (K-1,)


def hat(w: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) cross-product matrices."""
    z = np.zeros(len(w))
    return np.stack([np.stack([z, -w[:, 2], w[:, 1]], -1), np.stack([w[:, 2], z, -w[:, 0]], -1),
                     np.stack([-w[:, 1], w[:, 0], z], -1)], 1)


def _v_coeffs(th: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(1 - cos t)/t^2 and (t - sin t)/t^3, Taylor series near 0."""
    small = th < 1e-4
    t = np.where(small, 1.0, th)
    a = np.where(small, 0.5 - th**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    b = np.where(small, 1.0 / 6.0 - th**2 / 120.0, (t - np.sin(t)) / t**3)
    return a, b


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """(N, 6) [omega, v] -> (N, 4, 4)."""
    w, v = xi[:, :3], xi[:, 3:]
    th = np.linalg.norm(w, axis=1)
    wx = hat(w)
    a, b = _v_coeffs(th)
    vm = np.eye(3) + a[:, None, None] * wx + b[:, None, None] * (wx @ wx)
    out = np.tile(np.eye(4), (len(xi), 1, 1))
    out[:, :3, :3] = Rotation.from_rotvec(w).as_matrix()
    out[:, :3, 3] = np.einsum("nij,nj->ni", vm, v)
    return out


def se3_log(t: np.ndarray) -> np.ndarray:
    """(N, 4, 4) -> (N, 6) [omega, u] (GTSAM's Pose3.Logmap)."""
    w = Rotation.from_matrix(t[:, :3, :3]).as_rotvec()
    th = np.linalg.norm(w, axis=1)
    wx = hat(w)
    small = th < 1e-4
    s = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0 + th**2 / 720.0,
                 (1.0 - s * np.sin(s) / (2.0 * (1.0 - np.cos(s)))) / s**2)
    vinv = np.eye(3) - 0.5 * wx + c[:, None, None] * (wx @ wx)
    return np.hstack([w, np.einsum("nij,nj->ni", vinv, t[:, :3, 3])])


def _ad(xi: np.ndarray) -> np.ndarray:
    """(N, 6) -> (N, 6, 6) the adjoint ad(xi) of se(3) in [omega, v] order."""
    out = np.zeros((len(xi), 6, 6))
    wx, vx = hat(xi[:, :3]), hat(xi[:, 3:])
    out[:, :3, :3] = wx
    out[:, 3:, 3:] = wx
    out[:, 3:, :3] = vx
    return out


def _jr_inv(e: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SE(3), I + ad/2 + ad^2/12 (next term ad^4/720: the factors'
    errors are a few milliradians and centimetres at most near the solution)."""
    a = _ad(e)
    return np.eye(6) + 0.5 * a + (a @ a) / 12.0


def _huber(r: np.ndarray, k: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(loss, sqrt weight) per factor of whitened residuals (N, d) (GTSAM's Robust model)."""
    n = np.linalg.norm(r, axis=1)
    if k is None:
        return 0.5 * n**2, np.ones_like(n)
    big = n > k
    loss = np.where(big, k * (n - 0.5 * k), 0.5 * n**2)
    return loss, np.sqrt(np.where(big, k / np.where(big, n, 1.0), 1.0))


class Layout:
    """Columns of the states, ordered by time: X(k) (6), its VO scale s_k (1, with a scale
    state), then the biases of its fixes (3)."""

    def __init__(self, n_key: int, fix_key: np.ndarray, has_bias: bool,
                 has_scale: bool = False) -> None:
        ns = 1 if has_scale else 0
        size = np.full(n_key, 6 + ns)
        if has_bias:
            np.add.at(size, fix_key, 3)
        start = np.concatenate([[0], np.cumsum(size)[:-1]])
        self.x_col = start
        self.s_col = start + 6 if has_scale else np.empty(0, int)
        self.n = int(size.sum())
        if has_bias:  # the j-th fix of a key-frame (fixes are in time order)
            order = np.argsort(fix_key, kind="stable")
            first = np.searchsorted(fix_key[order], fix_key[order])
            rank = np.empty(len(fix_key), int)
            rank[order] = np.arange(len(fix_key)) - first
            self.b_col = start[fix_key] + 6 + ns + 3 * rank
        else:
            self.b_col = np.empty(0, int)


def layout(pb: Problem, n_key: int) -> Layout:
    return Layout(n_key, pb.fix_key, pb.has_bias, pb.has_scale)


def _scaled_rel(pb: Problem, scale: np.ndarray | None) -> np.ndarray:
    """The VO motions with each translation times its step's scale s_k."""
    if not pb.has_scale or scale is None:
        return pb.rel
    z = pb.rel.copy()
    z[:, :3, 3] *= scale[:-1, None]
    return z


def cost(pb: Problem, poses: np.ndarray, bias: np.ndarray,
         scale: np.ndarray | None = None) -> float:
    return _residuals(pb, poses, bias, scale)[0]


def _residuals(pb: Problem, poses: np.ndarray, bias: np.ndarray,
               scale: np.ndarray | None = None):
    """(cost, parts): the whitened residuals of every factor kind."""
    if pb.has_scale and scale is None:
        scale = np.ones(len(poses))
    e_btw = se3_log(inv_rigid(_scaled_rel(pb, scale)) @ inv_rigid(poses[:-1]) @ poses[1:])
    r_btw = e_btw / pb.between_sigma
    e_pr = se3_log((inv_rigid(pb.prior_pose) @ poses[0])[None])
    r_pr = e_pr / pb.prior_sigma
    tp = poses[pb.fix_key]
    ant = np.einsum("nij,nj->ni", tp[:, :3, :3], pb.fix_q_m) + tp[:, :3, 3]
    if pb.has_bias:
        ant = ant + bias
    r_gps = (ant - pb.fix_z_m) / pb.fix_sigma_m
    loss, sw = _huber(r_gps, pb.huber_k)
    loss_b, sw_b = _huber(r_btw, pb.vo_huber_k)
    c = float(loss_b.sum()) + 0.5 * float(np.sum(r_pr**2)) + float(loss.sum())
    r_b0 = r_bc = np.empty((0, 3))
    if pb.has_bias:
        r_b0 = (bias[0] / pb.bias_prior_sigma_m)[None]
        r_bc = (bias[1:] - pb.bias_phi[:, None] * bias[:-1]) / pb.bias_q_m
        c += 0.5 * float(np.sum(r_b0**2) + np.sum(r_bc**2))
    r_s0 = r_sw = np.empty(0)
    if pb.has_scale:
        r_s0 = np.array([(scale[0] - 1.0) / pb.scale_prior_sigma])
        r_sw = np.diff(scale) / pb.scale_walk_sigma
        c += 0.5 * float(np.sum(r_s0**2) + np.sum(r_sw**2))
    return c, (e_btw, r_btw * sw_b[:, None], e_pr, r_pr, tp, r_gps, sw, r_b0, r_bc, r_s0, r_sw,
               sw_b)


def linearize(pb: Problem, lay: Layout, poses: np.ndarray, bias: np.ndarray,
              scale: np.ndarray | None = None):
    """(cost, J (sparse, whitened and reweighted), r): the model r + J dx."""
    c, parts = _residuals(pb, poses, bias, scale)
    e_btw, r_btw, e_pr, r_pr, tp, r_gps, sw, r_b0, r_bc, r_s0, r_sw, sw_b = parts
    rows, cols, vals, res = [], [], [], []
    row0 = 0

    def block(jac: np.ndarray, col: np.ndarray, r0: np.ndarray) -> None:
        """(N, d, m) Jacobian blocks at columns col..col+m of rows r0..r0+d."""
        n, d, m = jac.shape
        rows.append(np.broadcast_to(r0[:, None, None] + np.arange(d)[None, :, None],
                                    (n, d, m)).ravel())
        cols.append(np.broadcast_to(col[:, None, None] + np.arange(m)[None, None, :],
                                    (n, d, m)).ravel())
        vals.append(jac.ravel())

    k = len(poses)
    # between: e = Log(Z^-1 T1^-1 T2); d/dT2 = Jr^-1(e), d/dT1 = -Jr^-1(e) Ad(T2^-1 T1)
    # Huber: whitened rows times sqrt(w) (r_btw comes reweighted), as the GPS rows below
    w_btw = sw_b[:, None] / pb.between_sigma
    jri = _jr_inv(e_btw) * w_btw[:, :, None]
    t21 = inv_rigid(poses[1:]) @ poses[:-1]
    ad = np.zeros((k - 1, 6, 6))
    ad[:, :3, :3] = t21[:, :3, :3]
    ad[:, 3:, 3:] = t21[:, :3, :3]
    ad[:, 3:, :3] = hat(t21[:, :3, 3]) @ t21[:, :3, :3]
    r_idx = row0 + 6 * np.arange(k - 1)
    block(-jri @ ad, lay.x_col[:-1], r_idx)
    block(jri, lay.x_col[1:], r_idx)
    if pb.has_scale:
        # Z(s + ds) = Z(s) Exp([0, R_z^T t_z ds]), so e(s + ds) = Log(Exp(-delta) E):
        # de/ds = -Jl^-1(e) [0; R_z^T t_z], Jl^-1(e) = Jr^-1(-e); t_z the VO's own translation
        u = np.einsum("nji,nj->ni", pb.rel[:, :3, :3], pb.rel[:, :3, 3])
        js = -np.einsum("nij,nj->ni", _jr_inv(-e_btw)[:, :, 3:], u) * w_btw
        block(js[:, :, None], lay.s_col[:-1], r_idx)
    res.append(r_btw.ravel())
    row0 += 6 * (k - 1)
    block(_jr_inv(e_pr) / pb.prior_sigma[None, :, None], lay.x_col[:1], np.array([row0]))
    res.append(r_pr.ravel())
    row0 += 6
    # GPS: e = p + R q + b - z; d/d[omega, v] = [-R [q]x, R], d/db = I; Huber: sqrt(w) rows
    nj = len(pb.fix_key)
    if nj:
        r = tp[:, :3, :3]
        s = (sw[:, None] / pb.fix_sigma_m)[:, :, None]
        jx = np.concatenate([-r @ hat(pb.fix_q_m), r], axis=2) * s
        r_idx = row0 + 3 * np.arange(nj)
        block(jx, lay.x_col[pb.fix_key], r_idx)
        if pb.has_bias:
            block(np.broadcast_to(np.eye(3), (nj, 3, 3)) * s, lay.b_col, r_idx)
        res.append((r_gps * sw[:, None]).ravel())
        row0 += 3 * nj
    if pb.has_bias and nj:
        block(np.diag(1.0 / pb.bias_prior_sigma_m)[None], lay.b_col[:1], np.array([row0]))
        res.append(r_b0.ravel())
        row0 += 3
        if nj > 1:
            r_idx = row0 + 3 * np.arange(nj - 1)
            block(-(pb.bias_phi[:, None] / pb.bias_q_m)[:, :, None] * np.eye(3),
                  lay.b_col[:-1], r_idx)
            block((1.0 / pb.bias_q_m)[:, :, None] * np.eye(3), lay.b_col[1:], r_idx)
            res.append(r_bc.ravel())
            row0 += 3 * (nj - 1)
    if pb.has_scale:
        block(np.full((1, 1, 1), 1.0 / pb.scale_prior_sigma), lay.s_col[:1], np.array([row0]))
        res.append(r_s0)
        row0 += 1
        if k > 1:
            r_idx = row0 + np.arange(k - 1)
            w = (1.0 / pb.scale_walk_sigma)[:, None, None]
            block(-w, lay.s_col[:-1], r_idx)
            block(w, lay.s_col[1:], r_idx)
            res.append(r_sw)
            row0 += k - 1
    jac = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(row0, lay.n))
    return c, jac, np.concatenate(res)


def retract(lay: Layout, poses: np.ndarray, bias: np.ndarray, dx: np.ndarray, has_bias: bool,
            scale: np.ndarray | None = None):
    """(poses, bias, scale) moved by dx (scale None without a scale state)."""
    xi = dx[lay.x_col[:, None] + np.arange(6)[None]]
    new_b = bias + dx[lay.b_col[:, None] + np.arange(3)[None]] if has_bias else bias
    new_s = scale + dx[lay.s_col] if lay.s_col.size else scale
    return poses @ se3_exp(xi), new_b, new_s


def _one_blas_thread(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with threadpool_limits(limits=1, user_api="blas"):
            return fn(*args, **kwargs)
    return wrapper


MAX_BAND = 512  # wider (a long GPS outage): the sparse LU, whose fill stays in the arrow


def _solve(h: sp.csc_matrix, g: np.ndarray) -> np.ndarray:
    """h x = g for the SPD h, banded in the Layout's time order (bias chain ~ 9 key-frames).

    Within MAX_BAND: LAPACK's banded Cholesky (0.48 s against SuperLU's 0.73 s on a 1 h
    drive); else SuperLU without pivoting or reordering (a fill-reducing ordering found
    the same fill in more time).
    """
    lo = sp.tril(h, format="coo")
    band = int((lo.row - lo.col).max(initial=0))
    if band <= MAX_BAND:
        ab = np.zeros((band + 1, h.shape[0]))
        ab[lo.row - lo.col, lo.col] = lo.data
        try:
            return sla.solveh_banded(ab, g, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            pass  # not numerically positive definite: the LU below decides
    lu = spla.splu(h, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    return lu.solve(g)


@_one_blas_thread
def optimize(pb: Problem, poses: np.ndarray, bias: np.ndarray, max_iterations: int,
             relative_tolerance: float, scale: np.ndarray | None = None):
    """Levenberg-Marquardt as `geovo.fuse.solve.optimize` (Gauss-Newton, then lambda I x10
    until the cost falls, /10 after a success): (poses, bias, scale, iterations, cost).

    `scale`: the initial VO scale per key-frame (a scale state; None: ones)."""
    lay = layout(pb, len(poses))
    if pb.has_scale and scale is None:
        scale = np.ones(len(poses))
    c = cost(pb, poses, bias, scale)
    lam = 0.0
    it = 0
    eye = sp.identity(lay.n, format="csc")
    for it in range(1, max_iterations + 1):  # noqa: B007 (it is returned)
        _, jac, r = linearize(pb, lay, poses, bias, scale)
        h = (jac.T @ jac).tocsc()
        g = jac.T @ r
        while True:
            dx = _solve(h if lam == 0.0 else h + lam * eye, -g)
            new_p, new_b, new_s = retract(lay, poses, bias, dx, pb.has_bias, scale)
            new_c = cost(pb, new_p, new_b, new_s)
            if new_c <= c or lam > 1e8:
                break
            lam = 1e-4 if lam == 0.0 else 10.0 * lam
        if new_c > c:
            break
        drop = (c - new_c) / max(c, 1e-300)
        poses, bias, scale, c = new_p, new_b, new_s, new_c
        lam = 0.0 if lam <= 1e-4 else lam / 10.0
        if drop < relative_tolerance:
            break
    return poses, bias, scale, it, c


@_one_blas_thread
def marginals(pb: Problem, poses: np.ndarray, bias: np.ndarray,
              scale: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """((K, 6, 6) pose covariances in the [omega, v] chart, (J, 3, 3) bias covariances,
    (K,) VO scale variances (empty without a scale state)).

    Raises numpy.linalg.LinAlgError when the information matrix is singular.
    """
    lay = layout(pb, len(poses))
    _, jac, _ = linearize(pb, lay, poses, bias, scale)
    h = (jac.T @ jac).tocsr()
    h.sort_indices()
    row_max = np.maximum.reduceat(h.indices, h.indptr[:-1])
    reach = np.maximum.accumulate(row_max)
    # blocks: [s_m, s_{m+1}); block m+1 ends past everything block m touches
    cuts = [0, min(6, lay.n)]
    while cuts[-1] < lay.n:
        cuts.append(max(int(reach[cuts[-1] - 1]) + 1, cuts[-1] + 6))
    cuts[-1] = lay.n
    nb = len(cuts) - 1
    diag = [h[cuts[m]:cuts[m + 1], cuts[m]:cuts[m + 1]].toarray() for m in range(nb)]
    off = [h[cuts[m]:cuts[m + 1], cuts[m + 1]:cuts[m + 2]].toarray() for m in range(nb - 1)]
    # forward: D_m = A_m - C_{m-1}^T D_{m-1}^-1 C_{m-1}; back: S_m = D_m^-1 + G S_{m+1} G^T
    dinv = []
    d = diag[0]
    for m in range(nb):
        if m:
            d = diag[m] - off[m - 1].T @ (dinv[m - 1] @ off[m - 1])
        fac = sla.cho_factor(d, lower=True)
        dinv.append(sla.cho_solve(fac, np.eye(len(d))))
    s = [None] * nb
    s[-1] = dinv[-1]
    for m in range(nb - 2, -1, -1):
        gm = dinv[m] @ off[m]
        s[m] = dinv[m] + gm @ s[m + 1] @ gm.T
    block_of = np.searchsorted(cuts, np.arange(lay.n), side="right") - 1

    def pick(col: np.ndarray, dim: int) -> np.ndarray:
        out = np.empty((len(col), dim, dim))
        for i, c0 in enumerate(col):
            m = block_of[c0]
            a = c0 - cuts[m]
            out[i] = s[m][a:a + dim, a:a + dim]
        return out

    cov_b = pick(lay.b_col, 3) if pb.has_bias else np.empty((0, 3, 3))
    var_s = pick(lay.s_col, 1)[:, 0, 0] if pb.has_scale else np.empty(0)
    return pick(lay.x_col, 6), cov_b, var_s
