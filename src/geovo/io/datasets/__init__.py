"""Stereo dataset readers behind one interface: KITTI odometry/raw, EuRoC, plain, Bumblebee.

`open_sequence(path)` recognises the layout; every reader yields rectified
uint8 grayscale pairs with timestamps in seconds and the rectified camera.
"""

from geovo.io.datasets.base import StereoFrame, StereoSequence
from geovo.io.datasets.detect import open_sequence

__all__ = ["StereoFrame", "StereoSequence", "open_sequence"]
