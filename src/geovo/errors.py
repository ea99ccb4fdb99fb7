"""One exception hierarchy for every error a user can cause.

The library raises these with a message that names the file/line/field, what
was expected and what was found; only `geovo.cli` turns them into a one-line
message and exit code 1.
"""

from __future__ import annotations


class GeovoError(Exception):
    """Base of every error geovo reports to a user as one line."""


class DataError(GeovoError):
    """An input file or array is missing, malformed or inconsistent."""


class ConfigError(GeovoError):
    """A parameter or configuration file is invalid."""


class SyncError(GeovoError):
    """Time synchronisation between VO and GPS is impossible or meaningless."""


class AlignmentError(GeovoError):
    """The spatial alignment cannot be computed from the given data."""


class CalibrationError(GeovoError):
    """Stereo calibration failed or a calibration file is unusable."""


class VOError(GeovoError):
    """The visual odometry cannot run on the given input."""
