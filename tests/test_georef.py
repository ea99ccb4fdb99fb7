"""georef maths and the export formats on small synthetic tracks with a known answer."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from datetime import UTC, datetime

import geojson
import gpxpy
import numpy as np
import pymap3d
import pytest

from geovo.errors import ConfigError
from geovo.geo import track_to_local_m
from geovo.georef import (
    Timing,
    georeference_frames,
    projector,
    timing_from_metrics,
    utc_iso_ms,
)
from geovo.io.geoexport import KML_NS, frames_csv, tracks_geojson, tracks_kml, vo_gpx
from geovo.types import GpsTrack

LAT0, LON0, H0 = 45.8, 15.97, 120.0
T0 = datetime(2012, 10, 31, 15, 11, 13, tzinfo=UTC)


def straight_track(n: int = 11, speed_m_s=(3.0, 4.0, 0.1), hdop=None) -> GpsTrack:
    """Fixes at 1 Hz on a straight line at constant velocity in the ENU frame of fix 0."""
    t = np.arange(n, dtype=float)
    enu = np.outer(t, speed_m_s)
    lat, lon, h = pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], LAT0, LON0, H0)
    hd = np.linspace(0.8, 1.8, n) if hdop is None else hdop
    return GpsTrack(t, lat, lon, h, hdop=hd, t0_utc=T0, source="synthetic")


def test_frames_follow_the_straight_line_at_the_shifted_times():
    gps = straight_track()
    local = track_to_local_m(gps, "enu")
    frame_t = np.arange(0.0, 12.0, 0.04)  # 25 Hz camera, runs past the GPS span
    tau, rho = 1.3, 50e-6
    vo_t = frame_t[::3]
    vo_aligned = np.outer(vo_t, (1.0, 0.0, 0.0))  # an aligned VO along east from the origin
    fr = georeference_frames(frame_t, Timing(tau, rho), gps, local, vo_t, vo_aligned, "enu")
    g = tau + (1 + rho) * frame_t
    inside = (g >= 0) & (g <= 10)
    np.testing.assert_array_equal(fr.frame, np.flatnonzero(inside))
    np.testing.assert_allclose(fr.t_gps_s, g[inside], rtol=0, atol=1e-12)
    # Constant velocity: linear interpolation in ENU is exact, so the expected position is
    # the line itself; 1e-9 deg ≈ 0.1 mm covers the ENU <-> geodetic round trip.
    exp = np.outer(g[inside], (3.0, 4.0, 0.1))
    lat, lon, h = pymap3d.enu2geodetic(exp[:, 0], exp[:, 1], exp[:, 2], LAT0, LON0, H0)
    np.testing.assert_allclose(fr.lat_deg, lat, atol=1e-9)
    np.testing.assert_allclose(fr.lon_deg, lon, atol=1e-9)
    np.testing.assert_allclose(fr.h_m, h, atol=1e-6)
    # VO: interpolated at camera time between key-frames; NaN after the last key-frame.
    vt = fr.t_camera_s
    in_vo = vt <= vo_t[-1]
    vlat, vlon, _ = pymap3d.enu2geodetic(vt, 0 * vt, 0 * vt, LAT0, LON0, H0)
    np.testing.assert_allclose(fr.vo_lat_deg[in_vo], vlat[in_vo], atol=1e-9)
    np.testing.assert_allclose(fr.vo_lon_deg[in_vo], vlon[in_vo], atol=1e-9)
    assert np.isnan(fr.vo_lat_deg[~in_vo]).all()
    # HDOP of the nearest fix in time.
    np.testing.assert_array_equal(fr.hdop, gps.hdop[np.round(fr.t_gps_s).astype(int)])


def test_spherical_frame_round_trips_at_the_fixes():
    gps = straight_track()
    local = track_to_local_m(gps, "spherical")
    fr = georeference_frames(gps.t_s, Timing(0.0), gps, local, gps.t_s, local, "spherical")
    np.testing.assert_allclose(fr.lat_deg, gps.lat_deg, atol=1e-10)
    np.testing.assert_allclose(fr.lon_deg, gps.lon_deg, atol=1e-10)
    np.testing.assert_allclose(fr.vo_lon_deg, gps.lon_deg, atol=1e-10)


def test_missing_heights_stay_missing_and_do_not_spoil_lat_lon():
    gps0 = straight_track(n=5)
    h = gps0.height_m.copy()
    h[2] = np.nan
    gps = GpsTrack(gps0.t_s, gps0.lat_deg, gps0.lon_deg, h, hdop=gps0.hdop, t0_utc=T0)
    local = track_to_local_m(gps, "enu")
    fr = georeference_frames(gps.t_s, Timing(0.0), gps, local, gps.t_s, local, "enu")
    assert np.isnan(fr.h_m[2]) and np.isfinite(np.delete(fr.h_m, 2)).all()
    np.testing.assert_allclose(fr.lat_deg, gps.lat_deg, atol=1e-10)


def test_timing_reads_window_and_rate_when_present():
    t = timing_from_metrics({"offset_s": 2.5}, "first-n", n_intervals=4, start_interval=3)
    assert t == Timing(2.5, 0.0, (3, 6))
    assert timing_from_metrics({"offset_s": 1.0}, "se3").align_window is None
    t = timing_from_metrics({"offset_s": 1.0, "clock_rate": 4e-5, "align_window": [2, 9]},
                            "first-n")
    assert t == Timing(1.0, 4e-5, (2, 9))


def test_timing_counts_the_offset_from_camera_frame_0():
    """offset_s is the GPS time of camera frame 0 (issue 20): g = tau + (1 + rho)(t - t0)
    for an epoch camera clock; metrics.json of older geovo (no camera_t0_s) stored
    g - t_cam and still reads that way; an offset given by hand takes frame 0 of the data."""
    epoch = 1.7e9
    t = np.array([epoch, epoch + 10.0])
    new = timing_from_metrics({"offset_s": 3.0, "clock_rate": 1e-4, "clock_t0_s": epoch,
                               "camera_t0_s": epoch}, "se3")
    np.testing.assert_allclose(new.gps_time_s(t), [3.0, 3.0 + 10.0 * (1 + 1e-4)], atol=1e-6)
    old = timing_from_metrics({"offset_s": 3.0 - epoch, "clock_rate": 1e-4,
                               "clock_t0_s": epoch}, "se3")
    np.testing.assert_allclose(old.gps_time_s(t), new.gps_time_s(t), atol=1e-6)
    by_hand = timing_from_metrics({"offset_s": 3.0, "camera_t0_s": None}, "se3")
    with pytest.raises(ValueError, match="unresolved"):
        by_hand.gps_time_s(t)
    np.testing.assert_allclose(by_hand.for_camera_t0(epoch).gps_time_s(t), [3.0, 13.0])


def test_iso_time_is_rounded_to_the_millisecond():
    # Rounding carries across a second, a day and a year; one day later is the next date.
    t0 = datetime(2012, 12, 31, 23, 59, 59, tzinfo=UTC)
    out = utc_iso_ms(t0, np.array([0.9996, 0.1234, 0.1236, np.nan, 86400.0]))
    assert out.tolist() == ["2013-01-01T00:00:00.000Z", "2012-12-31T23:59:59.123Z",
                            "2012-12-31T23:59:59.124Z", "", "2013-01-01T23:59:59.000Z"]
    assert utc_iso_ms(None, np.zeros(3)) is None


@pytest.mark.parametrize(("crs", "needle"), [("EPSG:4326", "not a projected CRS"),
                                             ("EPSG:999999", "unknown coordinate"),
                                             ("nonsense", "unknown coordinate")])
def test_bad_crs_is_a_config_error(crs, needle):
    with pytest.raises(ConfigError, match=needle):
        projector(crs)


def test_utm_projection_of_the_central_meridian():
    # On the central meridian of UTM 33N (15°E) the easting is the false easting 500000 m
    # exactly (transverse Mercator definition).
    e, _ = projector("EPSG:32633")(np.array([45.0]), np.array([15.0]))
    assert abs(e[0] - 500000.0) < 1e-6


def test_exports_follow_their_formats():
    gps = straight_track()
    local = track_to_local_m(gps, "enu")
    fr = georeference_frames(gps.t_s, Timing(0.5), gps, local, gps.t_s, local, "enu")
    text = frames_csv(fr, gps.t0_utc, projector("EPSG:32633"))
    header = text.splitlines()[0].split(",")
    assert header == ["frame", "t_camera_s", "t_gps_utc", "lat_deg", "lon_deg", "h_m", "hdop",
                      "vo_lat_deg", "vo_lon_deg", "vo_h_m", "easting_m", "northing_m",
                      "vo_easting_m", "vo_northing_m"]
    assert text.splitlines()[1].split(",")[2] == "2012-10-31T15:11:13.500Z"
    # No absolute time in the log: the column stays, empty.
    assert frames_csv(fr, None).splitlines()[1].split(",")[2] == ""

    gj = tracks_geojson(gps, gps.lat_deg, gps.lon_deg, gps.height_m)
    obj = geojson.loads(gj)
    assert obj.is_valid, obj.errors()
    kinds = [f["geometry"]["type"] for f in obj["features"]]
    assert kinds == ["LineString", "LineString"] + ["Point"] * len(gps)
    lon, lat, _ = obj["features"][0]["geometry"]["coordinates"][0]  # RFC 7946: lon first
    assert (lat, lon) == pytest.approx((LAT0, LON0), abs=1e-8)
    assert obj["features"][2]["properties"]["hdop"] == pytest.approx(0.8)
    assert json.loads(gj)["features"][2]["properties"]["time"] == "2012-10-31T15:11:13.000Z"

    root = ET.fromstring(tracks_kml(gps, gps.lat_deg, gps.lon_deg, gps.height_m))
    assert root.tag == f"{{{KML_NS}}}kml"
    coords = root.findall(f".//{{{KML_NS}}}LineString/{{{KML_NS}}}coordinates")
    assert [len(c.text.split()) for c in coords] == [len(gps), len(gps)]
    assert [s.get("id") for s in root.iter(f"{{{KML_NS}}}Style")] == ["gps", "vo"]

    parsed = gpxpy.parse(vo_gpx(gps.lat_deg, gps.lon_deg, gps.height_m,
                                utc_iso_ms(gps.t0_utc, gps.t_s)))
    pts = parsed.tracks[0].segments[0].points
    assert len(pts) == len(gps) and pts[3].time == T0.replace(second=16)
    assert pts[3].latitude == pytest.approx(gps.lat_deg[3], abs=1e-9)
