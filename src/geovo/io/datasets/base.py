"""The one stereo-sequence interface every dataset reader implements, plus shared helpers.

A reader parses the metadata (calibration, timestamps, ground truth) when it is
opened and loads images only when a frame is asked for, so opening a long
sequence is cheap. Every image comes out as uint8 HxW grayscale, rectified.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from geovo.errors import DataError
from geovo.types import GpsTrack, StereoCamera, Trajectory

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".pgm", ".ppm", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class StereoFrame:
    """One rectified stereo pair with its time on the sequence clock."""

    index: int
    t_s: float
    left: np.ndarray  # uint8 (H, W)
    right: np.ndarray  # uint8 (H, W)


class StereoSequence(abc.ABC):
    """An indexable, iterable stereo sequence whose images load lazily.

    `ground_truth` holds left-camera poses as the dataset gives them (for KITTI:
    in the frame of camera 0 at frame 0), or None.
    """

    name: str
    camera: StereoCamera
    timestamps_s: np.ndarray
    ground_truth: Trajectory | None
    gps: GpsTrack | None

    def __init__(
        self,
        name: str,
        camera: StereoCamera,
        timestamps_s: np.ndarray,
        ground_truth: Trajectory | None = None,
        gps: GpsTrack | None = None,
    ) -> None:
        self.name = name
        self.camera = camera
        self.timestamps_s = np.asarray(timestamps_s, dtype=np.float64)
        self.ground_truth = ground_truth
        self.gps = gps

    def __len__(self) -> int:
        return int(self.timestamps_s.shape[0])

    def _check_index(self, i: int) -> int:
        n = len(self)
        i = int(i)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"{self.name}: frame {i} out of range 0..{n - 1}")
        return i

    @abc.abstractmethod
    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Rectified uint8 (left, right) of frame i (0 <= i < len)."""

    def load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Rectified uint8 grayscale (left, right) images of frame i (negative i counts back)."""
        return self._load_pair(self._check_index(i))

    def __getitem__(self, i: int) -> StereoFrame:
        i = self._check_index(i)
        left, right = self._load_pair(i)
        return StereoFrame(i, float(self.timestamps_s[i]), left, right)

    def __iter__(self) -> Iterator[StereoFrame]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        c = self.camera
        return (
            f"{type(self).__name__}({self.name!r}, {len(self)} frames, "
            f"{c.width_px}x{c.height_px}, f={c.f_px:.3f} px, b={c.baseline_m:.4f} m)"
        )


# ----------------------------------------------------------------------------- helpers


def to_gray_u8(img: np.ndarray, path: str | os.PathLike) -> np.ndarray:
    """Grayscale uint8 from whatever cv2 read (8/16-bit, 1/3/4 channels)."""
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(img, code)
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise DataError(f"{path}: expected an 8- or 16-bit image, found dtype {img.dtype}")
    return np.ascontiguousarray(img)


def read_gray(path: str | os.PathLike) -> np.ndarray:
    """Read an image as uint8 grayscale; a missing or undecodable file is a DataError."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"{p}: image file not found")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise DataError(f"{p}: cannot decode image (corrupt or unsupported format)")
    return to_gray_u8(img, p)


def read_gray_pair(
    left_path: str | os.PathLike, right_path: str | os.PathLike
) -> tuple[np.ndarray, np.ndarray]:
    """Read a left/right pair and check that both have the same size."""
    left = read_gray(left_path)
    right = read_gray(right_path)
    if left.shape != right.shape:
        raise DataError(
            f"{left_path} is {left.shape[1]}x{left.shape[0]} but {right_path} is "
            f"{right.shape[1]}x{right.shape[0]}: left and right images must have the same size"
        )
    return left, right


def check_size(img: np.ndarray, path: str | os.PathLike, camera: StereoCamera) -> None:
    """A frame whose size differs from the sequence's camera is a DataError naming it."""
    h, w = img.shape[:2]
    if (w, h) != (camera.width_px, camera.height_px):
        raise DataError(
            f"{path}: image is {w}x{h}, expected {camera.width_px}x{camera.height_px} "
            "like the rest of the sequence"
        )


def list_images(folder: Path) -> list[Path]:
    """Image files of a folder, sorted by name (zero-padded names sort in frame order)."""
    if not folder.is_dir():
        raise DataError(f"{folder}: image folder not found")
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def match_right_images(left: Sequence[Path], right_dir: Path) -> list[Path]:
    """The right image with the same file name as each left one; a missing one is a DataError."""
    right = [right_dir / p.name for p in left]
    for r in right:
        if not r.is_file():
            raise DataError(f"{r}: right image missing (its left image exists)")
    return right


def read_number_rows(path: Path, n_cols: int | None = None, what: str = "") -> np.ndarray:
    """(N, C) float64 from a whitespace/comma text file; '#' comments and blank lines skipped.

    Any non-numeric field or a row of the wrong width is a DataError naming the line.
    """
    if not path.is_file():
        raise DataError(f"{path}: {what or 'file'} not found")
    rows: list[list[float]] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            s = line.split("#", 1)[0].replace(",", " ").strip()
            if not s:
                continue
            try:
                vals = [float(x) for x in s.split()]
            except ValueError:
                raise DataError(
                    f"{path}:{lineno}: expected numbers, found {line.strip()[:60]!r}"
                ) from None
            if n_cols is not None and len(vals) != n_cols:
                raise DataError(
                    f"{path}:{lineno}: expected {n_cols} numbers, found {len(vals)}"
                )
            if rows and len(vals) != len(rows[0]):
                raise DataError(
                    f"{path}:{lineno}: expected {len(rows[0])} numbers like line 1, "
                    f"found {len(vals)}"
                )
            rows.append(vals)
    if not rows:
        raise DataError(f"{path}: {what or 'file'} is empty")
    return np.asarray(rows, dtype=np.float64)


def read_times(path: Path, n_expected: int | None = None) -> np.ndarray:
    """One timestamp [s] per line (first column); count checked against the frames."""
    t = read_number_rows(path, what="timestamps file")[:, 0]
    if n_expected is not None and t.shape[0] != n_expected:
        raise DataError(
            f"{path}: expected {n_expected} timestamps (one per frame), found {t.shape[0]}"
        )
    if t.shape[0] > 1 and np.any(np.diff(t) < 0):
        k = int(np.argmax(np.diff(t) < 0)) + 1
        raise DataError(f"{path}: timestamps must not decrease, entry {k + 1} goes back in time")
    return t

