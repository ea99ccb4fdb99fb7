"""Reader for KITTI raw `*_sync` drives (rectified grayscale cameras 00 and 01).

Layout (KITTI raw devkit): `<date>/<date>_drive_XXXX_sync/` holds
`image_00/data/*.png` (left), `image_01/data/*.png` (right), each with a
`timestamps.txt` of date-time lines (`2011-09-26 13:02:25.964389445`), and
optionally `oxts/data/*.txt` + `oxts/timestamps.txt` (GPS/IMU, 10 Hz, 30 fields: first
fields lat lon alt in degrees/metres, field 27 the number of satellites).
`calib_cam_to_cam.txt` lives in the date folder (the drive's parent) and gives
the rectified projections `P_rect_00` / `P_rect_01`; it is also looked for in
the drive folder itself. Times are seconds from the first image, computed in
integer nanoseconds so the 9-digit stamps keep their precision.
"""

from __future__ import annotations

import os
import re
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from geovo.errors import DataError
from geovo.io.datasets.base import (
    StereoSequence,
    check_size,
    list_images,
    match_right_images,
    read_gray,
    read_gray_pair,
    read_number_rows,
)
from geovo.io.datasets.kitti_odometry import camera_from_projections, projection, read_kitti_calib
from geovo.types import GpsTrack

_STAMP_RE = re.compile(r"(\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2})(?:\.(\d{1,9}))?")
OXTS_SATS_COLUMN = 26  # 0-based (devkit: ..., pos_accuracy, vel_accuracy, navstat, numsats)


def is_kitti_raw(path: Path) -> bool:
    return (path / "image_00" / "data").is_dir() and (path / "image_01" / "data").is_dir()


def read_datetime_stamps(path: Path) -> tuple[np.ndarray, datetime]:
    """Integer nanoseconds since the first stamp, and the first stamp as UTC datetime."""
    if not path.is_file():
        raise DataError(f"{path}: timestamps file not found")
    ns: list[int] = []
    first: datetime | None = None
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.strip()
            if not s:
                continue
            m = _STAMP_RE.fullmatch(s)
            if m is None:
                raise DataError(
                    f"{path}:{lineno}: expected 'YYYY-MM-DD HH:MM:SS.fffffffff', found {s!r}"
                )
            dt = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S").replace(tzinfo=UTC)
            frac = (m.group(2) or "").ljust(9, "0")
            ns.append(int(dt.timestamp()) * 1_000_000_000 + int(frac or 0))
            if first is None:
                first = dt.replace(microsecond=int(frac[:6] or 0))
    if not ns or first is None:
        raise DataError(f"{path}: no timestamps")
    arr = np.asarray(ns, dtype=np.int64)
    return arr - arr[0], first


def _find_calib(drive: Path) -> Path:
    for cand in (drive / "calib_cam_to_cam.txt", drive.parent / "calib_cam_to_cam.txt"):
        if cand.is_file():
            return cand
    raise DataError(
        f"{drive}: calib_cam_to_cam.txt not found (looked in the drive folder and its parent)"
    )


def read_oxts(oxts_dir: Path) -> GpsTrack:
    """oxts/data/*.txt + oxts/timestamps.txt -> GpsTrack (time from the first fix)."""
    files = sorted((oxts_dir / "data").glob("*.txt"))
    if not files:
        raise DataError(f"{oxts_dir / 'data'}: no oxts files found")
    t_ns, t0 = read_datetime_stamps(oxts_dir / "timestamps.txt")
    if t_ns.shape[0] != len(files):
        raise DataError(
            f"{oxts_dir / 'timestamps.txt'}: expected {len(files)} timestamps (one per oxts "
            f"file), found {t_ns.shape[0]}"
        )
    rows = np.empty((len(files), 4))
    for k, f in enumerate(files):
        v = read_number_rows(f, what="oxts file")[0]
        if v.size <= OXTS_SATS_COLUMN:
            raise DataError(f"{f}: expected 30 oxts fields, found {v.size}")
        rows[k] = v[0], v[1], v[2], v[OXTS_SATS_COLUMN]
    t_s = t_ns.astype(np.float64) * 1e-9
    if np.any(np.diff(t_s) <= 0):
        k = int(np.argmax(np.diff(t_s) <= 0)) + 1
        raise DataError(f"{oxts_dir / 'timestamps.txt'}: line {k + 1} does not increase")
    return GpsTrack(
        t_s, rows[:, 0], rows[:, 1], rows[:, 2], None, rows[:, 3], t0, str(oxts_dir)
    )


class KittiRawSequence(StereoSequence):
    """A KITTI raw synced+rectified drive (grayscale cameras 00 = left, 01 = right)."""

    def __init__(self, path: str | os.PathLike) -> None:
        drive = Path(path)
        if not is_kitti_raw(drive):
            raise DataError(
                f"{drive}: not a KITTI raw drive (expected image_00/data/, image_01/data/)"
            )
        self.root = drive
        self.left_paths = list_images(drive / "image_00" / "data")
        if not self.left_paths:
            raise DataError(f"{drive / 'image_00' / 'data'}: no images found")
        self.right_paths = match_right_images(self.left_paths, drive / "image_01" / "data")
        n = len(self.left_paths)

        calib_path = _find_calib(drive)
        calib = read_kitti_calib(calib_path)
        p0 = projection(calib, "P_rect_00", calib_path)
        p1 = projection(calib, "P_rect_01", calib_path)
        first = read_gray(self.left_paths[0])
        camera = camera_from_projections(p0, p1, first.shape[1], first.shape[0], calib_path)

        stamps_path = drive / "image_00" / "timestamps.txt"
        t_ns, self.t0_utc = read_datetime_stamps(stamps_path)
        if t_ns.shape[0] != n:
            raise DataError(
                f"{stamps_path}: expected {n} timestamps (one per image), found {t_ns.shape[0]}"
            )
        timestamps_s = t_ns.astype(np.float64) * 1e-9
        if np.any(np.diff(timestamps_s) < 0):
            k = int(np.argmax(np.diff(timestamps_s) < 0)) + 1
            raise DataError(f"{stamps_path}: line {k + 1} goes back in time")

        gps = read_oxts(drive / "oxts") if (drive / "oxts" / "data").is_dir() else None
        super().__init__(f"kitti-raw/{drive.name}", camera, timestamps_s, None, gps)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        left, right = read_gray_pair(self.left_paths[i], self.right_paths[i])
        check_size(left, self.left_paths[i], self.camera)
        return left, right
