"""GPS logs -> GpsTrack: GPX 1.0/1.1, NMEA 0183 (GGA + RMC), a plain CSV `t,lat,lon,h`,
KITTI OXTS folders and ROS bags (NavSatFix or nmea_msgs/Sentence topics).

Every reader returns times as seconds after the first fix (`t_s`), the UTC time
of that fix when the format has absolute time (`t0_utc`), WGS84 lat/lon in
degrees, height in metres, and the quality fields HDOP and satellite count
(NaN where absent). Errors are one-line DataErrors naming the file and line.
Times must strictly increase (a repeated or backwards fix is an error naming
both fixes); gaps are fine, they are the evaluation's business.

Heights: GPX `ele` is taken as written (loggers usually write MSL). NMEA GGA
gives altitude above MSL plus the geoid separation; when every GGA fix carries
the separation the height is ellipsoidal (MSL + separation, what the WGS84
`enu` frame expects), otherwise MSL for all fixes, never a mix, so a log never
jumps by the geoid height. Only height differences matter for a drive.

Layout: `common` (reading bytes, final checks), one module per format (`gpx`,
`nmea`, `csvfile`); new sources get a module of their own and a branch in
`read_gps`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from geovo.errors import ConfigError, DataError
from geovo.io.gps.common import GpsDataWarning
from geovo.io.gps.csvfile import read_gps_csv
from geovo.io.gps.gpx import read_gpx, write_gpx
from geovo.io.gps.nmea import NmeaStats, nmea_checksum, parse_nmea, read_nmea
from geovo.io.text import strip_bom
from geovo.types import GpsTrack

__all__ = [
    "GPS_FORMATS", "GpsDataWarning", "GpsFormat", "NmeaStats", "detect_gps_format",
    "nmea_checksum", "parse_nmea", "read_gps", "read_gps_csv", "read_gpx", "read_nmea",
    "write_gpx",
]

GpsFormat = Literal["gpx", "nmea", "csv", "oxts", "bag"]
GPS_FORMATS: tuple[str, ...] = ("gpx", "nmea", "csv", "oxts", "bag")
_EXTENSIONS = {".gpx": "gpx", ".nmea": "nmea", ".nma": "nmea", ".csv": "csv"}


def detect_gps_format(path: str | os.PathLike) -> GpsFormat:
    """Format from the folder layout (OXTS, ROS 2 bag), the extension, else the content."""
    from geovo.io.bag import is_bag
    from geovo.io.gps.oxts import oxts_dir

    p = Path(path)
    if p.is_dir() and oxts_dir(p) is not None:
        return "oxts"
    if is_bag(p):
        return "bag"
    if p.is_dir():
        raise DataError(f"{p}: a folder, but neither an OXTS folder (data/*.txt + "
                        "timestamps.txt, or DRIVE/oxts) nor a ROS 2 bag (metadata.yaml)")
    ext = _EXTENSIONS.get(p.suffix.lower())
    if ext is not None:
        return ext  # type: ignore[return-value]
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    with open(p, "rb") as fh:
        head = fh.read(4096)
    body, enc = strip_bom(head)
    text = body.decode(enc, "replace").lstrip()
    if text.startswith("<"):
        return "gpx"
    if text.startswith("$"):
        return "nmea"
    return "csv"


def read_gps(path: str | os.PathLike, fmt: GpsFormat | None = None,
             topic: str | None = None) -> GpsTrack:
    """Read a GPS log as GpsTrack; `fmt=None` detects the format (layout, extension, content).

    `topic` picks the bag topic (NavSatFix or nmea_msgs/Sentence); None finds the only one.
    """
    if fmt is not None and fmt not in GPS_FORMATS:
        raise ConfigError(f"GPS format must be one of {', '.join(GPS_FORMATS)} or None "
                          f"(detect), got {fmt!r}")
    fmt = fmt or detect_gps_format(path)
    if topic is not None and fmt != "bag":
        raise ConfigError(f"{path}: a GPS topic ({topic!r}) only applies to ROS bags")
    if fmt == "oxts":
        from geovo.io.gps.oxts import read_oxts

        return read_oxts(path)
    if fmt == "bag":
        from geovo.io.gps.bag import read_bag_gps

        return read_bag_gps(path, topic)
    if fmt == "gpx":
        return read_gpx(path)
    if fmt == "nmea":
        return read_nmea(path)
    return read_gps_csv(path)
