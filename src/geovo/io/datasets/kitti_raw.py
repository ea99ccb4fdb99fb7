"""Reader for KITTI raw drives, both forms: `*_sync` (rectified) and `*_extract` (as recorded).

Layout (KITTI raw devkit): `<date>/<date>_drive_XXXX_{sync,extract}/` holds
`image_00/data/*.png` (left grey), `image_01/data/*.png` (right grey), each with
a `timestamps.txt` of date-time lines, and optionally `oxts/` (GPS/INS, see
geovo.io.gps.oxts). `calib_cam_to_cam.txt`, `calib_imu_to_velo.txt` and
`calib_velo_to_cam.txt` live in the date folder (also looked for in the drive).

The form is told by the first left image's size, not by the folder name: the
rectified size `S_rect_00` means sync (images used as they are, paired by file
name), the raw size `S_00` means extract: each camera is rectified on the fly
with OpenCV from `K_0x, D_0x, R_rect_0x, P_rect_0x` to `S_rect_0x` (maps
computed once), and left/right are paired by their own timestamps within half
a frame period; unpaired frames are dropped with one warning listing them.

Image `NNNNNNNNNN.png` has its stamp on line NNNNNNNNNN (0-based) of its
camera's `timestamps.txt`, as the devkit reads it. Real extract drives miss a
file on one side now and then but keep one line per index, so a missing image
is an unused line, and its partner on the other side an unpaired frame.
Any other size is an error naming the file (calibration and images disagree).
A calibration without S_* fields cannot be checked and is read as sync.

Frame times are the left stamps, seconds from the first used left frame, in
integer nanoseconds first so the 9-digit stamps keep their precision. With
OXTS and the two rigid calibrations the drive has ground truth: the pose of
rectified camera 0 at every frame time (METHOD §8).
"""

from __future__ import annotations

import os
import warnings
from datetime import datetime
from pathlib import Path

import cv2
import numpy as np

from geovo.errors import DataError
from geovo.io.datasets.base import (
    StereoSequence,
    list_images,
    match_right_images,
    read_gray,
)
from geovo.io.datasets.kitti_odometry import camera_from_projections, projection, read_kitti_calib
from geovo.io.datasets.pairing import pair_by_time
from geovo.io.gps.oxts import (
    cam0_ground_truth,
    ns_to_datetime,
    oxts_dir,
    read_oxts,
    read_oxts_log,
    read_stamps_ns,
    rigid,
    stamps_of_files,
)
from geovo.types import Trajectory

__all__ = ["KittiRawSequence", "UnpairedFramesWarning", "cam0_from_imu", "is_kitti_raw",
           "kitti_raw_ground_truth", "read_datetime_stamps", "read_oxts"]


class UnpairedFramesWarning(UserWarning):
    """Left or right frames without a partner within half a frame period were dropped."""


def is_kitti_raw(path: Path) -> bool:
    return (path / "image_00" / "data").is_dir() and (path / "image_01" / "data").is_dir()


def read_datetime_stamps(path: Path) -> tuple[np.ndarray, datetime]:
    """Integer nanoseconds since the first stamp, and the first stamp as UTC datetime."""
    ns = read_stamps_ns(path)
    return ns - ns[0], ns_to_datetime(ns[0])


def _find(drive: Path, name: str, required: bool = True) -> Path | None:
    for cand in (drive / name, drive.parent / name):
        if cand.is_file():
            return cand
    if required:
        raise DataError(f"{drive}: {name} not found (looked in the drive folder and its parent)")
    return None


def _field(calib: dict[str, np.ndarray], key: str, size: int, path: Path) -> np.ndarray:
    if key not in calib:
        raise DataError(f"{path}: missing field {key!r} (needed to rectify an extract drive)")
    v = calib[key]
    if v.size != size:
        raise DataError(f"{path}: field {key!r} must hold {size} numbers, found {v.size}")
    return v


def _size(calib: dict[str, np.ndarray], key: str) -> tuple[int, int] | None:
    v = calib.get(key)
    return (int(round(v[0])), int(round(v[1]))) if v is not None and v.size == 2 else None


def _rigid_file(path: Path) -> np.ndarray:
    calib = read_kitti_calib(path)
    return rigid(_field(calib, "R", 9, path), _field(calib, "T", 3, path))


def cam0_from_imu(drive: str | os.PathLike) -> np.ndarray:
    """T_cam0_imu = R_rect_00 T_velo_cam T_imu_velo (4x4: IMU coordinates -> rectified cam 0)."""
    d = Path(drive)
    cam_path = _find(d, "calib_cam_to_cam.txt")
    assert cam_path is not None
    r_rect = rigid(_field(read_kitti_calib(cam_path), "R_rect_00", 9, cam_path), np.zeros(3))
    velo_cam = _rigid_file(_find(d, "calib_velo_to_cam.txt"))  # type: ignore[arg-type]
    imu_velo = _rigid_file(_find(d, "calib_imu_to_velo.txt"))  # type: ignore[arg-type]
    return r_rect @ velo_cam @ imu_velo


def kitti_raw_ground_truth(drive: str | os.PathLike,
                           frame_t_ns: np.ndarray | None = None) -> np.ndarray:
    """(N, 4, 4) rectified camera-0 poses at the frame times (default: image_00 stamps)."""
    d = Path(drive)
    if frame_t_ns is None:
        frame_t_ns = read_stamps_ns(d / "image_00" / "timestamps.txt")
    return cam0_ground_truth(read_oxts_log(d), cam0_from_imu(d), frame_t_ns)


class KittiRawSequence(StereoSequence):
    """A KITTI raw drive, sync or extract form (grey cameras 00 = left, 01 = right)."""

    concurrent_loads = True  # one set of files per frame, nothing streamed

    def __init__(self, path: str | os.PathLike) -> None:
        drive = Path(path)
        if not is_kitti_raw(drive):
            raise DataError(
                f"{drive}: not a KITTI raw drive (expected image_00/data/, image_01/data/)"
            )
        self.root = drive
        left_dir, right_dir = drive / "image_00" / "data", drive / "image_01" / "data"
        left_paths = list_images(left_dir)
        if not left_paths:
            raise DataError(f"{left_dir}: no images found")
        calib_path = _find(drive, "calib_cam_to_cam.txt")
        assert calib_path is not None
        calib = read_kitti_calib(calib_path)
        p0 = projection(calib, "P_rect_00", calib_path)
        p1 = projection(calib, "P_rect_01", calib_path)
        first = read_gray(left_paths[0])
        size = (first.shape[1], first.shape[0])
        self.form = self._form(size, calib, calib_path, left_paths[0])
        out_size = _size(calib, "S_rect_00") or size
        camera = camera_from_projections(p0, p1, out_size[0], out_size[1], calib_path)

        left_ns = self._stamps(drive / "image_00" / "timestamps.txt", left_paths)
        self._maps: list[tuple[np.ndarray, np.ndarray]] | None = None
        if self.form == "sync":
            self.left_paths = left_paths
            self.right_paths = match_right_images(left_paths, right_dir)
            frame_ns = left_ns
        else:
            right_paths = list_images(right_dir)
            if not right_paths:
                raise DataError(f"{right_dir}: no images found")
            right_ns = self._stamps(drive / "image_01" / "timestamps.txt", right_paths)
            pairing = pair_by_time(left_ns, right_ns)
            if pairing.left.size == 0:
                raise DataError(f"{drive}: no left/right frames within half a frame period of "
                                "each other (check image_00/01 timestamps.txt)")
            if pairing.unpaired_left.size or pairing.unpaired_right.size:
                # named by file number: with missing files, positions would mislead
                labels = ([p.stem.lstrip("0") or "0" for p in left_paths],
                          [p.stem.lstrip("0") or "0" for p in right_paths])
                which = pairing.describe("left (image_00)", "right (image_01)", labels=labels)
                warnings.warn(f"{drive}: dropped unpaired {which}", UnpairedFramesWarning,
                              stacklevel=2)
            self.left_paths = [left_paths[i] for i in pairing.left]
            self.right_paths = [right_paths[i] for i in pairing.right]
            frame_ns = left_ns[pairing.left]
            self._maps = [self._rect_map(calib, calib_path, cam) for cam in ("00", "01")]
            self._raw_sizes = [_size(calib, "S_00"), _size(calib, "S_01")]
        self.frame_t_ns = frame_ns
        self.t0_utc = ns_to_datetime(frame_ns[0])
        timestamps_s = (frame_ns - frame_ns[0]).astype(np.float64) * 1e-9

        gps = gt = None
        self.ground_truth_error = ""
        if oxts_dir(drive / "oxts") is not None:
            gps = read_oxts(drive / "oxts")
            try:
                gt = Trajectory(kitti_raw_ground_truth(drive, frame_ns), timestamps_s)
            except DataError as err:  # GPS stays usable; --evaluate reports why
                self.ground_truth_error = str(err)
        super().__init__(f"kitti-raw/{drive.name}", camera, timestamps_s, gt, gps)

    @staticmethod
    def _form(size: tuple[int, int], calib: dict, calib_path: Path, image: Path) -> str:
        s_rect, s_raw = _size(calib, "S_rect_00"), _size(calib, "S_00")
        if s_rect is None and s_raw is None:
            return "sync"
        if size == s_rect:
            return "sync"
        if size == s_raw:
            return "extract"
        fits = " or ".join(f"{k} {v[0]}x{v[1]}" for k, v in (("S_rect_00 (sync)", s_rect),
                                                           ("S_00 (extract)", s_raw)) if v)
        raise DataError(f"{image}: image is {size[0]}x{size[1]}, but {calib_path.name} expects "
                        f"{fits}; images and calibration disagree (resized images?)")

    @staticmethod
    def _stamps(path: Path, images: list[Path]) -> np.ndarray:
        """Line i of timestamps.txt for image i (devkit); missing images leave lines unused."""
        return stamps_of_files(path, images, strict=False)

    @staticmethod
    def _rect_map(calib: dict, path: Path, cam: str) -> tuple[np.ndarray, np.ndarray]:
        k = _field(calib, f"K_{cam}", 9, path).reshape(3, 3)
        d = _field(calib, f"D_{cam}", 5, path)
        r = _field(calib, f"R_rect_{cam}", 9, path).reshape(3, 3)
        p = projection(calib, f"P_rect_{cam}", path)
        size = _size(calib, f"S_rect_{cam}")
        if size is None:
            raise DataError(f"{path}: missing field 'S_rect_{cam}' (rectified image size)")
        return cv2.initUndistortRectifyMap(k, d, r, p[:3, :3], size, cv2.CV_16SC2)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        out = []
        for k, p in enumerate((self.left_paths[i], self.right_paths[i])):
            img = read_gray(p)
            want = (self.camera.width_px, self.camera.height_px) if self._maps is None \
                else self._raw_sizes[k]
            if want is not None and (img.shape[1], img.shape[0]) != want:
                raise DataError(f"{p}: image is {img.shape[1]}x{img.shape[0]}, expected "
                                f"{want[0]}x{want[1]} like the rest of the drive")
            if self._maps is not None:
                img = cv2.remap(img, self._maps[k][0], self._maps[k][1], cv2.INTER_CUBIC)
            out.append(img)
        return out[0], out[1]
