"""Recognise a dataset layout from a folder and open it with the matching reader.

Each layout is recognised by a few files or folders only (no image is read), in
a fixed order; when nothing matches the error lists everything looked for.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from geovo.errors import DataError
from geovo.io.datasets.base import StereoSequence


def _kitti_odometry(p: Path) -> StereoSequence | None:
    from geovo.io.datasets.kitti_odometry import KittiOdometrySequence, is_kitti_odometry

    return KittiOdometrySequence(p) if is_kitti_odometry(p) else None


# (what is looked for, opener returning None when the layout does not match)
_LAYOUTS: list[tuple[str, Callable[[Path], StereoSequence | None]]] = [
    ("KITTI odometry (image_0/, image_1/, calib.txt)", _kitti_odometry),
]


def register_layout(description: str, opener: Callable[[Path], StereoSequence | None]) -> None:
    """Add a layout to the detection order (used by the readers of this package)."""
    _LAYOUTS.append((description, opener))


def open_sequence(path: str | os.PathLike) -> StereoSequence:
    """Open a stereo sequence folder of any supported layout."""
    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: dataset folder not found")
    if not p.is_dir():
        raise DataError(f"{p}: expected a dataset folder, found a file")
    for _, opener in _LAYOUTS:
        seq = opener(p)
        if seq is not None:
            return seq
    looked_for = "; ".join(d for d, _ in _LAYOUTS)
    raise DataError(f"{p}: no known stereo dataset layout found (looked for: {looked_for})")
