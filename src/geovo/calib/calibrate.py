"""Stereo calibration from left/right photos of a board (OpenCV calib3d).

Steps: pair the photos by file name, find the board with sub-pixel corners in
both images of each pair (pairs where it is not found in both are skipped and
listed), calibrate each camera alone, then refine both cameras and R, T jointly
with `stereoCalibrate`, and rectify with `stereoRectify`. The result carries the
RMS and per-view errors plus warnings a person should read (few pairs, board
covering little of the image). Lengths come out in the unit of `square`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np

from geovo.calib.rectify import StereoCalibration, stereo_rectify
from geovo.errors import CalibrationError, ConfigError, DataError
from geovo.io.datasets.base import IMAGE_SUFFIXES, read_gray

Pattern = Literal["chessboard", "circles", "acircles"]
MIN_GOOD_PAIRS = 10
MIN_COVERAGE = 0.4  # union of board outlines over views, as a share of the image area
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
CALIB_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-6)


@dataclass(frozen=True)
class CalibrationFlags:
    """OpenCV calibration model choices (the CALIB_* flags), off by default."""

    fix_aspect_ratio: bool = False
    same_focal_length: bool = False
    rational_model: bool = False
    zero_tangent_dist: bool = False
    fix_k: tuple[int, ...] = ()  # radial coefficients held at 0, 1..6

    def mono(self) -> int:
        f = 0
        if self.fix_aspect_ratio:
            f |= cv2.CALIB_FIX_ASPECT_RATIO
        if self.rational_model:
            f |= cv2.CALIB_RATIONAL_MODEL
        if self.zero_tangent_dist:
            f |= cv2.CALIB_ZERO_TANGENT_DIST
        for k in self.fix_k:
            if not 1 <= k <= 6:
                raise ConfigError(f"--fix-k: expected radial coefficient numbers 1..6, got {k}")
            f |= getattr(cv2, f"CALIB_FIX_K{k}")
        return f

    def stereo(self) -> int:
        f = self.mono() | cv2.CALIB_USE_INTRINSIC_GUESS
        if self.same_focal_length:
            f |= cv2.CALIB_SAME_FOCAL_LENGTH
        return f

    def names(self) -> list[str]:
        out = [n for n in ("fix_aspect_ratio", "same_focal_length", "rational_model",
                           "zero_tangent_dist") if getattr(self, n)]
        out += [f"fix_k{k}" for k in self.fix_k]
        return out


@dataclass(frozen=True)
class BoardPair:
    name: str
    left: Path
    right: Path


@dataclass
class CalibrationResult:
    """A calibration plus the numbers and warnings that say how much to trust it."""

    calibration: StereoCalibration
    rms_px: float  # stereo RMS reprojection error over both cameras
    rms_left_px: float  # per-camera RMS of the single-camera calibrations
    rms_right_px: float
    per_view_px: dict[str, tuple[float, float]]  # pair -> (left, right) RMS
    used: list[BoardPair]
    skipped: list[tuple[BoardPair, str]]
    coverage: tuple[float, float]  # left, right share of image covered by the board
    warnings: list[str] = field(default_factory=list)


MAX_BOARD = 200  # corners per side; printed boards have tens, cv2 allocates per corner


def check_alpha(alpha: float) -> None:
    """stereoRectify's alpha is a blend in [0, 1], or -1 for OpenCV's default scaling."""
    if not (alpha == -1 or 0.0 <= alpha <= 1.0):
        raise ConfigError(
            f"--alpha: expected a value in [0, 1] (0 crops to valid pixels, 1 keeps all) or -1 "
            f"(OpenCV default), got {alpha}"
        )


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6): inner corners (chessboard) or circles per row x per column."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", text)
    if not m or not all(2 <= int(g) <= MAX_BOARD for g in m.groups()):
        raise ConfigError(
            f"--board: expected COLSxROWS like 9x6 (each from 2 to {MAX_BOARD}), got {text!r}"
        )
    return int(m.group(1)), int(m.group(2))


def find_pairs(folder: Path) -> list[BoardPair]:
    """Left/right photo pairs: `left/` + `right/` with equal names, or names with left/right.

    `left01.jpg`/`right01.jpg`, `cam_Left_3.png`/`cam_Right_3.png` style names pair up
    (the first 'left' in the name, any case, becomes 'right'); a left photo without
    its right partner (or vice versa) is a DataError.
    """
    if not folder.is_dir():
        raise DataError(f"{folder}: calibration image folder not found")
    if (folder / "left").is_dir() and (folder / "right").is_dir():
        lefts = _images(folder / "left")
        rights = {p.name: p for p in _images(folder / "right")}
        pairs = [BoardPair(p.stem, p, rights.pop(p.name, folder / "right" / p.name)) for p in lefts]
        leftover = sorted(rights.values())
    else:
        files = _images(folder)
        by_lower = {p.name.lower(): p for p in files}
        pairs = []
        for p in files:
            m = re.search("left", p.name, flags=re.IGNORECASE)
            if m is None:
                continue
            word = m.group(0)
            right_word = "RIGHT" if word.isupper() else "Right" if word[0].isupper() else "right"
            name = p.name[: m.start()] + right_word + p.name[m.end():]
            pairs.append(BoardPair(p.stem, p, by_lower.get(name.lower(), p.with_name(name))))
        paired = {pair.right.name.lower() for pair in pairs}
        leftover = sorted(
            p for p in files if "right" in p.name.lower() and p.name.lower() not in paired
        )
    for pair in pairs:
        if not pair.right.is_file():
            raise DataError(
                f"{pair.right}: right image missing (its left image {pair.left} exists)"
            )
    if leftover:
        raise DataError(f"{leftover[0]}: right image has no matching left image")
    if not pairs:
        raise DataError(
            f"{folder}: no left/right photo pairs found (looked for left/ + right/ folders, or "
            "file names containing 'left'/'right' such as left01.jpg + right01.jpg)"
        )
    return pairs


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def board_points(board: tuple[int, int], square: float, pattern: Pattern) -> np.ndarray:
    """(N, 3) float32 board coordinates in OpenCV's corner order, z = 0."""
    cols, rows = board
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    if pattern == "acircles":
        x = (2 * j + i % 2) * square
    else:
        x = j * square
    pts = np.stack([x.ravel(), (i * square).ravel(), np.zeros(cols * rows)], axis=1)
    return pts.astype(np.float32)


def detect_board(gray: np.ndarray, board: tuple[int, int], pattern: Pattern) -> np.ndarray | None:
    """(N, 1, 2) float32 sub-pixel board points, or None when the board is not found."""
    if pattern == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        # FAST_CHECK rejects board-less images quickly but misses some real boards
        # (2 of 50 in the ximea set), so a miss is retried with the full search.
        found, corners = cv2.findChessboardCorners(
            gray, board, flags=flags | cv2.CALIB_CB_FAST_CHECK
        )
        if not found:
            found, corners = cv2.findChessboardCorners(gray, board, flags=flags)
        if not found:
            return None
        # Window scaled to the board: half the smallest corner spacing, within OpenCV's 11x11.
        pts = corners.reshape(-1, 2)
        spacing = np.min(np.linalg.norm(np.diff(pts.reshape(board[1], board[0], 2), axis=1),
                                        axis=2))
        win = int(np.clip(spacing / 2, 2, 11))
        return cv2.cornerSubPix(gray, corners, (win, win), (-1, -1), SUBPIX_CRITERIA)
    grid = cv2.CALIB_CB_SYMMETRIC_GRID if pattern == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    found, centers = cv2.findCirclesGrid(gray, board, flags=grid)
    return centers.astype(np.float32) if found else None


def _coverage(points: list[np.ndarray], size: tuple[int, int]) -> float:
    mask = np.zeros((size[1], size[0]), np.uint8)
    for p in points:
        hull = cv2.convexHull(p.reshape(-1, 2).astype(np.float32)).astype(np.int32)
        cv2.fillConvexPoly(mask, hull, 1)
    return float(mask.mean())


def calibrate_stereo(
    folder: Path,
    board: tuple[int, int],
    square: float = 1.0,
    pattern: Pattern = "chessboard",
    flags: CalibrationFlags = CalibrationFlags(),  # noqa: B008 - frozen, immutable default
    alpha: float = 0.0,
    swap: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> CalibrationResult:
    """Calibrate a stereo rig from the board photo pairs of `folder` (see module doc).

    swap=True uses the photos named 'right' as the left camera (for rigs whose
    files are named the other way round).
    """
    if not (math.isfinite(square) and square > 0):
        raise ConfigError(f"--square: expected a positive finite board square size, got {square}")
    check_alpha(alpha)
    if pattern not in ("chessboard", "circles", "acircles"):
        raise ConfigError(f"--pattern: expected chessboard, circles or acircles, got {pattern!r}")
    pairs = find_pairs(folder)
    if swap:
        pairs = [BoardPair(p.name, p.right, p.left) for p in pairs]
    size: tuple[int, int] | None = None
    size_from: Path | None = None
    used: list[BoardPair] = []
    skipped: list[tuple[BoardPair, str]] = []
    pts_l: list[np.ndarray] = []
    pts_r: list[np.ndarray] = []
    for k, pair in enumerate(pairs):
        left, right = read_gray(pair.left), read_gray(pair.right)
        for path, img in ((pair.left, left), (pair.right, right)):
            wh = (img.shape[1], img.shape[0])
            if size is None:
                size, size_from = wh, path
            elif wh != size:
                raise DataError(
                    f"{path}: image is {wh[0]}x{wh[1]}, expected {size[0]}x{size[1]} like "
                    f"{size_from}"
                )
        cl = detect_board(left, board, pattern)
        cr = detect_board(right, board, pattern) if cl is not None else None
        if cl is None or cr is None:
            side = "left" if cl is None else "right"
            skipped.append((pair, f"board not found in the {side} image"))
        else:
            used.append(pair)
            pts_l.append(cl)
            pts_r.append(cr)
        if progress is not None:
            progress(k + 1, len(pairs))
    assert size is not None
    board_txt = f"{board[0]}x{board[1]}"
    if len(used) < 3:
        raise CalibrationError(
            f"{folder}: {pattern} board {board_txt} found in {len(used)} of {len(pairs)} pairs, "
            "need at least 3 (check --board COLSxROWS counts inner corners, and --pattern)"
        )

    obj = [board_points(board, square, pattern)] * len(used)
    mono = flags.mono()
    k_init = np.eye(3)
    rms_l, K1, D1, *_ = cv2.calibrateCamera(obj, pts_l, size, k_init.copy(), None, flags=mono,
                                            criteria=CALIB_CRITERIA)
    rms_r, K2, D2, *_ = cv2.calibrateCamera(obj, pts_r, size, k_init.copy(), None, flags=mono,
                                            criteria=CALIB_CRITERIA)
    if flags.same_focal_length:
        # Start both cameras from their mean focal length so the tie starts consistent.
        f = 0.5 * (K1[0, 0] + K2[0, 0]), 0.5 * (K1[1, 1] + K2[1, 1])
        for K in (K1, K2):
            K[0, 0], K[1, 1] = f
    out = cv2.stereoCalibrateExtended(
        obj, pts_l, pts_r, K1, D1, K2, D2, size, None, None, flags=flags.stereo(),
        criteria=CALIB_CRITERIA,
    )
    rms, K1, D1, K2, D2, R, T = out[:7]
    per_view = out[11].reshape(-1, 2)
    coverage = (_coverage(pts_l, size), _coverage(pts_r, size))
    meta = {
        "tool": "geovo calibrate",
        "board": board_txt,
        "pattern": pattern,
        "square": float(square),
        "flags": flags.names(),
        "alpha": float(alpha),
        "swapped": bool(swap),
        "rms_px": float(rms),
        "pairs_used": len(used),
        "pairs_total": len(pairs),
        "skipped": [p.left.name for p, _ in skipped],
        "board_coverage": [round(c, 4) for c in coverage],
        "per_view_rms_px": {
            p.name: [round(float(a), 5), round(float(b), 5)]
            for p, (a, b) in zip(used, per_view, strict=True)
        },
    }
    calib = stereo_rectify(K1, D1, K2, D2, R, T, size, alpha=alpha, meta=meta)
    warnings: list[str] = []
    if len(used) < MIN_GOOD_PAIRS:
        warnings.append(
            f"only {len(used)} usable pairs (fewer than {MIN_GOOD_PAIRS}): the calibration may "
            "be poorly constrained; take more photos with the board in different poses"
        )
    for side, cov in zip(("left", "right"), coverage, strict=True):
        if cov < MIN_COVERAGE:
            warnings.append(
                f"the board covers only {100 * cov:.0f}% of the {side} image over all views "
                f"(want >= {100 * MIN_COVERAGE:.0f}%): distortion near the borders is guessed"
            )
    if calib.rectified_baseline <= 0:
        warnings.append(
            "the 'right' camera lies left of the 'left' one (T_x > 0): left/right must be "
            "swapped before this calibration can be used for VO"
        )
    return CalibrationResult(
        calibration=calib,
        rms_px=float(rms),
        rms_left_px=float(rms_l),
        rms_right_px=float(rms_r),
        per_view_px={p.name: (float(a), float(b)) for p, (a, b) in zip(used, per_view,
                                                                       strict=True)},
        used=used,
        skipped=skipped,
        coverage=coverage,
        warnings=warnings,
    )


def rectified_check_image(
    calib: StereoCalibration, left: np.ndarray, right: np.ndarray, spacing_px: int = 32
) -> np.ndarray:
    """Rectified pair side by side with horizontal lines: rows must meet the same features."""
    rl, rr = calib.rectify_pair(left, right)
    both = cv2.cvtColor(np.hstack([rl, rr]), cv2.COLOR_GRAY2BGR)
    for y in range(spacing_px // 2, both.shape[0], spacing_px):
        cv2.line(both, (0, y), (both.shape[1] - 1, y), (0, 255, 0), 1)
    cv2.line(both, (rl.shape[1], 0), (rl.shape[1], both.shape[0] - 1), (0, 0, 255), 1)
    return both
