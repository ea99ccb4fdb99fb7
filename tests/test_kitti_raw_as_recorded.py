"""KITTI raw extract drives as they are recorded: a file missing on one side, timestamps kept.

The devkit reads `image_0X/timestamps.txt` line i for file `NNNNNNNNNN.png` number i
(0-based), and `oxts/timestamps.txt` line i for `oxts/data/NNNNNNNNNN.txt`. Real
extract drives lose a file now and then but keep its line, so geovo must look the
stamp up by the number in the file name instead of demanding one line per file.

Acceptance (issue 19): the layout runs, and its OXTS folder gives the offset within
20 ms. The real sample drive (2011_09_26_drive_0001) has only 6 images, too few for a
visual odometry, but 108 real OXTS samples (10.7 s, braking from 13 to 5 m/s through
a slight curve). The acceptance drive therefore takes the motion from those real
samples: its OXTS folder is the real one (less one sample file, its line kept); its
images are rendered by geovo's street renderer (geovo.sim) for camera 0 at the
camera's own trigger times, posed by the devkit convention from the real OXTS samples
(Mercator, Rz Ry Rx, through the real calib_imu_to_velo / calib_velo_to_cam, written
in this file, not geovo's); camera 1 is rendered at its own stamps. The raw images
are rendered at the raw size S_0X with K_0X, and the rectified camera P_rect_0X is
the same pinhole shifted by whole pixels (D = 0, R_rect = I), so rectification is an
exact crop. The true offset is the stamp difference written into the files.
"""

from __future__ import annotations

import json
import math
import shutil
from datetime import UTC, datetime, timedelta
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from geovo.errors import DataError
from geovo.io.datasets import open_sequence
from geovo.io.datasets.kitti_raw import KittiRawSequence, UnpairedFramesWarning
from geovo.io.gps.oxts import read_oxts, read_oxts_log
from test_evaluate_cli import assert_one_line_error, run_geovo

# the tests' own calib parse and rigid transform, shared with the synced-form tests
from test_kitti_raw_run_evaluate import _calib_fields as _calib
from test_kitti_raw_run_evaluate import _rigid

ER_M = 6378137.0  # devkit latlonToMercator


def _stamp(t: datetime) -> str:
    return t.strftime("%Y-%m-%d %H:%M:%S.%f") + "000"


def _ns(line: str) -> int:
    """A KITTI stamp line -> ns since the epoch (whole seconds by datetime, then 9 digits)."""
    whole = datetime.strptime(line[:19], "%Y-%m-%d %H:%M:%S").replace(tzinfo=UTC)
    return int(whole.timestamp()) * 10**9 + int(line[20:29].ljust(9, "0"))


def _ns_stamp(ns: int) -> str:
    whole = datetime.fromtimestamp(ns // 10**9, tz=UTC)
    return whole.strftime("%Y-%m-%d %H:%M:%S") + f".{ns % 10**9:09d}"


def _line(key: str, values) -> str:
    return f"{key}: " + " ".join(repr(float(x)) for x in np.ravel(values)) + "\n"


# ----------------------------------------------------------------------------- small drives

T0 = datetime(2011, 9, 26, 13, 2, 25, 964389, tzinfo=UTC)
SMALL_RAW, SMALL_RECT = (28, 14), (24, 10)


def _small_extract(tmp: Path, n: int, missing: dict[str, set[int]]) -> Path:
    """An extract drive of n indices with tiny random images; `missing` files left out.

    Every timestamps.txt keeps one line per index, as real drives do. Right stamps are
    3 ms after the left ones (unsynchronised cameras), frame period 100 ms.
    """
    date = tmp / "2011_09_26"
    drive = date / "2011_09_26_drive_0002_extract"
    rng = np.random.default_rng(0)
    for cam, lag_s in (("00", 0.0), ("01", 0.003)):
        (drive / f"image_{cam}" / "data").mkdir(parents=True)
        for i in range(n):
            if i not in missing.get(cam, set()):
                img = rng.integers(0, 256, SMALL_RAW[::-1], dtype=np.uint8)
                cv2.imwrite(str(drive / f"image_{cam}" / "data" / f"{i:010d}.png"), img)
        (drive / f"image_{cam}" / "timestamps.txt").write_text("".join(
            _stamp(T0 + timedelta(seconds=0.1 * i + lag_s)) + "\n" for i in range(n)))
    k = np.array([[20.0, 0, 14], [0, 20.0, 7], [0, 0, 1]])
    text = ""
    for cam, tx in (("00", 0.0), ("01", -20.0 * 0.5)):
        p = np.array([[20.0, 0, 12, tx], [0, 20.0, 5, 0], [0, 0, 1, 0]])
        text += (_line(f"S_{cam}", SMALL_RAW) + _line(f"K_{cam}", k) + _line(f"D_{cam}", [0] * 5)
                 + _line(f"S_rect_{cam}", SMALL_RECT) + _line(f"R_rect_{cam}", np.eye(3))
                 + _line(f"P_rect_{cam}", p))
    (date / "calib_cam_to_cam.txt").write_text(text)
    return drive


def test_extract_stamps_by_file_number_and_missing_files_unpaired(tmp_path):
    # left misses index 4, right misses 7: both sides keep all 10 timestamp lines
    drive = _small_extract(tmp_path, 10, {"00": {4}, "01": {7}})
    with pytest.warns(UnpairedFramesWarning) as rec:
        seq = open_sequence(drive)
    assert len(rec) == 1  # one warning, naming the frames by their file numbers
    assert str(rec[0].message).endswith(
        "dropped unpaired left (image_00) frame(s) 7 and right (image_01) frame(s) 4")
    assert isinstance(seq, KittiRawSequence) and seq.form == "extract"
    used = [0, 1, 2, 3, 5, 6, 8, 9]  # indices with both files
    assert [p.name for p in seq.left_paths] == [f"{i:010d}.png" for i in used]
    assert [p.name for p in seq.right_paths] == [f"{i:010d}.png" for i in used]
    # frame i's time is line i: 0.1 s per index, so the gaps show in the times
    np.testing.assert_allclose(seq.timestamps_s, 0.1 * np.array(used), rtol=0, atol=1e-9)


def test_too_short_timestamps_name_file_index_and_lines(tmp_path):
    drive = _small_extract(tmp_path, 6, {"01": {2}})
    stamps = drive / "image_01" / "timestamps.txt"
    stamps.write_text("".join(stamps.read_text().splitlines(keepends=True)[:5]))
    with pytest.raises(DataError, match=r"image_01/timestamps.txt: has 5 timestamp lines, but "
                       r"0000000005.png \(index 5\) needs line 6"):
        open_sequence(drive)
    r = run_geovo("run", drive, "--out", tmp_path / "run")
    assert_one_line_error(r, "image_01/timestamps.txt", "has 5 timestamp lines",
                          "0000000005.png (index 5)")


def _oxts_folder(tmp: Path, n: int, missing: set[int], lines: int | None = None) -> Path:
    root = tmp / "oxts"
    (root / "data").mkdir(parents=True)
    for i in range(n):
        if i not in missing:
            f = [49.0 + 1e-5 * i, 8.4 + 2e-5 * i, 110.0 + 0.01 * i, 0, 0, 0.3] + [0.0] * 17 \
                + [0.05, 0.02, 4, 10 - i % 3, 4, 4, 0]
            (root / "data" / f"{i:010d}.txt").write_text(" ".join(repr(x) for x in f) + "\n")
    (root / "timestamps.txt").write_text("".join(
        _stamp(T0 + timedelta(seconds=0.01 * i)) + "\n" for i in range(lines or n)))
    return root


def test_oxts_sample_takes_the_line_of_its_number(tmp_path):
    root = _oxts_folder(tmp_path, 8, missing={3, 6})
    gps = read_oxts(root)
    kept = np.array([0, 1, 2, 4, 5, 7])
    np.testing.assert_allclose(gps.t_s, 0.01 * kept, rtol=0, atol=1e-9)
    np.testing.assert_allclose(gps.lat_deg, 49.0 + 1e-5 * kept, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(gps.sats, 10 - kept % 3)
    short = _oxts_folder(tmp_path / "b", 8, missing={3}, lines=6)
    with pytest.raises(DataError, match=r"oxts/timestamps.txt: has 6 timestamp lines, but "
                       r"0000000007.txt \(index 7\) needs line 8"):
        read_oxts_log(short)


# ----------------------------------------------------------------------------- acceptance

RAW = (480, 168)  # S_0X: rendered raw size
RECT = (464, 160)  # S_rect_0X: the raw image cropped by (8, 4) px
F_PX, BASELINE_M = 270.0, 0.537
CAM_LAG_S = 0.7321  # camera frame 0 is this long after the first OXTS sample
MISSING = {"00": 23, "01": 61}  # each camera lost one file (its timestamp line kept)
MISSING_OXTS = 40


def _oxts_camera_poses(oxts: Path, raw_date: Path):
    """Devkit poses of camera 0 (R_rect = I) from the real OXTS samples, road at z = 0.

    Returns (OXTS times in s from the first sample, a function t -> (N, 4, 4) poses).
    """
    files = sorted((oxts / "data").glob("*.txt"))
    fields = np.array([np.loadtxt(f) for f in files])
    lines = (oxts / "timestamps.txt").read_text().split("\n")
    t_abs = [datetime.strptime(lines[int(f.stem)][:26], "%Y-%m-%d %H:%M:%S.%f") for f in files]
    t_s = np.array([(t - t_abs[0]).total_seconds() for t in t_abs])
    lat, lon, alt = fields[:, 0], fields[:, 1], fields[:, 2]
    s = math.cos(math.radians(lat[0]))
    x = s * ER_M * np.radians(lon)
    y = s * ER_M * np.log(np.tan(np.pi * (90 + lat) / 360))
    r = Rotation.from_euler("ZYX", fields[:, [5, 4, 3]])
    velo = _calib(raw_date / "calib_velo_to_cam.txt")
    imu = _calib(raw_date / "calib_imu_to_velo.txt")
    cam_from_imu = _rigid(velo["R"], velo["T"]) @ _rigid(imu["R"], imu["T"])
    imu_from_cam = np.linalg.inv(cam_from_imu)
    # the KITTI IMU is 0.93 m above the road: the road plane of the rendered street
    ground = np.array([x[0], y[0], alt[0] - 0.93])
    pos = np.column_stack([x, y, alt]) - ground
    slerp = Slerp(t_s, r)

    def poses(t_q: np.ndarray) -> np.ndarray:
        w_imu = np.tile(np.eye(4), (t_q.size, 1, 1))
        w_imu[:, :3, :3] = slerp(t_q).as_matrix()
        for k in range(3):
            w_imu[:, k, 3] = np.interp(t_q, t_s, pos[:, k])
        return w_imu @ imu_from_cam

    return t_s, poses


def _street_scene(cam_xy: np.ndarray):
    """geovo.sim's street (facades, road, sky) along the camera's real path."""
    from geovo.sim.config import RenderConfig, StreetConfig
    from geovo.sim.motion import Motion
    from geovo.sim.render import make_scene
    from geovo.sim.world import make_street

    seg = np.diff(cam_xy, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    head = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    head = np.concatenate([head, head[-1:]])
    # straight run-up / run-out of 200 m so the street exists around the whole view
    ext = np.linspace(0, 200, 41)[1:]
    d0 = np.array([math.cos(head[0]), math.sin(head[0])])
    d1 = np.array([math.cos(head[-1]), math.sin(head[-1])])
    xy = np.vstack([cam_xy[0] - ext[::-1, None] * d0, cam_xy, cam_xy[-1] + ext[:, None] * d1])
    s_all = np.concatenate([-ext[::-1], s, s[-1] + ext])
    th = np.concatenate([np.full(ext.size, head[0]), head, np.full(ext.size, head[-1])])
    z1 = np.zeros(1)
    motion = Motion(s_grid_m=s_all, xy_grid_m=xy, heading_grid_rad=th, speed_mps=10.0,
                    speed_variation=0.0, speed_omegas_rad_s=z1 + 1, speed_phases_rad=z1,
                    duration_s=10.0, length_m=float(s[-1]), mount_height_m=1.65,
                    jitter_freqs_hz=z1, jitter_phases_rad=np.zeros((2, 1)),
                    jitter_amps_rad=np.zeros(2))
    rng = np.random.default_rng(19)
    street = make_street(StreetConfig(), motion, rng)
    return make_scene(street, RenderConfig(), rng)


@pytest.fixture(scope="module")
def recorded_drive(tmp_path_factory):
    """The acceptance drive (module docstring); returns (drive, true offset in s)."""
    from conftest import require_data
    from geovo.sim.render import finish_pair, render_threads, render_view
    from geovo.types import StereoCamera

    raw_date = require_data("kitti-raw", "2011_09_26")
    real_oxts = raw_date / "2011_09_26_drive_0001_sync" / "oxts"
    date = tmp_path_factory.mktemp("raw") / "2011_09_26"
    drive = date / "2011_09_26_drive_0001_extract"
    date.mkdir(parents=True)
    for name in ("calib_imu_to_velo.txt", "calib_velo_to_cam.txt"):
        shutil.copy(raw_date / name, date / name)
    # the real OXTS samples, less one file whose timestamp line stays
    shutil.copytree(real_oxts, drive / "oxts")
    (drive / "oxts" / "data" / f"{MISSING_OXTS:010d}.txt").unlink()
    first_line = (drive / "oxts" / "timestamps.txt").read_text().split("\n")[0]
    oxts0_ns = _ns(first_line)
    t_s, cam_poses = _oxts_camera_poses(drive / "oxts", raw_date)

    # camera trigger times: 10 Hz from CAM_LAG_S with 1 ms jitter, inside the OXTS span
    n = int((t_s[-1] - 0.3 - CAM_LAG_S) / 0.1)
    rng = np.random.default_rng(5)
    t_left = CAM_LAG_S + 0.1 * np.arange(n) + rng.uniform(-1e-3, 1e-3, n)
    t_right = t_left + rng.uniform(0.5e-3, 2.5e-3, n)  # unsynchronised camera 1
    poses_l, poses_r = cam_poses(t_left), cam_poses(t_right)
    poses_r[:, :3, 3] += BASELINE_M * poses_r[:, :3, 0]  # camera 1: baseline along x
    scene = _street_scene(cam_poses(np.linspace(t_s[0], t_s[-1], 200))[:, :2, 3])
    raw_cam = StereoCamera(F_PX, RAW[0] / 2, RAW[1] / 2, BASELINE_M, *RAW)
    with render_threads(None):
        for k in range(n):
            views = [render_view(scene, p[k], raw_cam) for p in (poses_l, poses_r)]
            left, right = finish_pair(*views, 1.0, 1000 + k)
            for cam, img in (("00", left), ("01", right)):
                if MISSING[cam] != k:
                    (drive / f"image_{cam}" / "data").mkdir(parents=True, exist_ok=True)
                    cv2.imwrite(str(drive / f"image_{cam}" / "data" / f"{k:010d}.png"), img)
    stamps_ns = {}
    for cam, t in (("00", t_left), ("01", t_right)):  # one line per index, files or not
        stamps_ns[cam] = oxts0_ns + np.round(t * 1e9).astype(np.int64)
        (drive / f"image_{cam}" / "timestamps.txt").write_text(
            "".join(_ns_stamp(int(x)) + "\n" for x in stamps_ns[cam]))
    k_raw = np.array([[F_PX, 0, RAW[0] / 2], [0, F_PX, RAW[1] / 2], [0, 0, 1]])
    cx, cy = RAW[0] / 2 - (RAW[0] - RECT[0]) / 2, RAW[1] / 2 - (RAW[1] - RECT[1]) / 2
    text = ""
    for cam, tx in (("00", 0.0), ("01", -F_PX * BASELINE_M)):
        p = np.array([[F_PX, 0, cx, tx], [0, F_PX, cy, 0], [0, 0, 1, 0]])
        text += (_line(f"S_{cam}", RAW) + _line(f"K_{cam}", k_raw) + _line(f"D_{cam}", [0] * 5)
                 + _line(f"R_{cam}", np.eye(3)) + _line(f"T_{cam}", [0, 0, 0])
                 + _line(f"S_rect_{cam}", RECT) + _line(f"R_rect_{cam}", np.eye(3))
                 + _line(f"P_rect_{cam}", p))
    (date / "calib_cam_to_cam.txt").write_text(text)
    # truth: GPS time (s after the first OXTS fix, which is kept) of camera frame 0
    # (index 0: both cameras have it), from the integer stamps written above
    return drive, (int(stamps_ns["00"][0]) - oxts0_ns) * 1e-9, n


def test_recorded_extract_runs_and_oxts_gives_the_offset(recorded_drive, tmp_path):
    drive, offset_true_s, n = recorded_drive
    r = run_geovo("run", drive, "--evaluate", "--out", tmp_path / "run")
    assert r.returncode == 0, r.stderr
    # one warning naming both lost files by number: left 61 lost its right partner
    assert "dropped unpaired left (image_00) frame(s) 61 and right (image_01) frame(s) 23" \
        in r.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["frames"] == n - 2 and summary["failures"] == 0
    ev = summary["evaluation"]
    print(f"VO on the rendered drive: {summary['frames']} frames, {ev['distance_m']:.1f} m, "
          f"RPE {ev['rpe_translation_percent']['mean']:.2f} %, "
          f"APE (se3) {ev['ape_se3_rmse_m']:.3f} m")
    assert ev["distance_m"] > 80  # the real drive's ~95 m after the camera starts
    r = run_geovo("evaluate", "--poses", tmp_path / "run" / "poses_tum.txt",
                  "--gps", drive / "oxts", "--out", tmp_path / "ev")
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    print(f"offset {m['offset_s']:.4f} s, true {offset_true_s:.4f} s")
    assert abs(m["offset_s"] - offset_true_s) < 0.020  # the acceptance bound
