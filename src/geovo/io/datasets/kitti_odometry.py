"""Reader for the KITTI odometry benchmark layout (one sequence folder).

Layout: `image_0/` (left) and `image_1/` (right) rectified grayscale images,
`calib.txt` with `P0:` .. `P3:` projection rows (3x4, row-major), `times.txt`
(seconds, one per frame) and optionally `poses.txt` (ground truth, 12 numbers a
line: left-camera pose of frame i in the coordinates of camera 0 at frame 0).
The rectified camera is f = P0[0,0], cx = P0[0,2], cy = P0[1,2] and the
baseline b = -P1[0,3] / P1[0,0] (P1 = K [I | -b e_x]).
"""

from __future__ import annotations

import os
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
    read_times,
)
from geovo.io.poses import read_kitti_poses
from geovo.io.text import read_text
from geovo.types import StereoCamera


def read_kitti_calib(path: Path) -> dict[str, np.ndarray]:
    """`KEY: v1 v2 ...` lines -> {KEY: array}; P* rows reshaped to 3x4."""
    if not path.is_file():
        raise DataError(f"{path}: KITTI calibration file not found")
    out: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(read_text(path, "KITTI calibration").split("\n"), 1):
            if not line.strip():
                continue
            key, sep, rest = line.partition(":")
            if not sep:
                raise DataError(f"{path}:{lineno}: expected 'KEY: numbers', found {line.strip()!r}")
            try:
                vals = np.array([float(x) for x in rest.split()], dtype=np.float64)
            except ValueError:
                # KITTI raw files carry text fields (calib_time: 09-Jan-2012 13:57:47)
                continue
            if not np.isfinite(vals).all():
                raise DataError(
                    f"{path}:{lineno}: {key.strip()}: NaN or inf value; expected finite numbers"
                )
            out[key.strip()] = vals
    return out


def projection(calib: dict[str, np.ndarray], key: str, path: Path) -> np.ndarray:
    """The 3x4 projection matrix `key` of a parsed KITTI calibration file."""
    if key not in calib:
        raise DataError(f"{path}: missing field {key!r} (expected a 3x4 projection matrix)")
    v = calib[key]
    if v.size != 12:
        raise DataError(f"{path}: field {key!r} must hold 12 numbers, found {v.size}")
    return v.reshape(3, 4)


def camera_from_projections(
    p_left: np.ndarray, p_right: np.ndarray, width_px: int, height_px: int, path: Path
) -> StereoCamera:
    """Rectified stereo camera from the left/right 3x4 projections (right = K [I | -b e_x])."""
    f_px = float(p_left[0, 0])
    if f_px <= 0 or abs(float(p_right[0, 0]) - f_px) > 1e-6 * f_px:
        raise DataError(
            f"{path}: left/right projections must share a positive focal length, found "
            f"{p_left[0, 0]} and {p_right[0, 0]}"
        )
    # Subtract the left camera's own x-offset too (non-zero for KITTI raw P_rect_02/03).
    baseline_m = float(-(p_right[0, 3] - p_left[0, 3]) / p_right[0, 0])
    if baseline_m <= 0:
        raise DataError(
            f"{path}: right projection implies baseline {baseline_m:.6g} m, expected > 0 "
            "(is left/right swapped?)"
        )
    return StereoCamera(
        f_px=f_px,
        cx_px=float(p_left[0, 2]),
        cy_px=float(p_left[1, 2]),
        baseline_m=baseline_m,
        width_px=int(width_px),
        height_px=int(height_px),
    )


def is_kitti_odometry(path: Path) -> bool:
    return (path / "image_0").is_dir() and (path / "image_1").is_dir() and (
        path / "calib.txt"
    ).is_file()


class KittiOdometrySequence(StereoSequence):
    """A KITTI odometry sequence folder (`image_0`, `image_1`, `calib.txt`, `times.txt`)."""

    concurrent_loads = True  # one set of files per frame, nothing streamed

    def __init__(self, path: str | os.PathLike) -> None:
        root = Path(path)
        if not is_kitti_odometry(root):
            raise DataError(
                f"{root}: not a KITTI odometry sequence (expected image_0/, image_1/, calib.txt)"
            )
        self.root = root
        self.left_paths = list_images(root / "image_0")
        if not self.left_paths:
            raise DataError(f"{root / 'image_0'}: no images found")
        self.right_paths = match_right_images(self.left_paths, root / "image_1")
        n = len(self.left_paths)

        calib_path = root / "calib.txt"
        calib = read_kitti_calib(calib_path)
        p0 = projection(calib, "P0", calib_path)
        p1 = projection(calib, "P1", calib_path)
        first = read_gray(self.left_paths[0])
        camera = camera_from_projections(p0, p1, first.shape[1], first.shape[0], calib_path)

        times_path = root / "times.txt"
        if times_path.is_file():
            timestamps_s = read_times(times_path, n)
        else:
            raise DataError(f"{times_path}: timestamps file not found (one time in s per frame)")

        ground_truth = None
        poses_path = root / "poses.txt"
        if poses_path.is_file():
            poses = read_kitti_poses(poses_path)
            if len(poses) != n:
                raise DataError(
                    f"{poses_path}: expected {n} poses (one per frame), found {len(poses)}"
                )
            ground_truth = poses.with_timestamps(timestamps_s)

        super().__init__(f"kitti-odometry/{root.name}", camera, timestamps_s, ground_truth)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        left, right = read_gray_pair(self.left_paths[i], self.right_paths[i])
        check_size(left, self.left_paths[i], self.camera)
        return left, right
