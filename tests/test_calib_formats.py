"""Other tools' calibration files: OpenCV FileStorage (stereo_calib), ROS, Kalibr.

Each fixture is written from a rig OpenCV computed (cv2.stereoRectify / cv2.fisheye),
in the layout the tool writes (OpenCV's own cv2.FileStorage writer for FileStorage),
and the parsed StereoCalibration must equal it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.formats import NoImageSizeError
from geovo.calib.rectify import stereo_rectify
from geovo.errors import DataError
from test_evaluate_cli import assert_one_line_error, run_geovo

SIZE = (752, 480)
FIELDS = ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q")


def rig(fisheye: bool = False, t_x: float = -0.11):
    """A slightly rotated, distorted rig; rectification from OpenCV."""
    K1 = np.array([[458.6, 0, 367.2], [0, 457.3, 248.4], [0, 0, 1]])
    K2 = np.array([[457.6, 0, 379.9], [0, 456.1, 255.2], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.003, -0.012, 0.0015]))[0]
    T = np.array([t_x, 0.0004, -0.0009])
    if fisheye:
        D1, D2 = [-0.01, 0.003, -0.002, 0.0005], [-0.012, 0.004, -0.001, 0.0002]
    else:
        D1, D2 = [-0.283, 0.074, 0.0002, 1.8e-05, 0.0], [-0.284, 0.074, -0.0001, -3.6e-05, 0.0]
    return stereo_rectify(K1, D1, K2, D2, R, T, SIZE, fisheye=fisheye)


def assert_same(got, want, rtol=0.0, atol=0.0, fields=FIELDS) -> None:
    for f in fields:
        np.testing.assert_allclose(getattr(got, f), getattr(want, f), rtol=rtol, atol=atol,
                                   err_msg=f)
    assert got.image_size == want.image_size and got.fisheye == want.fisheye


def write_fs(path: Path, values: dict) -> None:
    """Written by OpenCV's own FileStorage (YAML or XML by the suffix), like stereo_calib."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in values.items():
        fs.write(k, np.asarray(v, dtype=np.float64))
    fs.release()


def write_stereo_calib_pair(folder: Path, c, suffix: str = ".yml") -> tuple[Path, Path]:
    folder.mkdir(parents=True, exist_ok=True)
    intr, extr = folder / f"intrinsics{suffix}", folder / f"extrinsics{suffix}"
    write_fs(intr, {"M1": c.K1, "D1": c.D1, "M2": c.K2, "D2": c.D2})
    write_fs(extr, {"R": c.R, "T": c.T.reshape(3, 1), "R1": c.R1, "R2": c.R2, "P1": c.P1,
                    "P2": c.P2, "Q": c.Q})
    return intr, extr


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_opencv_stereo_calib_pair(tmp_path: Path, suffix: str):
    c = rig()
    intr, extr = write_stereo_calib_pair(tmp_path, c, suffix)
    # OpenCV 5 writes "%YAML 1.2" (4.x "%YAML:1.0", like the real set's reference file)
    text = intr.read_text()
    assert "!!opencv-matrix" in text if suffix == ".yml" else "<opencv_storage>" in text
    # either file of the pair finds its sibling; the sample writes no image size
    for given in (intr, extr):
        got = read_calibration(given, image_size=SIZE)
        assert_same(got, c)  # exact: FileStorage writes doubles with 17 digits
        assert got.meta["rectification"] == "from the file"
    with pytest.raises(NoImageSizeError, match="intrinsics.* records no image size"):
        read_calibration(intr)


def test_opencv_one_file_without_rectification(tmp_path: Path):
    c = rig()
    p = tmp_path / "stereo.yml"
    write_fs(p, {"M1": c.K1, "D1": c.D1, "M2": c.K2, "D2": c.D2, "R": c.R, "T": c.T})
    got = read_calibration(p, image_size=SIZE)
    assert_same(got, c)  # R1..Q recomputed with alpha 0, as `rig` did
    assert "stereoRectify alpha 0" in got.meta["rectification"]
    # half a pair is refused naming what is missing
    lone = tmp_path / "lone"
    lone.mkdir()
    write_fs(lone / "intrinsics.yml", {"M1": c.K1, "D1": c.D1, "M2": c.K2, "D2": c.D2})
    with pytest.raises(DataError, match=r"intrinsics.yml: missing field 'R' \(R T from "
                                        r"extrinsics.yml\)"):
        read_calibration(lone / "intrinsics.yml", image_size=SIZE)


def test_ros_mixed_opencv_header(tmp_path: Path):
    # ROS camera_calibration files are sometimes saved through OpenCV: %YAML:1.0 header,
    # !!opencv-matrix for some blocks, plain rows/cols/data for others.
    c = rig()
    for side, (K, D, R, P) in {"left": (c.K1, c.D1, c.R1, c.P1),
                               "right": (c.K2, c.D2, c.R2, c.P2)}.items():
        fs = cv2.FileStorage(str(tmp_path / f"{side}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", SIZE[0])
        fs.write("image_height", SIZE[1])
        fs.write("camera_name", f"stereo/{side}")
        fs.write("camera_matrix", K)
        fs.write("distortion_model", "plumb_bob")
        fs.write("distortion_coefficients", D.reshape(1, -1))
        fs.write("rectification_matrix", R)
        fs.write("projection_matrix", P)
        fs.release()
    got = read_calibration(tmp_path / "right.yaml")
    assert_same(got, c, fields=("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2"))
    assert_same(got, c, atol=1e-12, fields=("R", "T", "Q"))


def ros_block(K, D, R, P, side: str, model: str = "plumb_bob") -> dict:
    """One camera as image_pipeline's camera_calibration writes it (rows/cols/data)."""
    def m(a):
        a = np.atleast_2d(np.asarray(a, dtype=float))
        return {"rows": a.shape[0], "cols": a.shape[1], "data": a.ravel().tolist()}
    return {"image_width": SIZE[0], "image_height": SIZE[1], "camera_name": f"narrow_stereo/{side}",
            "camera_matrix": m(K), "distortion_model": model,
            "distortion_coefficients": m(np.asarray(D).reshape(1, -1)),
            "rectification_matrix": m(R), "projection_matrix": m(P)}


@pytest.mark.parametrize("fisheye", [False, True])
def test_ros_left_right_files(tmp_path: Path, fisheye: bool):
    c = rig(fisheye)
    model = "equidistant" if fisheye else "plumb_bob"
    (tmp_path / "left.yaml").write_text(yaml.safe_dump(
        ros_block(c.K1, c.D1, c.R1, c.P1, "left", model), sort_keys=False))
    (tmp_path / "right.yaml").write_text(yaml.safe_dump(
        ros_block(c.K2, c.D2, c.R2, c.P2, "right", model), sort_keys=False))
    for given in ("left.yaml", "right.yaml"):
        got = read_calibration(tmp_path / given)
        # K, D, R1, R2, P1, P2 are the file's numbers; R, T follow from R1, R2, P2
        # (R = R2^T R1, T = R2^T P2[:,3]/f) and Q from P1, P2: float round-off only.
        assert_same(got, c, fields=("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2"))
        assert_same(got, c, atol=1e-12, fields=("R", "T", "Q"))
        assert got.meta["tool"] == "ROS camera_calibration"


def test_ros_one_file_and_errors(tmp_path: Path):
    c = rig()
    p = tmp_path / "ost.yaml"
    p.write_text(yaml.safe_dump({"left": ros_block(c.K1, c.D1, c.R1, c.P1, "left"),
                                 "right": ros_block(c.K2, c.D2, c.R2, c.P2, "right")}))
    assert_same(read_calibration(p), c, atol=1e-12)
    mono = tmp_path / "mono"
    mono.mkdir()
    blk = ros_block(c.K1, c.D1, c.R1, c.P1, "")
    blk["camera_name"] = "narrow_stereo"
    (mono / "ost.yaml").write_text(yaml.safe_dump(blk))
    with pytest.raises(DataError, match="one ROS camera that is neither 'left' nor 'right'"):
        read_calibration(mono / "ost.yaml")
    (mono / "left.yaml").write_text(yaml.safe_dump(blk))
    with pytest.raises(DataError, match=r"left.yaml: the ROS left camera's file; its right "
                                        r"camera right.yaml was not found"):
        read_calibration(mono / "left.yaml")
    (mono / "right.yaml").write_text(yaml.safe_dump({**blk, "distortion_model": "fov"}))
    with pytest.raises(DataError, match="distortion_model 'fov' is not one geovo can use"):
        read_calibration(mono / "left.yaml")


def camchain(c, model: str) -> dict:
    def cam(K, D):
        return {"camera_model": "pinhole", "distortion_model": model,
                "distortion_coeffs": np.asarray(D, dtype=float).tolist(),
                "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
                "resolution": list(SIZE), "rostopic": "/cam/image_raw"}
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = c.R, c.T
    return {"cam0": cam(c.K1, c.D1), "cam1": {"T_cn_cnm1": T.tolist(), **cam(c.K2, c.D2)}}


@pytest.mark.parametrize(("model", "fisheye"), [("radtan", False), ("equidistant", True)])
def test_kalibr_camchain(tmp_path: Path, model: str, fisheye: bool):
    c = rig(fisheye)
    if not fisheye:  # Kalibr radtan has 4 coefficients (k1 k2 r1 r2): OpenCV's 4-term model
        c = stereo_rectify(c.K1, c.D1[:4], c.K2, c.D2[:4], c.R, c.T, SIZE)
    p = tmp_path / "camchain-imucam-run1.yaml"
    p.write_text(yaml.safe_dump(camchain(c, model), sort_keys=False))
    got = read_calibration(p)
    # K (fu fv pu pv), D, R, T are the file's numbers; R1..Q: OpenCV's rectification of
    # them (alpha 0 / balance 0), recomputed as `rig` did
    assert_same(got, c)
    assert got.fisheye is fisheye and got.meta["tool"] == "Kalibr camchain"
    # the rectified pair of a fisheye rig uses cv2.fisheye's maps
    if fisheye:
        m1 = cv2.fisheye.initUndistortRectifyMap(c.K1, c.D1, c.R1, c.P1, SIZE, cv2.CV_16SC2)
        img = cv2.GaussianBlur(np.random.default_rng(1).integers(0, 255, SIZE[::-1], np.uint8),
                               (9, 9), 3)
        np.testing.assert_array_equal(got.rectify_pair(img, img)[0],
                                      cv2.remap(img, *m1, cv2.INTER_LINEAR))
    # geovo's own file keeps the model
    write_calibration(tmp_path / "back.yaml", got)
    assert_same(read_calibration(tmp_path / "back.yaml"), c)


def test_kalibr_refusals(tmp_path: Path):
    c = rig()
    data = camchain(stereo_rectify(c.K1, c.D1[:4], c.K2, c.D2[:4], c.R, c.T, SIZE), "radtan")
    p = tmp_path / "camchain.yaml"
    p.write_text(yaml.safe_dump({**data, "cam0": {**data["cam0"], "camera_model": "omni"}}))
    with pytest.raises(DataError, match="cam0: camera_model 'omni'; geovo reads Kalibr's "
                                        "pinhole"):
        read_calibration(p)
    p.write_text(yaml.safe_dump({"cam0": data["cam0"]}))
    with pytest.raises(DataError, match="cam0 only; a stereo rig needs cam1"):
        read_calibration(p)


def test_cli_compare_reads_other_tools(tmp_path: Path):
    c = rig()
    intr, _ = write_stereo_calib_pair(tmp_path / "cv", c)
    write_calibration(tmp_path / "geovo.yaml", c)
    r = run_geovo("calibrate", "--compare", intr, tmp_path / "geovo.yaml")
    assert r.returncode == 0, r.stderr
    # the same rig: every difference is 0 (the size comes from the geovo file)
    rows = {ln[:20].strip(): ln for ln in r.stdout.splitlines()}
    assert rows["rotation R_a^T R_b"].split()[3] == "0.00000"
    assert float(rows["left fx [px]"].split()[-2]) == 0.0
    # neither records a size: one line that says so
    r = run_geovo("calibrate", "--compare", intr, tmp_path / "cv" / "extrinsics.yml")
    assert_one_line_error(r, "records no image size")
