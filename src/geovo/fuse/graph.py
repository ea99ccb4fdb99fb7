"""The factor graph of METHOD §9 in GTSAM: key-frame poses, GPS bias chain, VO and GPS factors.

States: X(k) a Pose3 per key-frame (camera -> local ENU at the first fix) and,
when the bias model has a sigma, B(j) a Point3 GPS error per used fix.
Factors:
- VO: BetweenFactorPose3(X(k), X(k+1)) with the measured relative motion and
  sigmas a |step| + c (rotation first: GTSAM's Pose3 tangent is [omega, v]), |step|
  at least the distance the GPS says was driven in the step, optionally under a Huber
  kernel;
  across a VO gap a weak tie instead (sigma per second of the gap);
- GPS: z_j = p(t_j) + R(t_j) l + b_j + v_j. The pose at the fix's camera time
  t_j is the nearest key-frame's times the VO's own interpolated motion to t_j
  (at 25/3 key-frames per second that motion is <= 60 ms of driving, taken as
  exact), so the antenna is the point q_j = dR l + dt of that key-frame. Without
  bias states this is GTSAM's GPSFactorArm; with them a CustomFactor (error and
  Jacobians below). Huber kernel on top;
- bias: B(0) ~ N(0, sigma_b^2) (stationary start) and the Gauss-Markov chain
  b_{j+1} - phi b_j ~ N(0, q^2): linear, so a LinearContainerFactor (exact on
  Point3, evaluated in C++);
- a weak prior on X(0)'s rotation around the initial guess (gauge of the roll
  a straight drive leaves open), its position free (1 km);
- optionally (FuseConfig.estimate_scale) a VO scale S(k) per key-frame: the VO
  factor's measured translation is S(k) times the VO's (a CustomFactor on X(k),
  X(k+1), S(k), its Jacobians from GTSAM's own between/Logmap), a prior
  S(0) ~ N(1, sigma^2) and a random walk S(k+1) - S(k) ~ N(0, q^2 |dp_k|) along the
  distance driven (linear: LinearContainerFactor).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, S, X
from scipy.spatial.transform import Rotation

from geovo.config import FuseConfig
from geovo.fuse.noise import BiasModel, VoNoise
from geovo.fuse.sparse import Problem


@dataclass(frozen=True)
class GraphInputs:
    """Everything the graph is built from, all in memory."""

    t_key_s: np.ndarray  # (K,) camera time of every key-frame
    vo_poses: np.ndarray  # (K, 4, 4) VO poses (any frame: only their relative motion is used)
    init_poses: np.ndarray  # (K, 4, 4) initial guess, camera -> local ENU
    fix_t_cam_s: np.ndarray  # (J,) camera time of each used fix
    fix_t_gps_s: np.ndarray  # (J,) GPS time of each used fix (bias chain steps)
    fix_enu_m: np.ndarray  # (J, 3) measured antenna position in local ENU
    fix_sigma_m: np.ndarray  # (J, 3) white sigma per axis
    lever_arm_m: np.ndarray  # (3,) antenna in the camera frame
    step_floor_m: np.ndarray | None = None  # (K-1,) VO noise grows with max(VO step, this)


@dataclass(frozen=True)
class Graph:
    graph: gtsam.NonlinearFactorGraph
    initial: gtsam.Values
    fix_key: np.ndarray  # (J,) key-frame each fix is attached to
    fix_q_m: np.ndarray  # (J, 3) antenna point in that key-frame's camera frame
    vo_gaps: np.ndarray  # (G,) index k of each step k -> k+1 that is a VO gap
    has_bias: bool
    n_vo_factors: int
    n_gps_factors: int


def vo_gap_steps(t_key_s: np.ndarray, cfg: FuseConfig) -> np.ndarray:
    """Steps k -> k+1 longer than vo_gap_s and 5 median steps: the VO failed in between."""
    dt = np.diff(t_key_s)
    if dt.size == 0:
        return np.empty(0, dtype=int)
    limit = max(cfg.vo_gap_s, 5.0 * float(np.median(dt)))
    return np.flatnonzero(dt > limit)


def relative_motions(poses: np.ndarray) -> np.ndarray:
    """(K-1, 4, 4) T_k^-1 T_{k+1}."""
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def step_sizes(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(|dp| [m], |dtheta| [deg]) of relative motions."""
    dp = np.linalg.norm(rel[:, :3, 3], axis=1)
    dth = np.degrees(Rotation.from_matrix(rel[:, :3, :3]).magnitude())
    return dp, dth


def interpolate_poses(t_query: np.ndarray, t: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(Q, 4, 4) poses at t_query: linear position, geodesic (slerp) rotation (METHOD §2)."""
    tq = np.asarray(t_query, float)
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    a = ((tq - t[k]) / (t[k + 1] - t[k]))[:, None]
    r0 = poses[k, :3, :3]
    rel = np.einsum("nji,njk->nik", r0, poses[k + 1, :3, :3])
    rv = Rotation.from_matrix(rel).as_rotvec() * a
    out = np.tile(np.eye(4), (len(tq), 1, 1))
    out[:, :3, :3] = r0 @ Rotation.from_rotvec(rv).as_matrix()
    out[:, :3, 3] = (1 - a) * poses[k, :3, 3] + a * poses[k + 1, :3, 3]
    return out


def _pose3(m: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(m[:3, :3]), m[:3, 3])


def _gps_bias_factor(noise, kx: int, kb: int, z: np.ndarray, q: np.ndarray):
    """z = p + R q + b: error p + R q + b - z; d/dpose = [-R [q]x, R], d/db = I."""
    qx = np.array([[0.0, -q[2], q[1]], [q[2], 0.0, -q[0]], [-q[1], q[0], 0.0]])
    eye = np.eye(3)

    def error(this, values, jac):
        pose = values.atPose3(kx)
        r = pose.rotation().matrix()
        if jac is not None:
            jac[0] = np.hstack([-r @ qx, r])
            jac[1] = eye
        return r @ q + pose.translation() + values.atPoint3(kb) - z

    return gtsam.CustomFactor(noise, [kx, kb], error)


def _scaled_between_factor(noise, k1: int, k2: int, ks: int, rel: np.ndarray):
    """e = Log(Z(s)^-1 T1^-1 T2), Z(s) = [R_z, s t_z]: GTSAM's between/Logmap Jacobians, and
    Z(s + ds) = Z(s) Exp([0, R_z^T t_z ds]) for the scale."""
    r_z, t_z = rel[:3, :3], rel[:3, 3]
    dz_ds = np.concatenate([np.zeros(3), r_z.T @ t_z])[:, None]

    def error(this, values, jac):
        t1, t2 = values.atPose3(k1), values.atPose3(k2)
        s = float(values.atVector(ks)[0])
        z = gtsam.Pose3(gtsam.Rot3(r_z), s * t_z)
        h1, h2 = np.zeros((6, 6), order="F"), np.zeros((6, 6), order="F")
        hz, ha = np.zeros((6, 6), order="F"), np.zeros((6, 6), order="F")
        hl = np.zeros((6, 6), order="F")
        a = t1.between(t2, h1, h2)
        e_pose = z.between(a, hz, ha)
        e = gtsam.Pose3.Logmap(e_pose, hl)
        if jac is not None:
            jac[0] = hl @ ha @ h1
            jac[1] = hl @ ha @ h2
            jac[2] = hl @ hz @ dz_ds
        return e

    return gtsam.CustomFactor(noise, [k1, k2, ks], error)


def problem_arrays(inp: GraphInputs, vo_noise: VoNoise, bias: BiasModel,
                   cfg: FuseConfig) -> tuple[Problem, np.ndarray]:
    """The factors of the graph as arrays (see the module docstring), and the VO gaps."""
    n_key = inp.t_key_s.shape[0]
    rel = relative_motions(inp.vo_poses)
    dp, dth = step_sizes(rel)
    # the noise grows with the distance driven: at least the GPS's (step_floor_m), so a VO
    # whose translation collapses for a while (a far scene) is not made precise by it
    dp_noise = dp if inp.step_floor_m is None else np.maximum(dp, inp.step_floor_m)
    st, sr = vo_noise.sigmas(dp_noise, dth)
    gaps = vo_gap_steps(inp.t_key_s, cfg)
    dt_key = np.diff(inp.t_key_s)
    st[gaps] = (cfg.gap_sigma_m_per_s * dt_key[gaps])[:, None]
    sr[gaps] = np.radians(cfg.gap_sigma_deg)
    # each fix on its nearest key-frame, through the VO's own motion to the fix time
    t = inp.t_key_s
    vo_at_fix = interpolate_poses(inp.fix_t_cam_s, t, inp.vo_poses)
    j_right = np.clip(np.searchsorted(t, inp.fix_t_cam_s), 1, n_key - 1)
    near = np.where(inp.fix_t_cam_s - t[j_right - 1] <= t[j_right] - inp.fix_t_cam_s,
                    j_right - 1, j_right)
    delta = np.linalg.inv(inp.vo_poses[near]) @ vo_at_fix
    q = delta[:, :3, :3] @ inp.lever_arm_m + delta[:, :3, 3]
    phi, qs = bias.step(np.diff(inp.fix_t_gps_s))
    has_scale = bool(cfg.estimate_scale)
    walk = cfg.scale_walk_per_sqrt_m * np.sqrt(np.maximum(dp, 1e-3)) if has_scale else None
    pb = Problem(
        rel=rel, between_sigma=np.column_stack([sr, sr, sr, st]),
        prior_pose=inp.init_poses[0].copy(),
        prior_sigma=np.array([np.radians(cfg.prior_rotation_deg)] * 3 + [1e3] * 3),
        fix_key=near.astype(int), fix_q_m=q, fix_z_m=np.asarray(inp.fix_enu_m, float),
        fix_sigma_m=np.asarray(inp.fix_sigma_m, float), huber_k=cfg.huber_k,
        has_bias=bias.sigma_m > 0, bias_prior_sigma_m=bias.axis_sigma_m, bias_phi=phi,
        bias_q_m=qs, vo_huber_k=cfg.vo_huber_k, has_scale=has_scale,
        scale_prior_sigma=cfg.scale_prior_sigma, scale_walk_sigma=walk)
    return pb, gaps


def build_graph(inp: GraphInputs, vo_noise: VoNoise, bias: BiasModel,
                cfg: FuseConfig) -> Graph:
    """The factor graph and its initial values (see the module docstring)."""
    pb, gaps = problem_arrays(inp, vo_noise, bias, cfg)
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    n_key = inp.t_key_s.shape[0]
    for k in range(n_key):
        v.insert(X(k), _pose3(inp.init_poses[k]))
    vo_huber = (gtsam.noiseModel.mEstimator.Huber.Create(pb.vo_huber_k)
                if pb.vo_huber_k is not None else None)
    for k in range(n_key - 1):
        noise = gtsam.noiseModel.Diagonal.Sigmas(pb.between_sigma[k])
        if vo_huber is not None:
            noise = gtsam.noiseModel.Robust.Create(vo_huber, noise)
        if pb.has_scale:
            g.add(_scaled_between_factor(noise, X(k), X(k + 1), S(k), pb.rel[k]))
        else:
            g.add(gtsam.BetweenFactorPose3(X(k), X(k + 1), _pose3(pb.rel[k]), noise))
    if pb.has_scale:
        one = np.ones(1)
        for k in range(n_key):
            v.insert(S(k), one)
        g.add(gtsam.PriorFactorVector(S(0), one, gtsam.noiseModel.Isotropic.Sigma(
            1, pb.scale_prior_sigma)))
        unit1 = gtsam.noiseModel.Unit.Create(1)
        for k in range(n_key - 1):
            w = 1.0 / pb.scale_walk_sigma[k]
            lin = gtsam.Values()
            lin.insert(S(k), one)
            lin.insert(S(k + 1), one)
            jf = gtsam.JacobianFactor(S(k), np.array([[-w]]), S(k + 1), np.array([[w]]),
                                      np.zeros(1), unit1)
            g.add(gtsam.LinearContainerFactor(jf, lin))
    prior = gtsam.noiseModel.Diagonal.Sigmas(pb.prior_sigma)
    g.add(gtsam.PriorFactorPose3(X(0), _pose3(pb.prior_pose), prior))
    near, q = pb.fix_key, pb.fix_q_m
    has_bias = pb.has_bias
    huber = (gtsam.noiseModel.mEstimator.Huber.Create(cfg.huber_k)
             if cfg.huber_k is not None else None)
    n_fix = inp.fix_t_cam_s.shape[0]
    for j in range(n_fix):
        base = gtsam.noiseModel.Diagonal.Sigmas(inp.fix_sigma_m[j])
        noise = gtsam.noiseModel.Robust.Create(huber, base) if huber is not None else base
        if has_bias:
            g.add(_gps_bias_factor(noise, X(int(near[j])), B(j), inp.fix_enu_m[j], q[j]))
        else:
            g.add(gtsam.GPSFactorArm(X(int(near[j])), inp.fix_enu_m[j], q[j], noise))
    if has_bias and n_fix:
        zero = np.zeros(3)
        for j in range(n_fix):
            v.insert(B(j), zero)
        g.add(gtsam.PriorFactorPoint3(B(0), zero,
                                      gtsam.noiseModel.Diagonal.Sigmas(pb.bias_prior_sigma_m)))
        phi, qs = pb.bias_phi, pb.bias_q_m
        unit = gtsam.noiseModel.Unit.Create(3)
        for j in range(n_fix - 1):
            a1 = np.diag(-phi[j] / qs[j])
            a2 = np.diag(1.0 / qs[j])
            lin = gtsam.Values()
            lin.insert(B(j), zero)
            lin.insert(B(j + 1), zero)
            jf = gtsam.JacobianFactor(B(j), a1, B(j + 1), a2, zero, unit)
            g.add(gtsam.LinearContainerFactor(jf, lin))
    return Graph(g, v, near, q, gaps, has_bias, n_key - 1, n_fix)
