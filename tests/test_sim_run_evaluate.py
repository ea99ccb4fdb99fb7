"""`geovo run SIMDIR --evaluate` on a `geovo simulate drive` folder scores against poses_true.txt.

A drive keeps the truth of its key-frames only (every keyframe_step-th frame, 3 by
default), so the VO's frames must be looked up by frame number, not by row. The
scores are checked against evo's APE (Umeyama SE(3), no scale) on the same two
files and against the path length and final drift computed here by hand.
"""

from __future__ import annotations

import copy
import json
import shutil

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PosePath3D
from evo.tools import file_interface

from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.vo.config import VOConfig
from geovo.vo.pipeline import run_to_dir
from test_evaluate_cli import assert_one_line_error, run_geovo

# a small, fast drive: 1 s at 25 Hz (26 frames, key-frames 0, 3, ..., 24), 320x240 images
SMALL = "rig:\n  width_px: 320\n  height_px: 240\n  f_px: 245.61\n  cx_px: 160.0\n  cy_px: 120.0\n"


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    (root / "small.yaml").write_text(SMALL)
    r = run_geovo("simulate", "drive", "--duration-s", "1.0", "--config", root / "small.yaml",
                  "--out", root / "drive")
    assert r.returncode == 0, r.stderr
    truth = json.loads((root / "drive" / "truth.json").read_text())
    assert truth["keyframe_step"] == 3 and truth["n_frames"] == 26
    return root / "drive"


def _evo_ate_rmse(gt: np.ndarray, est: np.ndarray, origin: bool = False) -> float:
    ref, e = PosePath3D(poses_se3=list(gt)), PosePath3D(poses_se3=list(est))
    e = copy.deepcopy(e)
    if origin:  # evo's --align_origin: the first poses made equal
        e.align_origin(ref)
    else:
        e.align(ref, correct_scale=False)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    return float(ape.get_statistic(evo_metrics.StatisticsType.rmse))


def _check_against_truth(ev: dict, gt: np.ndarray, est: np.ndarray) -> None:
    gt = np.linalg.inv(gt[0]) @ gt  # in the first key-frame's camera, like the VO
    # evo and geovo implement the same Umeyama fit: equal to rounding
    assert ev["ape_se3_rmse_m"] == pytest.approx(_evo_ate_rmse(gt, est), rel=1e-9)
    assert ev["ape_origin_rmse_m"] == pytest.approx(_evo_ate_rmse(gt, est, origin=True),
                                                    rel=1e-9)
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    assert ev["distance_m"] == pytest.approx(steps.sum(), rel=1e-12)
    final = np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]) / steps.sum() * 100
    assert ev["final_drift_percent"] == pytest.approx(final, rel=1e-9)


def test_run_evaluate_uses_poses_true(drive, tmp_path):
    r = run_geovo("run", drive, "--frame-step", "3", "--evaluate", "--out", tmp_path / "r")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    truth = file_interface.read_kitti_poses_file(str(drive / "poses_true.txt")).poses_se3
    est = file_interface.read_kitti_poses_file(str(tmp_path / "r" / "poses_kitti.txt"))
    assert summary["frames"] == 9 and len(truth) == 9  # frame step 3 = the drive's key-frames
    # the ground truth written beside the poses is poses_true.txt (frame 0 = identity), here
    # from truth_frames.csv: its rotations went through quaternions (1e-15 rounding)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "r" / "ground_truth_kitti.txt"),
                               np.loadtxt(drive / "poses_true.txt"), rtol=0, atol=1e-9)
    ev = summary["evaluation"]
    _check_against_truth(ev, np.array(truth), np.array(est.poses_se3))
    assert ev["distance_m"] > 10  # 1 s at ~50 km/h: the numbers are about a real motion
    print(f"APE (se3) {ev['ape_se3_rmse_m']:.4f} m over {ev['distance_m']:.2f} m")


def test_frame_step_twice_the_key_frame_step(drive, tmp_path):
    summary = run_to_dir(drive, tmp_path / "r6", VOConfig(frame_step=6), evaluate=True)
    truth = np.array(file_interface.read_kitti_poses_file(
        str(drive / "poses_true.txt")).poses_se3)
    est = np.array(file_interface.read_kitti_poses_file(
        str(tmp_path / "r6" / "poses_kitti.txt")).poses_se3)
    assert summary["frames"] == 5
    _check_against_truth(summary["evaluation"], truth[::2], est)  # frames 0, 6, ..., 24


def test_every_frame_has_truth_from_truth_frames(drive, tmp_path):
    """truth_frames.csv (every frame's true pose): the default --frame-step 1 is scored too."""
    summary = run_to_dir(drive, tmp_path / "r1", VOConfig(frame_step=1), evaluate=True)
    assert summary["frames"] == 26
    rows = np.loadtxt(drive / "truth_frames.csv", delimiter=",", skiprows=1)
    steps = np.linalg.norm(np.diff(rows[:, 3:6], axis=0), axis=1)  # ENU positions
    assert summary["evaluation"]["distance_m"] == pytest.approx(steps.sum(), rel=1e-9)


def test_frame_without_truth_is_one_line(drive, tmp_path):
    """An older drive (no truth_frames.csv) has the truth of its key-frames only."""
    old = tmp_path / "old"
    shutil.copytree(drive, old)
    (old / "truth_frames.csv").unlink()
    r = run_geovo("run", old, "--evaluate", "--out", tmp_path / "r1")
    assert_one_line_error(r, "no ground truth for frame 1", "poses_true.txt",
                          "one frame in 3 only", "use --frame-step 3 or a multiple of it")
    assert not (tmp_path / "r1").exists()  # refused before the VO ran


def test_truth_files_that_do_not_fit_are_refused(drive, tmp_path):
    d = tmp_path / "d"
    shutil.copytree(drive, d)
    (d / "truth_frames.csv").unlink()  # an older drive: the key-frame truth files only
    tum = (d / "poses_true_tum.txt").read_text().splitlines()
    (d / "poses_true_tum.txt").write_text("\n".join(tum[:4] + ["0.5" + tum[4][tum[4].index(" "):]]
                                                    + tum[5:]) + "\n")
    with pytest.raises(DataError, match=r"poses_true_tum.txt: pose 5 has time 0.5 s, which is "
                       r"no frame time of frame_times.txt"):
        open_sequence(d)
    (d / "poses_true_tum.txt").unlink()
    with pytest.raises(DataError, match=r"poses_true.txt: 9 poses for 26 frames, and no "
                       r"poses_true_tum.txt beside it"):
        open_sequence(d)
    (d / "poses_true.txt").unlink()  # a plain folder without truth: as before
    assert open_sequence(d).ground_truth is None
