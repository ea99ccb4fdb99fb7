"""Rotation-first prediction (geovo.vo.rotation_first): rotation from left images alone."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from geovo.types import StereoCamera
from geovo.vo import rotation_first

CAM = StereoCamera(700.0, 320.0, 240.0, 0.12, 640, 480)


def _project(X: np.ndarray) -> np.ndarray:
    return np.column_stack([CAM.f_px * X[:, 0] / X[:, 2] + CAM.cx_px,
                            CAM.f_px * X[:, 1] / X[:, 2] + CAM.cy_px])


def _scene(rng, n, z_lo, z_hi):
    uv = rng.uniform([20, 20], [620, 460], (n, 2))
    z = rng.uniform(z_lo, z_hi, n)
    return np.column_stack([(uv[:, 0] - CAM.cx_px) / CAM.f_px * z,
                            (uv[:, 1] - CAM.cy_px) / CAM.f_px * z, z])


def _motion(yaw_deg, t):
    R = Rotation.from_euler("yxz", [yaw_deg, 0.4, -0.3], degrees=True).as_matrix()
    return R, np.asarray(t, float)


def _angle_deg(A, B) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def test_homography_at_infinity_recovers_the_rotation_of_far_points():
    """Far points (200-1000 m) with 1 m of forward motion and 0.3 px of pixel noise.

    The prediction only has to land within the 10 px search window (0.8 deg at f = 700 px);
    bound 0.02 deg: 300 bearings with 0.3 px noise fix a rotation to ~0.3 / 700 / sqrt(300)
    rad (0.001 deg) and 1 m of motion leaves <= 0.5 % radial parallax (<= 2 px), inside the
    3 px inlier angle. A transposed or mis-signed rotation would be off by 2 x 6 deg.
    """
    rng = np.random.default_rng(1)
    X = _scene(rng, 300, 200.0, 1000.0)
    R, t = _motion(6.0, [0.0, 0.0, -1.0])
    uv0 = _project(X) + rng.normal(0, 0.3, (300, 2))
    uv1 = _project(X @ R.T + t) + rng.normal(0, 0.3, (300, 2))
    est = rotation_first.rotation_cur_prev(uv0, uv1, CAM, rng)
    assert est is not None and _angle_deg(est, R) < 0.02


def test_five_point_recovers_rotation_and_direction_with_near_points():
    """Points 4-15 m away, 1.2 m forward + 0.2 m sideways: parallax a homography cannot take.

    Bounds 0.3 deg / 3 deg: well inside the 0.8 deg a prediction may be off and still land
    in the 10 px window (forward motion makes yaw and sideways translation hard to tell
    apart, ~0.1 deg here); the homography-at-infinity fit is worse on the same data (what
    5-point is for).
    """
    rng = np.random.default_rng(2)
    X = _scene(rng, 300, 4.0, 15.0)
    R, t = _motion(5.0, [0.2, 0.0, -1.2])
    uv0 = _project(X) + rng.normal(0, 0.3, (300, 2))
    X1 = X @ R.T + t
    keep = X1[:, 2] > 1.0
    uv1 = _project(X1) + rng.normal(0, 0.3, (300, 2))
    got = rotation_first.essential_motion(uv0[keep], uv1[keep], CAM)
    assert got is not None
    R5, t5 = got
    assert _angle_deg(R5, R) < 0.3
    assert np.degrees(np.arccos(t5 @ t / np.linalg.norm(t))) < 3.0
    Rh = rotation_first.rotation_cur_prev(uv0[keep], uv1[keep], CAM, rng)
    assert Rh is None or _angle_deg(Rh, R) > _angle_deg(R5, R)


def test_prediction_carries_the_constant_velocity_length_and_refuses_blank_images():
    blank = np.full((480, 640), 90, np.uint8)
    assert rotation_first.predict(blank, blank, CAM, np.eye(4), np.random.default_rng(0)) is None
    rng = np.random.default_rng(3)
    import cv2

    tex = cv2.GaussianBlur(rng.normal(128, 50, (480, 640)), (0, 0), 1.2)
    tex = np.clip(tex, 0, 255).astype(np.uint8)
    K = np.array([[CAM.f_px, 0, CAM.cx_px], [0, CAM.f_px, CAM.cy_px], [0, 0, 1.0]])
    R = Rotation.from_rotvec([0.0, np.radians(1.5), 0.0]).as_matrix()  # X_cur = R X_prev
    moved = cv2.warpPerspective(tex, K @ R @ np.linalg.inv(K), (640, 480),
                                flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    T_cv = np.eye(4)
    T_cv[:3, 3] = [0.0, 0.0, 0.5]
    T = rotation_first.predict(tex, moved, CAM, T_cv, rng, "rotation")
    assert T is not None
    # T is T_prev_cur: its rotation is R^T. Bound 0.05 deg: LK tracks of a cubic-warped
    # texture are good to ~0.05 px (0.004 deg); the reflected border adds a few outliers.
    assert _angle_deg(T[:3, :3], R.T) < 0.05
    assert abs(np.linalg.norm(T[:3, 3]) - 0.5) < 1e-9
