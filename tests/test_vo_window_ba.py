"""Windowed bundle adjustment on synthetic windows with a known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.types import StereoCamera
from geovo.vo.config import BAConfig, EstimatorConfig
from geovo.vo.window_ba import WindowBA, robust_cost, schur_lm, scipy_lm

CAM = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)


def _project(T_cw, X):
    Xc = X @ T_cw[:3, :3].T + T_cw[:3, 3]
    z = Xc[:, 2]
    f, cu, cv, b = CAM.f_px, CAM.cx_px, CAM.cy_px, CAM.baseline_m
    return np.column_stack([f * Xc[:, 0] / z + cu, f * Xc[:, 1] / z + cv,
                            f * (Xc[:, 0] - b) / z + cu, f * Xc[:, 1] / z + cv]), z


def _window(rng, n_frames=5, n_points=300, noise_px=0.3):
    """Camera-to-world poses of a forward drive with a slight turn, points, observations."""
    poses = []
    for j in range(n_frames):
        P = np.eye(4)
        P[:3, :3] = Rotation.from_rotvec([0.0, 0.02 * j, 0.0]).as_matrix()
        P[:3, 3] = [0.05 * j, 0.0, 1.0 * j]
        poses.append(P)
    X = np.column_stack([rng.uniform(-15, 15, n_points), rng.uniform(-3, 2, n_points),
                         rng.uniform(6, 40, n_points)])
    obs = []
    for P in poses:
        o, z = _project(np.linalg.inv(P), X)
        o = o + rng.normal(0, noise_px, o.shape)
        o[:, 3] = o[:, 1] + rng.normal(0, noise_px, n_points)  # rectified: same row +- noise
        inside = (z > 0) & (o[:, 0] > 0) & (o[:, 0] < CAM.width_px) & (o[:, 1] > 0) & (
            o[:, 1] < CAM.height_px) & (o[:, 2] > 0)
        obs.append((np.flatnonzero(inside), o[inside]))
    return poses, X, obs


def _pose_err(A, B):
    E = np.linalg.inv(A) @ B
    return np.linalg.norm(E[:3, 3]), np.degrees(
        np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))


def _noisy_chain(rng, poses, sigma_t_m=0.02, sigma_r_rad=0.002):
    """The truth perturbed like a frame-to-frame chain: errors accumulate from frame 0."""
    out = [poses[0].copy()]
    for j in range(1, len(poses)):
        rel = np.linalg.inv(poses[j - 1]) @ poses[j]
        D = np.eye(4)
        D[:3, :3] = Rotation.from_rotvec(rng.normal(0, sigma_r_rad, 3)).as_matrix()
        D[:3, 3] = rng.normal(0, sigma_t_m, 3)
        out.append(out[-1] @ rel @ D)
    return out


def _filled(rng, noise_px=0.3):
    poses, X, obs = _window(rng, noise_px=noise_px)
    init = _noisy_chain(rng, poses)
    ba = WindowBA(BAConfig(enabled=True, window=5, max_iterations=10), CAM, EstimatorConfig())
    for j, (ids, o) in enumerate(obs):
        ba.frames.append(_Frame(j, init[j], ids.astype(np.int64), o))
    return poses, init, ba


from geovo.vo.window_ba import _Frame  # noqa: E402


def test_ba_reduces_pose_and_reprojection_error():
    rng = np.random.default_rng(1)
    poses, init, ba = _filled(rng)
    R, t, X, pt_start, obs_f, obs, wt = ba.problem()
    obs_p = np.repeat(np.arange(X.shape[0]), np.diff(pt_start))
    c = CAM
    before = robust_cost(
        R, t, X, obs_p, obs_f, obs, wt, c.f_px, c.cx_px, c.cy_px, c.baseline_m,
        1.0)
    ba._solve()
    c0, c1 = ba.last_cost
    assert c0 == pytest.approx(before)
    # 0.3 px noise on ~4 x 1500 residuals: the minimum is ~ 0.5 * 0.09 * (4 M - 3 P - 24)
    assert c1 < 0.25 * c0
    err_init = [_pose_err(P, Q)[0] for P, Q in zip(poses[1:], init[1:], strict=True)]
    err_ba = [_pose_err(P, fr.pose)[0] for P, fr in zip(poses[1:], list(ba.frames)[1:],
                                                        strict=True)]
    # the chain is off by 2-8 cm; 1500 stereo observations of points 6-40 m away pin each
    # pose to a few mm (0.3 px at 700 px focal length)
    assert max(err_ba) < 0.01 < max(err_init)
    np.testing.assert_allclose(ba.frames[0].pose, init[0])  # the gauge stays fixed


def test_numba_and_scipy_solvers_agree():
    rng = np.random.default_rng(2)
    poses, init, ba = _filled(rng)
    R, t, X, pt_start, obs_f, obs, wt = ba.problem()
    c = CAM
    Rn, tn, _, _, _ = schur_lm(R, t, X, pt_start, obs_f, obs, wt, c.f_px, c.cx_px, c.cy_px,
                               c.baseline_m, 100.0, 20)  # huge Huber: plain least squares
    Rs, ts, _ = scipy_lm(R, t, X, pt_start, obs_f, obs, wt, c, 100.0, 20)
    # same minimum of the same cost: the solvers agree to well below the pose accuracy
    np.testing.assert_allclose(tn, ts, atol=2e-4)
    np.testing.assert_allclose(Rn, Rs, atol=2e-5)


def test_ba_is_robust_to_outlier_observations():
    rng = np.random.default_rng(3)
    poses, init, ba = _filled(rng)
    last = ba.frames[-1]
    bad = rng.choice(last.obs.shape[0], size=last.obs.shape[0] // 10, replace=False)
    last.obs[bad, 0] += 25.0  # 10 % gross errors in the newest frame
    last.obs[bad, 2] += 25.0
    ba._solve()
    t_err, r_err = _pose_err(poses[-1], ba.frames[-1].pose)
    assert t_err < 0.02 and r_err < 0.05


def test_window_stays_bounded_and_returns_leaving_frames():
    ba = WindowBA(BAConfig(enabled=True, window=4), CAM, EstimatorConfig())
    gone_all = []
    empty = (np.zeros(0, np.int64), np.zeros((0, 4)), np.zeros((0, 4)))
    for k in range(10):
        P = np.eye(4)
        P[2, 3] = k
        _, gone = ba.add(k, P, *empty)
        gone_all += [g[0] for g in gone]
        assert len(ba.frames) <= 4
    assert gone_all == list(range(6))
    assert [g[0] for g in ba.flush()] == [6, 7, 8, 9]


def test_point_cap_keeps_tracks_linking_the_fixed_frame():
    # 100 short tracks seen in frames 0-1 and 100 long ones in frames 1-4: capping at 40
    # by length alone would keep only the long ones, leaving frame 0 (the gauge)
    # unconnected and the window free to slide
    rng = np.random.default_rng(4)
    poses, X, _ = _window(rng, n_points=200)
    ba = WindowBA(BAConfig(enabled=True, window=5, max_points=40), CAM, EstimatorConfig())
    for j, P in enumerate(poses):
        o, _ = _project(np.linalg.inv(P), X)
        ids = np.arange(200)
        sel = ids < 100 if j == 0 else (ids < 100) | (j >= 1) if j == 1 else ids >= 100
        ba.frames.append(_Frame(j, P, ids[sel].astype(np.int64), o[sel]))
    R, t, Xw, pt_start, obs_f, obs, wt = ba.problem()
    assert Xw.shape[0] == 40
    first = obs_f[pt_start[:-1]]
    assert np.sum(first == 0) >= 15 and np.sum(first == 1) >= 15


def test_chained_output_is_the_previous_output_times_the_refined_motion(kitti06, monkeypatch):
    """ba.output = "chained": pose_k = pose_(k-1) inv(P'_(k-1)) P'_k with P' the window's
    refined poses right after the solve at key-frame k (checked against a recorder of every
    solve); "latest" writes P'_k itself. Both are causal, and differ once the window solves."""
    from geovo.io.datasets import open_sequence
    from geovo.vo import window_ba
    from geovo.vo.config import VOConfig
    from geovo.vo.pipeline import run_vo

    seq = open_sequence(kitti06)
    seen: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    add = window_ba.WindowBA.add

    def recording_add(self, key, pose, ids, obs_prev, obs_cur):
        out = add(self, key, pose, ids, obs_prev, obs_cur)
        if len(self.frames) >= 2:
            seen[key] = (self.frames[-2].pose.copy(), self.frames[-1].pose.copy())
        return out

    monkeypatch.setattr(window_ba.WindowBA, "add", recording_add)
    chained = run_vo(seq, VOConfig.model_validate({"max_frames": 8, "ba": {"output": "chained"}}))
    rec = dict(seen)
    seen.clear()
    latest = run_vo(seq, VOConfig.model_validate({"max_frames": 8, "ba": {"output": "latest"}}))
    P = chained.trajectory.poses
    for k in range(1, 8):
        prev_ref, new = rec[k]
        expect = P[k - 1] @ np.linalg.inv(prev_ref) @ new
        np.testing.assert_allclose(P[k], expect, atol=1e-9)
        np.testing.assert_allclose(latest.trajectory.poses[k], seen[k][1], atol=1e-9)
    assert not np.allclose(P[7], latest.trajectory.poses[7], atol=1e-6)


def _far_window(rng, policy, n_near=200, n_far=150):
    """A straight 5-frame window (1 m per frame) with a skyline at infinity whose stereo
    disparity carries 0.25 px of matching noise; the chain starts from the truth."""
    poses = []
    for j in range(5):
        P = np.eye(4)
        P[2, 3] = 1.0 * j
        poses.append(P)
    X = np.column_stack([rng.uniform(-15, 15, n_near), rng.uniform(-3, 1.5, n_near),
                         rng.uniform(6, 40, n_near)])
    far = np.column_stack([rng.uniform(-0.8, 0.8, n_far), rng.uniform(-0.45, -0.05, n_far),
                           np.ones(n_far)]) * 1e7
    X = np.vstack([X, far])
    ba = WindowBA(BAConfig(enabled=True, window=5, max_iterations=10), CAM,
                  EstimatorConfig(floor_policy=policy))
    for j, P in enumerate(poses):
        o, _ = _project(np.linalg.inv(P), X)
        o = o + rng.normal(0, 0.1, o.shape)
        o[n_near:, 2] += rng.normal(0, 0.25, n_far)
        o[:, 3] = o[:, 1]
        ba.frames.append(_Frame(j, P.copy(), np.arange(X.shape[0], dtype=np.int64), o))
    return poses, ba


def test_numba_and_scipy_agree_on_signed_far_points():
    """Homogeneous points with w < 0 (a negative first disparity) in both solvers."""
    poses, ba = _far_window(np.random.default_rng(5), "signed")
    R, t, X, pt_start, obs_f, obs, wt = ba.problem()
    assert np.any(X[:, 3] < 0) and np.any(X[:, 3] == 1.0)
    c = CAM
    Rn, tn, _, _, _ = schur_lm(R, t, X, pt_start, obs_f, obs, wt, c.f_px, c.cx_px, c.cy_px,
                               c.baseline_m, 100.0, 20)
    Rs, ts, _ = scipy_lm(R, t, X, pt_start, obs_f, obs, wt, c, 100.0, 20)
    np.testing.assert_allclose(tn, ts, atol=2e-4)
    np.testing.assert_allclose(Rn, Rs, atol=2e-5)


def test_signed_points_remove_the_pitch_bias_of_clamped_far_points():
    """As in the estimator (tests/test_vo_estimate.py): clamped far points bias the pitch
    of the window's newest pose under forward motion, signed ones do not. Over 30 seeds an
    unbiased solve has a mean within 4 standard errors of zero."""
    z = {}
    for policy in ("clamp", "signed"):
        pitch = []
        for seed in range(30):
            poses, ba = _far_window(np.random.default_rng(100 + seed), policy)
            ba._solve()
            E = np.linalg.inv(poses[-1]) @ ba.frames[-1].pose
            pitch.append(Rotation.from_matrix(E[:3, :3]).as_rotvec()[0])
        pitch = np.asarray(pitch)
        z[policy] = pitch.mean() / (pitch.std(ddof=1) / np.sqrt(pitch.size))
    assert abs(z["signed"]) < 4.0
    assert abs(z["clamp"]) > 6.0


def _numpy_problem(ba):
    """The window's problem as numpy built it before the numba builder (issue 23): the
    independent reference the builder must reproduce bit for bit."""
    from geovo.vo.estimate import triangulate_h

    frames = list(ba.frames)
    ids = np.concatenate([fr.ids for fr in frames])
    obs = np.vstack([fr.obs for fr in frames])
    fidx = np.concatenate([np.full(fr.ids.size, j, np.int64) for j, fr in enumerate(frames)])
    ok = np.all(np.isfinite(obs), axis=1)
    if ba.est.floor_policy == "drop":
        ok &= obs[:, 0] - obs[:, 2] >= ba.est.disparity_floor_px
    ids, obs, fidx = ids[ok], obs[ok], fidx[ok]
    order = np.lexsort((fidx, ids))
    ids, obs, fidx = ids[order], obs[order], fidx[order]
    uniq, start, count = np.unique(ids, return_index=True, return_counts=True)
    multi = count >= 2
    if multi.sum() > ba.cfg.max_points:
        cand = np.flatnonzero(multi)
        first_f = fidx[start[cand]]
        o = np.lexsort((-count[cand], first_f))
        grp = first_f[o]
        grp_start = np.r_[0, np.flatnonzero(grp[1:] != grp[:-1]) + 1]
        within = np.arange(o.size) - np.repeat(grp_start, np.diff(np.r_[grp_start, o.size]))
        pick = o[np.argsort(within, kind="stable")[: ba.cfg.max_points]]
        multi = np.zeros(uniq.size, bool)
        multi[cand[pick]] = True
    start, count = start[multi], count[multi]
    rows = np.concatenate([np.arange(s, s + c) for s, c in zip(start, count, strict=True)])
    obs, fidx = obs[rows], fidx[rows]
    pt_start = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    P0_inv = np.linalg.inv(frames[0].pose)
    T_cw = np.linalg.inv(np.stack([P0_inv @ fr.pose for fr in frames]))
    first = obs[pt_start[:-1]]
    Xc, wc, _ = triangulate_h(first[:, 0], first[:, 1], first[:, 2], ba.camera,
                              ba.est.disparity_floor_px, ba.est.floor_policy)
    T_wc = np.linalg.inv(T_cw)[fidx[pt_start[:-1]]]
    X = np.empty((Xc.shape[0], 4))
    X[:, :3] = np.einsum("pij,pj->pi", T_wc[:, :3, :3], Xc) + wc[:, None] * T_wc[:, :3, 3]
    X[:, 3] = wc
    w = 1.0 / (np.abs(obs[:, 0] - ba.camera.cx_px) / abs(ba.camera.cx_px) + 0.05)
    if not ba.est.center_weighting:
        w = np.ones(obs.shape[0])
    return T_cw[:, :3, :3], T_cw[:, :3, 3], X, pt_start, fidx, obs, w / w.mean()


@pytest.mark.parametrize("policy, max_points, weighting", [
    ("signed", 600, True), ("signed", 70, True), ("clamp", 90, False), ("drop", 600, True)])
def test_problem_builder_matches_the_numpy_construction_bit_for_bit(policy, max_points,
                                                                    weighting):
    # far points (negative disparities under signed, dropped under drop), NaN rows, ids in
    # no particular order and tracks of every length; a cap below the track count takes
    # the round-robin path
    rng = np.random.default_rng(11)
    poses, X, obs = _window(rng, n_points=250)
    for P in poses:  # rotations about all three axes: no exact zeros to hide a sum's order
        P[:3, :3] = P[:3, :3] @ Rotation.from_rotvec(rng.normal(0, 0.01, 3)).as_matrix()
    X[:40, 2] = rng.uniform(500, 5000, 40)
    est = EstimatorConfig(floor_policy=policy, center_weighting=weighting)
    ba = WindowBA(BAConfig(enabled=True, window=5, max_points=max_points), CAM, est)
    perm = rng.permutation(1000)
    for j, P in enumerate(poses):
        o, _ = _project(np.linalg.inv(P), X)
        o[:, 2] += rng.normal(0, 0.3, o.shape[0])
        keep = rng.random(o.shape[0]) < 0.8
        ids = perm[np.flatnonzero(keep)]
        o = o[keep]
        o[rng.random(o.shape[0]) < 0.03, 1] = np.nan
        ba.frames.append(_Frame(j, P, ids.astype(np.int64), o))
    got, want = ba.problem(), _numpy_problem(ba)
    if max_points < 600:  # the cap's round-robin path was taken
        assert got[2].shape[0] == max_points
    for name, g, w in zip("R t X pt_start obs_f obs wt".split(), got, want, strict=True):
        assert g.dtype == w.dtype and np.array_equal(g, w), name
