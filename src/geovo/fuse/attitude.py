"""Heading, pitch and roll of camera poses in local ENU (METHOD §9 output conventions).

Camera axes: x right, y down, z forward (optical axis). Heading: degrees
clockwise from north of the optical axis projected on the horizontal plane,
in [0, 360). Pitch: positive nose up (the optical axis above the horizon).
Roll: positive right side down (about the optical axis).
"""

from __future__ import annotations

import numpy as np


def heading_pitch_roll_deg(rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(heading, pitch, roll) in degrees of (N, 3, 3) camera -> ENU rotations."""
    r = np.asarray(rotations, float)
    fwd = r[:, :, 2]  # optical axis in ENU
    right = r[:, :, 0]
    down = r[:, :, 1]
    heading = np.degrees(np.arctan2(fwd[:, 0], fwd[:, 1])) % 360.0
    pitch = np.degrees(np.arcsin(np.clip(fwd[:, 2], -1.0, 1.0)))
    # roll: how far the right axis dips below the horizontal, seen along the optical axis
    roll = np.degrees(np.arctan2(-right[:, 2], -down[:, 2]))
    return heading, pitch, roll


def angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b wrapped to (-180, 180]."""
    d = (np.asarray(a, float) - np.asarray(b, float)) % 360.0
    return np.where(d > 180.0, d - 360.0, d)
