"""Compare two stereo calibrations of the same rig (e.g. an A4 board vs a screen board).

Differences are b - a, in pixels for f/cx/cy and in the calibration unit for
the baseline; the rotation between them is the angle of R_a^T R_b of the
extrinsic rotations (how differently they see the right camera turned).

Both are compared in the same camera order: a calibration made with
`geovo calibrate --swap` (camera 1 = the photos named 'right') is turned back
into the files' order (cameras exchanged, rectified again with its own alpha)
when the other one is not swapped, so 'left fx' is the same camera in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geovo.calib.rectify import StereoCalibration, exchange_cameras


@dataclass(frozen=True)
class CalibrationDiff:
    rows: list[tuple[str, float, float]]  # (quantity, value a, value b)
    rotation_deg: float  # angle of R_a^T R_b
    translation_angle_deg: float  # angle between T_a and T_b directions
    notes: tuple[str, ...] = ()  # how the two were made comparable, and what differs by design


def _rectification(c: StereoCalibration) -> str:
    if "alpha" in c.meta and c.meta.get("rectification", "") != "from the file":
        return f"stereoRectify alpha {float(c.meta['alpha']):g}"
    return "from the file (alpha not recorded)" if "alpha" not in c.meta else \
        f"from the file, alpha {float(c.meta['alpha']):g}"


def rotation_angle_deg(R: np.ndarray) -> float:
    """Rotation angle of a 3x3 rotation matrix, robust near 0 and 180 degrees."""
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    s = np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    return float(np.degrees(np.arctan2(s, c)))


def compare_calibrations(a: StereoCalibration, b: StereoCalibration,
                         name_a: str = "a", name_b: str = "b") -> CalibrationDiff:
    notes = []
    if a.swapped != b.swapped:
        if a.swapped:
            a = exchange_cameras(a)
            which = name_a
        else:
            b = exchange_cameras(b)
            which = name_b
        notes.append(f"{which} was made with --swap (its camera 1 = the photos named 'right'): "
                     f"compared with its cameras exchanged back, rectified again")
    ra, rb = _rectification(a), _rectification(b)
    if ra != rb:
        notes.append(f"rectification: {name_a} {ra}, {name_b} {rb} (a different alpha "
                     f"changes the rectified f/cx/cy by design)")
    if a.fisheye != b.fisheye:
        notes.append("one is a fisheye (equidistant) calibration, the other not")
    ratio = abs(b.rectified_baseline) / abs(a.rectified_baseline)
    if not 0.5 < ratio < 2.0:
        notes.append(f"baseline ratio {ratio:.4g}: the two are in different length units "
                     f"(e.g. board squares and millimetres)")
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
        notes=tuple(notes),
    )


def format_diff(diff: CalibrationDiff, name_a: str = "a", name_b: str = "b") -> str:
    lines = [f"{'quantity':<20} {name_a[:14]:>14} {name_b[:14]:>14} {'b - a':>12} {'%':>8}"]
    for name, va, vb in diff.rows:
        pct = 100.0 * (vb - va) / va if va else float("nan")
        lines.append(f"{name:<20} {va:>14.6g} {vb:>14.6g} {vb - va:>12.5g} {pct:>8.3f}")
    lines.append(f"{'rotation R_a^T R_b':<20} {diff.rotation_deg:>14.5f} deg")
    lines.append(f"{'T direction angle':<20} {diff.translation_angle_deg:>14.5f} deg")
    lines += [f"note: {n}" for n in diff.notes]
    return "\n".join(lines)
