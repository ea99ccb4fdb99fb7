"""The ideal rectified stereo rig: intrinsics from the config and the calibration it implies.

Both cameras share K; the right camera sits `baseline_m` along the left camera's x
axis. `rectified_calibration` writes the full OpenCV-style calibration (K, D, R,
T, R1, R2, P1, P2, Q) consistently for such a rig, so readers that expect a real
calibration file get an exact one.
"""

from __future__ import annotations

import numpy as np

from geovo.sim.config import RigConfig
from geovo.types import StereoCamera


def make_camera(rig: RigConfig, baseline_m: float | None = None) -> StereoCamera:
    """The StereoCamera of the rig, optionally with another baseline (baseline study)."""
    return StereoCamera(
        f_px=rig.f_px,
        cx_px=rig.cx_px,
        cy_px=rig.cy_px,
        baseline_m=rig.baseline_m if baseline_m is None else float(baseline_m),
        width_px=rig.width_px,
        height_px=rig.height_px,
    )


def intrinsic_matrix(cam: StereoCamera) -> np.ndarray:
    return np.array(
        [[cam.f_px, 0.0, cam.cx_px], [0.0, cam.f_px, cam.cy_px], [0.0, 0.0, 1.0]]
    )


def rectified_calibration(cam: StereoCamera) -> dict:
    """All calibration matrices of an ideal rectified rig, as plain lists (YAML/JSON ready).

    T = [-b, 0, 0] maps left-camera points into the right camera (OpenCV
    convention); P2 = [K | (-f b, 0, 0)]; Q is what cv2.stereoRectify returns for
    identical principal points: Q = [[1,0,0,-cx],[0,1,0,-cy],[0,0,0,f],[0,0,1/b,0]].
    """
    k = intrinsic_matrix(cam)
    f, b = cam.f_px, cam.baseline_m
    p1 = np.hstack([k, np.zeros((3, 1))])
    p2 = np.hstack([k, np.array([[-f * b], [0.0], [0.0]])])
    q = np.array(
        [
            [1.0, 0.0, 0.0, -cam.cx_px],
            [0.0, 1.0, 0.0, -cam.cy_px],
            [0.0, 0.0, 0.0, f],
            [0.0, 0.0, 1.0 / b, 0.0],
        ]
    )
    eye = np.eye(3)
    return {
        "rectified": cam.to_dict(),
        "image_size": [cam.width_px, cam.height_px],
        "K1": k.tolist(),
        "D1": [0.0] * 5,
        "K2": k.tolist(),
        "D2": [0.0] * 5,
        "R": eye.tolist(),
        "T": [-b, 0.0, 0.0],
        "R1": eye.tolist(),
        "R2": eye.tolist(),
        "P1": p1.tolist(),
        "P2": p2.tolist(),
        "Q": q.tolist(),
    }
