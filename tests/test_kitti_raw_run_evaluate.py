"""`geovo run DRIVE --evaluate` on a KITTI raw sync drive scores against its OXTS ground truth.

The drive is built from KITTI 06: its images, and an OXTS log made by running
the devkit convention backwards on KITTI 06's ground-truth poses (camera 0 ->
IMU through the real 2011_09_26 calibrations, inverse Mercator, Euler ZYX).
geovo's forward formula must then give KITTI 06's poses back, and the run's
scores must equal those of the same run on the KITTI 06 folder.
"""

from __future__ import annotations

import json
import math
import shutil
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from geovo.io.datasets.kitti_odometry import KittiOdometrySequence
from geovo.vo.config import VOConfig
from geovo.vo.pipeline import run_to_dir

N = 12
ER = 6378137.0
LAT0, LON0, ALT0 = 49.011, 8.42, 112.0


def _calib_fields(path: Path) -> dict[str, np.ndarray]:
    out = {}
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(":")
        try:
            out[key] = np.array([float(x) for x in rest.split()])
        except ValueError:
            pass
    return out


def _rigid(r, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = np.reshape(r, (3, 3))
    m[:3, 3] = t
    return m


def _make_drive(tmp: Path, src: KittiOdometrySequence, raw_date: Path) -> Path:
    date = tmp / "2011_09_26"
    drive = date / "2011_09_26_drive_0006_sync"
    for name in ("calib_imu_to_velo.txt", "calib_velo_to_cam.txt"):
        date.mkdir(parents=True, exist_ok=True)
        shutil.copy(raw_date / name, date / name)
    real = _calib_fields(raw_date / "calib_cam_to_cam.txt")
    c = np.loadtxt(src.root / "calib.txt", usecols=range(1, 13))
    w, h = src.camera.width_px, src.camera.height_px
    (date / "calib_cam_to_cam.txt").write_text(
        f"S_rect_00: {w} {h}\nS_rect_01: {w} {h}\nS_00: 1392 512\n"
        + "R_rect_00: " + " ".join(repr(float(x)) for x in real["R_rect_00"]) + "\n"
        + "P_rect_00: " + " ".join(repr(float(x)) for x in c[0]) + "\n"
        + "P_rect_01: " + " ".join(repr(float(x)) for x in c[1]) + "\n")
    t0 = datetime(2011, 9, 26, 13, 2, 25, 964389, tzinfo=UTC)
    stamps = [(t0 + timedelta(seconds=float(src.timestamps_s[i]))).strftime(
        "%Y-%m-%d %H:%M:%S.%f") + "000" for i in range(N)]
    for cam, k in (("image_00", 0), ("image_01", 1)):
        (drive / cam / "data").mkdir(parents=True)
        for i in range(N):
            shutil.copy(src.left_paths[i] if k == 0 else src.right_paths[i],
                        drive / cam / "data" / f"{i:010d}.png")
        (drive / cam / "timestamps.txt").write_text("\n".join(stamps) + "\n")

    # camera 0 -> IMU through the real calibrations (R_rect_00 T_velo_cam T_imu_velo)
    velo = _calib_fields(raw_date / "calib_velo_to_cam.txt")
    imu = _calib_fields(raw_date / "calib_imu_to_velo.txt")
    cam0_imu = (_rigid(real["R_rect_00"], [0, 0, 0]) @ _rigid(velo["R"], velo["T"])
                @ _rigid(imu["R"], imu["T"]))
    s = math.cos(math.radians(LAT0))
    x0 = s * ER * math.radians(LON0)
    y0 = s * ER * math.log(math.tan(math.pi * (90 + LAT0) / 360))
    # camera 0 at frame 0 looks north-east, level: z_cam -> (1, 1, 0)/sqrt2, y_cam -> down
    fwd = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    down = np.array([0.0, 0.0, -1.0])
    r_w_cam = np.column_stack([np.cross(down, fwd), down, fwd])
    place = _rigid(r_w_cam, [x0, y0, ALT0])
    (drive / "oxts" / "data").mkdir(parents=True)
    for i in range(N + 1):  # one sample past the last frame: no clamping at the end
        w_imu = place @ src.ground_truth.poses[i] @ cam0_imu
        x, y, z = w_imu[:3, 3]
        lat = math.degrees(2 * math.atan(math.exp(y / (s * ER)))) - 90
        lon = math.degrees(x / (s * ER))
        yaw, pitch, roll = Rotation.from_matrix(w_imu[:3, :3]).as_euler("ZYX")
        fields = [lat, lon, z, roll, pitch, yaw] + [0.0] * 17 + [0.05, 0.02, 4, 9, 5, 5, 6]
        (drive / "oxts" / "data" / f"{i:010d}.txt").write_text(
            " ".join(repr(float(v)) for v in fields) + "\n")
    # OXTS stamps 2 ms before each image: the poses are interpolated to the frame times
    (drive / "oxts" / "timestamps.txt").write_text("\n".join(
        (t0 + timedelta(seconds=float(src.timestamps_s[i]) - 0.002)).strftime(
            "%Y-%m-%d %H:%M:%S.%f") + "000" for i in range(N + 1)) + "\n")
    return drive


def test_run_evaluate_uses_oxts_ground_truth(kitti06, kitti_raw, tmp_path):
    src = KittiOdometrySequence(kitti06)
    drive = _make_drive(tmp_path, src, kitti_raw)
    cfg = VOConfig(max_frames=N)
    s_raw = run_to_dir(drive, tmp_path / "raw", cfg, evaluate=True)
    s_odo = run_to_dir(kitti06, tmp_path / "odo", cfg, evaluate=True)
    gt = np.loadtxt(tmp_path / "raw" / "ground_truth_kitti.txt").reshape(-1, 3, 4)
    want = src.ground_truth.poses[:N, :3, :]
    print(f"OXTS ground truth vs KITTI 06 poses: max |dt| "
          f"{np.abs(gt[:, :, 3] - want[:, :, 3]).max():.2e} m, max |dR| "
          f"{np.abs(gt[:, :, :3] - want[:, :, :3]).max():.2e}")
    # Interpolating 2 ms (of ~100 ms) off the samples: positions move linearly between
    # samples, so the error is the curvature of 2 ms of motion (<1 mm at 13 m/s and the
    # turn rates of KITTI 06); rotations to the 7-digit calibration (~1e-7 rad).
    np.testing.assert_allclose(gt[:, :, 3], want[:, :, 3], rtol=0, atol=2e-3)
    np.testing.assert_allclose(gt[:, :, :3], want[:, :, :3], rtol=0, atol=1e-4)
    np.testing.assert_allclose(np.loadtxt(tmp_path / "raw" / "poses_kitti.txt"),
                               np.loadtxt(tmp_path / "odo" / "poses_kitti.txt"), atol=1e-9)
    a, b = s_raw["evaluation"], s_odo["evaluation"]
    # Same VO poses, two ground truths that differ by at most max |dt| per pose: a relative
    # error over one step of length d moves by at most 2 max|dt| / d, i.e. the RPE in
    # percent by 100 * 2 max|dt| / min d (~0.03 points here), whatever the VO does.
    step_m = np.linalg.norm(np.diff(want[:, :, 3], axis=0), axis=1)
    tol_pct = 100 * 2 * np.abs(gt[:, :, 3] - want[:, :, 3]).max() / step_m[step_m > 0].min()
    assert a["rpe_translation_percent"]["mean"] == pytest.approx(
        b["rpe_translation_percent"]["mean"], abs=tol_pct)
    assert a["ape_se3_rmse_m"] == pytest.approx(b["ape_se3_rmse_m"], abs=1e-3)
    summary = json.loads((tmp_path / "raw" / "summary.json").read_text())
    assert summary["evaluation"]["distance_m"] > 5
