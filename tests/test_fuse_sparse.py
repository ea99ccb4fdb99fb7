"""The numpy/scipy solver of the fusion graph (geovo.fuse.sparse) against GTSAM's own.

Independent references: GTSAM evaluates the same graph (graph.error), GTSAM's
linearisation + elimination run the same Levenberg-Marquardt loop
(geovo.fuse.solve.optimize), and gtsam.Marginals gives the covariances. Tolerances:
both solutions are iterated to convergence (relative cost change 1e-15), so they agree
to round-off; 1e-9 relative is the issue's "numerical noise".
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, S, X
from scipy.spatial.transform import Rotation

from fuse_samples import drive
from geovo.config import FuseConfig
from geovo.fuse import sparse
from geovo.fuse.graph import GraphInputs, build_graph, problem_arrays
from geovo.fuse.noise import BiasModel, VoNoise
from geovo.fuse.solve import camera_time_s, optimize
from geovo.geo import track_to_local_m


def _inputs(seed: int, bias_m: float, outage: bool = False, scale: bool = False):
    # the scale case shorter: GTSAM's Python CustomFactor is the slow part
    d = drive(seed, duration_s=15.0 if scale else 25.0, yaw_rate_dps=5.0,
              vo_scale=0.9 if scale else 1.0)
    gps = d["gps"]
    if outage:
        gps = gps.subset((gps.t_s < 8.0) | (gps.t_s > 14.0))
    cfg = FuseConfig(vo_noise="config", gps_sigma_m=0.5, bias_sigma_m=bias_m, bias_tau_s=60.0,
                     relative_tolerance=1e-15, max_iterations=100, estimate_scale=scale,
                     scale_walk_per_sqrt_m=3e-3, vo_huber_k=1.345 if scale else None)
    t_fix = camera_time_s(d["timing"], gps.t_s)
    t_key = d["traj"].timestamps_s
    use = (t_fix >= t_key[0]) & (t_fix <= t_key[-1])
    init = d["truth_poses"].copy()  # a perturbed truth as the initial guess
    init[:, :3, :3] = Rotation.from_euler("z", 2.0, degrees=True).as_matrix() @ init[:, :3, :3]
    init[:, :3, 3] += 1.5
    z = track_to_local_m(gps, "enu")[use]
    lever = np.array([0.3, -1.2, -0.5])
    inp = GraphInputs(t_key, d["traj"].poses, init, t_fix[use], gps.t_s[use], z,
                      np.full_like(z, 0.5) * np.array([1, 1, 1.5]), lever)
    bias = BiasModel(bias_m, 60.0, 1.5)
    noise = VoNoise(0.01, 0.002, 0.02, 0.01)
    return inp, noise, bias, cfg


@pytest.mark.parametrize(("bias_m", "outage", "scale"), [
    (0.5, False, False), (0.0, False, False), (0.5, True, False), (0.5, False, True)])
def test_sparse_solver_equals_gtsam(bias_m, outage, scale):
    """With `scale`: a VO whose translations are 0.9x the truth, a VO scale state per
    key-frame (GTSAM: a CustomFactor with GTSAM's own between/Logmap Jacobians) and the VO
    factors under a Huber kernel (GTSAM's Robust noise model)."""
    inp, noise, bias, cfg = _inputs(3, bias_m, outage, scale)
    gr = build_graph(inp, noise, bias, cfg)
    pb, _ = problem_arrays(inp, noise, bias, cfg)
    n_fix = len(pb.fix_key)
    b0 = np.zeros((n_fix, 3))
    # the cost: GTSAM's graph.error at the initial values (1e-10: round-off of the rotations)
    c_g = gr.graph.error(gr.initial)
    assert sparse.cost(pb, inp.init_poses, b0) == pytest.approx(c_g, rel=1e-10)
    values, _, cost_g = optimize(gr.graph, gr.initial, cfg)
    poses, bias_est, scale_est, _, cost_s = sparse.optimize(
        pb, inp.init_poses, b0, cfg.max_iterations, cfg.relative_tolerance)
    assert cost_s == pytest.approx(cost_g, rel=1e-9)
    p_g = np.stack([values.atPose3(X(k)).matrix() for k in range(len(poses))])
    size = np.abs(p_g[:, :3, 3]).max()
    np.testing.assert_allclose(poses[:, :3, 3], p_g[:, :3, 3], rtol=0, atol=1e-9 * size)
    # rotations: 1e-8 (2e-9 measured): the roll about the driving direction is held only by
    # the weak 10 deg prior, a flat cost where the two loops stop a few nanoradians apart
    np.testing.assert_allclose(poses[:, :3, :3], p_g[:, :3, :3], rtol=0, atol=1e-8)
    # covariances: both linearised at GTSAM's solution
    marg = gtsam.Marginals(gr.graph.linearize(values), values)
    b_g = (np.stack([values.atPoint3(B(j)) for j in range(n_fix)]) if pb.has_bias else b0)
    s_g = (np.array([values.atVector(S(k))[0] for k in range(len(poses))]) if scale else None)
    cov_x, cov_b, var_s = sparse.marginals(pb, p_g, b_g, s_g)
    for k in range(len(poses)):
        c = marg.marginalCovariance(X(k))
        np.testing.assert_allclose(cov_x[k], c, rtol=0, atol=1e-9 * np.abs(c).max())
    if scale:
        # 1e-8 (3e-9 measured with an outage, where only the VO and the walk hold the
        # scale): a flat cost like the roll's above
        np.testing.assert_allclose(scale_est, s_g, rtol=0, atol=1e-8)
        v_g = np.array([marg.marginalCovariance(S(k))[0, 0] for k in range(len(poses))])
        np.testing.assert_allclose(var_s, v_g, rtol=1e-8)
        # and the VO's 0.9 is found: the estimate's scale is 1 / 0.9 (true = s x VO)
        assert abs(np.median(scale_est) - 1 / 0.9) < 4 * np.sqrt(np.median(var_s))
    if pb.has_bias:
        np.testing.assert_allclose(bias_est, b_g, rtol=0, atol=1e-9 * size)
        for j in range(n_fix):
            c = marg.marginalCovariance(B(j))
            np.testing.assert_allclose(cov_b[j], c, rtol=0, atol=1e-9 * np.abs(c).max())


def test_se3_exp_log_match_gtsam():
    rng = np.random.default_rng(1)
    xi = np.vstack([rng.normal(0, 0.5, (5, 6)), rng.normal(0, 1e-6, (2, 6))])
    t = sparse.se3_exp(xi)
    for i in range(len(xi)):
        np.testing.assert_allclose(t[i], gtsam.Pose3.Expmap(xi[i]).matrix(), atol=1e-12)
        np.testing.assert_allclose(sparse.se3_log(t[i:i + 1])[0],
                                   gtsam.Pose3.Logmap(gtsam.Pose3(t[i])), atol=1e-12)
