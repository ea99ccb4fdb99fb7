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

TIME_FILES = ("frame_times.txt", "times.txt")
CALIB_FILES = ("calib.yaml", "calib.yml", "calib.json")
# Other tools' names, looked for after geovo's own (geovo.calib.formats reads them).
OTHER_CALIB_FILES = ("intrinsics.yml", "intrinsics.yaml", "intrinsics.xml", "extrinsics.yml",
                     "extrinsics.yaml", "extrinsics.xml", "ost.yaml", "left.yaml",
                     "camchain.yaml")


def is_plain(path: Path) -> bool:
    return (path / "left").is_dir() and (path / "right").is_dir()


def _first_existing(root: Path, names: tuple[str, ...]) -> Path | None:
    return next((root / n for n in names if (root / n).is_file()), None)


class PlainSequence(StereoSequence):
    """`left/` + `right/` images, `frame_times.txt` and `calib.yaml` in one folder."""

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
        super().__init__(f"plain/{root.name}", self.calibration.camera, timestamps_s)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        lp, rp = self.left_paths[i], self.right_paths[i]
        left, right = read_gray_pair(lp, rp)
        check_size(left, lp, self.camera)
        if self.rectify:  # honours a swapped calibration (right/ is then camera 1)
            left, right = self.calibration.rectify_files_pair(left, right)
        return left, right
