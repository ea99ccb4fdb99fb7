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


def _kitti_raw(p: Path) -> StereoSequence | None:
    from geovo.io.datasets.kitti_raw import KittiRawSequence, is_kitti_raw

    return KittiRawSequence(p) if is_kitti_raw(p) else None


def _euroc(p: Path) -> StereoSequence | None:
    from geovo.io.datasets.euroc import EurocSequence, euroc_root

    return EurocSequence(p) if euroc_root(p) is not None else None


def _plain(p: Path) -> StereoSequence | None:
    from geovo.io.datasets.plain import PlainSequence, is_plain

    return PlainSequence(p) if is_plain(p) else None


def _bumblebee(p: Path) -> StereoSequence | None:
    from geovo.io.datasets.bumblebee import BumblebeeSequence, is_bumblebee_raw

    first = next(iter(sorted(p.glob("*.pgm"))), None)
    return BumblebeeSequence(p) if first is not None and is_bumblebee_raw(first) else None


# (what is looked for, opener returning None when the layout does not match); the
# first match wins, so more specific layouts come first.
_LAYOUTS: list[tuple[str, Callable[[Path], StereoSequence | None]]] = [
    ("KITTI odometry (image_0/, image_1/, calib.txt)", _kitti_odometry),
    ("KITTI raw drive (image_00/data/, image_01/data/)", _kitti_raw),
    ("EuRoC MAV (mav0/cam0/data.csv, mav0/cam1/data.csv)", _euroc),
    ("plain folder (left/, right/, frame_times.txt, calib.yaml)", _plain),
    ("Bumblebee2 raw frames (16-bit *.pgm + calib.yaml)", _bumblebee),
]


def open_sequence(path: str | os.PathLike, left_topic: str | None = None,
                  right_topic: str | None = None) -> StereoSequence:
    """Open a stereo sequence folder of any supported layout, or a ROS bag (topics optional)."""
    from geovo.io.bag import is_bag

    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: dataset folder not found")
    if is_bag(p):
        from geovo.io.datasets.rosbag import RosbagSequence

        return RosbagSequence(p, left_topic, right_topic)
    if left_topic is not None or right_topic is not None:
        raise DataError(f"{p}: --left-topic/--right-topic only apply to ROS bags")
    if not p.is_dir():
        raise DataError(f"{p}: expected a dataset folder, found a file")
    for _, opener in _LAYOUTS:
        seq = opener(p)
        if seq is not None:
            return seq
    looked_for = "; ".join(d for d, _ in _LAYOUTS)
    raise DataError(f"{p}: no known stereo dataset layout found (looked for: {looked_for}; "
                    "ROS bag (.bag, .mcap or .db3 file, or a folder with metadata.yaml))")
