"""OpenCV stereo calibration from board photos, rectification, calibration files."""

from geovo.calib.calibfile import read_calibration, write_calibration
from geovo.calib.rectify import StereoCalibration, stereo_rectify

__all__ = ["StereoCalibration", "read_calibration", "stereo_rectify", "write_calibration"]
