"""KITTI odometry reader: real sequence 06 and small synthetic folders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.errors import DataError
from geovo.io.datasets import StereoFrame, open_sequence
from geovo.io.datasets.kitti_odometry import KittiOdometrySequence


def test_kitti06_real(kitti06: Path):
    seq = open_sequence(kitti06)
    assert isinstance(seq, KittiOdometrySequence)
    assert len(seq) == 51
    # Values from calib.txt as printed (P0[0,0] and -P1[0,3]/P1[0,0]); exact up to float parse.
    assert seq.camera.f_px == pytest.approx(707.0912, abs=1e-9)
    assert seq.camera.cx_px == pytest.approx(601.8873, abs=1e-9)
    assert seq.camera.cy_px == pytest.approx(183.1104, abs=1e-9)
    assert seq.camera.baseline_m == pytest.approx(379.8145 / 707.0912, rel=1e-12)
    assert seq.camera.baseline_m == pytest.approx(0.537, abs=5e-4)
    assert (seq.camera.width_px, seq.camera.height_px) == (1226, 370)
    np.testing.assert_array_equal(seq.timestamps_s, np.loadtxt(kitti06 / "times.txt"))
    gt = seq.ground_truth
    assert gt is not None and len(gt) == 51
    ref = np.loadtxt(kitti06 / "poses.txt").reshape(-1, 3, 4)
    np.testing.assert_array_equal(gt.poses[:, :3, :], ref)
    np.testing.assert_array_equal(gt.poses[:, 3, :], np.tile([0, 0, 0, 1.0], (51, 1)))
    frame = seq[-1]
    assert isinstance(frame, StereoFrame)
    assert frame.index == 50 and frame.t_s == seq.timestamps_s[50]
    assert frame.left.dtype == np.uint8 and frame.left.shape == (370, 1226)
    ref_left = cv2.imread(str(kitti06 / "image_0" / "000050.png"), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(frame.left, ref_left)


def make_kitti(root: Path, n: int = 3, f_px: float = 500.0, baseline_m: float = 0.25) -> Path:
    rng = np.random.default_rng(0)
    (root / "image_0").mkdir(parents=True)
    (root / "image_1").mkdir()
    for i in range(n):
        for cam in ("image_0", "image_1"):
            img = rng.integers(0, 255, (20, 30), np.uint8)
            cv2.imwrite(str(root / cam / f"{i:06d}.png"), img)
    p0 = [f_px, 0, 15, 0, 0, f_px, 10, 0, 0, 0, 1, 0]
    p1 = list(p0)
    p1[3] = -f_px * baseline_m
    lines = [f"P{k}: " + " ".join(f"{v:e}" for v in p) for k, p in enumerate([p0, p1, p0, p1])]
    (root / "calib.txt").write_text("\n".join(lines) + "\n")
    (root / "times.txt").write_text("".join(f"{0.1 * i:e}\n" for i in range(n)))
    return root


def test_synthetic_kitti(tmp_path: Path):
    root = make_kitti(tmp_path / "seq", f_px=500.0, baseline_m=0.25)
    seq = open_sequence(root)
    assert len(seq) == 3 and seq.ground_truth is None
    assert seq.camera.baseline_m == pytest.approx(0.25, rel=1e-12)
    assert (seq.camera.width_px, seq.camera.height_px) == (30, 20)
    np.testing.assert_allclose(seq.timestamps_s, [0.0, 0.1, 0.2], rtol=1e-12)
    left, right = seq.load_pair(1)
    np.testing.assert_array_equal(left, cv2.imread(str(root / "image_0/000001.png"), 0))
    np.testing.assert_array_equal(right, cv2.imread(str(root / "image_1/000001.png"), 0))
    assert [f.index for f in seq] == [0, 1, 2]
    with pytest.raises(IndexError):
        seq[3]


def test_missing_right_image(tmp_path: Path):
    root = make_kitti(tmp_path / "seq")
    (root / "image_1" / "000002.png").unlink()
    with pytest.raises(DataError, match="000002.png"):
        open_sequence(root)


def test_corrupt_image_named_on_load(tmp_path: Path):
    root = make_kitti(tmp_path / "seq")
    (root / "image_1" / "000001.png").write_bytes(b"not a png")
    seq = open_sequence(root)
    with pytest.raises(DataError, match=r"image_1.000001\.png"):
        seq[1]


def test_mixed_sizes_named(tmp_path: Path):
    root = make_kitti(tmp_path / "seq")
    cv2.imwrite(str(root / "image_1" / "000001.png"), np.zeros((21, 30), np.uint8))
    seq = open_sequence(root)
    with pytest.raises(DataError, match=r"000001\.png.*000001\.png"):
        seq.load_pair(1)


def test_times_count_and_missing_p1(tmp_path: Path):
    root = make_kitti(tmp_path / "seq")
    (root / "times.txt").write_text("0\n0.1\n")
    with pytest.raises(DataError, match="expected 3 timestamps"):
        open_sequence(root)
    root2 = make_kitti(tmp_path / "seq2")
    (root2 / "calib.txt").write_text("P0: " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(DataError, match="'P1'"):
        open_sequence(root2)


def test_poses_count_checked(tmp_path: Path):
    root = make_kitti(tmp_path / "seq")
    (root / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 2)
    with pytest.raises(DataError, match="poses.txt: expected 3 poses"):
        open_sequence(root)
    (root / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 3)
    gt = open_sequence(root).ground_truth
    assert gt is not None
    np.testing.assert_array_equal(gt.poses, np.tile(np.eye(4), (3, 1, 1)))
    np.testing.assert_allclose(gt.timestamps_s, [0, 0.1, 0.2])


def test_nothing_matches_lists_layouts(tmp_path: Path):
    with pytest.raises(DataError, match="looked for: .*KITTI odometry"):
        open_sequence(tmp_path)
