"""From an evaluation to georeferenced outputs: per-frame table, track files and the web map.

`georef_products` turns an `EvaluationResult` (offset, clock rate, aligned VO
in the local frame) plus the frame-time file into WGS84 (METHOD §8);
`write_georef` writes frames_georef.csv, tracks.geojson, tracks.kml and vo.gpx;
`evaluation_map` is the evaluate report's map: GPS coloured by HDOP, aligned
VO, the start and the GPS fixes of the alignment window.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from geovo.evaluation import EvaluationResult
from geovo.georef import (
    FrameGeoref,
    Timing,
    georeference_frames,
    local_origin,
    projector,
    timing_from_metrics,
    to_wgs84,
    utc_times,
)
from geovo.io.geoexport import Projector, write_georef_files
from geovo.report.leaflet_map import MapLayers, hdop_colors, map_fragment

GPS_COLOR = "#000000"
VO_COLOR = "#d62728"
WINDOW_COLOR = "#1f77b4"
START_COLOR = "#2ca02c"


@dataclass(frozen=True)
class GeorefProducts:
    timing: Timing
    frames: FrameGeoref
    vo_wgs84: tuple[np.ndarray, np.ndarray, np.ndarray]  # lat, lon, h of every VO pose
    vo_times_utc: list[datetime] | None
    crs: str | None
    project: Projector | None


def evaluation_timing(res: EvaluationResult) -> Timing:
    a = res.config.align
    return timing_from_metrics(res.metrics, a.method, a.n_intervals, a.start_interval)


def georef_products(res: EvaluationResult, frame_times_s: np.ndarray | None,
                    crs: str | None = None) -> GeorefProducts:
    """Georeference every frame (or every pose when there is no frame-time file)."""
    project = projector(crs) if crs else None  # fail on a bad CRS before any work
    timing = evaluation_timing(res)
    t_frames = res.vo_times_s if frame_times_s is None else np.asarray(frame_times_s, float)
    frames = georeference_frames(t_frames, timing, res.gps, res.gps_local_m, res.vo_times_s,
                                 res.vo_aligned_m, res.config.geo)
    vo_wgs84 = to_wgs84(res.vo_aligned_m, local_origin(res.gps), res.config.geo)
    vo_utc = utc_times(res.gps.t0_utc, timing.gps_time_s(res.vo_times_s))
    return GeorefProducts(timing, frames, vo_wgs84, vo_utc, crs, project)


def write_georef(out_dir: str | Path, res: EvaluationResult, prod: GeorefProducts) -> list[Path]:
    return write_georef_files(out_dir, prod.frames, res.gps, prod.vo_wgs84, prod.vo_times_utc,
                              prod.project)


def evaluation_map(res: EvaluationResult, prod: GeorefProducts) -> str:
    """The map section of the evaluate report (HTML with Leaflet inlined)."""
    g = res.gps
    layers = MapLayers()
    ll = np.column_stack([g.lat_deg, g.lon_deg])
    colors, lo, hi = hdop_colors(g.hdop)
    window = prod.timing.align_window
    if window is not None:
        idx = np.flatnonzero(res.overlap)
        a, b = window[0], min(window[1] + 1, len(idx) - 1)
        if 0 <= a < b:
            layers.add_line(f"alignment window (GPS intervals {window[0]}-{window[1]})",
                            ll[idx[a:b + 1]], WINDOW_COLOR, weight=12, opacity=0.45)
    for i in range(len(g) - 1):
        # Each segment takes the colour of the fix it starts from.
        layers.add_line(f"GPS fix {i}, HDOP {g.hdop[i]:.2g}", ll[i:i + 2], colors[i],
                        weight=5, legend=False)
    if np.isfinite(lo):
        layers.legend.insert(0, (colors[int(np.nanargmin(g.hdop))], f"GPS, HDOP {lo:.2g} (green)"
                                 f" to {hi:.2g} (red)"))
    else:
        layers.legend.insert(0, (GPS_COLOR, "GPS (no HDOP in the log)"))
    lat, lon, _ = prod.vo_wgs84
    layers.add_line("VO (aligned)", np.column_stack([lat, lon]), VO_COLOR, weight=3)
    layers.add_point("start (camera frame 0)", lat[0], lon[0], START_COLOR)
    return map_fragment(layers)
