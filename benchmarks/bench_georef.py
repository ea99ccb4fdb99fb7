"""Speed of the georeferenced outputs for a one-hour recording: 90,000 frames at 25 Hz.

Times geovo.georef.georeference_frames (interpolation + local -> WGS84) and each writer
(frames_georef.csv with --crs, tracks.geojson, tracks.kml, vo.gpx) on a synthetic 1 Hz
GPS spiral of 3600 fixes and an aligned VO on every 3rd frame, and prints seconds and
microseconds per frame. Not a test: it asserts nothing about time.
Run: .venv/bin/python benchmarks/bench_georef.py
"""

from __future__ import annotations

import time
from datetime import UTC, datetime

import numpy as np
import pymap3d

from geovo.geo import track_to_local_m
from geovo.georef import Timing, georeference_frames, projector, to_wgs84, utc_iso_ms
from geovo.io.geoexport import frames_csv, tracks_geojson, tracks_kml, vo_gpx
from geovo.types import GpsTrack

N_GPS = 3600
FRAME_DT_S = 0.04
FRAME_STEP = 3
LAT0, LON0, H0 = 45.8, 15.97, 120.0


def main() -> None:
    t = np.arange(N_GPS, dtype=float)
    r = 2.0 * t  # an outward spiral, ~10 m/s
    enu = np.column_stack([r * np.cos(t / 60), r * np.sin(t / 60), 0.01 * t])
    lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], LAT0, LON0, H0)
    gps = GpsTrack(t, lat, lon, h, hdop=np.full(N_GPS, 1.0),
                   t0_utc=datetime(2026, 1, 1, tzinfo=UTC))
    local = track_to_local_m(gps)
    frames = np.arange(0.0, N_GPS - 1.0, FRAME_DT_S)
    vo_t = frames[::FRAME_STEP]
    vo = np.column_stack([np.interp(vo_t + 0.5, t, local[:, k]) for k in range(3)]) + 1.0
    timings = {}
    t0 = time.perf_counter()
    fr = georeference_frames(frames, Timing(0.5), gps, local, vo_t, vo, "enu")
    timings["georeference_frames"] = time.perf_counter() - t0
    vlat, vlon, vh = to_wgs84(vo, (LAT0, LON0, H0), "enu")
    project = projector("EPSG:3765")
    for name, make in (
        ("frames_georef.csv (EPSG:3765)", lambda: frames_csv(fr, gps.t0_utc, project)),
        ("tracks.geojson", lambda: tracks_geojson(gps, vlat, vlon, vh)),
        ("tracks.kml", lambda: tracks_kml(gps, vlat, vlon, vh)),
        ("vo.gpx", lambda: vo_gpx(vlat, vlon, vh, utc_iso_ms(gps.t0_utc, vo_t + 0.5))),
    ):
        t0 = time.perf_counter()
        make()
        timings[name] = time.perf_counter() - t0
    print(f"{len(fr)} frames, {len(vo_t)} VO poses, {N_GPS} GPS fixes")
    for name, s in timings.items():
        print(f"{name:32s} {s:7.3f} s  {1e6 * s / len(fr):7.2f} us/frame")
    print(f"{'total':32s} {sum(timings.values()):7.3f} s")


if __name__ == "__main__":
    main()
