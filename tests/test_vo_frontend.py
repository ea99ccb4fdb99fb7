"""The libviso2-style front end on a real KITTI image and on exact synthetic warps of it.

Synthetic scenes: the real left image is a texture painted on a fronto-parallel
plane at depth Z0 in front of the previous left camera. Every other view (right
at t-1, left and right at t after a known motion) is then an exact plane-induced
homography of that texture, H = K (R + (t - c) n^T / Z0) K^-1, with c the view's
offset from the left camera (0 or the baseline along x) and n = (0, 0, 1).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.types import StereoCamera
from geovo.vo import EstimatorConfig, VOConfig, make_estimator
from geovo.vo.features import detect
from geovo.vo.frontend import make_frontend

CAM = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)
K = np.array([[CAM.f_px, 0, CAM.cx_px], [0, CAM.f_px, CAM.cy_px], [0, 0, 1.0]])


@pytest.fixture
def kitti_left(kitti06) -> np.ndarray:
    return open_sequence(kitti06).load_pair(0)[0]


def _view(texture, R, t, baseline_m, z0_m):
    """Image of the textured plane Z = z0 (prev-left coords) seen from X_cam = R X + t - c."""
    n = np.array([[0.0, 0.0, 1.0]])
    c = np.array([[baseline_m], [0.0], [0.0]])
    H = K @ (R + (t.reshape(3, 1) - c) @ n / z0_m) @ np.linalg.inv(K)
    return cv2.warpPerspective(texture, H, (CAM.width_px, CAM.height_px), flags=cv2.INTER_CUBIC)


def _synthetic_pairs(texture, T_cur_prev, z0_m):
    R, t = T_cur_prev[:3, :3], T_cur_prev[:3, 3]
    prev = (texture, _view(texture, np.eye(3), np.zeros(3), CAM.baseline_m, z0_m))
    cur = (_view(texture, R, t, 0.0, z0_m), _view(texture, R, t, CAM.baseline_m, z0_m))
    return prev, cur


def _T(rotvec, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _match(prev, cur, cfg=None):
    fe = make_frontend(CAM, cfg or VOConfig())
    fe.process(*prev)
    return fe.process(*cur).matches


def test_detector_repeats_under_even_shift(kitti_left):
    # An even integer shift keeps the 2x2 half-resolution grid aligned, so the filter
    # responses move exactly with the image: every feature away from the border and
    # from the blank band must reappear at the shifted position with the same class.
    cfg = VOConfig().detector
    dx, dy = 8, 4
    shifted = np.zeros_like(kitti_left)
    shifted[dy:, dx:] = kitti_left[:-dy, :-dx]
    a, b = detect(kitti_left, cfg), detect(shifted, cfg)
    inner = (a.u_px > 30) & (a.u_px < CAM.width_px - 30 - dx)
    inner &= (a.v_px > 30) & (a.v_px < CAM.height_px - 30 - dy)
    key_b = set(zip(b.u_px.tolist(), b.v_px.tolist(), b.cls.tolist(), strict=True))
    hits = [(u + dx, v + dy, c) in key_b for u, v, c in
            zip(a.u_px[inner].tolist(), a.v_px[inner].tolist(), a.cls[inner].tolist(),
                strict=True)]
    assert len(hits) > 500
    assert np.mean(hits) > 0.99


def test_detector_repeatability_under_small_rotation(kitti_left):
    # A 1 degree in-plane rotation about the centre resamples the image; blob/corner
    # extrema should mostly survive within 2 px (half a half-resolution pixel plus
    # interpolation). 50 % is a conservative bound for 5x5 filters + NMS n = 3.
    cfg = VOConfig().detector
    M = cv2.getRotationMatrix2D((CAM.cx_px, CAM.cy_px), 1.0, 1.0)
    rot = cv2.warpAffine(kitti_left, M, (CAM.width_px, CAM.height_px), flags=cv2.INTER_CUBIC)
    a, b = detect(kitti_left, cfg), detect(rot, cfg)
    pa = np.column_stack([a.u_px, a.v_px, np.ones(len(a))]) @ M.T
    inner = (pa[:, 0] > 40) & (pa[:, 0] < CAM.width_px - 40)
    inner &= (pa[:, 1] > 40) & (pa[:, 1] < CAM.height_px - 40)
    pb = np.column_stack([b.u_px, b.v_px]).astype(float)
    found = 0
    for p, c in zip(pa[inner], a.cls[inner], strict=True):
        d = np.abs(pb - p).max(axis=1)
        found += bool(np.any((d <= 2.0) & (b.cls == c)))
    assert found / inner.sum() > 0.5


def test_stereo_matches_lie_on_the_same_row_with_the_true_disparity(kitti_left):
    # Plane at Z0 = f b / 24 px: every true stereo match has disparity exactly 24 px.
    z0 = CAM.f_px * CAM.baseline_m / 24.0
    prev, cur = _synthetic_pairs(kitti_left, _T([0, 0, 0], [0, 0, 0]), z0)
    m = _match(prev, cur)
    assert len(m) > 100
    assert np.all(np.abs(m[:, 1] - m[:, 3]) <= 2) and np.all(np.abs(m[:, 5] - m[:, 7]) <= 2)
    # sub-pixel refinement: disparities within 0.25 px (a quarter of the integer grid)
    np.testing.assert_allclose(np.median(m[:, 0] - m[:, 2]), 24.0, atol=0.1)
    assert np.mean(np.abs(m[:, 0] - m[:, 2] - 24.0) < 0.25) > 0.9


@pytest.mark.parametrize(
    "rotvec, t_m",
    # T_cur_prev: X_cur = R X_prev + t, so t_z < 0 is the camera driving forward
    [([0.0, 0.0, 0.0], [0.0, 0.0, -0.8]),  # forward drive
     ([0.0, np.radians(1.5), 0.0], [0.1, 0.0, -0.5])],  # turning
)
def test_known_motion_recovered_from_synthetic_warps(kitti_left, rotvec, t_m):
    z0 = CAM.f_px * CAM.baseline_m / 32.0  # ~11.9 m
    T_cur_prev = _T(rotvec, t_m)
    prev, cur = _synthetic_pairs(kitti_left, T_cur_prev, z0)
    m = _match(prev, cur)
    est = make_estimator(EstimatorConfig()).estimate(m, CAM, np.random.default_rng(0))
    assert est.success
    E = np.linalg.inv(np.linalg.inv(T_cur_prev)) @ est.T_prev_cur
    # Disparity 32 px known to ~0.1 px gives depth/scale to ~0.3 %; with one plane the
    # x-translation / y-rotation coupling adds a little: 3 cm and 0.1 deg are ~5x that.
    assert np.linalg.norm(E[:3, 3]) < 0.03
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec())) < 0.1


def test_pure_rotation_from_synthetic_warps_gives_zero_translation(kitti_left):
    z0 = CAM.f_px * CAM.baseline_m / 32.0
    T_cur_prev = _T([0.0, np.radians(2.0), 0.0], [0.0, 0.0, 0.0])
    prev, cur = _synthetic_pairs(kitti_left, T_cur_prev, z0)
    est = make_estimator(EstimatorConfig()).estimate(_match(prev, cur), CAM,
                                                     np.random.default_rng(0))
    assert est.success
    assert np.linalg.norm(est.T_prev_cur[:3, 3]) < 0.03  # same bound as the test above
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(est.T_prev_cur[:3, :3]).as_rotvec()))
    assert angle == pytest.approx(2.0, abs=0.1)


def test_klt_frontend_recovers_forward_motion(kitti_left):
    z0 = CAM.f_px * CAM.baseline_m / 32.0
    T_cur_prev = _T([0, 0, 0], [0, 0, -0.8])  # camera drives 0.8 m forward
    prev, cur = _synthetic_pairs(kitti_left, T_cur_prev, z0)
    m = _match(prev, cur, VOConfig(frontend="klt"))
    est = make_estimator(EstimatorConfig()).estimate(m, CAM, np.random.default_rng(0))
    assert est.success
    assert np.abs(est.T_prev_cur[:3, 3] - [0, 0, 0.8]).max() < 0.03  # bound as above


@pytest.mark.parametrize("frontend", ["viso", "klt"])
def test_mismatched_left_right_sizes_are_a_data_error(frontend):
    fe = make_frontend(CAM, VOConfig(frontend=frontend))
    left = np.zeros((CAM.height_px, CAM.width_px), np.uint8)
    with pytest.raises(DataError, match="same size"):
        fe.process(left, left[:, :-10])
    with pytest.raises(DataError, match="camera expects"):
        fe.process(left[:-2], left[:-2])


def test_black_frame_gives_no_matches():
    fe = make_frontend(CAM, VOConfig())
    black = np.zeros((CAM.height_px, CAM.width_px), np.uint8)
    fe.process(black, black)
    assert fe.process(black, black).matches.shape == (0, 8)
