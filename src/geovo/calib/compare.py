"""Compare two stereo calibrations of the same rig (e.g. an A4 board vs a screen board).

Differences are b - a, in pixels for f/cx/cy and in the calibration unit for
the baseline; the rotation between them is the angle of R_a^T R_b of the
extrinsic rotations (how differently they see the right camera turned).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geovo.calib.rectify import StereoCalibration


@dataclass(frozen=True)
class CalibrationDiff:
    rows: list[tuple[str, float, float]]  # (quantity, value a, value b)
    rotation_deg: float  # angle of R_a^T R_b
    translation_angle_deg: float  # angle between T_a and T_b directions


def rotation_angle_deg(R: np.ndarray) -> float:
    """Rotation angle of a 3x3 rotation matrix, robust near 0 and 180 degrees."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    s = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return float(np.degrees(np.arctan2(s, c)))


def compare_calibrations(a: StereoCalibration, b: StereoCalibration) -> CalibrationDiff:
    rows = [
        ("rectified f [px]", float(a.P1[0, 0]), float(b.P1[0, 0])),
        ("rectified cx [px]", float(a.P1[0, 2]), float(b.P1[0, 2])),
        ("rectified cy [px]", float(a.P1[1, 2]), float(b.P1[1, 2])),
        ("baseline", abs(a.rectified_baseline), abs(b.rectified_baseline)),
        ("left fx [px]", float(a.K1[0, 0]), float(b.K1[0, 0])),
        ("right fx [px]", float(a.K2[0, 0]), float(b.K2[0, 0])),
    ]
    cos_t = np.dot(a.T, b.T) / (np.linalg.norm(a.T) * np.linalg.norm(b.T))
    return CalibrationDiff(
        rows=rows,
        rotation_deg=rotation_angle_deg(a.R.T @ b.R),
        translation_angle_deg=float(np.degrees(np.arccos(np.clip(cos_t, -1.0, 1.0)))),
    )


def format_diff(diff: CalibrationDiff, name_a: str = "a", name_b: str = "b") -> str:
    lines = [f"{'quantity':<20} {name_a[:14]:>14} {name_b[:14]:>14} {'b - a':>12} {'%':>8}"]
    for name, va, vb in diff.rows:
        pct = 100.0 * (vb - va) / va if va else float("nan")
        lines.append(f"{name:<20} {va:>14.6g} {vb:>14.6g} {vb - va:>12.5g} {pct:>8.3f}")
    lines.append(f"{'rotation R_a^T R_b':<20} {diff.rotation_deg:>14.5f} deg")
    lines.append(f"{'T direction angle':<20} {diff.translation_angle_deg:>14.5f} deg")
    return "\n".join(lines)
