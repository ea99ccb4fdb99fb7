"""Issue 21, class 5: geodesy that is right, not just plausible, at the edges."""

from __future__ import annotations

import json
import warnings

import geojson
import numpy as np
import pyproj
import pytest

from geovo.georef import projector
from geovo.io.geoexport import line_geometry, tracks_geojson
from geovo.types import GpsTrack

US_SURVEY_FOOT_M = 1200.0 / 3937.0  # its definition (NIST), not a number pyproj gives us


def test_a_crs_in_us_survey_feet_gives_metres():
    lat, lon = np.array([40.7128, 40.75]), np.array([-74.0060, -73.98])  # Manhattan
    e_m, n_m = projector("EPSG:2263")(lat, lon)
    tr = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2263", always_xy=True)
    e_ft, n_ft = tr.transform(lon, lat)
    np.testing.assert_allclose(e_m, np.asarray(e_ft) * US_SURVEY_FOOT_M, rtol=1e-12)
    np.testing.assert_allclose(n_m, np.asarray(n_ft) * US_SURVEY_FOOT_M, rtol=1e-12)
    # the distance between the two points is the geodesic one to the projection's scale
    # error (state plane: < 1:10000), so the numbers really are metres
    d_geod = pyproj.Geod(ellps="WGS84").inv(lon[0], lat[0], lon[1], lat[1])[2]
    assert np.hypot(np.diff(e_m), np.diff(n_m))[0] == pytest.approx(d_geod, rel=1e-4)


def test_a_metre_crs_is_unchanged():
    lat, lon = np.array([45.8]), np.array([15.97])
    e, n = projector("EPSG:3765")(lat, lon)
    e0, n0 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3765", always_xy=True).transform(
        lon, lat)
    np.testing.assert_allclose([e[0], n[0]], [e0[0], n0[0]], rtol=0, atol=1e-9)


def test_a_crs_whose_area_does_not_hold_the_track_warns():
    with pytest.warns(UserWarning, match=r"--crs EPSG:3765: 2 of 2 positions lie outside its "
                      r"area of use"):
        projector("EPSG:3765")(np.array([40.71, 40.75]), np.array([-74.0, -73.98]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        projector("EPSG:3765")(np.array([45.8]), np.array([15.97]))  # Zagreb: inside


def test_lines_crossing_the_antimeridian_are_cut():
    lat = np.array([-16.0, -16.2, -16.4, -16.6])
    lon = np.array([179.8, 179.95, -179.95, -179.8])  # Fiji, eastwards over 180
    h = np.array([10.0, 20.0, 30.0, 40.0])
    g = line_geometry(lat, lon, h)
    assert g["type"] == "MultiLineString"
    west, east = g["coordinates"]
    assert west[-1][0] == 180.0 and east[0][0] == -180.0
    # the crossing lies halfway along the 0.1 deg step (179.95 -> 180.05 unwrapped)
    assert west[-1][1] == pytest.approx(-16.3) and east[0][1] == pytest.approx(-16.3)
    assert west[-1][2] == pytest.approx(25.0)
    assert all(abs(p[0]) <= 180 for part in g["coordinates"] for p in part)
    obj = geojson.loads(json.dumps({"type": "Feature", "properties": {}, "geometry": g}))
    assert obj.is_valid, obj.errors()
    # westwards too, and a line that stays on one side is one LineString
    g2 = line_geometry(lat[::-1], lon[::-1], h[::-1])
    assert g2["type"] == "MultiLineString" and g2["coordinates"][0][-1][0] == -180.0
    assert line_geometry(lat[:2], lon[:2], h[:2])["type"] == "LineString"


def test_tracks_geojson_cuts_the_gps_line_too():
    lat = np.array([-16.0, -16.2, -16.4])
    lon = np.array([179.9, -179.9, -179.7])
    trk = GpsTrack(np.arange(3.0), lat, lon, np.zeros(3))
    fc = json.loads(tracks_geojson(trk, lat, lon, np.zeros(3)))
    kinds = {f["properties"]["kind"]: f["geometry"]["type"] for f in fc["features"]}
    assert kinds["gps_track"] == "MultiLineString" and kinds["vo_track"] == "MultiLineString"
    assert geojson.loads(json.dumps(fc)).is_valid
