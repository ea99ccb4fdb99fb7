"""Motion estimators on synthetic matches projected from known 3-D points (no images)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.errors import DataError
from geovo.types import StereoCamera
from geovo.vo import EstimatorConfig, make_estimator, triangulate

CAM = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)


def _T(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _project(X: np.ndarray, cam: StereoCamera) -> np.ndarray:
    u = cam.f_px * X[:, 0] / X[:, 2] + cam.cx_px
    v = cam.f_px * X[:, 1] / X[:, 2] + cam.cy_px
    ur = cam.f_px * (X[:, 0] - cam.baseline_m) / X[:, 2] + cam.cx_px
    return np.column_stack([u, v, ur, v])


def _matches(T_prev_cur, n=300, noise_px=0.3, outliers=0.1, seed=1, far=0.0):
    """Matches of points seen from prev and cur; X_prev = T_prev_cur @ X_cur."""
    rng = np.random.default_rng(seed)
    X_cur = np.column_stack(
        [rng.uniform(-15, 15, n), rng.uniform(-3, 2, n), rng.uniform(5, 60, n)]
    )
    n_far = int(far * n)
    X_cur[:n_far, 2] = 1e5  # effectively at infinity: zero disparity
    X_cur[:n_far, 0] = rng.uniform(-0.5, 0.5, n_far) * X_cur[:n_far, 2]
    X_cur[:n_far, 1] = rng.uniform(-0.1, 0.1, n_far) * X_cur[:n_far, 2]
    X_prev = X_cur @ T_prev_cur[:3, :3].T + T_prev_cur[:3, 3]
    m = np.column_stack([_project(X_prev, CAM), _project(X_cur, CAM)])
    m += rng.normal(0.0, noise_px, m.shape)
    n_out = int(outliers * n)
    bad = rng.choice(n, n_out, replace=False)
    m[bad, 4:] += rng.uniform(20, 60, (n_out, 4)) * rng.choice([-1, 1], (n_out, 4))
    return m, bad


def _errors(T_est, T_true):
    E = np.linalg.inv(T_true) @ T_est
    rot_deg = np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))
    return rot_deg, float(np.linalg.norm(E[:3, 3]))


@pytest.mark.parametrize("kind", ["gn", "pnp"])
def test_known_motion_recovered(kind):
    T = _T([0.01, 0.03, -0.005], [0.1, -0.02, 1.0])
    m, bad = _matches(T)
    est = make_estimator(EstimatorConfig(kind=kind)).estimate(m, CAM, np.random.default_rng(0))
    assert est.success and est.reason == ""
    rot_deg, t_err_m = _errors(est.T_prev_cur, T)
    # 0.3 px noise on ~270 points spread over 5-60 m: the least-squares error is ~1 mm /
    # 0.005 deg; 1 cm and 0.05 deg leave a 10x margin but catch any convention error
    # (a sign or inverse mistake gives errors of ~2 m / ~3.6 deg).
    assert t_err_m < 0.01
    assert rot_deg < 0.05
    # every injected outlier moved >= 20 px: all must be rejected (threshold 2 px)
    assert not est.inliers[bad].any()
    assert est.n_inliers >= 0.95 * (len(m) - len(bad))
    assert est.n_matches == len(m)


def test_pure_rotation_gives_zero_translation():
    T = _T([0.0, np.radians(3.0), 0.0], [0.0, 0.0, 0.0])
    m, _ = _matches(T, far=0.3)
    est = make_estimator(EstimatorConfig()).estimate(m, CAM, np.random.default_rng(0))
    assert est.success
    rot_deg, t_err_m = _errors(est.T_prev_cur, T)
    assert np.linalg.norm(est.T_prev_cur[:3, 3]) < 0.01  # same noise argument as above
    assert rot_deg < 0.05


def test_deterministic_given_seed():
    T = _T([0.0, 0.02, 0.0], [0.0, 0.0, 1.2])
    m, _ = _matches(T)
    e = make_estimator(EstimatorConfig())
    a = e.estimate(m, CAM, np.random.default_rng(7))
    b = e.estimate(m, CAM, np.random.default_rng(7))
    np.testing.assert_array_equal(a.T_prev_cur, b.T_prev_cur)
    np.testing.assert_array_equal(a.inliers, b.inliers)


@pytest.mark.parametrize("floor", [1.0, 0.01])
def test_floor_sets_depth_of_zero_disparity_points(floor):
    # METHOD §6.6: Z = f b / max(d, floor); X, Y scale with b / max(d, floor).
    u_l = np.array([700.0, 650.0, 500.0, 610.0])
    u_r = np.array([700.0, 650.0 - 0.5 * floor, 490.0, 611.0])  # d = 0, floor/2, 10, -1
    v = np.array([100.0, 200.0, 150.0, 183.1104])
    X, keep = triangulate(u_l, v, u_r, CAM, floor, "clamp")
    d_used = np.array([floor, floor, 10.0, floor])
    fb = CAM.f_px * CAM.baseline_m
    np.testing.assert_allclose(X[:, 2], fb / d_used, rtol=1e-12)
    np.testing.assert_allclose(X[:, 0], (u_l - CAM.cx_px) * CAM.baseline_m / d_used, rtol=1e-12)
    np.testing.assert_allclose(X[:, 1], (v - CAM.cy_px) * CAM.baseline_m / d_used, rtol=1e-12)
    assert keep.all()
    if floor == 1.0:  # the original libviso2 plane: f b / 1 px, here ~380 m for KITTI
        assert X[0, 2] == pytest.approx(707.0912 * 0.5372)
    X, keep = triangulate(u_l, v, u_r, CAM, floor, "drop")
    np.testing.assert_array_equal(keep, [False, False, True, False])
    assert X[2, 2] == pytest.approx(fb / 10.0)


def test_drop_policy_removes_low_disparity_matches_from_estimate():
    T = _T([0.0, 0.01, 0.0], [0.0, 0.0, 1.0])
    m, _ = _matches(T, far=0.3, outliers=0.0)
    est = make_estimator(EstimatorConfig(floor_policy="drop", disparity_floor_px=1.0))
    r = est.estimate(m, CAM, np.random.default_rng(0))
    d = m[:, 0] - m[:, 2]
    assert r.success
    assert not r.inliers[d < 1.0].any()  # dropped points are never inliers
    assert _errors(r.T_prev_cur, T)[1] < 0.01


@pytest.mark.parametrize("kind", ["gn", "pnp"])
def test_too_few_matches_is_a_reported_failure(kind):
    T = _T([0, 0, 0], [0, 0, 1.0])
    m, _ = _matches(T, n=5, outliers=0.0)
    r = make_estimator(EstimatorConfig(kind=kind)).estimate(m, CAM, np.random.default_rng(0))
    assert not r.success
    assert "too few matches" in r.reason
    assert r.n_matches == 5 and r.n_inliers == 0 and r.inliers.shape == (5,)
    np.testing.assert_array_equal(r.T_prev_cur, np.eye(4))
    empty = make_estimator(EstimatorConfig(kind=kind)).estimate(np.zeros((0, 8)), CAM)
    assert not empty.success


def test_random_matches_have_no_consensus():
    rng = np.random.default_rng(3)
    m = np.column_stack([rng.uniform(0, 1226, (200, 1)), rng.uniform(0, 370, (200, 1))] * 4)
    m[:, 2] -= rng.uniform(1, 50, 200)
    m[:, 4:] = rng.uniform(0, 370, (200, 4))
    r = make_estimator(EstimatorConfig()).estimate(m, CAM, np.random.default_rng(0))
    # unrelated positions: any 3-point solution explains only a handful of others
    assert r.n_inliers < 0.2 * len(m)


def test_bad_matches_shape_is_a_data_error():
    with pytest.raises(DataError, match=r"\(N, 8\)"):
        make_estimator(EstimatorConfig()).estimate(np.zeros((10, 6)), CAM)


def _far_sky_matches(seed: int, n: int = 400, far: float = 0.4):
    """Forward motion 1 m; 40 % of the points at infinity above the horizon (a skyline)
    whose previous-frame disparity carries 0.25 px of matching noise, the rest 5-40 m away;
    0.1 px on every position."""
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-15, 15, n), rng.uniform(-3, 1.5, n), rng.uniform(5, 40, n)])
    nf = int(far * n)
    X[:nf] = np.column_stack([rng.uniform(-0.8, 0.8, nf), rng.uniform(-0.45, -0.05, nf),
                              np.ones(nf)]) * 1e7
    T = _T([0, 0, 0], [0, 0, 1.0])
    X_prev = X @ T[:3, :3].T + T[:3, 3]
    m = np.column_stack([_project(X_prev, CAM), _project(X, CAM)])
    m += rng.normal(0, 0.1, m.shape)
    m[:nf, 2] += rng.normal(0, 0.25, nf)
    return m, T


def test_signed_floor_policy_removes_the_pitch_bias_of_clamped_far_points():
    """Clamping a far point's noisy disparity to the floor keeps the positive half of the
    noise and sends the negative half to infinity: on average the point sits at a finite
    depth and should stream outwards under forward motion. It does not, and the estimate
    answers with a pitch (on a rendered 700 m drive, +0.007 deg per metre). "signed" keeps
    the sign of d (inverse depth), so the noise averages out.

    Over 60 seeds the mean pitch error of an unbiased estimator is within 4 standard errors
    of zero (the seeds are independent); clamp's bias is well outside that (~10 SE), which
    shows the scene provokes the effect.
    """
    pitch = {}
    for policy in ("clamp", "signed"):
        est = make_estimator(EstimatorConfig(floor_policy=policy))
        p = []
        for seed in range(60):
            m, T = _far_sky_matches(seed)
            r = est.estimate(m, CAM, np.random.default_rng(0))
            assert r.success
            E = np.linalg.inv(T) @ r.T_prev_cur
            p.append(Rotation.from_matrix(E[:3, :3]).as_rotvec()[0])
        p = np.asarray(p)
        pitch[policy] = p.mean() / (p.std(ddof=1) / np.sqrt(p.size))
    assert abs(pitch["signed"]) < 4.0
    assert pitch["clamp"] > 6.0


def test_signed_policy_equals_clamp_above_the_floor():
    """Points with d >= floor are the same Cartesian points (w = 1) under both policies.

    Both policies are named: the default is signed now, so comparing the default with
    signed would compare signed with signed and could not fail (issue 20).
    """
    T = _T([0.01, 0.03, -0.005], [0.1, -0.02, 1.0])
    m, _ = _matches(T, outliers=0.0)
    assert np.all(m[:, 0] - m[:, 2] > 0.01)

    def estimate(policy, matches):
        # refine_disparity off: signed's two-frame BA refinement is another solve (its
        # own test below); the triangulated points are what this test compares
        cfg = EstimatorConfig(floor_policy=policy, refine_disparity=False)
        return make_estimator(cfg).estimate(matches, CAM, np.random.default_rng(0)).T_prev_cur

    np.testing.assert_array_equal(estimate("clamp", m), estimate("signed", m))
    # the comparison can fail: with far points below the floor (d ~ 0 +- noise) the two
    # policies see different points and give different motions
    m_far, _ = _matches(T, outliers=0.0, far=0.3)
    assert np.any(m_far[:, 0] - m_far[:, 2] < 0.01)
    assert not np.array_equal(estimate("clamp", m_far), estimate("signed", m_far))


def test_signed_triangulation_is_the_inverse_depth_with_its_sign():
    """triangulate_h: X / w is the point for w != 0, and w = d / max(|d|, floor)."""
    from geovo.vo.estimate import triangulate_h

    u_l = np.array([700.0, 650.0, 500.0, 610.0, 300.0])
    u_r = np.array([700.0, 650.004, 490.0, 611.0, 299.996])  # d = 0, -0.004, 10, -1, 0.004
    v = np.array([100.0, 200.0, 150.0, 183.1104, 50.0])
    X, w, keep = triangulate_h(u_l, v, u_r, CAM, 0.01, "signed")
    d = u_l - u_r
    np.testing.assert_allclose(w, d / np.maximum(np.abs(d), 0.01), atol=1e-9)
    fb = CAM.f_px * CAM.baseline_m
    np.testing.assert_allclose(X[:, 2], fb / np.maximum(np.abs(d), 0.01), rtol=1e-9)
    # projecting (X, w) after a sideways shift t: u = f (X + w t) / Z: a negative d moves
    # the point the other way, as a point "beyond infinity" should
    t = 0.5
    u_new = CAM.f_px * (X[:, 0] + w * t) / X[:, 2] + CAM.cx_px
    np.testing.assert_allclose(u_new - u_l, d * t / CAM.baseline_m, atol=1e-6)
    assert keep.all()
    X2, w2, _ = triangulate_h(u_l, v, u_r, CAM, 0.01, "clamp")
    np.testing.assert_array_equal(w2, 1.0)


def _sideways_pairs(noise_px: float, seed: int = 3, n: int = 150):
    """A 0.3 m sideways step seen by n points at disparities 1-6 px; every point twice,
    with noise +e and -e on its six independent positions (v_r = v_l), so over a pair the
    disparity noise is uncorrelated with the disparity exactly."""
    rng = np.random.default_rng(seed)
    fb = CAM.f_px * CAM.baseline_m
    d = rng.uniform(1, 6, n)
    Z = fb / d
    u, v = rng.uniform(100, 1100, n), rng.uniform(20, 350, n)
    X_prev = np.column_stack([(u - CAM.cx_px) * Z / CAM.f_px, (v - CAM.cy_px) * Z / CAM.f_px, Z])
    t = np.array([0.3, 0.0, 0.0])
    m = np.column_stack([_project(X_prev, CAM), _project(X_prev - t, CAM)])
    e = rng.normal(0, noise_px, (n, 6))
    M = np.vstack([m, m])
    M[:, [0, 1, 2, 4, 5, 6]] += np.vstack([e, -e])
    M[:, 3], M[:, 7] = M[:, 1], M[:, 5]
    e_d = np.concatenate([e[:, 0] - e[:, 2], e[:, 2] - e[:, 0]])
    return M, np.concatenate([d, d]), e_d, t


def test_two_frame_refinement_removes_the_attenuation_of_noisy_disparities():
    """Regression dilution (issue 23): a sideways step t moves a point's image by
    f t / Z = t d / b, so the fit of t on the triangulated disparities d_hat = d + e_d is a
    regression on a noisy regressor, with the yaw as its intercept (yaw moves every point
    alike). Its slope is attenuated to Var(d) / (Var(d) + mean(e_d^2)) (e_d uncorrelated
    with d by construction): 0.91 here, the translation 9 % short. The tolerance 0.015
    covers the linearisation (a 0.3 m step at depths of 60-380 m). The two-frame bundle
    adjustment (floor_policy signed, refine_disparity) estimates each d with the motion
    from all eight positions with the same noise, the errors-in-variables maximum
    likelihood, which has no such attenuation: within 2 % of the truth, a quarter of the
    bias it removes (its second-order terms are ~0.1 %).
    """
    M, d, e_d, t = _sideways_pairs(0.3)
    attenuation = d.var() / (d.var() + np.mean(e_d**2))
    assert attenuation < 0.93  # the scene provokes the effect
    ratio = {}
    for refine in (False, True):
        # no centre weights (the formula is the unweighted fit); a wide inlier gate: the
        # 0.3 px noise is the measurement, no outliers
        cfg = EstimatorConfig(refine_disparity=refine, center_weighting=False,
                              inlier_threshold_px=50.0)
        r = make_estimator(cfg).estimate(M, CAM, np.random.default_rng(0))
        assert r.success and r.n_inliers == M.shape[0]
        # T_prev_cur's translation is the camera's step in previous-camera coordinates
        ratio[refine] = r.T_prev_cur[0, 3] / t[0]
    assert abs(ratio[False] - attenuation) < 0.015
    assert abs(ratio[True] - 1.0) < 0.02


def _two_motion_points(n_a=60, n_b=40, seed=3):
    """Points in the previous camera and their current stereo observations: the first n_a
    moved by motion A, the other n_b by motion B (a second rigid motion, 1.5 m apart)."""
    rng = np.random.default_rng(seed)
    n = n_a + n_b
    X = np.column_stack([rng.uniform(-10, 10, n), rng.uniform(-2, 2, n), rng.uniform(8, 40, n)])
    ta, tb = np.array([0.0, 0.0, -1.0]), np.array([1.5, 0.0, -1.0])
    Xc = X.copy()
    Xc[:n_a] += ta
    Xc[n_a:] += tb
    return X, _project(Xc, CAM), n_a, n_b


def test_ransac_adaptive_stop_follows_the_sample_count_formula():
    """With confidence p the loop stops after k = log(1 - p) / log(1 - w^3) samples once the
    best hypothesis holds a fraction w of the points (Hartley & Zisserman 4.7.1). Samples
    from the minority motion B (w = 0.4: k = 104.5 at p = 0.999) come first, one sample of
    the majority motion A sits at row `at`: found when `at` < k, never looked at when
    after; the fixed count (confidence 0) always finds it."""
    from geovo.vo import gn_kernels

    X, obs, n_a, n_b = _two_motion_points()
    hw = np.ones(len(X))
    k = np.log(1 - 0.999) / np.log(1 - (n_b / (n_a + n_b)) ** 3)
    assert 104 < k < 105  # the boundary the rows below straddle
    rng = np.random.default_rng(0)
    args = (CAM.f_px, CAM.cx_px, CAM.cy_px, CAM.baseline_m, 4.0, 20, 1e-10)
    for at, want in ((100, n_a), (110, n_b)):
        samples = n_a + np.stack([rng.choice(n_b, 3, replace=False) for _ in range(200)])
        samples[at] = rng.choice(n_a, 3, replace=False)
        _, _, n_fixed = gn_kernels.ransac(X, hw, obs, samples, *args, 0.0, 1)
        _, _, n_adapt = gn_kernels.ransac(X, hw, obs, samples, *args, 0.999, 1)
        assert n_fixed == n_a
        assert n_adapt == want, (at, n_adapt)
    # min_samples holds the loop open: the same late A sample is reached with 120
    _, _, n_min = gn_kernels.ransac(X, hw, obs, samples, *args, 0.999, 120)
    assert n_min == n_a


def test_adaptive_ransac_matches_the_fixed_count_on_a_clean_pair():
    """The default (confidence 0.999) and the paper's fixed 200 samples agree on a pair
    with 10 % outliers to well inside the noise (0.3 px on 300 points: ~1 mm, ~0.001 deg)."""
    T = _T([0.0, 0.02, 0.0], [0.05, -0.01, 1.2])
    m, _ = _matches(T)
    a = make_estimator(EstimatorConfig()).estimate(m, CAM, np.random.default_rng(5))
    b = make_estimator(EstimatorConfig(ransac_confidence=None)).estimate(
        m, CAM, np.random.default_rng(5))
    assert a.success and b.success
    np.testing.assert_allclose(a.T_prev_cur[:3, 3], b.T_prev_cur[:3, 3], atol=1e-3)
    assert EstimatorConfig().ransac_confidence == 0.999
