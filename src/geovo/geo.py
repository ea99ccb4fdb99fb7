"""WGS84 latitude/longitude/height -> local metric frame (x east, y north, z up) and back.

Two methods (METHOD §1): `spherical`, the reference study's local sphere of
radius R = 6378137 m around the origin (x = R cos(lat0) dlon, y = R dlat,
z = dh, radians), and `enu`, the tangent plane of the WGS84 ellipsoid at the
origin (via pymap3d, vectorised), which is the default because it does not
carry the sphere's ~0.2 % scale error. Heights are used as given (the readers
document whether they are ellipsoidal or MSL); only differences matter at the
scale of a drive. The origin defaults to the first fix.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pymap3d

from geovo.errors import ConfigError, DataError
from geovo.types import GpsTrack

R_SPHERE_M = 6378137.0  # METHOD §1: the WGS84 equatorial radius used as sphere radius
GeoMethod = Literal["enu", "spherical"]
GEO_METHODS: tuple[str, ...] = ("enu", "spherical")


def _check_method(method: str) -> None:
    if method not in GEO_METHODS:
        raise ConfigError(
            f"geo method must be one of {', '.join(GEO_METHODS)}, got {method!r}"
        )


def _as_columns(lat_deg, lon_deg, h_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=np.float64))
    h = np.atleast_1d(np.asarray(h_m, dtype=np.float64))
    if not (lat.ndim == lon.ndim == h.ndim == 1 and lat.shape == lon.shape == h.shape):
        raise DataError(
            f"lat/lon/h must be 1-D arrays of one length, got {lat.shape}, {lon.shape}, {h.shape}"
        )
    if np.any(np.abs(lat) > 90.0) or np.any(np.abs(lon) > 360.0):
        raise DataError("latitude must be within [-90, 90] deg and longitude within [-360, 360]")
    return lat, lon, h


def _origin(origin, lat, lon, h) -> tuple[float, float, float]:
    if origin is None:
        if lat.size == 0:
            raise DataError("no GPS fixes to take the local origin from")
        return float(lat[0]), float(lon[0]), float(h[0])
    if len(origin) != 3:
        raise ConfigError(f"origin must be (lat0_deg, lon0_deg, h0_m), got {origin!r}")
    lat0, lon0, h0 = (float(v) for v in origin)
    if not np.isfinite([lat0, lon0, h0]).all() or abs(lat0) > 90.0:
        raise ConfigError(f"origin must be finite with |lat0| <= 90 deg, got {origin!r}")
    return lat0, lon0, h0


def _wrap_deg(dlon_deg: np.ndarray) -> np.ndarray:
    """Longitude difference in (-180, 180] so a track across the antimeridian stays local."""
    return dlon_deg - 360.0 * np.round(dlon_deg / 360.0)


def to_local_m(
    lat_deg, lon_deg, h_m, method: GeoMethod = "enu", origin=None
) -> np.ndarray:
    """(M, 3) local coordinates in metres (x east, y north, z up) of WGS84 fixes.

    NaN heights stay NaN in z only; lat/lon must be finite where x/y are wanted.
    """
    _check_method(method)
    lat, lon, h = _as_columns(lat_deg, lon_deg, h_m)
    lat0, lon0, h0 = _origin(origin, lat, lon, h)
    if method == "spherical":
        x = R_SPHERE_M * np.cos(np.radians(lat0)) * np.radians(_wrap_deg(lon - lon0))
        y = R_SPHERE_M * np.radians(lat - lat0)
        z = h - h0
        return np.column_stack((x, y, z))
    # Missing heights (NaN) would poison east/north through ECEF; use h0 for them, keep z NaN.
    h_known = np.where(np.isfinite(h), h, h0 if np.isfinite(h0) else 0.0)
    e, n, u = pymap3d.geodetic2enu(lat, lon, h_known, lat0, lon0,
                                   h0 if np.isfinite(h0) else 0.0)
    out = np.column_stack((np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)))
    out[~np.isfinite(h), 2] = np.nan
    if not np.isfinite(h0):
        out[:, 2] = np.nan
    return out


def track_to_local_m(track: GpsTrack, method: GeoMethod = "enu", origin=None) -> np.ndarray:
    """(M, 3) local metres of every fix of a GpsTrack (origin default: its first fix)."""
    return to_local_m(track.lat_deg, track.lon_deg, track.height_m, method, origin)


def from_local_m(
    xyz_m, origin, method: GeoMethod = "enu"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact inverse of `to_local_m` for the given origin: returns (lat_deg, lon_deg, h_m)."""
    _check_method(method)
    xyz = np.asarray(xyz_m, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise DataError(f"local coordinates must have shape (M, 3), got {xyz.shape}")
    if origin is None or len(origin) != 3:
        raise ConfigError(f"origin must be (lat0_deg, lon0_deg, h0_m), got {origin!r}")
    lat0, lon0, h0 = _origin(origin, np.empty(0), np.empty(0), np.empty(0))
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if method == "spherical":
        lat = lat0 + np.degrees(y / R_SPHERE_M)
        lon = lon0 + np.degrees(x / (R_SPHERE_M * np.cos(np.radians(lat0))))
        return lat, _wrap_deg(lon), h0 + z
    lat, lon, h = pymap3d.enu2geodetic(x, y, z, lat0, lon0, h0)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(h, float)
