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


# ---- the set's own reference file, and a --swap calibration used end to end (issue 19) ----

XIMEA_FLAGS = ("--rational-model", "--same-focal-length", "--fix-aspect-ratio",
               "--zero-tangent-dist", "--fix-k", "4,5", "--alpha", "1")


def test_ximea_reference_file_loads():
    """OpenCV's FileStorage (%YAML:1.0, !!opencv-matrix) pair, read as cv2.FileStorage does."""
    from conftest import require_data
    from geovo.calib.calibfile import read_calibration

    folder = require_data("calibration", "ximea-chessboard-9x6")
    c = read_calibration(folder / "intrinsics.yml", image_size=(640, 512))
    ref = read_opencv_yml(folder / "intrinsics.yml", "M1", "D1", "M2", "D2") + read_opencv_yml(
        folder / "extrinsics.yml", "R", "T", "R1", "R2", "P1", "P2", "Q")
    for name, want in zip(("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"), ref,
                          strict=True):
        np.testing.assert_array_equal(getattr(c, name), want.reshape(getattr(c, name).shape))
    # 14 stored coefficients, of which the rational model's 8 (k1 k2 p1 p2 k3 k4 k5 k6)
    assert c.D1.size == 14 and not c.D1[8:].any()
    assert c.image_size == (640, 512) and c.meta["rectification"] == "from the file"


@pytest.fixture(scope="module")
def ximea_swapped(tmp_path_factory):
    """`geovo calibrate --swap` on 12 of the 25 pairs (the set's files are named the other
    way round: without --swap the baseline comes out negative)."""
    from conftest import require_data
    from test_evaluate_cli import run_geovo

    folder = require_data("calibration", "ximea-chessboard-9x6")
    tmp = tmp_path_factory.mktemp("ximea")
    sub = tmp / "pairs"
    sub.mkdir()
    for k in range(1, 13):
        for side in ("left", "right"):
            (sub / f"{side}{k:02d}.jpg").symlink_to(folder / f"{side}{k:02d}.jpg")
    out = tmp / "swapped.yaml"
    r = run_geovo("calibrate", sub, "--swap", *XIMEA_FLAGS, "--out", out)
    assert r.returncode == 0, r.stderr
    return folder, sub, out


def test_ximea_compare_with_reference(ximea_swapped):
    from test_evaluate_cli import run_geovo

    folder, _, ours = ximea_swapped
    r = run_geovo("calibrate", "--compare", folder / "intrinsics.yml", ours)
    assert r.returncode == 0, r.stderr
    print(r.stdout)
    rows = {ln[:20].strip(): ln.split() for ln in r.stdout.splitlines()}
    # the same cameras in the same order (ours exchanged back): fx within 1 %, the rig's
    # rotation and baseline direction within 0.5 deg (ours is 12 pairs, theirs 25)
    assert abs(float(rows["left fx [px]"][-1])) < 1.0
    assert abs(float(rows["right fx [px]"][-1])) < 1.0
    assert float(rows["rotation R_a^T R_b"][3]) < 0.5
    assert float(rows["T direction angle"][3]) < 0.5
    assert "was made with --swap" in r.stdout
    # theirs is in the author's unit (24 mm squares), ours in squares
    assert float(rows["baseline"][1]) / float(rows["baseline"][2]) == pytest.approx(24.0,
                                                                                   rel=0.01)


def _corners(img: np.ndarray) -> np.ndarray | None:
    ok, c = cv2.findChessboardCorners(img, BOARD)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
    return cv2.cornerSubPix(img, c, (5, 5), (-1, -1), crit).reshape(-1, 2)


def test_rectify_honours_swapped(ximea_swapped, tmp_path: Path):
    from geovo.calib.calibfile import read_calibration
    from test_evaluate_cli import run_geovo

    _, sub, calib = ximea_swapped
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for k in (1, 5, 9):  # three pairs to rectify
        for side in ("left", "right"):
            (pairs / f"{side}{k:02d}.jpg").symlink_to((sub / f"{side}{k:02d}.jpg").resolve())
    out = tmp_path / "rect"
    r = run_geovo("rectify", pairs, "--calib", calib, "--out", out)
    assert r.returncode == 0, r.stderr
    assert "swapped calibration" in r.stdout
    dy, disp = [], []
    for k in (1, 5, 9):
        cl = _corners(cv2.imread(str(out / "left" / f"{k:02d}.png"), 0))
        cr = _corners(cv2.imread(str(out / "right" / f"{k:02d}.png"), 0))
        assert cl is not None and cr is not None
        dy.append(cl[:, 1] - cr[:, 1])
        disp.append(cl[:, 0] - cr[:, 0])
    dy, disp = np.concatenate(dy), np.concatenate(disp)
    print(f"rectified row difference: max {np.abs(dy).max():.3f} px, disparity "
          f"{disp.min():.1f}..{disp.max():.1f} px")
    # stereo RMS ~0.17 px: the same corner's rows agree to well under half a pixel
    assert np.abs(dy).max() < 0.5
    assert disp.min() > 0  # the board is in front of the rig: positive disparities
    # the output is an ordinary (unswapped, rectified) plain folder
    back = read_calibration(out / "calib.yaml")
    assert back.swapped is False
    # what rectify did before: the files in their named order (camera 1 = 'left' file);
    # the rows are tens of pixels apart, so this test can tell the two apart
    c = read_calibration(calib)
    left, right = (cv2.imread(str(pairs / f"{s}01.jpg"), 0) for s in ("left", "right"))
    wl, wr = c.rectify_pair(left, right)
    bl, br = _corners(wl), _corners(wr)
    assert bl is not None and br is not None
    assert np.abs(bl[:, 1] - br[:, 1]).min() > 5.0  # measured: 47..58 px on this pair
