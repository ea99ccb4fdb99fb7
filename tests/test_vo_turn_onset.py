"""Regression: a turn that starts between two key-frames must not derail the viso front end.

The predicted temporal search is centred on the constant-velocity prediction.
When the yaw rate changes between key-frames (a turn begins or ends) that
prediction is off by f * dyaw (3 deg at f = 707 px: ~37 px, far beyond the
10 px predicted radius); the window then holds only wrong features that still
close ~100 cycles, so neither the "too few matches" fallback nor RANSAC's
6-inlier floor noticed, and the wrong motion became the next prediction.

Scene: the real KITTI 06 left image painted on a fronto-parallel plane (as in
test_vo_frontend.py); each view is the exact plane-induced homography. Three
key-frames: a straight 0.8 m step, then a 0.8 m step with a 3 deg yaw.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.io.datasets import StereoSequence, open_sequence
from geovo.types import StereoCamera
from geovo.vo import VOConfig
from geovo.vo.pipeline import run_vo

CAM = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)
K = np.array([[CAM.f_px, 0, CAM.cx_px], [0, CAM.f_px, CAM.cy_px], [0, 0, 1.0]])
Z0_M = CAM.f_px * CAM.baseline_m / 32.0  # plane at 32 px disparity (~11.9 m)


def _T(yaw_deg: float, t_m) -> np.ndarray:
    """T_cur_prev (X_cur = R X_prev + t) for a yaw about the camera y axis."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, np.radians(yaw_deg), 0.0]).as_matrix()
    T[:3, 3] = t_m
    return T


def _view(texture, T_cam_0, offset_m):
    """Image of the plane Z = Z0 (frame-0 left coords) from a camera offset by offset_m in x."""
    R, t = T_cam_0[:3, :3], T_cam_0[:3, 3]
    c = np.array([[offset_m], [0.0], [0.0]])
    n = np.array([[0.0, 0.0, 1.0]])
    H = K @ (R + (t.reshape(3, 1) - c) @ n / Z0_M) @ np.linalg.inv(K)
    return cv2.warpPerspective(texture, H, (CAM.width_px, CAM.height_px), flags=cv2.INTER_CUBIC)


class _PlaneDrive(StereoSequence):
    """Key-frames of a rig driving towards a textured plane; frame k sees it from T_k0[k]."""

    def __init__(self, texture: np.ndarray, steps: list[np.ndarray]):
        T = [np.eye(4)]
        for s in steps:
            T.append(s @ T[-1])
        self.T_k0 = T
        self.texture = texture
        super().__init__("plane-drive", CAM, np.arange(len(T)) * 0.12)

    def _load_pair(self, i):
        T = self.T_k0[i]
        return _view(self.texture, T, 0.0), _view(self.texture, T, CAM.baseline_m)


@pytest.fixture
def drive(kitti06) -> _PlaneDrive:
    texture = open_sequence(kitti06).load_pair(0)[0]
    # t_z < 0: the camera moves forward; then the same step while turning 3 deg
    return _PlaneDrive(texture, [_T(0.0, [0, 0, -0.8]), _T(3.0, [0, 0, -0.8])])


@pytest.mark.parametrize("rematch", ["wide", "rotation", "5-point"])
@pytest.mark.parametrize("yaw_deg", [3.0, 8.0])
def test_turn_onset_between_key_frames_is_recovered(kitti06, rematch, yaw_deg):
    """Every rematch mode: the wide search, the rotation-first homography at infinity and
    the rotation-first 5-point prediction (a plane 12 m away: no far points; the rotation
    fit may fail and fall back to the wide search, but the result must hold)."""
    texture = open_sequence(kitti06).load_pair(0)[0]
    drive = _PlaneDrive(texture, [_T(0.0, [0, 0, -0.8]), _T(yaw_deg, [0, 0, -0.8])])
    cfg = VOConfig.model_validate({"matcher": {"rematch": rematch}})
    res = run_vo(drive, cfg)
    assert not res.failed.any()
    est = np.linalg.inv(res.trajectory.poses[1]) @ res.trajectory.poses[2]  # T_prev_cur
    true = np.linalg.inv(drive.T_k0[2] @ np.linalg.inv(drive.T_k0[1]))
    E = np.linalg.inv(true) @ est
    # Same bounds as the single-step warp tests in test_vo_frontend.py (3 cm, 0.1 deg,
    # ~5x the depth/scale error of a 32 px disparity known to ~0.1 px); the failure
    # mode this guards against gives a motion off by degrees and decimetres.
    assert np.linalg.norm(E[:3, 3]) < 0.03
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec())) < 0.1
    # most matches of the turning step agree with the motion
    assert res.n_inliers[2] >= 0.5 * res.n_matches[2]


def test_rematch_only_offered_after_a_predicted_search(drive):
    from geovo.vo.frontend import make_frontend

    fe = make_frontend(CAM, VOConfig())
    fe.process(*drive.load_pair(0))
    fe.process(*drive.load_pair(1))  # no prediction: the wide search already ran
    assert fe.rematch() is None
    step1 = np.linalg.inv(drive.T_k0[1])  # T_prev_cur of the straight step
    fe.process(*drive.load_pair(2), step1)  # constant velocity: wrong by the 3 deg yaw
    again = fe.rematch()
    assert again is not None and again.matches.shape[0] > 0
    assert fe.rematch() is None  # once per frame
    klt = make_frontend(CAM, VOConfig(frontend="klt"))
    klt.process(*drive.load_pair(0))
    klt.process(*drive.load_pair(1))
    assert klt.rematch() is None
