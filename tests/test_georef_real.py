"""Georeferenced outputs of `geovo evaluate --crs` and `geovo georef` on the real fer-bumble drive.

Expected values are computed here independently of geovo: the GPX is parsed
with gpxpy and interpolated linearly in degrees, projections come from pyproj
directly, and the map is checked in headless Chromium with the network off.
"""

from __future__ import annotations

import csv
import json
import re
import xml.etree.ElementTree as ET
from datetime import datetime, timedelta

import geojson
import gpxpy
import numpy as np
import pyproj
import pytest

from test_evaluate_cli import assert_one_line_error, run_geovo
from test_report_experiment import chromium, run_chromium

KML_NS = "{http://www.opengis.net/kml/2.2}"
FRAME_STEP = 3  # data README: libviso2 ran on every 3rd frame
# Linear interpolation in degrees vs in local metres differs by ~L^2/R over a 1 s GPS
# segment of L <= 15 m: < 1e-4 m, i.e. < 1e-9 deg. 1e-7 deg (about 1 cm) is the bound.
LATLON_TOL_DEG = 1e-7


@pytest.fixture(scope="module")
def fer_georef(tmp_path_factory):
    from conftest import require_data

    root = require_data("fer-bumble")
    out = tmp_path_factory.mktemp("georef") / "eval"
    r = run_geovo("evaluate", "--poses", root / "vo" / "libviso2_lcd_corrected.txt",
                  "--frame-times", root / "frame_times.txt", "--gps", root / "gps_track.gpx",
                  "--frame-step", FRAME_STEP, "--crs", "EPSG:3765", "--out", out)
    assert r.returncode == 0, r.stderr
    return root, out


def read_gpx(path):
    with open(path, encoding="utf-8") as f:
        pts = [p for t in gpxpy.parse(f).tracks for s in t.segments for p in s.points]
    t0 = pts[0].time
    t = np.array([(p.time - t0).total_seconds() for p in pts])
    return (t0, t, np.array([p.latitude for p in pts]), np.array([p.longitude for p in pts]))


def parse_utc(s: str) -> datetime:
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z", s), s
    return datetime.fromisoformat(s.replace("Z", "+00:00"))


def test_every_frame_in_the_gps_span_is_georeferenced(fer_georef):
    root, out = fer_georef
    offset_s = json.loads((out / "metrics.json").read_text())["offset_s"]
    rows = list(csv.DictReader((out / "frames_georef.csv").open(encoding="utf-8")))
    assert list(rows[0]) == ["frame", "t_camera_s", "t_gps_utc", "lat_deg", "lon_deg", "h_m",
                             "hdop", "vo_lat_deg", "vo_lon_deg", "vo_h_m", "easting_m",
                             "northing_m", "vo_easting_m", "vo_northing_m"]
    t0, t_gps, lat_gps, lon_gps = read_gpx(root / "gps_track.gpx")
    frame_times = np.loadtxt(root / "frame_times.txt")
    g = frame_times + offset_s
    expected_frames = np.flatnonzero((g >= t_gps[0]) & (g <= t_gps[-1]))
    assert len(rows) >= 2700
    np.testing.assert_array_equal([int(r["frame"]) for r in rows], expected_frames)

    for r in rows[:: 97] + [rows[-1]]:
        t_cam = float(r["t_camera_s"])
        assert t_cam == frame_times[int(r["frame"])]
        t = t_cam + offset_s
        assert abs(float(r["lat_deg"]) - np.interp(t, t_gps, lat_gps)) < LATLON_TOL_DEG
        assert abs(float(r["lon_deg"]) - np.interp(t, t_gps, lon_gps)) < LATLON_TOL_DEG
        # Rounded to the millisecond: within 0.5 ms of first fix + offset + t_camera.
        err = parse_utc(r["t_gps_utc"]) - (t0 + timedelta(seconds=offset_s + t_cam))
        assert abs(err.total_seconds()) <= 0.0005 + 1e-9

    # One point (and its VO) against pyproj directly: HTRS96/TM, EPSG:3765.
    tr = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3765", always_xy=True)
    r = rows[1234]
    e, n = tr.transform(float(r["lon_deg"]), float(r["lat_deg"]))
    assert abs(float(r["easting_m"]) - e) < 1e-3 and abs(float(r["northing_m"]) - n) < 1e-3
    e, n = tr.transform(float(r["vo_lon_deg"]), float(r["vo_lat_deg"]))
    assert abs(float(r["vo_easting_m"]) - e) < 1e-3
    assert abs(float(r["vo_northing_m"]) - n) < 1e-3


def test_vo_columns_are_the_aligned_vo_in_wgs84(fer_georef):
    import pymap3d

    root, out = fer_georef
    rows = {int(r["frame"]): r for r in
            csv.DictReader((out / "frames_georef.csv").open(encoding="utf-8"))}
    vo = np.loadtxt(out / "aligned_vo.csv", delimiter=",", skiprows=1)
    _, _, lat_gps, lon_gps = read_gpx(root / "gps_track.gpx")
    with open(root / "gps_track.gpx", encoding="utf-8") as f:
        h0 = next(p for t in gpxpy.parse(f).tracks for s in t.segments for p in s.points).elevation
    # Pose k is frame 3k; the ENU origin is the first fix (geo=enu, the default).
    for k in (0, 100, 500, 900):
        lat, lon, h = pymap3d.enu2geodetic(*vo[k, 2:5], lat_gps[0], lon_gps[0], h0)
        r = rows[FRAME_STEP * k]
        assert abs(float(r["vo_lat_deg"]) - lat) < 1e-9
        assert abs(float(r["vo_lon_deg"]) - lon) < 1e-9
        assert abs(float(r["vo_h_m"]) - h) < 1e-6


def test_track_files_validate(fer_georef):
    root, out = fer_georef
    text = (out / "tracks.geojson").read_text(encoding="utf-8")
    obj = geojson.loads(text)
    assert obj.is_valid, obj.errors()
    t0, t_gps, lat_gps, lon_gps = read_gpx(root / "gps_track.gpx")
    # Values from plain json: the geojson package rounds coordinates to 6 decimals on load.
    pts = [f for f in json.loads(text)["features"] if f["geometry"]["type"] == "Point"]
    assert len(pts) == len(t_gps)
    lon, lat, _ = pts[5]["geometry"]["coordinates"]
    assert abs(lat - lat_gps[5]) < 1e-8 and abs(lon - lon_gps[5]) < 1e-8
    assert pts[5]["properties"]["hdop"] is not None and pts[5]["properties"]["time"]

    kml = ET.parse(out / "tracks.kml").getroot()
    assert kml.tag == f"{KML_NS}kml"
    names = [p.findtext(f"{KML_NS}name") for p in kml.iter(f"{KML_NS}Placemark")]
    assert names == ["GPS", "VO (aligned)"]

    offset_s = json.loads((out / "metrics.json").read_text())["offset_s"]
    with open(out / "vo.gpx", encoding="utf-8") as f:
        gpx = gpxpy.parse(f)
    vo_pts = gpx.tracks[0].segments[0].points
    pose_t = np.loadtxt(root / "frame_times.txt")[::FRAME_STEP][: len(vo_pts)]
    assert len(vo_pts) == 929  # data README: 929 poses
    for i in (0, 400, 928):
        err = vo_pts[i].time - (t0 + timedelta(seconds=offset_s + pose_t[i]))
        assert abs(err.total_seconds()) <= 0.0005 + 1e-9


def test_georef_from_the_evaluate_folder_reproduces_it(fer_georef, tmp_path):
    _, out = fer_georef
    r = run_geovo("georef", "--from", out, "--crs", "EPSG:3765", "--out", tmp_path / "g")
    assert r.returncode == 0, r.stderr
    # Same offset, same alignment settings: the same table, byte for byte.
    assert (tmp_path / "g" / "frames_georef.csv").read_bytes() == \
        (out / "frames_georef.csv").read_bytes()
    assert (tmp_path / "g" / "map.html").is_file()
    assert_one_line_error(run_geovo("georef", "--from", out, "--crs", "EPSG:4326",
                                    "--out", tmp_path / "bad"), "EPSG:4326", "projected")
    assert_one_line_error(run_geovo("georef", "--from", tmp_path / "nothing",
                                    "--out", tmp_path / "bad"), "nothing", "evaluate")
    assert not (tmp_path / "bad").exists()


def test_report_map_works_offline_in_headless_chromium(fer_georef, tmp_path):
    exe = chromium()
    root, out = fer_georef
    page = (out / "report.html").read_text(encoding="utf-8")
    # Nothing is fetched for the page to work: no external script or stylesheet.
    assert not re.search(r"<script[^>]*\bsrc=", page) and "<link" not in page
    url = (out / "report.html").resolve().as_uri()
    offline = ("--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
               "--virtual-time-budget=5000")
    shot = tmp_path / "map.png"
    r = run_chromium(exe, tmp_path, *offline, f"--screenshot={shot}",
                     "--window-size=1280,1800", url)
    assert r.returncode == 0, r.stderr[-2000:]
    assert shot.stat().st_size > 10_000
    bad = [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln
           or ("net::ERR" in ln and "tile.openstreetmap.org" not in ln)]
    assert not bad, bad
    dom = run_chromium(exe, tmp_path, *offline, "--dump-dom", url)
    assert dom.returncode == 0, dom.stderr[-2000:]
    errors = re.search(r'<pre id="map-errors"[^>]*>(.*?)</pre>', dom.stdout, re.S)
    assert errors is not None and errors.group(1).strip() == "", errors
    assert "leaflet-container" in dom.stdout
    # Drawn by Leaflet as SVG paths: one per GPS segment (coloured by HDOP), the alignment
    # window, the VO and the start marker.
    _, t_gps, _, _ = read_gpx(root / "gps_track.gpx")
    assert dom.stdout.count('class="leaflet-interactive"') == (len(t_gps) - 1) + 3


def test_evaluate_rejects_a_geographic_crs_before_writing(fer_georef, tmp_path):
    root, _ = fer_georef
    out = tmp_path / "ev"
    r = run_geovo("evaluate", "--poses", root / "vo" / "libviso2_lcd_corrected.txt",
                  "--frame-times", root / "frame_times.txt", "--gps", root / "gps_track.gpx",
                  "--frame-step", FRAME_STEP, "--crs", "EPSG:4326", "--out", out)
    assert_one_line_error(r, "--crs", "EPSG:4326", "not a projected CRS")
    assert not out.exists()
