"""GPS logs -> GpsTrack: NMEA 0183 (GGA + RMC/ZDA), u-blox UBX (NAV-PVT + NAV-HPPOSLLH, also
mixed with NMEA), GPX 1.0/1.1, a plain CSV `t,lat,lon,h`, KITTI OXTS folders and ROS bags
(NavSatFix or nmea_msgs/Sentence topics).

Every reader returns times as seconds after the first fix (`t_s`), the UTC time
of that fix when the format has absolute time (`t0_utc`), WGS84 lat/lon in
degrees, height in metres, and the quality fields HDOP and satellite count
(NaN where absent), and names itself in `format`. Errors are one-line DataErrors
naming the file and line.

The format is found from the content, not the name (`detect_gps_format`): a folder
is an OXTS folder or a ROS 2 bag; a file's first 8 KB are sniffed for bag magic
(`#ROSBAG V2.0`, SQLite, MCAP), GPX/XML, UBX frames (sync 0xB5 0x62 and a valid
checksum), NMEA sentences (anywhere, after comments or binary junk) and CSV; the
extension only breaks ties (a stream with both UBX frames and NMEA) or decides
when the content says nothing.

Real receiver logs are messy (comments, several talkers per epoch, binary frames,
repeated or backward fixes, clock resets): the NMEA, UBX and GPX readers skip what
they cannot use and say so in GpsDataWarnings, and refuse a log only when fewer
than two usable fixes remain, saying why (`nmea`, `ubx`, `common.drop_disorder`).
The CSV, OXTS and NavSatFix readers, whose files geovo or a program writes, keep
the strict rule: times must strictly increase (a repeated or backwards fix is an
error naming both fixes); gaps are fine, they are the evaluation's business.

Heights: GPX `ele` is taken as written (loggers usually write MSL). NMEA GGA
gives altitude above MSL plus the geoid separation; when every GGA fix carries
the separation the height is ellipsoidal (MSL + separation, what the WGS84
`enu` frame expects), otherwise MSL for all fixes, never a mix, so a log never
jumps by the geoid height. UBX NAV-PVT gives the ellipsoidal height directly.
Only height differences matter for a drive.

Layout: `common` (reading bytes, time order, final checks), `stream` (framing of
NMEA/UBX byte streams), one module per format (`gpx`, `nmea`, `ubx`, `csvfile`,
`oxts`, `bag`); new sources get a module of their own and a branch in `read_gps`.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path
from typing import Literal

from geovo.errors import ConfigError, DataError
from geovo.io.gps.common import GpsDataWarning
from geovo.io.gps.csvfile import read_gps_csv
from geovo.io.gps.gpx import read_gpx, write_gpx
from geovo.io.gps.nmea import NmeaStats, nmea_checksum, parse_nmea, read_nmea
from geovo.io.gps.stream import scan
from geovo.io.gps.ubx import NAV_PVT, read_ubx
from geovo.io.text import strip_bom
from geovo.types import GpsTrack

__all__ = [
    "GPS_FORMATS", "GpsDataWarning", "GpsFormat", "NmeaStats", "detect_gps_format",
    "nmea_checksum", "parse_nmea", "read_gps", "read_gps_csv", "read_gpx", "read_nmea",
    "read_ubx", "sniff_gps_format", "write_gpx",
]

GpsFormat = Literal["gpx", "nmea", "csv", "oxts", "bag", "ubx"]
GPS_FORMATS: tuple[str, ...] = ("gpx", "nmea", "csv", "oxts", "bag", "ubx")
_EXTENSIONS = {".gpx": "gpx", ".nmea": "nmea", ".nma": "nmea", ".csv": "csv", ".ubx": "ubx",
               ".bag": "bag", ".mcap": "bag", ".db3": "bag"}
_SNIFF_BYTES = 8192
_BAG_MAGIC = (b"#ROSBAG V2.0", b"SQLite format 3\0", b"\x89MCAP0\r\n")
_NMEA_HEAD = re.compile(rb"\$(?:[A-Z]{2}[A-Z]{3}|P[A-Z]{3,})[,*]")
_GPX_ROOT = re.compile(rb"<(?:[\w.-]+:)?gpx[\s>/]")
_CSV_WORDS = re.compile(r"[A-Za-z_]+")


def sniff_gps_format(head: bytes, suffix: str = "") -> GpsFormat | None:
    """The format the first bytes of a file show (module docstring), or None.

    `suffix` (the file's extension) breaks ties: a stream holding both UBX frames and
    NMEA sentences is "nmea" for `.nmea`/`.nma`, "ubx" for `.ubx`, else "ubx" when a
    NAV-PVT frame is among them (the UBX reader falls back to the NMEA when NAV-PVT
    gives no fixes).
    """
    if head.startswith(_BAG_MAGIC):
        return "bag"
    body, enc = strip_bom(head)
    if enc != "utf-8":
        body = body[: len(body) // 2 * 2].decode(enc, "replace").encode("utf-8", "replace")
    text_start = body.lstrip()[:256]
    if text_start.startswith(b"<?xml") or _GPX_ROOT.search(body[:4096]):
        return "gpx"
    frames, _ = scan(body)
    n_ubx = pvt = n_nmea = 0
    for fr in frames:
        if fr.kind == "ubx":
            n_ubx += 1
            pvt = pvt or (body[fr.start + 2], body[fr.start + 3]) == NAV_PVT
        elif _NMEA_HEAD.match(body, fr.start):
            n_nmea += 1
    if n_ubx and n_nmea:
        tie = _EXTENSIONS.get(suffix.lower())
        if tie in ("nmea", "ubx"):
            return tie  # type: ignore[return-value]
        return "ubx" if pvt else "nmea"
    if n_ubx:
        return "ubx"
    if n_nmea:
        return "nmea"
    if text_start.startswith(b"<"):
        return "gpx"  # XML of another kind: the GPX reader names its root element
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as err:
        if err.start < len(body) - 4:  # not just a character cut at the end of the head
            return None
        text = body[: err.start].decode("utf-8")
    for line in text.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in s.split(",")]
        if len(fields) >= 3 and (all(_CSV_WORDS.fullmatch(f) or not f for f in fields)
                                 or _numbers(fields)):
            return "csv"
        return None
    return None


def _numbers(fields: list[str]) -> bool:
    try:
        [float(f) for f in fields if f]
    except ValueError:
        return False
    return True


def detect_gps_format(path: str | os.PathLike) -> GpsFormat:
    """Format from the folder layout (OXTS, ROS 2 bag), else the content, else the extension."""
    from geovo.io.bag import is_bag
    from geovo.io.gps.oxts import oxts_dir

    p = Path(path)
    if p.is_dir() and oxts_dir(p) is not None:
        return "oxts"
    if p.is_dir():
        if is_bag(p):
            return "bag"
        raise DataError(f"{p}: a folder, but neither an OXTS folder (data/*.txt + "
                        "timestamps.txt, or DRIVE/oxts) nor a ROS 2 bag (metadata.yaml)")
    if not p.is_file():
        raise DataError(f"{p}: GPS file not found")
    try:
        with open(p, "rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError as err:
        raise DataError(f"{p}: cannot read GPS file: {err.strerror or err}") from None
    fmt = sniff_gps_format(head, p.suffix)
    if fmt is None:
        fmt = _EXTENSIONS.get(p.suffix.lower())  # type: ignore[assignment]
    if fmt is None and is_bag(p):
        fmt = "bag"
    if fmt is None:
        raise DataError(
            f"{p}: not a GPS log geovo can read: no NMEA sentence, UBX frame, GPX/XML, CSV "
            f"line (t,lat,lon,...) or bag magic in its first {_SNIFF_BYTES // 1024} KB"
        )
    return fmt


def read_gps(path: str | os.PathLike, fmt: GpsFormat | None = None,
             topic: str | None = None) -> GpsTrack:
    """Read a GPS log as GpsTrack; `fmt=None` detects the format (layout, content, extension).

    `topic` picks the bag topic (NavSatFix or nmea_msgs/Sentence); None finds the only one.
    """
    if fmt is not None and fmt not in GPS_FORMATS:
        raise ConfigError(f"GPS format must be one of {', '.join(GPS_FORMATS)} or None "
                          f"(detect), got {fmt!r}")
    fmt = fmt or detect_gps_format(path)
    if topic is not None and fmt != "bag":
        raise ConfigError(f"{path}: a GPS topic ({topic!r}) only applies to ROS bags")
    track = _read_as(path, fmt, topic)
    return track if track.format else dataclasses.replace(track, format=fmt)


def _read_as(path: str | os.PathLike, fmt: str, topic: str | None) -> GpsTrack:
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
    if fmt == "ubx":
        return read_ubx(path)
    return read_gps_csv(path)
