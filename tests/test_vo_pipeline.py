"""The VO frame loop and `geovo run` on real KITTI 06 frames, plus bad-input behaviour."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from geovo.cli import app
from geovo.errors import ConfigError, DataError, VOError
from geovo.io.datasets import StereoSequence, open_sequence
from geovo.io.poses import read_kitti_poses, read_tum_trajectory
from geovo.vo import EstimatorConfig, VOConfig
from geovo.vo.frontend import make_frontend
from geovo.vo.pipeline import run_to_dir, run_vo


class _Edited(StereoSequence):
    """A view of a real sequence with some frames replaced (black) or a size changed."""

    def __init__(self, base: StereoSequence, n: int, black=(), crop_right=()):
        super().__init__("edited", base.camera, base.timestamps_s[:n], None)
        self.base, self.black, self.crop_right = base, set(black), set(crop_right)

    def _load_pair(self, i):
        left, right = self.base.load_pair(i)
        if i in self.black:
            return np.zeros_like(left), np.zeros_like(right)
        if i in self.crop_right:
            return left, right[:, :-4]
        return left, right


def _rel(poses):
    return np.linalg.inv(poses[:-1]) @ poses[1:]


def test_kitti06_frame_motions_match_ground_truth(kitti06):
    seq = open_sequence(kitti06)
    res = run_vo(seq, VOConfig(max_frames=8))
    assert res.failures == 0 and len(res.trajectory) == 8
    gt = _rel(seq.ground_truth.poses[:8])
    est = _rel(res.trajectory.poses)
    E = np.linalg.inv(gt) @ est
    # KITTI 06 moves ~1.2 m per frame; libviso2-class VO is good to ~1 % per frame
    # (0.9 % over 10 frames in the issue): 4 cm per frame is ~3x that. Rotation: the
    # reference's 0.027 deg/m is ~0.03 deg per frame on average, single frames vary
    # several-fold; 0.2 deg still rejects any wrong axis/sign convention, which the GT
    # motion (1.2 m forward) would turn into decimetre translation errors as well.
    assert np.linalg.norm(E[:, :3, 3], axis=1).max() < 0.04
    ang = np.degrees(np.linalg.norm(Rotation.from_matrix(E[:, :3, :3]).as_rotvec(), axis=1))
    assert ang.max() < 0.2
    np.testing.assert_array_equal(res.frame_index, np.arange(8))
    np.testing.assert_allclose(res.trajectory.timestamps_s, seq.timestamps_s[:8])
    assert np.all(res.n_inliers[1:] >= 50)


def test_kitti06_stereo_matches_on_same_row(kitti06):
    seq = open_sequence(kitti06)
    fe = make_frontend(seq.camera, VOConfig())
    fe.process(*seq.load_pair(0))
    m = fe.process(*seq.load_pair(1)).matches
    assert len(m) > 100
    tol = VOConfig().matcher.stereo_row_tolerance_px
    # matching keeps rows within +-tol; refinement may move a position by <= 1.5 px more
    assert np.all(np.abs(m[:, 1] - m[:, 3]) <= tol + 1.5)
    assert np.all(np.abs(m[:, 5] - m[:, 7]) <= tol + 1.5)
    # rectified images: the typical row offset after refinement is well below a pixel
    assert np.median(np.abs(m[:, 1] - m[:, 3])) < 0.5
    assert np.median(np.abs(m[:, 5] - m[:, 7])) < 0.5
    assert np.all(m[:, 0] - m[:, 2] >= -1.0) and np.all(m[:, 4] - m[:, 6] >= -1.0)


def test_frame_step_uses_every_kth_frame(kitti06):
    seq = open_sequence(kitti06)
    res = run_vo(seq, VOConfig(frame_step=3, max_frames=4, estimator=EstimatorConfig(kind="pnp")))
    np.testing.assert_array_equal(res.frame_index, [0, 3, 6, 9])
    gt = seq.ground_truth.poses
    step = np.linalg.norm((np.linalg.inv(gt[0]) @ gt[9])[:3, 3])
    assert np.linalg.norm(res.trajectory.poses[-1, :3, 3]) == pytest.approx(step, rel=0.03)


def test_black_frame_is_a_failed_frame_and_the_run_goes_on(kitti06):
    base = open_sequence(kitti06)
    # frame-to-frame only: with the BA the causal poses of frames 1-2 are not the
    # refined ones the constant velocity repeats (checked in the BA case below)
    f2f = {"ba": {"enabled": False}}
    res = run_vo(_Edited(base, 6, black={3}), VOConfig.model_validate(f2f))
    assert len(res.trajectory) == 6
    assert res.failed[3] and "too few matches" in res.reasons[3]
    assert res.failed[4]  # black -> real frame has nothing to match either
    assert not res.failed[[1, 2, 5]].any()
    assert res.failures == 2
    # constant velocity: the failed steps repeat the last good motion
    rel = _rel(res.trajectory.poses)
    np.testing.assert_allclose(rel[2], rel[1], atol=1e-12)
    np.testing.assert_allclose(rel[3], rel[1], atol=1e-12)
    ident = run_vo(_Edited(base, 5, black={3}),
                   VOConfig.model_validate({**f2f, "failure_motion": "identity"}))
    np.testing.assert_allclose(_rel(ident.trajectory.poses)[2], np.eye(4), atol=1e-12)
    # with the BA (default) both failed steps repeat one motion: the refined last one
    ba = run_vo(_Edited(base, 6, black={3}), VOConfig())
    assert ba.failures == 2 and ba.failed[3] and ba.failed[4]
    rel = _rel(ba.trajectory.poses)
    np.testing.assert_allclose(rel[3], rel[2], atol=1e-12)
    np.testing.assert_allclose(rel[2], rel[1], atol=0.01)  # 1.2 m steps, refined by mm


def test_one_frame_sequence_is_an_error(kitti06):
    with pytest.raises(VOError, match="at least 2"):
        run_vo(_Edited(open_sequence(kitti06), 1), VOConfig())


def test_mismatched_sizes_in_a_sequence_is_a_data_error(kitti06):
    with pytest.raises(DataError, match="same size"):
        run_vo(_Edited(open_sequence(kitti06), 4, crop_right={2}), VOConfig())


def test_geovo_run_writes_outputs(kitti06, tmp_path):
    out = tmp_path / "run"
    r = CliRunner().invoke(app, ["run", str(kitti06), "--max-frames", "6", "--out", str(out),
                                 "--disparity-floor", "1.0", "--evaluate"])
    assert r.exit_code == 0, r.output
    kitti = read_kitti_poses(out / "poses_kitti.txt")
    tum = read_tum_trajectory(out / "poses_tum.txt")
    assert len(kitti) == 6 and len(tum) == 6
    np.testing.assert_allclose(kitti.poses[0], np.eye(4))
    np.testing.assert_allclose(tum.poses[:, :3, 3], kitti.poses[:, :3, 3], atol=1e-6)
    rows = (out / "frames.csv").read_text().splitlines()
    assert rows[0].startswith("index,t_s,detection_ms,matching_ms,estimation_ms")
    assert len(rows) == 7
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 6 and summary["failures"] == 0
    assert summary["median_ms_per_frame"] > 0
    ev = summary["evaluation"]  # the absolute errors name their alignment (issue 20)
    assert {"ape_se3_rmse_m", "ape_se3_max_m", "ape_origin_rmse_m"} <= ev.keys()
    assert "ate_se3_m" not in ev
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["estimator"]["disparity_floor_px"] == 1.0
    assert VOConfig.model_validate(cfg).estimator.disparity_floor_px == 1.0


def test_geovo_run_bad_option_is_one_line(kitti06, tmp_path, capsys):
    import sys

    from geovo.cli import main
    argv = sys.argv
    sys.argv = ["geovo", "run", str(kitti06), "--disparity-floor", "0", "--out", str(tmp_path)]
    try:
        with pytest.raises(SystemExit) as e:
            main()
    finally:
        sys.argv = argv
    assert e.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "disparity_floor_px" in err[0]
    assert not (tmp_path / "poses_kitti.txt").exists()


def test_evaluate_without_ground_truth_is_refused_before_running(tmp_path, kitti06):
    # the same sequence without poses.txt (symlinks in a temp folder, nothing copied)
    ds = tmp_path / "06-no-gt"
    ds.mkdir()
    for name in ("image_0", "image_1", "calib.txt", "times.txt"):
        (ds / name).symlink_to(kitti06 / name)
    assert open_sequence(ds).ground_truth is None
    with pytest.raises(ConfigError, match="ground truth"):
        run_to_dir(ds, tmp_path / "o", VOConfig(max_frames=3), evaluate=True)
    assert not (tmp_path / "o").exists()
    summary = run_to_dir(ds, tmp_path / "o", VOConfig(max_frames=3))
    assert summary["frames"] == 3 and "evaluation" not in summary
