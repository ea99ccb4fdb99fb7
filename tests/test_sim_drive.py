"""Synthetic drive: timing, GPS log, truth, files, determinism, and the evaluation acceptance."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.calib.calibfile import read_calibration
from geovo.config import EvaluateConfig
from geovo.evaluation import evaluate
from geovo.geo import to_local_m
from geovo.io.gps import read_gpx
from geovo.io.poses import read_kitti_poses
from geovo.io.timestamps import read_frame_times
from geovo.sim.config import DriveConfig, MotionConfig
from geovo.sim.drive import generate_drive, simulate_drive
from geovo.types import Trajectory

SHORT = DriveConfig().motion.model_dump() | {"duration_s": 12.0}


def _short(seed: int = 0, **kw) -> DriveConfig:
    return DriveConfig(seed=seed, motion=MotionConfig(**SHORT), **kw)


def test_frame_times_and_gps_log_are_consistent_with_the_truth():
    d = simulate_drive(_short(seed=3))
    t = d.frame_times_s
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    # 25 Hz nominal; jitter 0.5 ms and rare late frames leave the median interval at 40 ms
    assert np.median(np.diff(t)) == pytest.approx(0.04, abs=0.002)
    g = d.gps
    assert np.all(np.diff(g.t_s) >= 1.0 - 1e-12)
    assert len(d.dropped_fix_indices) == 2
    # every dropped fix leaves one missing second in the 1 Hz log
    assert int(round(np.sum(np.diff(g.t_s) - 1.0))) == 2
    # lat/lon are the ENU fixes: the inverse conversion returns them to < 1 mm
    cfg = d.config.gps
    back = to_local_m(g.lat_deg, g.lon_deg, g.height_m, "enu",
                      (cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_height_m))
    np.testing.assert_allclose(back, d.gps_local_m, atol=1e-3)
    # GPS time tau is camera frame 0: the truth at fix j is the camera at t_j - tau; the error
    # sigma is at most 2 m, so every fix lies within a few sigma of that position
    truth = d.motion.poses(g.t_s - d.offset_s)[:, :3, 3]
    err = np.linalg.norm(d.gps_local_m[:, :2] - truth[:, :2], axis=1)
    assert err.max() < 4 * d.gps_error_sigma_m + 0.1
    # the VO -> ENU rotation is the frame-0 camera orientation
    r = d.rotation_vo_to_enu
    np.testing.assert_allclose(r @ d.true_vo_poses[5, :3, 3] + d.poses_world[0, :3, 3],
                               d.poses_world[5 * d.keyframe_step, :3, 3], atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_evaluation_recovers_offset_and_rotation(seed):
    """Issue acceptance: offset to 10 ms, VO -> ENU rotation to 0.5 deg, on the default drive.

    Uses the true key-frame VO poses and the noisy GPS through geovo.evaluation.evaluate (the
    code `geovo evaluate` runs): what is measured is the evaluation, not the VO.
    """
    d = simulate_drive(DriveConfig(seed=seed))
    traj = Trajectory(d.true_vo_poses, d.frame_times_s[d.key_indices])
    res = evaluate(traj, d.gps, EvaluateConfig())
    assert abs(res.sync.offset_s - d.offset_s) < 0.010
    err = Rotation.from_matrix(res.alignment.rotation.T @ d.rotation_vo_to_enu).magnitude()
    assert math.degrees(err) < 0.5


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_same_seed_gives_byte_identical_files(tmp_path):
    motion = SHORT | {"duration_s": 0.5}
    cfg = DriveConfig(seed=7, motion=MotionConfig(**motion))
    a = generate_drive(tmp_path / "a", cfg)
    # a longer earlier drive in the same folder: its extra frames must not survive
    (tmp_path / "b" / "left").mkdir(parents=True)
    (tmp_path / "b" / "left" / "000099.png").write_bytes(b"stale")
    generate_drive(tmp_path / "b", cfg)
    fa, fb = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert fa.keys() == fb.keys()
    assert "left/000012.png" in fa and "truth.json" in fa and "gps.gpx" in fa
    for name in fa:
        assert fa[name] == fb[name], name
    # another seed changes the recording
    generate_drive(tmp_path / "c", cfg.model_copy(update={"seed": 8}))
    assert _files(tmp_path / "c")["gps.gpx"] != fa["gps.gpx"]
    assert a.n_frames == 13


def test_written_recording_reads_back(tmp_path):
    cfg = _short(seed=2).model_copy(update={"render": DriveConfig().render.model_copy(
        update={"enabled": False})})
    info = generate_drive(tmp_path, cfg)
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["offset_s"] == info.offset_s
    np.testing.assert_allclose(truth["vo_to_enu"]["rotation"], info.rotation_vo_to_enu)
    t = read_frame_times(tmp_path / "frame_times.txt")
    assert t.shape == (info.n_frames,)
    poses = read_kitti_poses(tmp_path / "poses_true.txt").poses
    assert poses.shape[0] == len(range(0, info.n_frames, info.keyframe_step))
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    gps = read_gpx(tmp_path / "gps.gpx")
    assert len(gps) == truth["gps"]["n_fixes"]
    cal = read_calibration(tmp_path / "calib.yaml")
    assert cal.camera == info.camera
    vo = read_kitti_poses(tmp_path / "vo_sim.txt").poses
    assert vo.shape == poses.shape
