"""KITTI raw extract form: a distorted, unsynchronised drive built from KITTI 06 frames.

The rectified KITTI 06 images are warped into raw camera images with a known K,
D (plumb-bob) and R_rect through OpenCV (for every raw pixel, undistortPoints
gives its rectified position: the inverse of the map geovo must build). geovo
must rectify them back from calib_cam_to_cam.txt alone.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo import metrics
from geovo.io.datasets import StereoSequence, open_sequence
from geovo.io.datasets.kitti_odometry import KittiOdometrySequence
from geovo.io.datasets.kitti_raw import KittiRawSequence, UnpairedFramesWarning
from geovo.types import Trajectory
from geovo.vo.config import VOConfig
from geovo.vo.pipeline import run_vo

N_FRAMES = 51
DROPPED_RIGHT = 7  # the right camera "missed" this frame
RAW_SIZE = (1300, 430)
K = {"00": np.array([[720.0, 0, 655.0], [0, 716.0, 212.0], [0, 0, 1]]),
     "01": np.array([[724.0, 0, 648.0], [0, 719.0, 219.0], [0, 0, 1]])}
D = {"00": np.array([-0.30, 0.12, 1.5e-3, -8e-4, -0.02]),
     "01": np.array([-0.28, 0.10, -1.0e-3, 6e-4, -0.015])}
R = {"00": Rotation.from_rotvec([0.010, -0.008, 0.005]).as_matrix(),
     "01": Rotation.from_rotvec([-0.006, 0.012, -0.004]).as_matrix()}


def _raw_map(cam: str, p_rect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every raw pixel, where it lies in the rectified image (OpenCV undistortPoints)."""
    w, h = RAW_SIZE
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    # Iterate to convergence: the default 5 iterations leave ~0.1 px at the corners.
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
    rect_pts = cv2.undistortPoints(pts, K[cam], D[cam], None, R[cam], p_rect[:3, :3], crit)
    return (rect_pts[:, 0, 0].reshape(h, w).astype(np.float32),
            rect_pts[:, 0, 1].reshape(h, w).astype(np.float32))


def _line(key: str, m: np.ndarray) -> str:
    return f"{key}: " + " ".join(f"{x:.12e}" for x in np.ravel(m)) + "\n"


def _stamp(t: datetime) -> str:
    return t.strftime("%Y-%m-%d %H:%M:%S.%f") + "000"


@pytest.fixture(scope="module")
def extract_drive(tmp_path_factory, request) -> tuple[Path, KittiOdometrySequence]:
    from conftest import require_data

    src = KittiOdometrySequence(require_data("kitti-odometry", "06"))
    p0 = np.loadtxt(src.root / "calib.txt", usecols=range(1, 13), max_rows=1).reshape(3, 4)
    p1 = np.loadtxt(src.root / "calib.txt", usecols=range(1, 13), skiprows=1,
                    max_rows=1).reshape(3, 4)
    date = tmp_path_factory.mktemp("raw") / "2011_10_03"
    drive = date / "2011_10_03_drive_0006_extract"
    t0 = datetime(2011, 10, 3, 12, 0, 0, tzinfo=UTC)
    jitter = np.random.default_rng(1).uniform(-0.004, 0.004, N_FRAMES)
    for cam, p in (("00", p0), ("01", p1)):
        mx, my = _raw_map(cam, p)
        (drive / f"image_{cam}" / "data").mkdir(parents=True)
        stamps = []
        for i in range(N_FRAMES):
            if cam == "01" and i == DROPPED_RIGHT:
                continue
            left, right = src.load_pair(i)
            raw = cv2.remap(left if cam == "00" else right, mx, my, cv2.INTER_CUBIC)
            # extract drives number files by their own camera: the names do not pair
            name = f"{len(stamps):010d}.png"
            cv2.imwrite(str(drive / f"image_{cam}" / "data" / name), raw)
            dt = src.timestamps_s[i] + (jitter[i] if cam == "01" else 0.0)
            stamps.append(_stamp(t0 + timedelta(seconds=float(dt))))
        (drive / f"image_{cam}" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    w, h = 1226, 370
    text = "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
    for cam, p in (("00", p0), ("01", p1)):
        text += (_line(f"S_{cam}", RAW_SIZE) + _line(f"K_{cam}", K[cam]) + _line(f"D_{cam}", D[cam])
                 + _line(f"R_{cam}", np.eye(3)) + _line(f"T_{cam}", np.zeros(3))
                 + _line(f"S_rect_{cam}", [w, h]) + _line(f"R_rect_{cam}", R[cam])
                 + _line(f"P_rect_{cam}", p))
    (date / "calib_cam_to_cam.txt").write_text(text)
    return drive, src


class _Subset(StereoSequence):
    """The original KITTI 06 frames without the one the extract drive lost."""

    def __init__(self, src: KittiOdometrySequence, keep: np.ndarray) -> None:
        self.src, self.keep = src, keep
        gt = Trajectory(src.ground_truth.poses[keep], src.timestamps_s[keep])
        super().__init__("subset", src.camera, src.timestamps_s[keep], gt)

    def _load_pair(self, i):
        return self.src.load_pair(int(self.keep[i]))


_LK = {"winSize": (15, 15), "maxLevel": 3,
       "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 0.001)}


def _stereo_dy(left: np.ndarray, right: np.ndarray) -> tuple[float, float]:
    """(median |dy|, median dy) of sub-pixel corners tracked left -> right (LK, checked back)."""
    p = cv2.goodFeaturesToTrack(left, 1500, 0.01, 6)
    q, st, _ = cv2.calcOpticalFlowPyrLK(left, right, p, None, **_LK)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(right, left, q, None, **_LK)
    d = (q - p)[:, 0]
    ok = (st[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - p, axis=2)[:, 0] < 0.05)
    ok &= (d[:, 0] < 0.5) & (d[:, 0] > -200)  # a right image point lies left of its match
    assert ok.sum() > 100
    return float(np.median(np.abs(d[ok, 1]))), float(np.median(d[ok, 1]))


def _shift_px(a: np.ndarray, b: np.ndarray) -> float:
    """Median |displacement| of corners tracked from image a to image b (same camera)."""
    p = cv2.goodFeaturesToTrack(a, 1500, 0.01, 6)
    q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, **_LK)
    return float(np.median(np.linalg.norm((q - p)[st[:, 0] == 1, 0], axis=1)))


def test_extract_form_detected_paired_and_rectified(extract_drive):
    drive, src = extract_drive
    with pytest.warns(UnpairedFramesWarning,
                      match=rf"left \(image_00\) frame\(s\) {DROPPED_RIGHT}$"):
        seq = open_sequence(drive)
    assert isinstance(seq, KittiRawSequence) and seq.form == "extract"
    assert len(seq) == N_FRAMES - 1
    assert (seq.camera.width_px, seq.camera.height_px) == (1226, 370)
    assert seq.camera.f_px == src.camera.f_px
    assert seq.camera.baseline_m == pytest.approx(src.camera.baseline_m, rel=1e-12)
    # frame times are the left stamps (written to the microsecond)
    keep = np.delete(np.arange(N_FRAMES), DROPPED_RIGHT)
    np.testing.assert_allclose(seq.timestamps_s, src.timestamps_s[keep] - src.timestamps_s[0],
                               atol=1e-6)
    left, right = seq.load_pair(3)
    orig_left, orig_right = src.load_pair(3)
    assert left.shape == (370, 1226)
    # Geometry comes back: features sit where they were in KITTI's own rectified images.
    # OpenCV's fixed-point maps quantise to 1/32 px; LK on two interpolated copies adds a
    # few hundredths, so 0.1 px is a wide bound (a missing R_rect gives ~9 px, a missing D
    # several px).
    assert _shift_px(orig_left, left) < 0.1 and _shift_px(orig_right, right) < 0.1
    # Rows agree between left and right. The issue's bound is 0.3 px; KITTI 06's own
    # images measure a median |dy| of ~0.33 px with this tracker (a -0.15..-0.3 px row
    # offset of far points and LK noise), so |dy| can only be compared with the source:
    # rectification may add at most 0.05 px, and the systematic row offset (median of
    # the signed dy) must be below 0.3 px.
    dy_abs, dy_med = _stereo_dy(left, right)
    src_abs, src_med = _stereo_dy(orig_left, orig_right)
    raw_abs, _ = _stereo_dy(*(cv2.imread(str(drive / f"image_0{c}/data/0000000003.png"), 0)
                              for c in (0, 1)))
    print(f"median |dy|: rectified back {dy_abs:.3f} px, KITTI 06 {src_abs:.3f} px, "
          f"raw {raw_abs:.3f} px; median dy {dy_med:.3f} / {src_med:.3f} px")
    assert dy_abs < src_abs + 0.05 and abs(dy_med) < 0.3
    assert raw_abs > 1.0  # the check can fail: unrectified images are far off


def test_extract_vo_matches_original_rpe(extract_drive):
    drive, src = extract_drive
    with pytest.warns(UnpairedFramesWarning):
        seq = open_sequence(drive)
    keep = np.delete(np.arange(N_FRAMES), DROPPED_RIGHT)
    orig = _Subset(src, keep)
    cfg = VOConfig()
    gt = orig.ground_truth
    rpe = {}
    for name, s in (("original", orig), ("extract", seq)):
        traj = run_vo(s, cfg).trajectory
        rpe[name] = metrics.rpe_percent(gt, traj, delta_frames=10).translation_percent.mean
    print(f"RPE original {rpe['original']:.3f} %, rectified extract {rpe['extract']:.3f} %")
    assert abs(rpe["extract"] - rpe["original"]) <= 0.10 * rpe["original"]
