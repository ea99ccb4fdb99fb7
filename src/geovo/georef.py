"""Georeference of every camera frame: GPS time, GPS position and aligned VO position (METHOD §8).

Once the offset τ (and a clock rate ρ, 0 unless estimated) is known, frame i
taken at camera time t_cam,i has GPS time g_i = τ + (1 + ρ)·(t_cam,i - t_cam,0), τ being
the GPS time of camera frame 0 whatever the camera clock's origin. Its GPS
position is the linear interpolation of the two fixes that bracket g_i, done in
the local metric frame of the evaluation (ENU or the reference sphere, origin
the first fix) and converted back to WGS84 with the exact inverse of that
frame, so that a position between two fixes lies on the straight segment a
user sees in metres. Its VO position is the aligned VO (already in the same
local frame) interpolated at t_cam,i between the two bracketing key-frames.
Only frames with g_i inside the GPS span are georeferenced. Absolute UTC time is
the first fix's UTC + g_i when the log has absolute times.

Projected coordinates (easting/northing in any projected CRS, e.g. EPSG:3765
HTRS96/TM) come from pyproj. Nothing here reads or writes files.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from datetime import UTC, datetime

import numpy as np

from geovo.errors import ConfigError, DataError
from geovo.geo import GeoMethod, from_local_m
from geovo.sync import interpolate_positions
from geovo.types import GpsTrack


@dataclass(frozen=True)
class Timing:
    """The camera-to-GPS clock model and the alignment window used by an evaluation."""

    offset_s: float  # τ: GPS time (s after the first fix) of camera frame 0
    clock_rate: float = 0.0  # ρ: g = τ + (t_cam - c0) + ρ (t_cam - t0)
    # First and last GPS interval of the alignment; interval j joins the j-th and (j+1)-th
    # fix inside the VO time span (the numbering of --align-start).
    align_window: tuple[int, int] | None = None
    clock_t0_s: float = 0.0  # t0: camera time where the rate counts from (frame 0)
    # c0: camera time of frame 0, where τ counts from; None: frame 0 of the data the timing
    # is applied to (an offset given by hand). 0 reads metrics.json of geovo before issue
    # 20, whose offset_s was g - t_cam (-1.7e9 s for an epoch camera clock).
    camera_t0_s: float | None = 0.0

    def gps_time_s(self, t_camera_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_camera_s, np.float64)
        if self.camera_t0_s is None:
            raise ValueError("Timing.camera_t0_s is unresolved: call for_camera_t0 first")
        return self.offset_s + (t - self.camera_t0_s) + self.clock_rate * (t - self.clock_t0_s)

    def for_camera_t0(self, camera_t0_s: float) -> Timing:
        """This timing with an unresolved frame-0 time (None) set to `camera_t0_s`."""
        if self.camera_t0_s is not None:
            return self
        return replace(self, camera_t0_s=float(camera_t0_s), clock_t0_s=float(camera_t0_s))


def timing_from_metrics(metrics: dict, align_method: str, n_intervals: int = 4,
                        start_interval: int = 0) -> Timing:
    """The one place that reads τ, ρ and the alignment window from an evaluation's metrics.

    Evaluations that estimate a clock rate store it as `clock_rate` and the
    window as `align_window` = [first, last] interval; older ones have neither:
    then ρ = 0 and, for first-n, the window is the N intervals from the start
    interval (METHOD §4). Other methods without a stored window have none.
    `camera_t0_s` (the camera time of frame 0 that offset_s refers to) is absent from older
    metrics (0: their offset was g - t_cam) and None in an offset given by hand.
    """
    rate = metrics.get("clock_rate")
    window = metrics.get("align_window")
    if window is not None:
        window = (int(window[0]), int(window[1]))
    elif align_method == "first-n":
        window = (start_interval, start_interval + n_intervals - 1)
    c0 = metrics.get("camera_t0_s", 0.0)
    return Timing(float(metrics["offset_s"]), float(rate or 0.0), window,
                  float(metrics.get("clock_t0_s") or 0.0), None if c0 is None else float(c0))


@dataclass(frozen=True)
class FrameGeoref:
    """Per georeferenced frame (F rows): times, GPS and aligned-VO positions in WGS84."""

    frame: np.ndarray  # (F,) index into the frame-time file
    t_camera_s: np.ndarray
    t_gps_s: np.ndarray  # g_i, seconds after the first fix
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    h_m: np.ndarray
    hdop: np.ndarray  # the nearest fix's, NaN where unknown
    vo_lat_deg: np.ndarray  # NaN outside the VO time span
    vo_lon_deg: np.ndarray
    vo_h_m: np.ndarray

    def __len__(self) -> int:
        return self.frame.shape[0]


def _nearest_index(t_query: np.ndarray, t: np.ndarray) -> np.ndarray:
    j = np.clip(np.searchsorted(t, t_query), 1, len(t) - 1)
    return np.where(t_query - t[j - 1] <= t[j] - t_query, j - 1, j)


def local_origin(gps: GpsTrack) -> tuple[float, float, float]:
    """The local frame's origin used by `geo.track_to_local_m`: the first fix.

    A missing first height is 0 there too (z is then NaN throughout).
    """
    h0 = float(gps.height_m[0])
    return float(gps.lat_deg[0]), float(gps.lon_deg[0]), h0 if np.isfinite(h0) else 0.0


def to_wgs84(p_m: np.ndarray, origin, geo: GeoMethod):
    """`from_local_m` row-wise; NaN x/y give NaN lat/lon, a NaN height only a NaN h."""
    lat, lon, h = (np.full(len(p_m), np.nan) for _ in range(3))
    ok = np.isfinite(p_m[:, :2]).all(axis=1)
    if ok.any():
        z_nan = ~np.isfinite(p_m[ok, 2])
        q = p_m[ok].copy()
        q[z_nan, 2] = 0.0  # through ECEF a NaN height would also poison lat/lon
        lat[ok], lon[ok], h[ok] = from_local_m(q, origin, geo)
        h[np.flatnonzero(ok)[z_nan]] = np.nan
    return lat, lon, h


def georeference_frames(
    frame_times_s: np.ndarray,
    timing: Timing,
    gps: GpsTrack,
    gps_local_m: np.ndarray,
    vo_times_s: np.ndarray,
    vo_aligned_m: np.ndarray,
    geo: GeoMethod,
) -> FrameGeoref:
    """Georeference every frame whose GPS time falls inside the GPS span.

    `gps_local_m` are the fixes in the local frame of method `geo` with origin
    the first fix, `vo_aligned_m` the aligned VO at `vo_times_s` in that frame.
    """
    t_cam = np.asarray(frame_times_s, dtype=np.float64)
    if len(gps) < 2:
        raise DataError(f"need at least 2 GPS fixes to georeference frames, got {len(gps)}")
    g_all = timing.gps_time_s(t_cam)
    inside = (g_all >= gps.t_s[0]) & (g_all <= gps.t_s[-1])
    frame = np.flatnonzero(inside)
    g = g_all[inside]
    origin = local_origin(gps)

    p_gps, _ = interpolate_positions(g, gps.t_s, gps_local_m)
    lat, lon, h = to_wgs84(p_gps, origin, geo)
    p_vo, _ = interpolate_positions(t_cam[inside], vo_times_s, vo_aligned_m)
    vo_lat, vo_lon, vo_h = to_wgs84(p_vo, origin, geo)
    hdop = gps.hdop[_nearest_index(g, gps.t_s)] if len(g) else np.empty(0)
    return FrameGeoref(frame, t_cam[inside], g, lat, lon, h, hdop, vo_lat, vo_lon, vo_h)


def utc_iso_ms(t0_utc: datetime | None, t_gps_s: np.ndarray) -> np.ndarray | None:
    """ISO 8601 UTC strings of t0 + g, rounded to the millisecond, with Z (vectorised).

    None when the log has no absolute times. NaN times give empty strings.
    """
    if t0_utc is None:
        return None
    if t0_utc.tzinfo is not None:
        t0_utc = t0_utc.astimezone(UTC).replace(tzinfo=None)
    g = np.asarray(t_gps_s, dtype=np.float64)
    ok = np.isfinite(g)
    t0_us = np.datetime64(t0_utc, "us").astype(np.int64)
    us = t0_us + np.round(np.where(ok, g, 0.0) * 1e6).astype(np.int64)
    ms = np.floor_divide(us + 500, 1000).astype("datetime64[ms]")  # round half up
    out = np.char.add(np.datetime_as_string(ms, unit="ms"), "Z")
    return np.where(ok, out, "")


def projector(crs: str):
    """A callable (lat_deg, lon_deg) -> (easting_m, northing_m) into a projected CRS."""
    import pyproj

    try:
        target = pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError as err:
        raise ConfigError(f"--crs: unknown coordinate reference system {crs!r} ({err})") from None
    if not target.is_projected:
        raise ConfigError(
            f"--crs: {crs!r} ({target.name}) is not a projected CRS; expected one with "
            "easting/northing in metres, e.g. EPSG:3765 (HTRS96/TM) or a UTM zone"
        )
    tr = pyproj.Transformer.from_crs("EPSG:4326", target, always_xy=True)
    # The columns say metres: a CRS in US survey feet (EPSG:2263) or feet is converted.
    axes = [a for a in target.axis_info if a.direction in ("east", "north")] or target.axis_info
    m_per_unit = float(axes[0].unit_conversion_factor) if axes else 1.0
    area = target.area_of_use
    warned: list[bool] = []

    def project(lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        lat = np.asarray(lat_deg, np.float64)
        lon = np.asarray(lon_deg, np.float64)
        ok = np.isfinite(lat) & np.isfinite(lon)
        if area is not None and ok.any() and not warned:
            outside = ~((lat[ok] >= area.south) & (lat[ok] <= area.north) & _lon_inside(
                lon[ok], area.west, area.east))
            if outside.any():
                warned.append(True)
                warnings.warn(
                    f"--crs {crs}: {int(outside.sum())} of {int(ok.sum())} positions lie "
                    f"outside its area of use ({area.name}: lat {area.south:g}..{area.north:g}, "
                    f"lon {area.west:g}..{area.east:g} deg); its easting/northing are "
                    "distorted there", UserWarning, stacklevel=2)
        e, n = tr.transform(lon, lat)
        return (np.asarray(e, np.float64) * m_per_unit,
                np.asarray(n, np.float64) * m_per_unit)

    return project


def _lon_inside(lon: np.ndarray, west: float, east: float) -> np.ndarray:
    """Longitude inside [west, east], for areas that cross the antimeridian (west > east)."""
    if west <= east:
        return (lon >= west) & (lon <= east)
    return (lon >= west) | (lon <= east)
