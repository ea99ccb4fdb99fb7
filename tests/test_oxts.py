"""OXTS on the real KITTI raw sample: GPS fields, and camera-0 ground truth derived by hand.

The expected poses are written out here from the devkit equations (METHOD §8),
with explicit Mercator and rotation matrices and a plain text parser for the
calibration files, independent of geovo.io.gps.oxts.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.kitti_raw import kitti_raw_ground_truth
from geovo.io.gps import detect_gps_format, read_gps
from geovo.io.gps.oxts import cam0_ground_truth, read_oxts_log, read_stamps_ns

DRIVE = "2011_09_26_drive_0001_sync"


def _fields(path: Path) -> dict[str, list[float]]:
    out = {}
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(":")
        try:
            out[key] = [float(x) for x in rest.split()]
        except ValueError:
            pass  # calib_time
    return out


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _t(r, t):
    m = np.eye(4)
    m[:3, :3] = np.reshape(r, (3, 3))
    m[:3, 3] = t
    return m


def _inv(m):
    """[R t]^-1 = [R^T, -R^T t] (exact; a general 4x4 inverse loses um at 5e6 m)."""
    r, t = m[:3, :3], m[:3, 3]
    return _t(r.T, -r.T @ t)


def _by_hand(date: Path, samples: list[int]) -> np.ndarray:
    """T_w_cam0 of the OXTS samples, relative to the first one listed (devkit convention)."""
    oxts = date / DRIVE / "oxts" / "data"
    first = [float(x) for x in (oxts / "0000000000.txt").read_text().split()]
    er = 6378137.0
    scale = math.cos(first[0] * math.pi / 180.0)
    cam = _fields(date / "calib_cam_to_cam.txt")
    velo = _fields(date / "calib_velo_to_cam.txt")
    imu = _fields(date / "calib_imu_to_velo.txt")
    cam0_imu = (_t(cam["R_rect_00"], [0, 0, 0]) @ _t(velo["R"], velo["T"])
                @ _t(imu["R"], imu["T"]))
    poses = []
    for k in samples:
        v = [float(x) for x in (oxts / f"{k:010d}.txt").read_text().split()]
        lat, lon, alt, roll, pitch, yaw = v[:6]
        x = scale * er * lon * math.pi / 180.0
        y = scale * er * math.log(math.tan(math.pi * (90.0 + lat) / 360.0))
        w_imu = _t(_rz(yaw) @ _ry(pitch) @ _rx(roll), [x, y, alt])
        poses.append(w_imu @ _inv(cam0_imu))
    return np.array([_inv(poses[0]) @ p for p in poses])


def test_oxts_as_gps(kitti_raw: Path):
    drive = kitti_raw / DRIVE
    assert detect_gps_format(drive / "oxts") == "oxts"
    assert detect_gps_format(drive) == "oxts"  # the drive folder itself
    track = read_gps(drive / "oxts")
    assert len(track) == 108
    # Sample 0 as written in oxts/data/0000000000.txt (fields 0-2, 23, 26).
    assert track.lat_deg[0] == 49.015003823272 and track.lon_deg[0] == 8.4342971002335
    assert track.height_m[0] == 116.43032836914
    assert track.accuracy_m[0] == 0.027658633371879 and track.sats[0] == 11
    assert np.isnan(track.hdop).all()
    assert track.t0_utc == datetime(2011, 9, 26, 13, 2, 25, 964389, tzinfo=UTC)
    # 10 Hz log: steps of 0.1 s within the logger's jitter (the stamps show +-10 ms).
    assert np.all(np.abs(np.diff(track.t_s) - 0.1) < 0.02)
    assert track.t_s[1] == pytest.approx(26.074347616 - 25.964389445, abs=1e-9)


def test_oxts_ground_truth_by_hand(kitti_raw: Path):
    drive = kitti_raw / DRIVE
    log = read_oxts_log(drive)
    from geovo.io.datasets.kitti_raw import cam0_from_imu

    samples = [0, 60]
    got = cam0_ground_truth(log, cam0_from_imu(drive), log.t_ns[samples])
    want = _by_hand(kitti_raw, samples)
    # The calibration files print 7 significant digits, so their rotation product is
    # orthonormal only to ~1e-7 (|R^T R - I| = 9.6e-8 here); the code's slerp
    # re-orthonormalises, the hand formula does not. Over the 71 m between the samples
    # that is up to 71 m * 1e-7 * a few = ~2e-5 m; rounding of the 5e6 m Mercator
    # numbers (eps * 5e6 ~ 1e-9 m) is far below.
    np.testing.assert_allclose(got[:, :3, 3], want[:, :3, 3], rtol=0, atol=3e-5)
    np.testing.assert_allclose(got[:, :3, :3], want[:, :3, :3], rtol=0, atol=3e-7)
    # The car drives forward (camera z) at vf ~ 13 m/s for the 6 s between the samples.
    assert 50 < want[1, 2, 3] < 100

    # Half-way between samples 10 and 11: linear position, rotation half-way (slerp).
    t_mid = (log.t_ns[10] + log.t_ns[11]) // 2
    g = cam0_ground_truth(log, cam0_from_imu(drive), log.t_ns[[0, 10, 11]].tolist() + [t_mid])
    frac = (t_mid - log.t_ns[10]) / (log.t_ns[11] - log.t_ns[10])
    np.testing.assert_allclose(g[3, :3, 3], g[1, :3, 3] + frac * (g[2, :3, 3] - g[1, :3, 3]),
                               atol=1e-9)
    def angle(a, b):
        return math.acos(min(1.0, (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2))
    total = angle(g[1], g[2])
    assert angle(g[1], g[3]) == pytest.approx(frac * total, rel=1e-6, abs=1e-12)


def test_ground_truth_at_frame_times_and_outside(kitti_raw: Path):
    drive = kitti_raw / DRIVE
    gt = kitti_raw_ground_truth(drive)  # at the six image_00 stamps
    assert gt.shape == (6, 4, 4)
    np.testing.assert_allclose(gt[0], np.eye(4), atol=1e-12)
    # 0.516 s at ~13.2 m/s (vf of sample 0) forward along the camera's z axis
    assert gt[-1, 2, 3] == pytest.approx(13.17 * 0.5158, rel=0.05)
    far = read_stamps_ns(drive / "image_00" / "timestamps.txt") + 60 * 10**9
    with pytest.raises(DataError, match="no ground truth outside"):
        kitti_raw_ground_truth(drive, far)


def test_downscaled_images_refused(kitti_raw: Path):
    with pytest.raises(DataError, match=r"0000000000.png: image is 497x150, but "
                                        r"calib_cam_to_cam.txt expects S_rect_00 \(sync\) "
                                        r"1242x375 or S_00 \(extract\) 1392x512"):
        open_sequence(kitti_raw / DRIVE)


def test_nan_attitude_is_one_line(kitti_raw, tmp_path):
    """Issue 21, class 6: NaN in an OXTS sample's attitude gave numpy's LinAlgError from the
    ground-truth poses; now one DataError names the sample and the field."""
    import shutil

    from geovo.errors import DataError
    from geovo.io.gps.oxts import cam0_ground_truth, read_oxts_log

    oxts = tmp_path / "oxts"
    shutil.copytree(kitti_raw / "2011_09_26_drive_0001_sync" / "oxts", oxts)
    sample = sorted((oxts / "data").glob("*.txt"))[7]
    fields = sample.read_text().split()
    fields[4] = "nan"  # pitch
    sample.write_text(" ".join(fields) + "\n")
    log = read_oxts_log(oxts)
    with pytest.raises(DataError, match=r"sample 7: field 4 \(pitch\) is nan; expected a "
                       "finite number"):
        cam0_ground_truth(log, np.eye(4), log.t_ns[:3])
