"""PointGrey Bumblebee2 raw frames: interleaved 16-bit PGM with an embedded cycle-time stamp.

Each raw frame is a binary PGM (`P5`, 640x480, maxval 65535) whose 16-bit
pixels hold one byte of the left image (even bytes of the pixel data) and one
of the right image (odd bytes). The camera overwrites the first four pixel-data
bytes b0..b3 with its IEEE-1394 cycle time `w = b1<<24 | b0<<16 | b3<<8 | b2`
(METHOD §1): seconds = bits 31..25 (wraps every 128 s), cycle count = bits
24..12 (8000/s), cycle offset = bits 11..0 (3072 per cycle).

Masking: those bytes are pixels (0,0) and (0,1) of both images. They are
overwritten with the pixel directly below them (row 1, same column), the
nearest neighbour that carries image content, so no stamp value leaks into an
image.

Time: stamps are unwrapped by taking every frame-to-frame difference modulo
128 s into (-64, 64] s and summing, so a roll-over adds 128 s while a frame
whose stamp is a little earlier than its predecessor's ("out of order", e.g.
written late by the bus buffer) keeps its true, earlier time instead of
jumping 128 s ahead. Such frames are put back in stamp order (`stamp_order`)
and reported: the camera clock, not the file order, says when a frame was taken.
A gap of more than 64 s between consecutive frames cannot be told from a
roll-over: it looks like a frame that is 128 s - gap early. Frames more than
1 s early, and frames with equal stamps, are therefore refused naming the file
rather than silently reordered (gaps of a whole multiple of 128 s stay undetectable).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from geovo.calib.calibfile import read_calibration
from geovo.calib.rectify import StereoCalibration
from geovo.errors import DataError
from geovo.io.datasets.base import StereoSequence

ROLLOVER_S = 128.0
CYCLES_PER_S = 8000.0
OFFSETS_PER_CYCLE = 3072.0
MAX_LATE_S = 1.0  # a late bus write is a few frames (40 ms each) behind, never a second
_HEADER_RE = re.compile(rb"P5(?:\s|#[^\n]*\n)+(\d+)(?:\s|#[^\n]*\n)+(\d+)(?:\s|#[^\n]*\n)+(\d+)\s")


def parse_pgm_header(data: bytes, path: str | os.PathLike) -> tuple[int, int, int, int]:
    """(width, height, maxval, offset of the pixel data) of a binary PGM."""
    m = _HEADER_RE.match(data[:512])
    if m is None:
        raise DataError(f"{path}: not a binary PGM (expected a 'P5' header)")
    w, h, maxval = (int(x) for x in m.groups())
    return w, h, maxval, m.end()


def is_bumblebee_raw(path: Path) -> bool:
    """True for a 16-bit binary PGM (the header alone is checked)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
        _, _, maxval, _ = parse_pgm_header(head, path)
    except (OSError, DataError):
        return False
    return maxval > 255


def read_bumblebee_raw(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, int]:
    """(left, right, stamp_word) of one raw frame; stamp pixels masked (module doc)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{p}: raw frame not found") from None
    w, h, maxval, start = parse_pgm_header(data, p)
    if maxval <= 255:
        raise DataError(
            f"{p}: expected a 16-bit PGM (maxval 65535, interleaved left/right), found "
            f"maxval {maxval}"
        )
    n = w * h * 2
    if len(data) - start < n:
        raise DataError(
            f"{p}: truncated raw frame, expected {n} pixel bytes for {w}x{h}, found "
            f"{len(data) - start}"
        )
    if h < 2 or w < 2:
        raise DataError(f"{p}: raw frame {w}x{h} too small to hold a stamp")
    pix = np.frombuffer(data, dtype=np.uint8, count=n, offset=start).reshape(h, w, 2)
    b0, b1, b2, b3 = (int(x) for x in pix[0, :2].ravel())
    word = (b1 << 24) | (b0 << 16) | (b3 << 8) | b2
    left = pix[:, :, 0].copy()
    right = pix[:, :, 1].copy()
    for img in (left, right):
        img[0, :2] = img[1, :2]
    return left, right, word


def cycle_time_to_seconds(word: np.ndarray | int) -> np.ndarray:
    """IEEE-1394 cycle-time word(s) -> seconds within the 128 s period (vectorised)."""
    w = np.asarray(word, dtype=np.uint64)
    seconds = (w >> np.uint64(25)) & np.uint64(0x7F)
    cycles = (w >> np.uint64(12)) & np.uint64(0x1FFF)
    offset = w & np.uint64(0xFFF)
    return seconds.astype(np.float64) + (
        cycles.astype(np.float64) + offset.astype(np.float64) / OFFSETS_PER_CYCLE
    ) / CYCLES_PER_S


def unwrap_times(seconds: np.ndarray) -> np.ndarray:
    """Unwrap the 128 s roll-over, frame 0 at 0 (see module doc for out-of-order frames)."""
    s = np.asarray(seconds, dtype=np.float64).ravel()
    if s.size == 0:
        return s.copy()
    d = np.diff(s)
    d = (d + ROLLOVER_S / 2) % ROLLOVER_S - ROLLOVER_S / 2  # into [-64, 64)
    # A drop of exactly 64 s is ambiguous; count it as the roll-over (forward in time).
    d[d == -ROLLOVER_S / 2] = ROLLOVER_S / 2
    return np.concatenate([[0.0], np.cumsum(d)])


def stamp_order(times_s: np.ndarray) -> np.ndarray:
    """Indices that put frames in camera-time order (stable: equal stamps keep file order)."""
    return np.argsort(np.asarray(times_s), kind="stable")


def list_raw_frames(folder: Path) -> list[Path]:
    """The raw `*.pgm` frames of a folder in file-name order."""
    if not folder.is_dir():
        raise DataError(f"{folder}: raw frame folder not found")
    frames = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".pgm" and p.is_file())
    if not frames:
        raise DataError(f"{folder}: no raw frames (*.pgm) found")
    return frames


def read_stamps(frames: list[Path]) -> np.ndarray:
    """Stamp words of all frames, reading only the first bytes of each file.

    Also checks every file's size and that all frames share one image size, so a
    truncated or odd frame fails before anything is extracted.
    """
    words = np.empty(len(frames), dtype=np.uint64)
    size: tuple[int, int] | None = None
    for k, p in enumerate(frames):
        with open(p, "rb") as fh:
            head = fh.read(512)
        w, h, maxval, start = parse_pgm_header(head, p)
        if maxval <= 255 or len(head) < start + 4:
            raise DataError(f"{p}: expected a 16-bit raw PGM frame with a cycle-time stamp")
        n_bytes = p.stat().st_size - start
        if n_bytes < w * h * 2:
            raise DataError(
                f"{p}: truncated raw frame, expected {w * h * 2} pixel bytes for {w}x{h}, "
                f"found {n_bytes}"
            )
        if size is None:
            size = (w, h)
        elif (w, h) != size:
            raise DataError(
                f"{p}: raw frame is {w}x{h}, expected {size[0]}x{size[1]} like {frames[0].name}"
            )
        b0, b1, b2, b3 = head[start : start + 4]
        words[k] = (b1 << 24) | (b0 << 16) | (b3 << 8) | b2
    return words


def check_stamp_steps(frames: list[Path], t_s: np.ndarray) -> None:
    """Refuse stamps that cannot be put in order honestly (module doc).

    Two frames with the same stamp leave their order unknown; a frame more than
    MAX_LATE_S earlier than the one before it is not a late bus write but either a
    gap of more than 64 s (indistinguishable from the roll-over) or a mixed-up folder.
    """
    d = np.diff(t_s)
    same = np.flatnonzero(d == 0)
    if same.size:
        k = int(same[0])
        raise DataError(
            f"{frames[k + 1]}: same camera stamp as {frames[k].name}; duplicated frame? "
            "(stamps must differ so the frame order is known)"
        )
    back = np.flatnonzero(d < -MAX_LATE_S)
    if back.size:
        k = int(back[0])
        raise DataError(
            f"{frames[k + 1]}: camera stamp {-d[k]:.3f} s before {frames[k].name}'s: either a gap "
            f"of {ROLLOVER_S + d[k]:.3f} s (over 64 s cannot be told from the 128 s clock "
            f"roll-over) or frames out of order by more than {MAX_LATE_S:g} s; split the folder "
            "at the gap"
        )


def scan_raw_folder(folder: Path) -> tuple[list[Path], np.ndarray, list[Path]]:
    """Frames in camera-time order, their times [s] (first frame 0), out-of-order files.

    A frame is out of order when its stamp is earlier than that of the frame
    before it in file order; it is moved to its place in time (module doc).
    """
    frames = list_raw_frames(folder)
    t_file = unwrap_times(cycle_time_to_seconds(read_stamps(frames)))
    check_stamp_steps(frames, t_file)
    late = [frames[k + 1] for k in np.flatnonzero(np.diff(t_file) < 0)]
    order = stamp_order(t_file)
    t = t_file[order]
    return [frames[k] for k in order], t - t[0], late


class BumblebeeSequence(StereoSequence):
    """A folder of Bumblebee2 raw frames plus the rig's calibration file (to rectify)."""

    concurrent_loads = True  # one set of files per frame, nothing streamed

    def __init__(
        self, path: str | os.PathLike, calibration: StereoCalibration | None = None
    ) -> None:
        root = Path(path)
        self.frames, times_s, self.out_of_order = scan_raw_folder(root)
        if calibration is None:
            calib_path = root / "calib.yaml"
            if not calib_path.is_file():
                raise DataError(
                    f"{root}: Bumblebee raw frames need a calibration to be rectified: put "
                    "calib.yaml (from `geovo calibrate`) in the folder or pass one"
                )
            calibration = read_calibration(calib_path)
        self.calibration = calibration
        super().__init__(f"bumblebee/{root.name}", calibration.camera, times_s)

    def _load_pair(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        left, right, _ = read_bumblebee_raw(self.frames[i])
        try:
            return self.calibration.rectify_pair(left, right)
        except DataError as err:
            raise DataError(f"{self.frames[i]}: {err}") from None
