"""Simulated tracker: projection (against OpenCV), infinity, occlusion, bucketing, matches."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from geovo.errors import DataError
from geovo.sim.camera import intrinsic_matrix, make_camera, rectified_calibration
from geovo.sim.config import MotionConfig, ObservationConfig, RigConfig, StreetConfig
from geovo.sim.motion import make_motion
from geovo.sim.project import bucket, iter_matches, observe, occluded
from geovo.sim.world import DISTANT, Facades, Street, make_street
from geovo.vo.config import EstimatorConfig
from geovo.vo.estimate import make_estimator

CAM = make_camera(RigConfig())


def _pose(yaw_rad: float = 0.3, origin=(2.0, -1.0, 1.5)) -> np.ndarray:
    """Camera looking along heading yaw (math angle) in the ENU world, level."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    p = np.eye(4)
    p[:3, 0] = [s, -c, 0]
    p[:3, 1] = [0, 0, -1]
    p[:3, 2] = [c, s, 0]
    p[:3, 3] = origin
    return p


def _street(points_h: np.ndarray, facades: Facades | None = None) -> Street:
    z3, z1 = np.zeros((0, 3)), np.zeros(0)
    f = facades or Facades(z3, z3, z3, z1, z1, z1, z1)
    kind = np.where(points_h[:, 3] == 0, DISTANT, 0).astype(np.int8)
    return Street(points_h, kind, f, 4.0, np.zeros(3))


def test_projection_matches_opencv_and_disparity_is_fb_over_z():
    rng = np.random.default_rng(1)
    pose = _pose()
    # points 5..60 m ahead, spread across the view
    cam_pts = np.column_stack(
        [rng.uniform(-3, 3, 50), rng.uniform(-2, 1, 50), rng.uniform(5, 60, 50)]
    )
    world = cam_pts @ pose[:3, :3].T + pose[:3, 3]
    ob = observe(_street(np.column_stack([world, np.ones(50)])), pose, CAM, 1.0)
    k = intrinsic_matrix(CAM)
    ref, _ = cv2.projectPoints(cam_pts, np.zeros(3), np.zeros(3), k, np.zeros(5))
    vis = ob.visible
    assert vis.sum() > 30
    np.testing.assert_allclose(ob.uv_left_px[vis], ref[vis, 0, :], atol=1e-9)
    # right camera: OpenCV projection of the points shifted by -b along x (T = [-b, 0, 0])
    ref_r, _ = cv2.projectPoints(cam_pts, np.zeros(3), np.array([-CAM.baseline_m, 0, 0]), k,
                                 np.zeros(5))
    np.testing.assert_allclose(ob.uv_right_px[vis], ref_r[vis, 0, :], atol=1e-9)
    d = ob.uv_left_px[vis, 0] - ob.uv_right_px[vis, 0]
    np.testing.assert_allclose(d, CAM.f_px * CAM.baseline_m / cam_pts[vis, 2], rtol=1e-12)


def test_points_at_infinity_have_zero_disparity_and_ignore_translation():
    pose_a, pose_b = _pose(origin=(0, 0, 1.5)), _pose(origin=(50, 20, 1.5))
    dirs = np.array([[np.cos(0.3), np.sin(0.3), 0.05], [np.cos(0.4), np.sin(0.4), 0.1]])
    st = _street(np.column_stack([dirs, np.zeros(2)]))
    a, b = observe(st, pose_a, CAM, 1.0), observe(st, pose_b, CAM, 1.0)
    assert a.visible.all() and b.visible.all()
    np.testing.assert_allclose(a.uv_left_px, a.uv_right_px, atol=1e-12)
    np.testing.assert_allclose(a.uv_left_px, b.uv_left_px, atol=1e-9)


def test_facade_hides_points_behind_it_only():
    # a wall 10 m ahead (x = 10 plane, facing -x), 20 m wide, 5 m high; camera at origin looks +x
    wall = Facades(
        origin_m=np.array([[10.0, 10.0, 0.0]]), u_axis=np.array([[0.0, -1.0, 0.0]]),
        normal=np.array([[-1.0, 0.0, 0.0]]), length_m=np.array([20.0]),
        height_m=np.array([5.0]), tex_u0_m=np.zeros(1), side=np.ones(1),
    )
    o = np.array([0.0, 0.0, 1.5])
    pts = np.array([
        [20.0, 0.0, 1.5, 1.0],  # behind the wall
        [5.0, 0.0, 1.5, 1.0],  # in front of it
        [10.0, 0.0, 1.5, 1.0],  # on it
        [20.0, 0.0, 30.0, 1.0],  # above it: the ray passes over the top (z = 15.75 m at x = 10)
        [1.0, 0.0, 0.0, 0.0],  # at infinity straight ahead: hidden
    ])
    np.testing.assert_array_equal(occluded(pts, o, wall), [True, False, False, False, True])


def test_bucketing_keeps_at_most_n_per_cell_and_everything_when_sparse():
    rng = np.random.default_rng(2)
    uv = rng.uniform(0, 200, size=(500, 2))
    keep = bucket(uv, 50, 2, rng)
    cells = (uv[keep, 1] // 50) * 10 + uv[keep, 0] // 50
    _, counts = np.unique(cells, return_counts=True)
    assert counts.max() <= 2 and counts.size == 16  # every one of the 4x4 cells is occupied
    sparse = np.array([[10.0, 10.0], [60.0, 10.0], [10.0, 60.0]])
    np.testing.assert_array_equal(bucket(sparse, 50, 2, rng), [0, 1, 2])


def test_noise_free_tracks_give_the_true_motion_through_the_vo_estimator():
    rig = RigConfig()
    motion = make_motion(MotionConfig(kind="turns", length_m=40.0), rig, np.random.default_rng(3),
                         margin_m=100.0)
    street = make_street(StreetConfig(), motion, np.random.default_rng(4))
    poses = motion.poses(np.arange(0, 1.0, 0.12))
    obs = ObservationConfig(noise_px=0.0)
    est = make_estimator(EstimatorConfig(disparity_floor_px=1e-9))
    rng = np.random.default_rng(5)
    for k, m in enumerate(iter_matches(street, poses, CAM, obs, rng, rng)):
        assert m.shape[1] == 8 and m.shape[0] >= 50
        # rows of the left and right image agree (rectified)
        np.testing.assert_allclose(m[:, 1], m[:, 3], atol=1e-9)
        e = est.estimate(m, CAM, rng)
        true = np.linalg.inv(poses[k]) @ poses[k + 1]
        # exact data: the Gauss-Newton solution equals the truth to solver tolerance
        np.testing.assert_allclose(e.T_prev_cur, true, atol=1e-5)


def test_camera_that_sees_no_points_is_a_data_error():
    st = _street(np.array([[0.0, -50.0, 1.5, 1.0]]))  # one point, behind the camera
    with pytest.raises(DataError, match="key-frame 0: the camera sees 0 street points"):
        next(iter_matches(st, np.stack([_pose(np.pi / 2)] * 2), CAM, ObservationConfig(),
                          np.random.default_rng(0), np.random.default_rng(0)))


def test_rectified_calibration_is_what_opencv_stereo_rectify_gives():
    cal = rectified_calibration(CAM)
    k = np.array(cal["K1"])
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        k, np.zeros((1, 5)), k, np.zeros((1, 5)), (CAM.width_px, CAM.height_px), np.eye(3),
        np.array([[-CAM.baseline_m], [0.0], [0.0]]), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0,
    )
    np.testing.assert_allclose(cal["R1"], r1, atol=1e-12)
    np.testing.assert_allclose(cal["R2"], r2, atol=1e-12)
    # identical cameras without rotation: OpenCV keeps f and the principal point up to its
    # alpha=0 crop arithmetic (~2e-8 relative), hence rtol 1e-6
    np.testing.assert_allclose(cal["P1"], p1, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(cal["P2"], p2, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(cal["Q"], q, rtol=1e-6, atol=1e-9)


def _bucket_by_stable_sort(uv, cell_px, per_cell, rng):
    """The construction bucket() replaced: a stable sort by cell of one random permutation,
    the first per_cell of each cell."""
    cell = (uv[:, 1] // cell_px).astype(np.int64) * 100_000 + (uv[:, 0] // cell_px).astype(
        np.int64)
    order = rng.permutation(uv.shape[0])
    cell_o = cell[order]
    srt = np.argsort(cell_o, kind="stable")
    cs = cell_o[srt]
    first = np.concatenate([[True], cs[1:] != cs[:-1]])
    rank = np.arange(cs.size) - np.maximum.accumulate(np.where(first, np.arange(cs.size), 0))
    return np.sort(order[srt[rank < per_cell]])


def test_bucketing_equals_a_stable_sort_by_cell_of_the_same_permutation():
    # the same random stream gives the same rows, also off the image (negative u/v, noise
    # pushes points out) and on a dense clump; simulated drives stay byte for byte the same
    for seed, per_cell, cell in ((0, 2, 50), (1, 1, 16), (2, 5, 7)):
        uv = np.random.default_rng(seed).uniform(-60, 700, (3000, 2))
        uv[:500] = 123.0 + np.random.default_rng(seed + 9).normal(0, 3, (500, 2))
        got = bucket(uv, cell, per_cell, np.random.default_rng(seed + 100))
        want = _bucket_by_stable_sort(uv, cell, per_cell, np.random.default_rng(seed + 100))
        np.testing.assert_array_equal(got, want)
