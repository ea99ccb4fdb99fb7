"""WGS84 -> local metres: expectations from ellipsoid geometry written out in the test."""

from __future__ import annotations

import numpy as np
import pytest

from geovo.errors import ConfigError
from geovo.geo import from_local_m, to_local_m, track_to_local_m
from geovo.io.gps import read_gps
from geovo.types import GpsTrack

A_M = 6378137.0  # WGS84 semi-major axis (= the METHOD §1 sphere radius)
F = 1 / 298.257223563  # WGS84 flattening
E2 = F * (2 - F)  # first eccentricity squared
LAT0, LON0, H0 = 45.8019, 15.9694, 123.0  # the fer-bumble drive, Zagreb


def meridian_radius_m(lat_deg):
    s2 = np.sin(np.radians(lat_deg)) ** 2
    return A_M * (1 - E2) / (1 - E2 * s2) ** 1.5


def prime_vertical_radius_m(lat_deg):
    return A_M / np.sqrt(1 - E2 * np.sin(np.radians(lat_deg)) ** 2)


def ecef_m(lat_deg, lon_deg, h_m):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = prime_vertical_radius_m(lat_deg)
    return np.stack([(n + h_m) * np.cos(lat) * np.cos(lon),
                     (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1 - E2) + h_m) * np.sin(lat)], axis=-1)


def test_spherical_is_method_formula():
    # 0.001 deg north and east of the origin, 5 m up, on the R = 6378137 m sphere
    xyz = to_local_m([LAT0, LAT0 + 0.001], [LON0, LON0 + 0.001], [H0, H0 + 5], "spherical")
    arc_m = A_M * np.pi / 180 * 0.001
    np.testing.assert_allclose(xyz[0], 0.0, atol=0)
    # (LAT0 + 0.001) - LAT0 is 0.001 only to ~1e-14 deg ~ 1e-9 m: that is the tolerance
    np.testing.assert_allclose(xyz[1], [arc_m * np.cos(np.radians(LAT0)), arc_m, 5.0],
                               rtol=0, atol=2e-9)


def test_enu_equals_ecef_rotation():
    # ENU by definition: ECEF difference rotated into east/north/up at the origin.
    rng = np.random.default_rng(0)
    lat = LAT0 + rng.uniform(-0.02, 0.02, 200)
    lon = LON0 + rng.uniform(-0.02, 0.02, 200)
    h = H0 + rng.uniform(-30, 30, 200)
    d = ecef_m(lat, lon, h) - ecef_m(LAT0, LON0, H0)
    p, l = np.radians(LAT0), np.radians(LON0)
    rot = np.array([[-np.sin(l), np.cos(l), 0],
                    [-np.sin(p) * np.cos(l), -np.sin(p) * np.sin(l), np.cos(p)],
                    [np.cos(p) * np.cos(l), np.cos(p) * np.sin(l), np.sin(p)]])
    got = to_local_m(lat, lon, h, "enu", origin=(LAT0, LON0, H0))
    # ECEF coordinates are ~6e6 m: float64 cancellation leaves ~1e-9 m, 1e-6 m is generous
    np.testing.assert_allclose(got, d @ rot.T, rtol=0, atol=1e-6)


@pytest.mark.parametrize("h_m", [0.0, H0])
def test_enu_north_is_meridian_arc(h_m):
    # 100 m north along the meridian at height h: n = (M + h) dlat; the neglected
    # M' dlat^2 / 2 and chord-vs-arc terms are ~1e-5 m
    dlat_rad = 100.0 / meridian_radius_m(LAT0)
    lat1 = LAT0 + np.degrees(dlat_rad)
    e, n, _ = to_local_m([LAT0, lat1], [LON0, LON0], [h_m, h_m], "enu")[1]
    m_mid = meridian_radius_m((LAT0 + lat1) / 2)
    assert abs(n - (m_mid + h_m) * dlat_rad) < 1e-3
    assert abs(e) < 1e-9


@pytest.mark.parametrize("h_m", [0.0, H0])
def test_enu_east_is_parallel_arc(h_m):
    # 100 m east along the parallel: e = (N + h) cos(lat) dlon; chord vs arc is ~4e-9 m
    dlon_rad = 100.0 / (prime_vertical_radius_m(LAT0) * np.cos(np.radians(LAT0)))
    lon1 = LON0 + np.degrees(dlon_rad)
    e, _, _ = to_local_m([LAT0, LAT0], [LON0, lon1], [h_m, h_m], "enu")[1]
    expected = (prime_vertical_radius_m(LAT0) + h_m) * np.cos(np.radians(LAT0)) * dlon_rad
    assert abs(e - expected) < 1e-3


def _flattening_bound(xyz_sph, lat0_deg, h0_m):
    """Per-axis |enu - spherical| bound over a local track, from the ellipsoid geometry.

    x: the sphere uses R=a instead of N0 + h0 (first order, |(N0 + h0)/a - 1| |x|) and a fixed
    cos(lat0) (|x||y| tan(lat0)/R); y: a instead of M0 + h0 (|(M0 + h0)/a - 1| |y|) and the
    parallels' curvature in the plane (x^2 tan(lat0) / 2R); both: a fix dz higher lies on a
    circle larger by dz/R; z: the tangent plane's drop d^2 / 2R. Second-order terms get a
    factor 2 of headroom, plus 1 mm.
    """
    x, y = np.abs(xyz_sph[:, 0]), np.abs(xyz_sph[:, 1])
    t = np.tan(np.radians(lat0_deg))
    n0, m0 = prime_vertical_radius_m(lat0_deg), meridian_radius_m(lat0_deg)
    dz = np.abs(xyz_sph[:, 2]) / m0  # a fix dz above the origin sits on a larger circle
    bx = (abs((n0 + h0_m) / A_M - 1) + dz) * x + 2 * x * y * t / m0
    by = (abs((m0 + h0_m) / A_M - 1) + dz) * y + 2 * x * x * t / (2 * m0)
    bz = 2 * (x * x + y * y) / (2 * m0)
    return np.column_stack([bx, by, bz]) + 1e-3


def test_spherical_vs_enu_over_1km_is_flattening():
    rng = np.random.default_rng(1)
    lat = LAT0 + rng.uniform(-0.009, 0.009, 500)  # +- 1 km north/south
    lon = LON0 + rng.uniform(-0.013, 0.013, 500)  # +- 1 km east/west
    h = H0 + rng.uniform(-5, 5, 500)
    org = (LAT0, LON0, H0)
    sph = to_local_m(lat, lon, h, "spherical", org)
    enu = to_local_m(lat, lon, h, "enu", org)
    diff = np.abs(enu - sph)
    assert np.all(diff <= _flattening_bound(sph, LAT0, H0))
    # and the difference is real: ~0.17 % in east at 1 km, i.e. metres, not noise
    assert diff[:, 0].max() > 1.0


def test_spherical_vs_enu_on_real_track(fer_bumble):
    gps = read_gps(fer_bumble / "gps_track.gpx")
    sph, enu = track_to_local_m(gps, "spherical"), track_to_local_m(gps, "enu")
    bound = _flattening_bound(sph, gps.lat_deg[0], gps.height_m[0])
    assert np.all(np.abs(enu - sph) <= bound)


@pytest.mark.parametrize("method", ["enu", "spherical"])
def test_round_trip(method):
    rng = np.random.default_rng(2)
    lat = LAT0 + rng.uniform(-0.05, 0.05, 300)
    lon = LON0 + rng.uniform(-0.05, 0.05, 300)
    h = H0 + rng.uniform(-50, 50, 300)
    org = (LAT0 + 0.001, LON0 - 0.002, H0 + 1)
    la, lo, hh = from_local_m(to_local_m(lat, lon, h, method, org), org, method)
    np.testing.assert_allclose(la, lat, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lo, lon, rtol=0, atol=1e-9)
    np.testing.assert_allclose(hh, h, rtol=0, atol=1e-6)  # 1e-9 deg ~ 0.1 mm; 1 um in h


def test_origin_defaults_to_first_fix_and_nan_height():
    track = GpsTrack(np.array([0.0, 1.0]), np.array([LAT0, LAT0 + 1e-4]),
                     np.array([LON0, LON0]), np.array([H0, np.nan]))
    xyz = track_to_local_m(track, "enu")
    np.testing.assert_array_equal(xyz[0], 0.0)
    assert np.isnan(xyz[1, 2]) and np.isfinite(xyz[1, :2]).all()


def test_unknown_method():
    with pytest.raises(ConfigError, match="enu, spherical"):
        to_local_m([LAT0], [LON0], [H0], "utm")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="enu, spherical"):
        from_local_m(np.zeros((1, 3)), (LAT0, LON0, H0), "flat")  # type: ignore[arg-type]
