"""Reader for a plain stereo folder: `left/`, `right/`, a timestamps file, `calib.yaml`.

Left and right images pair up by equal file names. Times come from
`frame_times.txt` (or `times.txt`), one value in seconds per frame; without
either file the sequence is refused rather than given invented times.
`calib.yaml` is a file written by `geovo calibrate`: the reader rectifies the
images with it, unless it carries `images_rectified: true` (written by
`geovo extract --calib` / `geovo rectify`), in which case only its rectified
camera is used. A calibration made with `calibrate --swap` takes right/ as its
camera 1. Other tools' calibrations beside the images are read too (OpenCV's
intrinsics.yml + extrinsics.yml, ROS left.yaml + right.yaml or ost.yaml, Kalibr
camchain*.yaml; geovo.calib.formats), with the images' size where the file has none.

Ground truth: `poses_true.txt` (KITTI format, left camera in the frame-0
camera's coordinates), as `geovo simulate drive` writes it. A drive keeps the
truth of its key-frames only (every `keyframe_step`-th frame), so the frame of
each pose is found by its time in `poses_true_tum.txt` (the same poses with
their frame times, written beside it), matched to `frame_times.txt`; without
that file the poses must be one per frame.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from geovo.calib.calibfile import images_rectified, read_calibration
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
from geovo.types import Trajectory

TIME_FILES = ("frame_times.txt", "times.txt")
CALIB_FILES = ("calib.yaml", "calib.yml", "calib.json")
# Other tools' names, looked for after geovo's own (geovo.calib.formats reads them).
OTHER_CALIB_FILES = ("intrinsics.yml", "intrinsics.yaml", "intrinsics.xml", "extrinsics.yml",
                     "extrinsics.yaml", "extrinsics.xml", "ost.yaml", "left.yaml",
                     "camchain.yaml")
GROUND_TRUTH_FILE = "poses_true.txt"
GROUND_TRUTH_TIMES_FILE = "poses_true_tum.txt"
# Every frame's true pose (camera -> ENU), written by newer `simulate drive`s: with it any
# --frame-step has ground truth, not only multiples of the drive's key-frame step.
TRUTH_FRAMES_FILE = "truth_frames.csv"
# Frame times and TUM times are both written from the same doubles (repr, %.18e), so
# they agree exactly; 1 us only absorbs hand-edited rounding, far below a frame period.
_TIME_MATCH_S = 1e-6


def is_plain(path: Path) -> bool:
    return (path / "left").is_dir() and (path / "right").is_dir()


def _first_existing(root: Path, names: tuple[str, ...]) -> Path | None:
    return next((root / n for n in names if (root / n).is_file()), None)


class PlainSequence(StereoSequence):
    """`left/` + `right/` images, `frame_times.txt` and `calib.yaml` in one folder."""

    concurrent_loads = True  # one set of files per frame, nothing streamed

    def __init__(self, path: str | os.PathLike) -> None:
        root = Path(path)
        if not is_plain(root):
            raise DataError(f"{root}: not a plain stereo folder (expected left/ and right/)")
        self.root = root
        self.left_paths = list_images(root / "left")
        if not self.left_paths:
            raise DataError(f"{root / 'left'}: no images found")
        self.right_paths = match_right_images(self.left_paths, root / "right")
        left_names = {p.name for p in self.left_paths}
        extra = sorted(p.name for p in list_images(root / "right") if p.name not in left_names)
        if extra:
            raise DataError(f"{root / 'right' / extra[0]}: right image has no left image")

        times_path = _first_existing(root, TIME_FILES)
        if times_path is None:
            raise DataError(
                f"{root}: timestamps file not found (looked for {', '.join(TIME_FILES)})"
            )
        timestamps_s = read_times(times_path, len(self.left_paths))

        calib_path = _first_existing(root, CALIB_FILES + OTHER_CALIB_FILES)
        if calib_path is None:
            calib_path = next(iter(sorted(root.glob("camchain*.yaml"))), None)
        if calib_path is None:
            raise DataError(
                f"{root}: calibration file not found (looked for {', '.join(CALIB_FILES)}, "
                "OpenCV's intrinsics.yml + extrinsics.yml, ROS left.yaml + right.yaml or "
                "ost.yaml, Kalibr camchain*.yaml; write one with `geovo calibrate`)"
            )
        first = read_gray(self.left_paths[0])
        self.calibration = read_calibration(calib_path, image_size=(first.shape[1],
                                                                    first.shape[0]))
        self.rectify = not images_rectified(calib_path)
        gt, frames = _ground_truth(root, timestamps_s, times_path)
        super().__init__(f"plain/{root.name}", self.calibration.camera, timestamps_s, gt)
        self.ground_truth_frames = frames
        self.ground_truth_source = str(root / GROUND_TRUTH_FILE)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        lp, rp = self.left_paths[i], self.right_paths[i]
        left, right = read_gray_pair(lp, rp)
        check_size(left, lp, self.camera)
        if self.rectify:  # honours a swapped calibration (right/ is then camera 1)
            left, right = self.calibration.rectify_files_pair(left, right)
        return left, right


def _ground_truth(root: Path, frame_t_s: np.ndarray,
                  times_path: Path) -> tuple[Trajectory | None, np.ndarray | None]:
    """poses_true.txt and the frame of each pose (see the module docstring), or (None, None)."""
    from geovo.io.poses import read_kitti_poses, read_tum_trajectory

    path = root / GROUND_TRUTH_FILE
    if not path.is_file():
        return None, None
    poses = read_kitti_poses(path).poses
    every = _truth_of_every_frame(root / TRUTH_FRAMES_FILE, frame_t_s)
    if every is not None:
        return every, np.arange(frame_t_s.size, dtype=np.int64)
    tum_path = root / GROUND_TRUTH_TIMES_FILE
    if not tum_path.is_file():
        if poses.shape[0] != frame_t_s.shape[0]:
            raise DataError(f"{path}: {poses.shape[0]} poses for {frame_t_s.shape[0]} frames, "
                            f"and no {GROUND_TRUTH_TIMES_FILE} beside it to tell which frame "
                            "each pose belongs to")
        frames = np.arange(poses.shape[0])
        return Trajectory(poses, frame_t_s.copy()), frames
    tum = read_tum_trajectory(tum_path)
    if len(tum) != poses.shape[0]:
        raise DataError(f"{tum_path}: {len(tum)} poses, but {path.name} has {poses.shape[0]}; "
                        "they must be the same poses")
    t = np.asarray(tum.timestamps_s, dtype=np.float64)
    k = np.clip(np.searchsorted(frame_t_s, t), 1, frame_t_s.size - 1) if frame_t_s.size > 1 \
        else np.zeros(t.size, np.int64)
    if frame_t_s.size > 1:
        k = np.where(np.abs(frame_t_s[k - 1] - t) <= np.abs(frame_t_s[k] - t), k - 1, k)
    off = np.abs(frame_t_s[k] - t)
    if np.any(off > _TIME_MATCH_S):
        i = int(np.argmax(off > _TIME_MATCH_S))
        raise DataError(f"{tum_path}: pose {i + 1} has time {float(t[i])!r} s, which is no frame "
                        f"time of {times_path.name} (nearest {float(frame_t_s[k[i]])!r} s)")
    if np.any(np.diff(k) <= 0):
        i = int(np.argmax(np.diff(k) <= 0)) + 1
        raise DataError(f"{tum_path}: pose {i + 1} is not after pose {i} in frame order")
    # the TUM copy must hold the same positions (a stale file beside new poses would
    # give the truth of other frames); both are written from the same numbers
    dev = np.abs(tum.poses[:, :3, 3] - poses[:, :3, 3]).max()
    if dev > 1e-6:
        raise DataError(f"{tum_path}: positions differ from {path.name} by up to {dev:.3g} m; "
                        "they must be the same poses")
    return Trajectory(poses, frame_t_s[k]), k.astype(np.int64)


def _truth_of_every_frame(path: Path, frame_t_s: np.ndarray) -> Trajectory | None:
    """truth_frames.csv as poses relative to frame 0 (as poses_true.txt), or None.

    Used only when it has one row per frame with the frames' own times; anything else
    (an older drive, a hand-edited file) falls back to poses_true.txt.
    """
    if not path.is_file():
        return None
    from scipy.spatial.transform import Rotation

    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as err:
        raise DataError(f"{path}: not a truth_frames.csv table of numbers ({err})") from None
    if data.shape != (frame_t_s.size, 13) or not np.isfinite(data).all():
        return None
    if np.abs(data[:, 1] - frame_t_s).max() > _TIME_MATCH_S:
        return None
    world = np.tile(np.eye(4), (data.shape[0], 1, 1))
    world[:, :3, :3] = Rotation.from_quat(data[:, 9:13]).as_matrix()
    world[:, :3, 3] = data[:, 3:6]
    rel = np.linalg.inv(world[0]) @ world
    return Trajectory(rel, frame_t_s.copy())
