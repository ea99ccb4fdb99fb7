"""Stereo calibration on the real board sets in $GEOVO_DATA/calibration.

Each set is calibrated once per module (detection dominates: ~0.1 s per image).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from geovo.calib.calibrate import CalibrationFlags, calibrate_stereo, find_pairs

BOARD = (9, 6)


@pytest.fixture(scope="module")
def opencv_result():
    from conftest import require_data

    return calibrate_stereo(require_data("calibration", "opencv-chessboard-9x6"), BOARD)


def read_opencv_yml(path: Path, *names: str) -> list[np.ndarray]:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        return [fs.getNode(n).mat() for n in names]
    finally:
        fs.release()


def test_opencv_set_all_pairs_and_rms(opencv_result):
    assert len(opencv_result.used) == 13 and not opencv_result.skipped
    assert opencv_result.rms_px < 0.5
    assert len(opencv_result.per_view_px) == 13
    # RMS over both cameras can never exceed the worst per-view RMS.
    assert opencv_result.rms_px <= max(max(v) for v in opencv_result.per_view_px.values())


def test_opencv_set_rectified_rows(opencv_result, calib_data: Path):
    """Board corners of every pair land on the same rectified row (sub-pixel)."""
    from geovo.calib.calibrate import detect_board

    c = opencv_result.calibration
    dys = []
    for pair in find_pairs(calib_data / "opencv-chessboard-9x6"):
        pl = detect_board(cv2.imread(str(pair.left), 0), BOARD, "chessboard")
        pr = detect_board(cv2.imread(str(pair.right), 0), BOARD, "chessboard")
        ul = cv2.undistortPoints(pl, c.K1, c.D1, R=c.R1, P=c.P1).reshape(-1, 2)
        ur = cv2.undistortPoints(pr, c.K2, c.D2, R=c.R2, P=c.P2).reshape(-1, 2)
        dys.append(ul[:, 1] - ur[:, 1])
    dy = np.abs(np.concatenate(dys))
    # Stereo RMS 0.36 px mixes x and y over both images; row residuals stay of that order.
    assert np.median(dy) < 0.3 and np.percentile(dy, 95) < 1.0


@pytest.fixture(scope="module")
def ximea_result():
    from conftest import require_data

    folder = require_data("calibration", "ximea-chessboard-9x6")
    # The set's own D1/D2 have p1 = p2 = 0 and k4 = k5 = 0 beside the rational terms: it was
    # made with zero tangential distortion and K4/K5 fixed, like OpenCV's stereo_calib sample.
    flags = CalibrationFlags(fix_aspect_ratio=True, same_focal_length=True, rational_model=True,
                             zero_tangent_dist=True, fix_k=(4, 5))
    # alpha = 1 reproduces the set's P1 from its own K, D, R, T (checked below).
    return calibrate_stereo(folder, BOARD, square=1.0, flags=flags, alpha=1.0), folder


def test_ximea_matches_reference(ximea_result):
    result, folder = ximea_result
    assert len(result.used) == 25
    ref_k1, ref_d1, ref_k2, ref_d2 = read_opencv_yml(folder / "intrinsics.yml", "M1", "D1",
                                                     "M2", "D2")
    ref_r, ref_t, ref_p1, ref_p2 = read_opencv_yml(folder / "extrinsics.yml", "R", "T", "P1",
                                                   "P2")
    # The reference P1 is what stereoRectify(alpha=1) gives for the reference K, D, R, T.
    r = cv2.stereoRectify(ref_k1, ref_d1, ref_k2, ref_d2, (640, 512), ref_r, ref_t,
                          flags=cv2.CALIB_ZERO_DISPARITY, alpha=1)
    assert r[2][0, 0] == pytest.approx(ref_p1[0, 0], rel=1e-3)

    c = result.calibration
    assert c.P1[0, 0] == pytest.approx(ref_p1[0, 0], rel=0.01)
    assert c.K1[0, 0] == pytest.approx(ref_k1[0, 0], rel=0.01)
    # Baseline: the set stores T in its author's unit, |T| = 92.05, and ours is in squares
    # (3.836). The ratio is 24.00, i.e. 24 mm squares; the square size itself is not recorded.
    ref_baseline = abs(ref_p2[0, 3] / ref_p2[0, 0])
    assert abs(c.rectified_baseline) * 24.0 == pytest.approx(ref_baseline, rel=0.01)
    # Same sign convention as the reference: its 'right' camera sits at -x of the 'left' one.
    assert np.sign(c.T[0]) == np.sign(ref_t[0, 0])
    ang = np.degrees(np.arccos(np.clip((np.trace(c.R.T @ ref_r) - 1) / 2, -1, 1)))
    assert ang < 0.5
