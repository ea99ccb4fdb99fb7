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

from geovo.errors import ConfigError, DataError
from geovo.io.text import read_text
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
    in the frame of camera 0 at frame 0), or None. Pose i belongs to frame i,
    unless `ground_truth_frames` names the frame of each pose (a simulated drive
    keeps the truth of its key-frames only); `ground_truth_at` looks them up.
    """

    name: str
    camera: StereoCamera
    timestamps_s: np.ndarray
    ground_truth: Trajectory | None
    gps: GpsTrack | None
    ground_truth_frames: np.ndarray | None = None  # frame of each ground-truth pose
    # True when the truth has its own clock (EuRoC's 200 Hz motion capture): poses are
    # looked up at the frames' times, not by index
    ground_truth_by_time: bool = False
    ground_truth_source: str = "the ground truth"  # named in errors
    # load_pair may run on several threads at once and out of order (each frame is its own
    # files); False (a streamed input) makes the VO's read-ahead load one frame at a time
    concurrent_loads: bool = False

    def __init__(
        self,
        name: str,
        camera: StereoCamera,
        timestamps_s: np.ndarray,
        ground_truth: Trajectory | None = None,
        gps: GpsTrack | None = None,
    ) -> None:
        self.name = name
        self.camera = check_camera(camera, name)
        self.timestamps_s = check_timestamps(np.asarray(timestamps_s, dtype=np.float64), name)
        self.ground_truth = ground_truth
        self.gps = gps

    def __len__(self) -> int:
        return int(self.timestamps_s.shape[0])

    def ground_truth_at(self, frame_index: np.ndarray) -> np.ndarray:
        """(K, 4, 4) ground-truth poses of the given frames; a frame without one is an error."""
        gt = self.ground_truth
        if gt is None:
            raise ConfigError(f"{self.name}: no ground truth in the dataset")
        idx = np.asarray(frame_index, dtype=np.int64)
        if self.ground_truth_by_time:
            return self._ground_truth_by_time(gt, idx)
        frames = self.ground_truth_frames
        if frames is None:
            if idx.size and int(idx.max()) >= len(gt):
                raise DataError(f"{self.name}: {self.ground_truth_source} holds {len(gt)} "
                                f"poses, but the VO used frame {int(idx.max())}")
            return gt.poses[idx]
        pos = np.clip(np.searchsorted(frames, idx), 0, frames.size - 1)
        missing = idx[frames[pos] != idx]
        if missing.size:
            step = np.unique(np.diff(frames))
            if frames[0] == 0 and step.size == 1:
                k = int(step[0])
                have = (f"the truth of one frame in {k} only (frames 0, {k}, {2 * k}, ...); "
                        f"use --frame-step {k} or a multiple of it")
            else:
                have = (f"the truth of {frames.size} frames only ("
                        + ", ".join(str(int(f)) for f in frames[:6])
                        + (", ..." if frames.size > 6 else "") + ")")
            raise ConfigError(f"{self.name}: no ground truth for frame {int(missing[0])}: "
                              f"{self.ground_truth_source} holds {have}")
        return gt.poses[pos]

    def _ground_truth_by_time(self, gt: Trajectory, idx: np.ndarray) -> np.ndarray:
        """Truth interpolated at the frames' times (slerp); a frame outside it is an error.

        A frame farther than two truth intervals from the nearest truth sample (a gap in
        the motion capture) has no truth either: interpolating across it would invent one.
        """
        from geovo.io.gps.oxts import interpolate_poses

        t_gt = gt.timestamps_s
        t = self.timestamps_s[idx]
        if t_gt is None or t_gt.size < 2:
            raise DataError(f"{self.name}: {self.ground_truth_source} needs at least 2 "
                            "timestamped poses")
        max_gap_s = 2.0 * float(np.median(np.diff(t_gt)))
        pos = np.clip(np.searchsorted(t_gt, t), 1, t_gt.size - 1)
        near_s = np.minimum(np.abs(t - t_gt[pos - 1]), np.abs(t_gt[pos] - t))
        bad = (t < t_gt[0]) | (t > t_gt[-1]) | (near_s > max_gap_s)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ConfigError(
                f"{self.name}: no ground truth for frame {int(idx[k])} (t={t[k]:.3f} s on the "
                f"camera clock): {self.ground_truth_source} covers {t_gt[0]:.3f}..{t_gt[-1]:.3f} "
                f"s (gaps above {max_gap_s:.3f} s count as none); {int(bad.sum())} of "
                f"{idx.size} frames used have no truth")
        return interpolate_poses(t_gt, gt.poses, t)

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
        i = self._check_index(i)
        left, right = self._load_pair(i)
        check_not_identical(left, right, f"{self.name}: frame {i}")
        return left, right

    def __getitem__(self, i: int) -> StereoFrame:
        i = self._check_index(i)
        left, right = self.load_pair(i)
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


def check_camera(camera: StereoCamera, where: str) -> StereoCamera:
    """Refuse a camera the VO cannot use: NaN/inf, f or baseline <= 0, an empty image.

    Every reader's camera passes here, so a NaN cx from any file stops at the
    reader instead of flowing into poses and invalid JSON.
    """
    for key, value in camera.to_dict().items():
        v = float(value)
        if not np.isfinite(v):
            raise DataError(f"{where}: camera parameter {key} is {v}; expected a finite number")
        if key in ("f_px", "baseline_m", "width_px", "height_px") and v <= 0:
            raise DataError(f"{where}: camera parameter {key} is {v:g}; expected > 0")
    return camera


def check_timestamps(t_s: np.ndarray, where: str) -> np.ndarray:
    """Frame times must be finite and strictly increase (a duplicate gives a zero time step)."""
    if t_s.ndim != 1:
        raise DataError(f"{where}: timestamps must be one number per frame, found {t_s.shape}")
    bad = ~np.isfinite(t_s)
    if bad.any():
        k = int(np.argmax(bad))
        raise DataError(f"{where}: timestamp of frame {k} is {float(t_s[k])}; expected finite")
    step = np.flatnonzero(np.diff(t_s) <= 0)
    if step.size:
        k = int(step[0]) + 1
        kind = "duplicates" if t_s[k] == t_s[k - 1] else "goes back from"
        raise DataError(
            f"{where}: timestamp of frame {k} ({float(t_s[k])!r} s) {kind} frame {k - 1} "
            f"({float(t_s[k - 1])!r} s); frame times must strictly increase"
        )
    return t_s


def check_not_identical(left: np.ndarray, right: np.ndarray, where: str) -> None:
    """Left equal to right (a copied folder) means zero disparity everywhere: no depth at all.

    A uniform frame (lens cap, black start-up frame) is equal on both sides for a real
    rig too, so only a textured pair is refused.
    """
    if left.shape == right.shape and np.array_equal(left, right) and left.min() != left.max():
        raise DataError(
            f"{where}: left and right images are identical (zero disparity everywhere, so "
            "no depth); is the right folder a copy of the left one?"
        )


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
    for lineno, line in enumerate(read_text(path, what or "text").split("\n"), 1):
            s = line.split("#", 1)[0].replace(",", " ").strip()
            if not s:
                continue
            try:
                vals = [float(x) for x in s.split()]
            except ValueError:
                raise DataError(
                    f"{path}:{lineno}: expected numbers, found {line.strip()[:60]!r}"
                ) from None
            if not all(np.isfinite(vals)):
                raise DataError(f"{path}:{lineno}: NaN or inf value; expected finite numbers")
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
    return check_timestamps(t, str(path))

