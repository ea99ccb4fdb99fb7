"""Issue 21, class 5: a log spanning a leap second is read, and 23:59:60 is one second
before the next 00:00:00 (the real one at the end of 2016-12-31, IERS Bulletin C 52)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pynmea2

from geovo.io.gps import read_gps

TIMES = [("235958", "311216"), ("235959", "311216"), ("235960", "311216"),
         ("000000", "010117"), ("000001", "010117")]


def nmea_log(path: Path) -> Path:
    """GGA + RMC per epoch, rendered (with checksums) by pynmea2, not by geovo."""
    lines = []
    for k, (hms, date) in enumerate(TIMES):
        lat = f"4548.{k:02d}00"
        lines.append(str(pynmea2.GGA("GP", "GGA", (
            f"{hms}.00", lat, "N", "01558.0000", "E", "1", "08", "0.9", "120.0", "M", "42.0",
            "M", "", ""))))
        lines.append(str(pynmea2.RMC("GP", "RMC", (
            f"{hms}.00", "A", lat, "N", "01558.0000", "E", "10.0", "90.0", date, "", "", "A"))))
    path.write_text("\r\n".join(lines) + "\r\n")
    return path


def gpx_log(path: Path) -> Path:
    stamps = ["2016-12-31T23:59:58Z", "2016-12-31T23:59:59Z", "2016-12-31T23:59:60Z",
              "2017-01-01T00:00:00Z", "2017-01-01T00:00:01Z"]
    pts = "".join(f'<trkpt lat="45.8{k}" lon="15.97"><ele>120</ele><time>{t}</time></trkpt>'
                  for k, t in enumerate(stamps))
    path.write_text('<?xml version="1.0"?><gpx version="1.1" '
                    'xmlns="http://www.topografix.com/GPX/1/1"><trk><trkseg>'
                    f"{pts}</trkseg></trk></gpx>")
    return path


def test_nmea_across_a_leap_second(tmp_path):
    trk = read_gps(nmea_log(tmp_path / "leap.log"))
    np.testing.assert_array_equal(trk.t_s, [0.0, 1.0, 2.0, 3.0, 4.0])
    assert len(trk) == 5  # nothing dropped as "repeated"


def test_gpx_across_a_leap_second(tmp_path):
    trk = read_gps(gpx_log(tmp_path / "leap.gpx"))
    np.testing.assert_array_equal(trk.t_s, [0.0, 1.0, 2.0, 3.0, 4.0])
    assert trk.t0_utc.isoformat() == "2016-12-31T23:59:58+00:00"
