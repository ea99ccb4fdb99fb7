"""Stereo calibration on rendered chessboard photos of a rig whose geometry is known.

The board is drawn with an exact homography H = K [r1 r2 t] (2x supersampled,
then area-averaged), so the calibration must recover K, R = I and T = (-b, 0, 0).
Also the command-line errors: unreadable image, missing right image, board never
found, mixed sizes, a calibration file with a missing field.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from geovo.calib.calibfile import read_calibration
from geovo.calib.calibrate import calibrate_stereo, find_pairs
from geovo.calib.compare import compare_calibrations
from geovo.errors import CalibrationError, DataError

W, H = 640, 480
F_PX = 500.0
K_TRUE = np.array([[F_PX, 0, 319.5], [0, F_PX, 239.5], [0, 0, 1]])
BASELINE = 3.0  # squares
COLS, ROWS = 9, 6  # inner corners
TEX_PX = 48  # texture pixels per square


def board_texture() -> np.ndarray:
    """(COLS+1)x(ROWS+1) squares with a one-square white margin."""
    tex = np.full(((ROWS + 3) * TEX_PX, (COLS + 3) * TEX_PX), 235, np.uint8)
    for i in range(ROWS + 1):
        for j in range(COLS + 1):
            if (i + j) % 2 == 0:
                y0, x0 = (i + 1) * TEX_PX, (j + 1) * TEX_PX
                tex[y0 : y0 + TEX_PX, x0 : x0 + TEX_PX] = 20
    return tex


def render(K: np.ndarray, R: np.ndarray, t: np.ndarray, tex: np.ndarray) -> np.ndarray:
    """Image of the board plane (z = 0, inner corner (0,0) at the origin, unit squares)."""
    # Texture pixel centres are integers; square edges at k*TEX_PX - 0.5. Inner corner (0,0)
    # is the edge at texture coordinate 2*TEX_PX - 0.5.
    a = np.array([[1 / TEX_PX, 0, 0.5 / TEX_PX - 2], [0, 1 / TEX_PX, 0.5 / TEX_PX - 2], [0, 0, 1]])
    up = np.array([[2, 0, 0.5], [0, 2, 0.5], [0, 0, 1.0]])  # 1x pixel u -> 2x pixel 2u + 0.5
    h = up @ K @ np.column_stack([R[:, 0], R[:, 1], t]) @ a
    big = cv2.warpPerspective(tex, h, (2 * W, 2 * H), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    return cv2.resize(big, (W, H), interpolation=cv2.INTER_AREA)


def board_poses(n: int = 12) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(3)
    poses = []
    for _ in range(n):
        angles = rng.uniform([-30, -30, -15], [30, 30, 15])
        R = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
        z = rng.uniform(13, 19)
        # Keep the board inside both images: the right camera sees it shifted by f b / z.
        centre = np.array([rng.uniform(-2.5, 0.5) * z / 12, rng.uniform(-1.5, 1.5) * z / 12, z])
        centre[0] += BASELINE / 2
        t = centre - R @ np.array([(COLS - 1) / 2, (ROWS - 1) / 2, 0])
        poses.append((R, t))
    return poses


def circles_texture() -> np.ndarray:
    """COLS x ROWS black dots, unit spacing, radius 0.3; dot (j, i) at board point (j, i)."""
    tex = np.full(((ROWS + 3) * TEX_PX, (COLS + 3) * TEX_PX), 235, np.uint8)
    for i in range(ROWS):
        for j in range(COLS):
            # centre at texture coordinate (x + 2) * TEX_PX - 0.5 (see render), 1/16 px units
            centre = (int(((j + 2) * TEX_PX - 0.5) * 16), int(((i + 2) * TEX_PX - 0.5) * 16))
            cv2.circle(tex, centre, int(0.3 * TEX_PX * 16), 20, -1, cv2.LINE_AA, shift=4)
    return tex


def write_board_set(folder: Path, n: int = 12, tex: np.ndarray | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    tex = board_texture() if tex is None else tex
    t_rl = np.array([-BASELINE, 0, 0])  # x_right = x_left + T (R = I)
    for k, (R, t) in enumerate(board_poses(n)):
        cv2.imwrite(str(folder / f"left{k + 1:02d}.png"), render(K_TRUE, R, t, tex))
        cv2.imwrite(str(folder / f"right{k + 1:02d}.png"), render(K_TRUE, R, t + t_rl, tex))


@pytest.fixture(scope="module")
def board_set(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("boards") / "set"
    write_board_set(folder)
    return folder


@pytest.fixture(scope="module")
def result(board_set: Path):
    return calibrate_stereo(board_set, (COLS, ROWS), square=1.0)


def test_recovers_known_rig(result):
    c = result.calibration
    assert not result.skipped and len(result.used) == 12
    # Noise-free renders: corner error ~0.05 px, so the RMS must be far below 0.2 px.
    assert result.rms_px < 0.2
    for K in (c.K1, c.K2):
        # 12 views at 13-19 squares: f and the principal point to well within 0.5 %.
        np.testing.assert_allclose(K[[0, 1], [0, 1]], [F_PX, F_PX], rtol=5e-3)
        np.testing.assert_allclose(K[:2, 2], K_TRUE[:2, 2], atol=3.0)
    np.testing.assert_allclose(c.T, [-BASELINE, 0, 0], atol=0.02 * BASELINE)
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(c.R).as_rotvec())) < 0.2
    cam = c.camera
    assert cam.baseline_m == pytest.approx(BASELINE, rel=0.01)
    assert (cam.width_px, cam.height_px) == (W, H)


def test_rectified_rows_agree(result, board_set: Path):
    """Corners of one pair, mapped through each camera's rectification, share their row."""
    c = result.calibration
    pair = find_pairs(board_set)[0]
    from geovo.calib.calibrate import detect_board

    pl = detect_board(cv2.imread(str(pair.left), 0), (COLS, ROWS), "chessboard")
    pr = detect_board(cv2.imread(str(pair.right), 0), (COLS, ROWS), "chessboard")
    ul = cv2.undistortPoints(pl, c.K1, c.D1, R=c.R1, P=c.P1).reshape(-1, 2)
    ur = cv2.undistortPoints(pr, c.K2, c.D2, R=c.R2, P=c.P2).reshape(-1, 2)
    assert np.max(np.abs(ul[:, 1] - ur[:, 1])) < 0.2
    # and the disparity is f b / Z > 0 (right image shifted left)
    assert np.all(ul[:, 0] - ur[:, 0] > 0)


def test_few_pairs_warn_and_not_found_are_skipped(tmp_path: Path):
    folder = tmp_path / "few"
    write_board_set(folder, n=6)
    blank = np.full((H, W), 128, np.uint8)
    cv2.imwrite(str(folder / "left07.png"), blank)
    cv2.imwrite(str(folder / "right07.png"), blank)
    res = calibrate_stereo(folder, (COLS, ROWS))
    assert [p.name for p, _ in res.skipped] == ["left07"]
    assert any("only 6 usable pairs" in w for w in res.warnings)


def test_board_never_found(tmp_path: Path):
    folder = tmp_path / "set"
    write_board_set(folder, n=3)
    with pytest.raises(CalibrationError, match="5x4 found in 0 of 3 pairs"):
        calibrate_stereo(folder, (5, 4))


def test_circle_grid(tmp_path: Path):
    folder = tmp_path / "circles"
    write_board_set(folder, n=10, tex=circles_texture())
    res = calibrate_stereo(folder, (COLS, ROWS), pattern="circles")
    assert len(res.used) == 10
    # A dot's image centroid is not the projected centre under perspective (~0.1 px here),
    # so allow 1 % on f and baseline.
    assert res.calibration.K1[0, 0] == pytest.approx(F_PX, rel=0.01)
    assert res.calibration.camera.baseline_m == pytest.approx(BASELINE, rel=0.01)


def test_compare_rotation_and_baseline(result):
    c = result.calibration
    rot = Rotation.from_euler("y", 0.5, degrees=True).as_matrix()
    from dataclasses import replace

    from geovo.calib.rectify import stereo_rectify

    other = stereo_rectify(c.K1, c.D1, c.K2, c.D2, rot @ c.R, 1.1 * c.T, c.image_size)
    diff = compare_calibrations(c, other)
    assert diff.rotation_deg == pytest.approx(0.5, abs=1e-9)
    rows = {name: (a, b) for name, a, b in diff.rows}
    assert rows["baseline"][1] / rows["baseline"][0] == pytest.approx(1.1, rel=1e-6)
    assert replace(c).camera == c.camera


# ------------------------------------------------------------------ command line


def run_geovo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "geovo", *args], capture_output=True, text=True, timeout=300
    )


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 1, r.stdout + r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.splitlines()
    errors = [ln for ln in lines if ln.startswith("geovo: error:")]
    assert len(errors) == 1 and errors[0] == lines[-1], r.stderr
    assert not [ln for ln in lines if not ln.startswith("geovo: ")], r.stderr
    for n in needles:
        assert n in errors[0], errors[0]


def test_cli_calibrate_writes_file_and_figure(board_set: Path, tmp_path: Path):
    out = tmp_path / "rig.yaml"
    r = run_geovo("calibrate", str(board_set), "--board", "9x6", "--square", "1", "--out",
                  str(out))
    assert r.returncode == 0, r.stderr
    assert "RMS reprojection error" in r.stdout and "left12" in r.stdout
    calib = read_calibration(out)
    assert calib.camera.baseline_m == pytest.approx(BASELINE, rel=0.01)
    fig = cv2.imread(str(tmp_path / "rig_rectified.png"))
    assert fig.shape == (H, 2 * W, 3)
    r = run_geovo("calibrate", "--compare", str(out), str(out))
    assert r.returncode == 0 and "rotation" in r.stdout


def test_cli_unreadable_image(board_set: Path, tmp_path: Path):
    folder = tmp_path / "set"
    write_board_set(folder, n=3)
    (folder / "left02.png").write_bytes(b"\x89PNG broken")
    r = run_geovo("calibrate", str(folder), "--board", "9x6")
    assert_one_line_error(r, "left02.png", "cannot decode")


def test_cli_missing_right_image(tmp_path: Path):
    folder = tmp_path / "set"
    write_board_set(folder, n=3)
    (folder / "right03.png").unlink()
    r = run_geovo("calibrate", str(folder), "--board", "9x6")
    assert_one_line_error(r, "right03.png", "right image missing")


def test_cli_board_never_found(tmp_path: Path):
    folder = tmp_path / "set"
    write_board_set(folder, n=3)
    r = run_geovo("calibrate", str(folder), "--board", "7x3")
    assert_one_line_error(r, str(folder), "7x3 found in 0 of 3 pairs")


def test_cli_mixed_image_sizes(tmp_path: Path):
    folder = tmp_path / "set"
    write_board_set(folder, n=3)
    img = cv2.imread(str(folder / "right02.png"), 0)
    cv2.imwrite(str(folder / "right02.png"), cv2.resize(img, (320, 240)))
    r = run_geovo("calibrate", str(folder), "--board", "9x6")
    assert_one_line_error(r, "right02.png", "320x240", "640x480")


def test_cli_calibration_missing_field(result, tmp_path: Path):
    from geovo.calib.calibfile import write_calibration

    good = tmp_path / "good.yaml"
    write_calibration(good, result.calibration)
    data = yaml.safe_load(good.read_text())
    del data["P2"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(DataError, match="bad.yaml: missing field 'P2'"):
        read_calibration(bad)
    pairs = tmp_path / "pairs"
    write_board_set(pairs, n=1)
    r = run_geovo("rectify", str(pairs), "--calib", str(bad), "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "bad.yaml", "missing field 'P2'")
    del data["rectified"]["baseline_m"]
    bad.write_text(yaml.safe_dump(data | {"P2": result.calibration.P2.tolist()}))
    r = run_geovo("rectify", str(pairs), "--calib", str(bad), "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "bad.yaml", "rectified.baseline_m")


def test_cli_rectify_folder(result, tmp_path: Path):
    from geovo.calib.calibfile import write_calibration

    calib_path = tmp_path / "rig.yaml"
    write_calibration(calib_path, result.calibration)
    pairs = tmp_path / "pairs"
    write_board_set(pairs, n=2)
    out = tmp_path / "rect"
    r = run_geovo("rectify", str(pairs), "--calib", str(calib_path), "--out", str(out))
    assert r.returncode == 0, r.stderr
    got = cv2.imread(str(out / "left" / "01.png"), cv2.IMREAD_UNCHANGED)
    assert sorted(p.name for p in (out / "right").iterdir()) == ["01.png", "02.png"]
    want, _ = result.calibration.rectify_pair(cv2.imread(str(pairs / "left01.png"), 0),
                                              cv2.imread(str(pairs / "right01.png"), 0))
    np.testing.assert_array_equal(got, want)
    # With a timestamps file the output is a plain sequence that opens directly.
    (pairs / "frame_times.txt").write_text("0.0\n0.5\n")
    r = run_geovo("rectify", str(pairs), "--calib", str(calib_path), "--out", str(out))
    assert r.returncode == 0, r.stderr
    from geovo.io.datasets import open_sequence

    seq = open_sequence(out)
    assert len(seq) == 2 and seq.camera == result.calibration.camera
    np.testing.assert_array_equal(seq[0].left, want)


def test_cli_swapped_sides_need_swap(board_set: Path, tmp_path: Path):
    folder = tmp_path / "swapped"
    folder.mkdir()
    for k in range(1, 11):  # files named the wrong way round
        (folder / f"left{k:02d}.png").write_bytes((board_set / f"right{k:02d}.png").read_bytes())
        (folder / f"right{k:02d}.png").write_bytes((board_set / f"left{k:02d}.png").read_bytes())
    r = run_geovo("calibrate", str(folder), "--out", str(tmp_path / "s.yaml"))
    assert_one_line_error(r, "rerun with --swap")
    assert not (tmp_path / "s.yaml").exists()
    r = run_geovo("calibrate", str(folder), "--swap", "--out", str(tmp_path / "s.yaml"))
    assert r.returncode == 0, r.stderr
    assert read_calibration(tmp_path / "s.yaml").camera.baseline_m == pytest.approx(BASELINE,
                                                                                    rel=0.01)
