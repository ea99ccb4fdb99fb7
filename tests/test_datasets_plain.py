"""Plain stereo folder reader (left/, right/, frame_times.txt, calib.yaml)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.calib.calibfile import write_calibration
from geovo.calib.rectify import stereo_rectify
from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.plain import PlainSequence

W, H = 64, 48


def rig():
    """A small distorted, slightly rotated rig, so rectification visibly moves pixels."""
    K = np.array([[60.0, 0, 31.0], [0, 60.0, 23.0], [0, 0, 1]])
    D = np.array([-0.2, 0.05, 0, 0, 0])
    R = cv2.Rodrigues(np.array([0.01, -0.02, 0.005]))[0]
    return stereo_rectify(K, D, K, D, R, [-0.1, 0.002, 0.0], (W, H))


def make_plain(root: Path, n: int = 3, times_name: str = "frame_times.txt") -> Path:
    rng = np.random.default_rng(5)
    for side in ("left", "right"):
        (root / side).mkdir(parents=True)
        for i in range(n):
            img = cv2.GaussianBlur(rng.integers(0, 256, (H, W), dtype=np.uint8), (5, 5), 1.5)
            cv2.imwrite(str(root / side / f"{i:06d}.png"), img)
    (root / times_name).write_text("".join(f"{0.04 * i:.6f}\n" for i in range(n)))
    write_calibration(root / "calib.yaml", rig())
    return root


def test_plain_rectifies_with_its_calibration(tmp_path: Path):
    root = make_plain(tmp_path / "p")
    seq = open_sequence(root)
    assert isinstance(seq, PlainSequence) and len(seq) == 3
    np.testing.assert_allclose(seq.timestamps_s, [0, 0.04, 0.08], atol=1e-12)
    c = rig()
    assert seq.camera.baseline_m == pytest.approx(-c.P2[0, 3] / c.P2[0, 0], rel=1e-9)
    # Reference: OpenCV maps built here from the same matrices.
    m1, m2 = cv2.initUndistortRectifyMap(c.K1, c.D1, c.R1, c.P1, (W, H), cv2.CV_32FC1)
    raw = cv2.imread(str(root / "left" / "000002.png"), 0)
    want = cv2.remap(raw, m1, m2, cv2.INTER_LINEAR)
    got = seq[2].left
    # CV_16SC2 fixed-point maps (1/32 px) vs float maps: at most a couple of grey levels.
    assert np.abs(got.astype(int) - want.astype(int)).max() <= 3
    assert np.abs(got.astype(int) - raw.astype(int)).max() > 10  # it did rectify


def test_plain_already_rectified_and_times_txt(tmp_path: Path):
    root = make_plain(tmp_path / "p", times_name="times.txt")
    write_calibration(root / "calib.yaml", rig(), images_rectified=True)
    seq = open_sequence(root)
    np.testing.assert_array_equal(seq[1].right, cv2.imread(str(root / "right/000001.png"), 0))


def test_plain_errors(tmp_path: Path):
    root = make_plain(tmp_path / "p")
    (root / "frame_times.txt").unlink()
    with pytest.raises(DataError, match="looked for frame_times.txt, times.txt"):
        open_sequence(root)
    root = make_plain(tmp_path / "q")
    (root / "calib.yaml").unlink()
    with pytest.raises(DataError, match="calibration file not found"):
        open_sequence(root)
    root = make_plain(tmp_path / "r")
    cv2.imwrite(str(root / "right" / "000009.png"), np.zeros((H, W), np.uint8))
    with pytest.raises(DataError, match=r"right/000009.png: right image has no left image"):
        open_sequence(root)
    root = make_plain(tmp_path / "s")
    (root / "frame_times.txt").write_text("0\n0.04\nabc\n")
    with pytest.raises(DataError, match=r"frame_times.txt:3: expected numbers"):
        open_sequence(root)
    root = make_plain(tmp_path / "t")
    cv2.imwrite(str(root / "left" / "000001.png"), np.zeros((H, W + 2), np.uint8))
    cv2.imwrite(str(root / "right" / "000001.png"), np.zeros((H, W + 2), np.uint8))
    seq = open_sequence(root)
    with pytest.raises(DataError, match=r"left/000001.png: image is 66x48, expected 64x48"):
        seq.load_pair(1)


def test_plain_swapped_calibration_takes_right_as_camera_1(tmp_path: Path):
    import dataclasses

    root = make_plain(tmp_path / "p")
    c = rig()
    write_calibration(root / "calib.yaml", dataclasses.replace(c, meta={"swapped": True}))
    seq = open_sequence(root)
    raw_l = cv2.imread(str(root / "left" / "000001.png"), 0)
    raw_r = cv2.imread(str(root / "right" / "000001.png"), 0)
    # camera 1 of a --swap calibration is the camera of the files named 'right'
    want_1, want_2 = c.rectify_pair(raw_r, raw_l)
    np.testing.assert_array_equal(seq[1].left, want_1)
    np.testing.assert_array_equal(seq[1].right, want_2)


def test_plain_opencv_calibration_beside_images(tmp_path: Path):
    # OpenCV stereo_calib's pair of files, written by OpenCV; it records no image size, which
    # comes from the images
    root = make_plain(tmp_path / "p")
    (root / "calib.yaml").unlink()
    c = rig()
    for name, values in (("intrinsics.yml", {"M1": c.K1, "D1": c.D1, "M2": c.K2, "D2": c.D2}),
                         ("extrinsics.yml", {"R": c.R, "T": c.T, "R1": c.R1, "R2": c.R2,
                                             "P1": c.P1, "P2": c.P2, "Q": c.Q})):
        fs = cv2.FileStorage(str(root / name), cv2.FILE_STORAGE_WRITE)
        for k, v in values.items():
            fs.write(k, np.asarray(v, dtype=np.float64))
        fs.release()
    seq = open_sequence(root)
    assert seq.camera == c.camera
    raw = [cv2.imread(str(root / s / "000002.png"), 0) for s in ("left", "right")]
    np.testing.assert_array_equal(seq[2].left, c.rectify_pair(*raw)[0])
