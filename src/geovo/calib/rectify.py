"""A stereo calibration and the rectification it implies (OpenCV calib3d).

`StereoCalibration` holds both cameras' intrinsics/distortion, the extrinsics
R, T (x_right = R x_left + T, in the unit of the board square), the
`stereoRectify` output R1, R2, P1, P2, Q, and rectifies image pairs with
`cv2.initUndistortRectifyMap` maps computed once and cached.
The rectified camera the VO consumes is f = P1[0,0], cx = P1[0,2], cy = P1[1,2],
baseline = -P2[0,3] / P2[0,0] (same unit as T).

`fisheye` marks the equidistant (Kannala-Brandt) model of cv2.fisheye, four
coefficients k1..k4 (Kalibr's `equidistant`, ROS's `equidistant`); otherwise D
is OpenCV's pinhole distortion (k1 k2 p1 p2 [k3 [k4 k5 k6 ...]]).

`meta["swapped"]` (written by `geovo calibrate --swap`) says the calibration's
camera 1 is the one whose photos are named 'right': `rectify_files_pair` then
takes the 'right' file as camera 1, so the rectified pair is left/right in the
calibration's order (positive disparities).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from geovo.errors import CalibrationError, DataError
from geovo.types import StereoCamera


@dataclass(frozen=True)
class StereoCalibration:
    """Intrinsics, extrinsics and rectification of a stereo rig; images are (width, height)."""

    K1: np.ndarray
    D1: np.ndarray
    K2: np.ndarray
    D2: np.ndarray
    R: np.ndarray
    T: np.ndarray
    image_size: tuple[int, int]  # (width_px, height_px) of the raw images
    R1: np.ndarray
    R2: np.ndarray
    P1: np.ndarray
    P2: np.ndarray
    Q: np.ndarray
    meta: dict = field(default_factory=dict, compare=False)
    fisheye: bool = False  # cv2.fisheye's equidistant model (D = k1..k4)

    def __post_init__(self) -> None:
        shapes = {"K1": (3, 3), "K2": (3, 3), "R": (3, 3), "R1": (3, 3), "R2": (3, 3),
                  "P1": (3, 4), "P2": (3, 4), "Q": (4, 4), "T": (3,)}
        for name, shape in shapes.items():
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.size != int(np.prod(shape)):
                raise DataError(f"calibration field {name}: expected shape {shape}, got {v.shape}")
            object.__setattr__(self, name, v.reshape(shape))
        for name in ("D1", "D2"):
            v = np.asarray(getattr(self, name), dtype=np.float64).ravel()
            if v.size not in (4, 5, 8, 12, 14):
                raise DataError(
                    f"calibration field {name}: expected 4, 5, 8, 12 or 14 distortion "
                    f"coefficients, got {v.size}"
                )
            if self.fisheye and v.size != 4:
                raise DataError(f"calibration field {name}: the fisheye (equidistant) model "
                                f"has 4 coefficients k1..k4, got {v.size}")
            object.__setattr__(self, name, v)
        for name in (*shapes, "D1", "D2"):
            if not np.isfinite(getattr(self, name)).all():
                raise DataError(f"calibration field {name}: holds NaN or inf; expected numbers")
        size = np.asarray(self.image_size, dtype=np.float64)
        if size.shape != (2,) or not np.isfinite(size).all() or np.any(size > 1e6):
            raise DataError(
                f"calibration field image_size: expected [width, height] in pixels, found "
                f"{list(np.atleast_1d(size).tolist())}"
            )
        w, h = (int(x) for x in self.image_size)
        if w <= 0 or h <= 0:
            raise DataError(f"calibration field image_size: expected positive, got {w}x{h}")
        object.__setattr__(self, "image_size", (w, h))

    @property
    def rectified_baseline(self) -> float:
        """Signed baseline -P2[0,3]/P2[0,0]; negative when the 'right' camera sits on the left."""
        return float(-self.P2[0, 3] / self.P2[0, 0])

    @property
    def camera(self) -> StereoCamera:
        """The rectified camera; both rectified images keep the raw image size."""
        b = self.rectified_baseline
        if abs(self.P2[1, 3]) > abs(self.P2[0, 3]):
            raise CalibrationError(
                "calibration rectifies vertically (P2[1,3] dominates): geovo needs a "
                "horizontal stereo rig"
            )
        if b <= 0:
            raise CalibrationError(
                f"calibration gives baseline {b:.6g} <= 0: the 'right' camera is left of the "
                "'left' one; swap the left and right images"
            )
        w, h = self.image_size
        return StereoCamera(
            f_px=float(self.P1[0, 0]),
            cx_px=float(self.P1[0, 2]),
            cy_px=float(self.P1[1, 2]),
            baseline_m=b,
            width_px=w,
            height_px=h,
        )

    @property
    def swapped(self) -> bool:
        """Camera 1 is the camera of the files named 'right' (`geovo calibrate --swap`)."""
        return bool(self.meta.get("swapped", False))

    @cached_property
    def _maps(self) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        size = self.image_size
        init = cv2.fisheye.initUndistortRectifyMap if self.fisheye else \
            cv2.initUndistortRectifyMap
        m1 = init(self.K1, self.D1, self.R1, self.P1, size, cv2.CV_16SC2)
        m2 = init(self.K2, self.D2, self.R2, self.P2, size, cv2.CV_16SC2)
        return m1, m2

    def rectify_files_pair(
        self, left_file: np.ndarray, right_file: np.ndarray,
        interpolation: int = cv2.INTER_LINEAR,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rectify the images of the files named left and right, honouring `swapped`.

        Returns (camera 1, camera 2) rectified: for a swapped calibration the 'right'
        file's image comes first, so the pair is a proper left/right pair.
        """
        if self.swapped:
            return self.rectify_pair(right_file, left_file, interpolation)
        return self.rectify_pair(left_file, right_file, interpolation)

    def rectify_pair(
        self, left: np.ndarray, right: np.ndarray, interpolation: int = cv2.INTER_LINEAR
    ) -> tuple[np.ndarray, np.ndarray]:
        """Undistort and rectify a raw pair (images must have the calibrated size)."""
        w, h = self.image_size
        for side, img in (("left", left), ("right", right)):
            if img.shape[1] != w or img.shape[0] != h:
                raise DataError(
                    f"{side} image is {img.shape[1]}x{img.shape[0]}, the calibration is for "
                    f"{w}x{h}"
                )
        (l1, l2), (r1, r2) = self._maps
        return (
            cv2.remap(left, l1, l2, interpolation),
            cv2.remap(right, r1, r2, interpolation),
        )


def exchange_cameras(calib: StereoCalibration) -> StereoCalibration:
    """The same rig with cameras 1 and 2 exchanged (and `swapped` flipped), rectified again.

    x2 = R x1 + T gives x1 = R^T x2 - R^T T. The rectification is recomputed with the
    calibration's own alpha (meta, default 0), as `geovo calibrate` would have made it.
    """
    meta = dict(calib.meta)
    meta["swapped"] = not calib.swapped
    r_inv = calib.R.T
    return stereo_rectify(calib.K2, calib.D2, calib.K1, calib.D1, r_inv, -r_inv @ calib.T,
                          calib.image_size, alpha=float(meta.get("alpha", 0.0)), meta=meta,
                          fisheye=calib.fisheye)


def stereo_rectify(
    K1: np.ndarray,
    D1: np.ndarray,
    K2: np.ndarray,
    D2: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    image_size: tuple[int, int],
    alpha: float = 0.0,
    meta: dict | None = None,
    fisheye: bool = False,
) -> StereoCalibration:
    """Run `cv2.stereoRectify` (principal points made equal, CALIB_ZERO_DISPARITY).

    alpha = 0 keeps only valid pixels (no black border, f grows), 1 keeps every
    source pixel (f shrinks), -1 is OpenCV's default scaling. For the fisheye model
    `cv2.fisheye.stereoRectify` is used, whose `balance` plays alpha's part (0..1).
    """
    # contiguous copies: OpenCV refuses strided views (e.g. R sliced out of a 4x4 transform)
    K1, K2, R = (np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(3, 3))
                 for a in (K1, K2, R))
    D1, D2 = (np.ascontiguousarray(np.asarray(a, dtype=np.float64).ravel()) for a in (D1, D2))
    T = np.ascontiguousarray(np.asarray(T, dtype=np.float64).reshape(3))
    size = tuple(int(x) for x in image_size)
    if fisheye:
        for name, d in (("D1", D1), ("D2", D2)):
            if d.size != 4:
                raise DataError(f"calibration field {name}: the fisheye (equidistant) model "
                                f"has 4 coefficients k1..k4, got {d.size}")
        R1, R2, P1, P2, Q = cv2.fisheye.stereoRectify(
            K1, D1.reshape(4, 1), K2, D2.reshape(4, 1), size, R, T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, balance=float(np.clip(alpha, 0.0, 1.0)))
    else:
        R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
            K1, D1, K2, D2, size, R, T.reshape(3, 1),
            flags=cv2.CALIB_ZERO_DISPARITY, alpha=float(alpha),
        )
    return StereoCalibration(K1, D1, K2, D2, R, T, size, R1, R2, P1, P2, Q,
                             dict(meta or {}), fisheye=fisheye)
