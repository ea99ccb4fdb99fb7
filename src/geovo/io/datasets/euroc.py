"""Reader for EuRoC MAV sequences (`mav0/cam0`, `mav0/cam1`): rectified on the fly.

EuRoC images are raw (radial-tangential distortion, cameras not row-aligned),
so the reader builds a `StereoCalibration` from the two `sensor.yaml` files and
rectifies every pair with OpenCV. `T_BS` maps sensor coordinates into the body
(IMU) frame, p_B = T_BS p_S, hence p_cam1 = inv(T_BS1) T_BS0 p_cam0, which is
OpenCV's (R, T) from camera 0 to camera 1; lengths are metres.

Times: camera timestamps are nanoseconds; `timestamps_s` counts seconds from
the first stereo frame (`t0_s` holds that frame's absolute time), and the
ground truth uses the same origin. Ground truth: `groundtruth_tum.txt`
(body pose in the world frame, TUM `t tx ty tz qx qy qz qw`) when present,
mapped to the left rectified camera: T_W_rect = T_WB T_B_cam0 [R1^T | 0]
(R1 rotates cam0 coordinates into rectified ones: p_rect = R1 p_cam0).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from geovo.calib.rectify import StereoCalibration, stereo_rectify
from geovo.errors import DataError
from geovo.io.datasets.base import StereoSequence, read_gray_pair
from geovo.io.poses import read_tum_trajectory
from geovo.io.text import read_text
from geovo.types import Trajectory

GT_FILES = ("groundtruth_tum.txt", "mav0/state_groundtruth_estimate0/groundtruth_tum.txt")


def euroc_root(path: Path) -> Path | None:
    """The `mav0` folder of a sequence (given the sequence folder or mav0 itself)."""
    for cand in (path / "mav0", path):
        if (cand / "cam0" / "data.csv").is_file() and (cand / "cam1" / "data.csv").is_file():
            return cand
    return None


def read_sensor_yaml(path: Path) -> dict:
    """Camera `sensor.yaml`: intrinsics, radtan distortion, resolution, T_BS (4x4)."""
    if not path.is_file():
        raise DataError(f"{path}: EuRoC camera sensor.yaml not found")
    text = read_text(path, "EuRoC sensor.yaml")
    # OpenCV-style "%YAML:1.0" is not a valid YAML directive for PyYAML.
    lines = [ln for ln in text.splitlines() if not ln.startswith("%YAML")]
    try:
        data = yaml.safe_load("\n".join(lines))
    except yaml.YAMLError:
        raise DataError(f"{path}: not readable as YAML") from None
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a mapping of sensor fields")

    def field(name: str, n: int) -> np.ndarray:
        v = data.get(name)
        if isinstance(v, dict):
            v = v.get("data")
        if v is None:
            raise DataError(f"{path}: missing field {name!r}")
        try:
            arr = np.asarray(v, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            raise DataError(f"{path}: field {name!r} must hold numbers") from None
        if arr.size != n:
            raise DataError(f"{path}: field {name!r} must hold {n} numbers, found {arr.size}")
        return arr

    model = data.get("distortion_model", "radial-tangential")
    if model not in ("radial-tangential", "radtan"):
        raise DataError(
            f"{path}: distortion_model {model!r} not supported, expected radial-tangential"
        )
    if data.get("camera_model", "pinhole") != "pinhole":
        raise DataError(f"{path}: camera_model must be pinhole, found {data['camera_model']!r}")
    fu, fv, cu, cv = field("intrinsics", 4)
    return {
        "K": np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]]),
        "D": field("distortion_coefficients", 4),
        "size": tuple(int(x) for x in field("resolution", 2)),
        "T_BS": field("T_BS", 16).reshape(4, 4),
    }


def euroc_calibration(mav0: Path, alpha: float = 0.0) -> tuple[StereoCalibration, np.ndarray]:
    """Stereo calibration of cam0/cam1 and T_B_cam0 (camera 0 -> body)."""
    c0 = read_sensor_yaml(mav0 / "cam0" / "sensor.yaml")
    c1 = read_sensor_yaml(mav0 / "cam1" / "sensor.yaml")
    if c0["size"] != c1["size"]:
        raise DataError(
            f"{mav0 / 'cam1' / 'sensor.yaml'}: resolution {c1['size']} differs from cam0's "
            f"{c0['size']}"
        )
    t_10 = np.linalg.inv(c1["T_BS"]) @ c0["T_BS"]
    calib = stereo_rectify(
        c0["K"], c0["D"], c1["K"], c1["D"], t_10[:3, :3], t_10[:3, 3], c0["size"], alpha,
        meta={"source": str(mav0), "alpha": alpha},
    )
    return calib, c0["T_BS"]


def _read_csv(path: Path) -> tuple[np.ndarray, list[str]]:
    """EuRoC `data.csv`: (timestamps ns int64, file names)."""
    if not path.is_file():
        raise DataError(f"{path}: EuRoC data.csv not found")
    stamps, names = [], []
    for lineno, line in enumerate(read_text(path, "EuRoC data.csv").split("\n"), 1):
            s = line.strip()
            if not s or s.startswith("#"):
                continue
            parts = [x.strip() for x in s.split(",")]
            if len(parts) < 2 or not parts[0].isdigit():
                raise DataError(f"{path}:{lineno}: expected 'timestamp_ns,filename', found {s!r}")
            if int(parts[0]) >= 2**63:
                raise DataError(f"{path}:{lineno}: timestamp {parts[0]} ns is out of range "
                                "(expected nanoseconds below 2^63)")
            stamps.append(int(parts[0]))
            names.append(parts[1])
    if not stamps:
        raise DataError(f"{path}: no frames listed")
    return np.asarray(stamps, dtype=np.int64), names


class EurocSequence(StereoSequence):
    """An EuRoC MAV sequence; pairs are rectified with the sensor.yaml calibration."""

    concurrent_loads = True  # one set of files per frame, nothing streamed

    def __init__(self, path: str | os.PathLike, alpha: float = 0.0) -> None:
        root = Path(path)
        mav0 = euroc_root(root)
        if mav0 is None:
            raise DataError(
                f"{root}: not an EuRoC sequence (expected mav0/cam0/data.csv, mav0/cam1/data.csv)"
            )
        self.calibration, t_b_cam0 = euroc_calibration(mav0, alpha)
        ns0, names0 = _read_csv(mav0 / "cam0" / "data.csv")
        ns1, names1 = _read_csv(mav0 / "cam1" / "data.csv")
        # Pair by timestamp: a frame recorded by one camera only is dropped.
        common, i0, i1 = np.intersect1d(ns0, ns1, assume_unique=False, return_indices=True)
        if common.size == 0:
            raise DataError(f"{mav0}: cam0 and cam1 data.csv share no timestamp")
        self.left_paths = [mav0 / "cam0" / "data" / names0[k] for k in i0]
        self.right_paths = [mav0 / "cam1" / "data" / names1[k] for k in i1]
        for p in (*self.left_paths, *self.right_paths):
            if not p.is_file():
                raise DataError(f"{p}: image listed in data.csv not found")
        self.t0_ns = int(common[0])
        self.t0_s = self.t0_ns * 1e-9
        timestamps_s = (common - common[0]).astype(np.float64) * 1e-9

        ground_truth = None
        seq_dir = mav0.parent
        gt_path = next((seq_dir / g for g in GT_FILES if (seq_dir / g).is_file()), None)
        if gt_path is not None:
            body = read_tum_trajectory(gt_path)
            t_cam0_rect = np.eye(4)
            t_cam0_rect[:3, :3] = self.calibration.R1.T
            poses = body.poses @ t_b_cam0 @ t_cam0_rect
            ground_truth = Trajectory(poses, body.timestamps_s - self.t0_s)
            self.ground_truth_by_time = True  # 200 Hz motion capture, not one pose a frame
            self.ground_truth_source = gt_path.name
        name = seq_dir.name if mav0.name == "mav0" else mav0.name
        super().__init__(f"euroc/{name}", self.calibration.camera, timestamps_s, ground_truth)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        left, right = read_gray_pair(self.left_paths[i], self.right_paths[i])
        try:
            return self.calibration.rectify_pair(left, right)
        except DataError as err:
            raise DataError(f"{self.left_paths[i]}: {err}") from None
