"""Viso feature tracks, old-track bucketing, parallax key-frames, the BA in the frame loop."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.io.datasets import StereoSequence, open_sequence
from geovo.types import StereoCamera
from geovo.vo import VOConfig, make_estimator, matching
from geovo.vo.frontend import make_frontend
from geovo.vo.pipeline import run_to_dir, run_vo

CAM = StereoCamera(707.0912, 601.8873, 183.1104, 0.5372, 1226, 370)
K = np.array([[CAM.f_px, 0, CAM.cx_px], [0, CAM.f_px, CAM.cy_px], [0, 0, 1.0]])
Z0_M = CAM.f_px * CAM.baseline_m / 32.0  # textured plane at 32 px disparity (~11.9 m)


def _T(yaw_deg: float, t_m) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, np.radians(yaw_deg), 0.0]).as_matrix()
    T[:3, 3] = t_m
    return T


class _PlaneDrive(StereoSequence):
    """A rig moving in front of a textured plane (exact homographies, as test_vo_turn_onset)."""

    def __init__(self, texture, steps):
        T = [np.eye(4)]
        for s in steps:
            T.append(s @ T[-1])
        self.T_k0 = T
        self.texture = texture
        super().__init__("plane-drive", CAM, np.arange(len(T)) * 0.1)

    def _view(self, T, offset_m):
        R, t = T[:3, :3], T[:3, 3]
        c = np.array([[offset_m], [0.0], [0.0]])
        H = K @ (R + (t.reshape(3, 1) - c) @ np.array([[0.0, 0.0, 1.0]]) / Z0_M) @ np.linalg.inv(K)
        return cv2.warpPerspective(self.texture, H, (CAM.width_px, CAM.height_px),
                                   flags=cv2.INTER_CUBIC)

    def _load_pair(self, i):
        return self._view(self.T_k0[i], 0.0), self._view(self.T_k0[i], CAM.baseline_m)


def test_track_ids_persist_and_ages_grow(kitti06):
    seq = open_sequence(kitti06)
    fe = make_frontend(seq.camera, VOConfig())
    est = make_estimator()
    fe.process(*seq.load_pair(0))
    prev = None
    pred = None
    for k in range(1, 5):
        out = fe.process(*seq.load_pair(k), pred)
        pred = est.estimate(out.matches, seq.camera).T_prev_cur
        assert out.track_ids.shape == (out.matches.shape[0],)
        assert len(np.unique(out.track_ids)) == out.track_ids.size  # one match per track
        if prev is not None:
            common, a, b = np.intersect1d(prev.track_ids, out.track_ids, return_indices=True)
            # tracks do continue (a broken id hand-over gives none): at 1.2 m per frame,
            # with re-detection and 2 matches per 50 px bucket, KITTI 06 keeps 15-50 %
            assert common.size > 0.1 * out.matches.shape[0]
            np.testing.assert_array_equal(out.track_age[b], prev.track_age[a] + 1)
            # the previous observation of a continued track is its stored one
            np.testing.assert_allclose(out.obs_prev[b], prev.obs_cur[a])
            new = ~np.isin(out.track_ids, prev.track_ids)
            assert np.all(out.track_age[new] == 0)
            assert out.track_ids[new].min() > prev.track_ids.max()
        # a new track's observations are the matched positions themselves
        fresh = out.track_age == 0
        np.testing.assert_allclose(out.obs_prev[fresh], out.matches[fresh, 0:4])
        np.testing.assert_allclose(out.obs_cur[fresh], out.matches[fresh, 4:8])
        prev = out


def test_bucketing_prefers_old_tracks():
    cfg = VOConfig().matcher.model_copy(update={"bucket_max_features": 1})
    pos = np.array([[10.0, 10, 0, 0, 0, 0, 0, 0], [20, 20, 0, 0, 0, 0, 0, 0],
                    [70, 10, 0, 0, 0, 0, 0, 0]])
    cost = np.array([100, 500, 50])
    np.testing.assert_array_equal(matching.bucket(pos, cost, cfg), [0, 2])
    # the older track wins its cell although its descriptor cost is higher
    np.testing.assert_array_equal(matching.bucket(pos, cost, cfg, np.array([1, 4, 0])), [1, 2])


@pytest.fixture
def texture(kitti06):
    return open_sequence(kitti06).load_pair(0)[0]


def test_parallax_key_frames_are_denser_in_turns(texture):
    straight = [_T(0.0, [0, 0, -0.1])] * 6  # 0.1 m per frame: a few px of flow
    turn = [_T(1.5, [0, 0, -0.1])] * 6  # + 1.5 deg: ~18 px of flow per frame
    drive = _PlaneDrive(texture, straight + turn)
    cfg = VOConfig.model_validate({"keyframes": {"policy": "parallax", "parallax_px": 8.0}})
    res = run_vo(drive, cfg)
    assert not res.failed.any()
    keys_straight = int(res.key_frame[1:7].sum())
    keys_turn = int(res.key_frame[7:].sum())
    assert keys_turn == 6 and keys_straight < keys_turn
    step = run_vo(drive, VOConfig())
    assert step.key_frame.all()  # the fixed step keeps every frame

    def final_error(r):
        E = drive.T_k0[-1] @ r.trajectory.poses[-1]  # inv(true pose) @ estimate
        return np.linalg.norm(E[:3, 3]), np.degrees(
            np.linalg.norm(Rotation.from_matrix(E[:3, :3]).as_rotvec()))

    # every frame still gets a pose; its error is that of a chain of key-frame steps,
    # each within test_vo_turn_onset's 3 cm / 0.1 deg: independent step errors grow
    # like sqrt(steps), for the parallax chain and the fixed-step chain alike
    for r in (res, step):
        n_steps = int(r.key_frame[1:].sum())
        t_err, r_err = final_error(r)
        assert t_err < 0.03 * np.sqrt(n_steps) and r_err < 0.1 * np.sqrt(n_steps)


@pytest.mark.parametrize("policy", ["clamp", "drop"])
def test_ba_in_the_loop_on_kitti06(kitti06, policy):
    seq = open_sequence(kitti06)
    cfg = VOConfig.model_validate({"max_frames": 8, "ba": {"enabled": True, "window": 5},
                                   "estimator": {"floor_policy": policy}})
    res = run_vo(seq, cfg)
    assert res.failures == 0
    gt = seq.ground_truth.poses[:8]
    rel = lambda p: np.linalg.inv(p[:-1]) @ p[1:]  # noqa: E731
    E = np.linalg.inv(rel(gt)) @ rel(res.trajectory.poses)
    # the frame-to-frame bounds of test_vo_pipeline (4 cm, 0.2 deg per frame)
    assert np.linalg.norm(E[:, :3, 3], axis=1).max() < 0.04
    ang = np.degrees(np.linalg.norm(Rotation.from_matrix(E[:, :3, :3]).as_rotvec(), axis=1))
    assert ang.max() < 0.2
    assert np.all(res.ba_ms[3:] > 0)  # a window of >= 3 key-frames was solved


def test_klt_front_end_runs_without_ba(kitti06):
    res = run_vo(open_sequence(kitti06), VOConfig.model_validate(
        {"frontend": "klt", "max_frames": 4, "ba": {"enabled": True}}))
    assert res.failures == 0
    assert np.all(res.ba_ms == 0)  # no multi-frame tracks: frame-to-frame only


def test_smoothed_poses_are_written(kitti06, tmp_path):
    # "latest" output: the causal pose of the newest key-frame is the window's own pose
    # (with "chained" it is the previous output times the refined motion instead)
    cfg = VOConfig.model_validate({"max_frames": 7, "ba": {"enabled": True, "output": "latest",
                                                           "write_smoothed": True}})
    run_to_dir(kitti06, tmp_path, cfg)
    causal = np.loadtxt(tmp_path / "poses_kitti.txt")
    smooth = np.loadtxt(tmp_path / "poses_smoothed_kitti.txt")
    assert smooth.shape == causal.shape == (7, 12)
    np.testing.assert_allclose(smooth[-1], causal[-1])  # the newest has no later frames
    assert not np.allclose(smooth[1:-1], causal[1:-1])  # the earlier ones were refined
