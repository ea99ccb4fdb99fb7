"""EuRoC reader: rectification direction, row alignment, ground truth mapping."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from geovo.calib.rectify import stereo_rectify
from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.euroc import EurocSequence, read_sensor_yaml


def sensor(path: Path) -> dict:
    """The test's own parse of sensor.yaml (skip the OpenCV '%YAML:1.0' line)."""
    return yaml.safe_load("\n".join(path.read_text().splitlines()[1:]))


def t_bs(path: Path) -> np.ndarray:
    return np.array(sensor(path)["T_BS"]["data"], dtype=float).reshape(4, 4)


def stereo_dy(left: np.ndarray, right: np.ndarray, sift) -> np.ndarray:
    """Row differences of SIFT left/right matches (cross-checked), sub-pixel keypoints."""
    k1, d1 = sift.detectAndCompute(left, None)
    k2, d2 = sift.detectAndCompute(right, None)
    matches = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(d1, d2)
    return np.array([k1[m.queryIdx].pt[1] - k2[m.trainIdx].pt[1] for m in matches])


@pytest.fixture(scope="module")
def euroc_seq():
    from conftest import require_data

    return EurocSequence(require_data("euroc", "V1_01_easy_head"))


def test_frames_camera_times(euroc_seq, euroc_v101: Path):
    seq = open_sequence(euroc_v101)
    assert isinstance(seq, EurocSequence) and len(seq) == 40
    cam0 = euroc_v101 / "mav0" / "cam0"
    ns = np.loadtxt(cam0 / "data.csv", delimiter=",", usecols=0, dtype=np.int64)
    np.testing.assert_allclose(seq.timestamps_s, (ns - ns[0]) * 1e-9, atol=1e-12)
    # Baseline = distance between the two camera centres in the body frame.
    c0, c1 = t_bs(cam0 / "sensor.yaml"), t_bs(euroc_v101 / "mav0/cam1/sensor.yaml")
    assert seq.camera.baseline_m == pytest.approx(np.linalg.norm(c1[:3, 3] - c0[:3, 3]), rel=1e-9)
    assert (seq.camera.width_px, seq.camera.height_px) == (752, 480)
    frame = seq[0]
    assert frame.left.dtype == np.uint8 and frame.left.shape == (480, 752)


def test_rectified_rows_match(euroc_seq):
    sift = cv2.SIFT_create(500)
    dy = np.concatenate([stereo_dy(*euroc_seq.load_pair(i), sift) for i in range(len(euroc_seq))])
    # Acceptance: corresponding points on the same row, median |dy| < 0.5 px over 40 frames.
    assert np.median(np.abs(dy)) < 0.5
    # The check has power: the raw (unrectified) pairs are ~12 px off.
    left = cv2.imread(str(euroc_seq.left_paths[0]), 0)
    right = cv2.imread(str(euroc_seq.right_paths[0]), 0)
    assert np.median(np.abs(stereo_dy(left, right, sift))) > 5


def test_extrinsics_direction(euroc_seq, euroc_v101: Path):
    """The opposite direction, inv(T_BS0) T_BS1, would break the rows (and flip the baseline)."""
    m = euroc_v101 / "mav0"
    y0, y1 = read_sensor_yaml(m / "cam0/sensor.yaml"), read_sensor_yaml(m / "cam1/sensor.yaml")
    wrong = np.linalg.inv(y0["T_BS"]) @ y1["T_BS"]
    bad = stereo_rectify(y0["K"], y0["D"], y1["K"], y1["D"], wrong[:3, :3], wrong[:3, 3],
                         y0["size"])
    assert bad.rectified_baseline < 0 < euroc_seq.calibration.rectified_baseline
    left = cv2.imread(str(euroc_seq.left_paths[5]), 0)
    right = cv2.imread(str(euroc_seq.right_paths[5]), 0)
    dy = stereo_dy(*bad.rectify_pair(left, right), cv2.SIFT_create(500))
    assert np.median(np.abs(dy)) > 2


def test_ground_truth_is_left_rectified_camera(euroc_seq, euroc_v101: Path):
    """Right camera centre = left rectified pose applied to (b, 0, 0): checks R1 and T_BS0."""
    gt = euroc_seq.ground_truth
    rows = np.loadtxt(euroc_v101 / "groundtruth_tum.txt")
    assert gt is not None and len(gt) == rows.shape[0]
    from scipy.spatial.transform import Rotation

    c1 = t_bs(euroc_v101 / "mav0/cam1/sensor.yaml")
    b = euroc_seq.camera.baseline_m
    for k in (0, len(gt) // 2, len(gt) - 1):
        t_wb = np.eye(4)
        t_wb[:3, :3] = Rotation.from_quat(rows[k, 4:8]).as_matrix()
        t_wb[:3, 3] = rows[k, 1:4]
        right_centre = (t_wb @ c1)[:3, 3]
        np.testing.assert_allclose(gt.poses[k] @ [b, 0, 0, 1], [*right_centre, 1], atol=1e-6)
        # rectified optical axes of both cameras are parallel: right z-axis ~ left z-axis
        z_right = (t_wb @ c1)[:3, :3] @ euroc_seq.calibration.R2.T[:, 2]
        np.testing.assert_allclose(gt.poses[k][:3, 2], z_right, atol=1e-6)
    assert gt.timestamps_s[0] == pytest.approx(rows[0, 0] - euroc_seq.t0_s, abs=1e-6)


def test_synthetic_errors(tmp_path: Path, euroc_v101: Path):
    root = tmp_path / "seq" / "mav0"
    for cam in ("cam0", "cam1"):
        (root / cam / "data").mkdir(parents=True)
        src = euroc_v101 / "mav0" / cam
        (root / cam / "sensor.yaml").write_text((src / "sensor.yaml").read_text())
        (root / cam / "data.csv").write_text("#timestamp [ns],filename\n100,100.png\n")
    cv2.imwrite(str(root / "cam0/data/100.png"), np.zeros((480, 752), np.uint8))
    with pytest.raises(DataError, match=r"cam1/data/100\.png: image listed in data.csv"):
        open_sequence(tmp_path / "seq")
    cv2.imwrite(str(root / "cam1/data/100.png"), np.zeros((240, 376), np.uint8))
    seq = open_sequence(root)  # the mav0 folder itself is accepted too
    with pytest.raises(DataError, match=r"100\.png is 752x480 but .*100\.png is 376x240"):
        seq[0]
    text = (root / "cam1/sensor.yaml").read_text().replace("intrinsics:", "intrinsix:")
    (root / "cam1/sensor.yaml").write_text(text)
    with pytest.raises(DataError, match=r"cam1/sensor.yaml: missing field 'intrinsics'"):
        open_sequence(root)


def test_run_evaluate_on_the_static_head_gives_no_ratios(euroc_v101: Path, tmp_path: Path):
    """The head barely moves (millimetres): RPE %, drift % and deg/m are null, one warning.

    (Before: "86 %" and "34 deg/m" printed as if they meant something.)
    """
    import json

    from test_evaluate_cli import run_geovo

    out = tmp_path / "run"
    r = run_geovo("run", euroc_v101, "--evaluate", "--max-frames", 12, "--out", out)
    assert r.returncode == 0, r.stderr
    ev = json.loads((out / "summary.json").read_text())["evaluation"]
    # the ground-truth path of the key-frames, from the file geovo wrote beside the poses
    g = np.loadtxt(out / "ground_truth_kitti.txt").reshape(-1, 3, 4)[:, :, 3]
    dist = float(np.sum(np.linalg.norm(np.diff(g, axis=0), axis=1)))
    assert dist < 0.05 and ev["distance_m"] == pytest.approx(dist, rel=1e-6)
    for key in ("rpe_translation_percent", "rpe_rotation_deg_per_m", "final_drift_percent",
                "kitti_segments"):
        assert ev[key] is None, key
    want = f"path {dist:.3g} m is shorter than 1 m: RPE %, drift % and deg/m are not meaningful"
    assert ev["warnings"] == [want]
    warned = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert warned == [f"geovo: warning: {want}"]
    assert "RPE %, drift % and deg/m null" in r.stderr and "ATE(SE3)" in r.stderr


def _mirror_head(src: Path, dst: Path) -> Path:
    """The real head's mav0 linked into dst, beside a ground-truth file the test writes."""
    (dst / "mav0").mkdir(parents=True)
    for cam in ("cam0", "cam1"):
        (dst / "mav0" / cam).symlink_to(src / "mav0" / cam)
    return dst


def test_ground_truth_at_200_hz_is_looked_up_by_time(euroc_v101: Path, tmp_path: Path):
    """Full EuRoC truth is 200 Hz motion capture: frame i's truth is at frame i's time.

    Before: pose i of the file was frame i's truth, i.e. the truth of t0 + i / 200 s, not of
    t0 + i / 20 s. The truth here moves the body along x at 1 m/s with no rotation, so the
    left camera's truth at frame time t is the camera at body position (t - t_start, 0, 0):
    an independent construction, exact under linear interpolation.
    """
    from scipy.spatial.transform import Rotation

    seq20 = EurocSequence(euroc_v101)
    t_frames = seq20.t0_s + seq20.timestamps_s
    t_gt = np.arange(t_frames[0] - 0.5, t_frames[-1] + 0.5, 0.005)  # 200 Hz
    rows = np.column_stack([t_gt, t_gt - t_gt[0], np.zeros((t_gt.size, 2)),
                            np.tile([0.0, 0.0, 0.0, 1.0], (t_gt.size, 1))])
    root = _mirror_head(euroc_v101, tmp_path / "seq")
    np.savetxt(root / "groundtruth_tum.txt", rows, fmt="%.9f")
    seq = EurocSequence(root)
    idx = np.arange(len(seq))
    got = seq.ground_truth_at(idx)
    c0 = t_bs(euroc_v101 / "mav0/cam0/sensor.yaml")
    r_rect = np.eye(4)
    r_rect[:3, :3] = seq.calibration.R1.T
    for i in idx:
        t_wb = np.eye(4)
        t_wb[0, 3] = t_frames[i] - t_gt[0]
        want = t_wb @ c0 @ r_rect
        # the file's times are 1.4e9 s with 9 decimals: float64 keeps them to 2.4e-7 s,
        # i.e. 2.4e-7 m at 1 m/s
        np.testing.assert_allclose(got[i], want, atol=1e-6)
    assert Rotation.from_matrix(got[:, :3, :3]).magnitude().std() < 1e-12
    # the experiment's all-frame truth is the same lookup (it indexes by frame number)
    from geovo.experiment.spec import DatasetSpec
    from geovo.experiment.vo_task import _ground_truth

    per_frame = _ground_truth(DatasetSpec(name="euroc200", path=str(root)))
    assert len(per_frame) == len(seq)
    np.testing.assert_array_equal(per_frame.poses, got)


def test_frames_outside_the_200_hz_truth_are_named(euroc_v101: Path, tmp_path: Path):
    seq20 = EurocSequence(euroc_v101)
    t_frames = seq20.t0_s + seq20.timestamps_s
    t_gt = np.arange(t_frames[10], t_frames[-1], 0.005)  # truth starts at frame 10
    rows = np.column_stack([t_gt, np.zeros((t_gt.size, 3)),
                            np.tile([0.0, 0.0, 0.0, 1.0], (t_gt.size, 1))])
    root = _mirror_head(euroc_v101, tmp_path / "seq")
    np.savetxt(root / "groundtruth_tum.txt", rows, fmt="%.9f")
    seq = EurocSequence(root)
    with pytest.raises(Exception, match=r"no ground truth for frame 0 \(t=0\.000 s on the "
                       r"camera clock\): groundtruth_tum\.txt covers 0\.500\.\..*; 10 of 40 "
                       r"frames used have no truth"):
        seq.ground_truth_at(np.arange(len(seq)))
    assert seq.ground_truth_at(np.array([10, 20])).shape == (2, 4, 4)  # inside: answered
