"""Writers of the georeferenced outputs: frames_georef.csv, tracks.geojson, tracks.kml, vo.gpx.

Formats GIS users open directly: GeoJSON per RFC 7946 ([lon, lat, h], WGS84,
a FeatureCollection), KML 2.2 (Google Earth; styled LineStrings) and GPX 1.1
(the aligned VO as a track with times). All are built with the standard
library and written atomically. Missing values: an empty CSV cell, a JSON
null, a 2-element position without height.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from xml.sax.saxutils import escape as xml_escape

import numpy as np

from geovo.georef import FrameGeoref, utc_iso_ms
from geovo.io.atomic import atomic_write_text
from geovo.types import GpsTrack

KML_NS = "http://www.opengis.net/kml/2.2"
GPX_NS = "http://www.topografix.com/GPX/1/1"
Projector = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

FRAME_COLUMNS = ("frame", "t_camera_s", "t_gps_utc", "lat_deg", "lon_deg", "h_m", "hdop",
                 "vo_lat_deg", "vo_lon_deg", "vo_h_m")
CRS_COLUMNS = ("easting_m", "northing_m", "vo_easting_m", "vo_northing_m")
# `geovo fuse` / `evaluate --fuse` (METHOD §9 conventions); NaN (empty) outside the fused span
FUSED_COLUMNS = ("fused_lat_deg", "fused_lon_deg", "fused_h_m", "fused_sigma_e_m",
                 "fused_sigma_n_m", "fused_sigma_u_m", "fused_heading_deg", "fused_pitch_deg",
                 "fused_roll_deg")
FUSED_CRS_COLUMNS = ("fused_easting_m", "fused_northing_m")


def _str_col(x) -> list[str]:
    """Shortest round-trip text of every value (repr), '' for NaN/inf."""
    return [repr(v) if math.isfinite(v) else "" for v in np.asarray(x, np.float64).tolist()]


def frames_csv(fr: FrameGeoref, t0_utc: datetime | None, project: Projector | None = None,
               fused: dict[str, np.ndarray] | None = None) -> str:
    """frames_georef.csv: one row per georeferenced frame; CRS columns when `project` is given.

    `fused`: the FUSED_COLUMNS, one value per row (NaN where a frame was not fused).

    Built column-wise (about 1 s per 10^5 frames), no quoting needed: no text field has commas.
    """
    utc = utc_iso_ms(t0_utc, fr.t_gps_s)
    # Python lists: joining them is ~10x faster than joining numpy strings.
    cols = [[str(i) for i in np.asarray(fr.frame).tolist()], _str_col(fr.t_camera_s),
            utc.tolist() if utc is not None else [""] * len(fr),
            *(_str_col(c) for c in (fr.lat_deg, fr.lon_deg, fr.h_m, fr.hdop,
                                    fr.vo_lat_deg, fr.vo_lon_deg, fr.vo_h_m))]
    header = list(FRAME_COLUMNS)
    if project is not None:
        e, n = project(fr.lat_deg, fr.lon_deg)
        ve, vn = project(fr.vo_lat_deg, fr.vo_lon_deg)
        cols += [_str_col(c) for c in (e, n, ve, vn)]
        header += CRS_COLUMNS
    if fused is not None:
        cols += [_str_col(fused[c]) for c in FUSED_COLUMNS]
        header += FUSED_COLUMNS
        if project is not None:
            fe, fn = project(fused["fused_lat_deg"], fused["fused_lon_deg"])
            cols += [_str_col(fe), _str_col(fn)]
            header += FUSED_CRS_COLUMNS
    lines = [",".join(header), *(",".join(row) for row in zip(*cols, strict=True))]
    return "\n".join(lines) + "\n"


def _position(lat: float, lon: float, h: float) -> list[float]:
    # RFC 7946 §3.1.1: longitude, latitude[, altitude]; 8 decimals ≈ 1 mm.
    pos = [round(float(lon), 8), round(float(lat), 8)]
    if np.isfinite(h):
        pos.append(round(float(h), 3))
    return pos


def line_geometry(lat, lon, h) -> dict:
    """A GeoJSON LineString, cut at the antimeridian into a MultiLineString (RFC 7946 §3.1.9).

    A step whose longitude changes by more than 180° crosses ±180°: the line ends at the
    crossing on one side and starts again there on the other, the crossing's latitude
    and height interpolated along the step (in unwrapped longitude), so no segment spans
    the globe the wrong way.
    """
    lat, lon, h = (np.asarray(a, np.float64) for a in (lat, lon, h))
    ok = np.isfinite(lat) & np.isfinite(lon)
    lat, lon, h = lat[ok], lon[ok], h[ok]
    parts: list[list[list[float]]] = [[]]
    for i in range(lat.size):
        if i and abs(lon[i] - lon[i - 1]) > 180.0:
            east = lon[i] < lon[i - 1]  # 179.9 -> -179.9 goes east over +180
            edge = 180.0 if east else -180.0
            lon_u = lon[i] + (360.0 if east else -360.0)
            f = (edge - lon[i - 1]) / (lon_u - lon[i - 1])
            lat_x = lat[i - 1] + f * (lat[i] - lat[i - 1])
            h_x = h[i - 1] + f * (h[i] - h[i - 1])
            parts[-1].append(_position(lat_x, edge, h_x))
            parts.append([_position(lat_x, -edge, h_x)])
        parts[-1].append(_position(lat[i], lon[i], h[i]))
    if len(parts) == 1:
        return {"type": "LineString", "coordinates": parts[0]}
    return {"type": "MultiLineString", "coordinates": parts}


def _opt(x) -> float | None:
    return float(x) if np.isfinite(x) else None


# an extra track: (name, kind, lat, lon, h), e.g. the fused trajectory ("fused_track")
ExtraTrack = tuple[str, str, np.ndarray, np.ndarray, np.ndarray]


def tracks_geojson(gps: GpsTrack, vo_lat, vo_lon, vo_h, vo_name: str = "VO (aligned)",
                   extra: list[ExtraTrack] | None = None) -> str:
    """A FeatureCollection: GPS and aligned VO LineStrings (and `extra` ones), every fix a
    Point (time, hdop)."""
    utc = utc_iso_ms(gps.t0_utc, gps.t_s)
    features = [
        {"type": "Feature", "properties": {"name": "GPS", "kind": "gps_track"},
         "geometry": line_geometry(gps.lat_deg, gps.lon_deg, gps.height_m)},
        {"type": "Feature", "properties": {"name": vo_name, "kind": "vo_track"},
         "geometry": line_geometry(vo_lat, vo_lon, vo_h)},
    ]
    for name, kind, lat, lon, h in extra or []:
        features.append({"type": "Feature", "properties": {"name": name, "kind": kind},
                         "geometry": line_geometry(lat, lon, h)})
    for i in range(len(gps)):
        if not (np.isfinite(gps.lat_deg[i]) and np.isfinite(gps.lon_deg[i])):
            continue
        props = {"kind": "gps_fix", "index": i, "t_s": float(gps.t_s[i]),
                 "time": str(utc[i]) if utc is not None else None,
                 "hdop": _opt(gps.hdop[i]), "sats": _opt(gps.sats[i])}
        features.append({"type": "Feature", "properties": props, "geometry": {
            "type": "Point",
            "coordinates": _position(gps.lat_deg[i], gps.lon_deg[i], gps.height_m[i])}})
    return json.dumps({"type": "FeatureCollection", "features": features}) + "\n"


def _kml_coords(lat, lon, h) -> str:
    ok = np.isfinite(lat) & np.isfinite(lon)
    hh = np.where(np.isfinite(h), h, 0.0)
    return " ".join(f"{b:.8f},{a:.8f},{c:.2f}"
                    for a, b, c in zip(lat[ok], lon[ok], hh[ok], strict=True))


def tracks_kml(gps: GpsTrack, vo_lat, vo_lon, vo_h, title: str = "geovo tracks",
               vo_name: str = "VO (aligned)", extra: list[ExtraTrack] | None = None) -> str:
    """KML 2.2 document with the GPS (black), the VO (red) and `extra` tracks (blue) as
    styled, ground-clamped lines."""
    ET.register_namespace("", KML_NS)

    def sub(parent, tag, text=None, **attrib):
        el = ET.SubElement(parent, f"{{{KML_NS}}}{tag}", attrib)
        if text is not None:
            el.text = text
        return el

    root = ET.Element(f"{{{KML_NS}}}kml")
    doc = sub(root, "Document")
    sub(doc, "name", title)
    # KML colours are aabbggrr.
    styles = [("gps", "ff000000", "4"), ("vo", "ff2827d6", "3")]
    if extra:
        styles.append(("extra", "ffb4771f", "3"))
    for sid, color, width in styles:
        ls = sub(sub(doc, "Style", id=sid), "LineStyle")
        sub(ls, "color", color)
        sub(ls, "width", width)
    for name, sid, lat, lon, h in (
        ("GPS", "gps", gps.lat_deg, gps.lon_deg, gps.height_m),
        (vo_name, "vo", np.asarray(vo_lat), np.asarray(vo_lon), np.asarray(vo_h)),
        *((name, "extra", np.asarray(a), np.asarray(b), np.asarray(c))
          for name, _kind, a, b, c in extra or []),
    ):
        pm = sub(doc, "Placemark")
        sub(pm, "name", name)
        sub(pm, "styleUrl", f"#{sid}")
        line = sub(pm, "LineString")
        sub(line, "tessellate", "1")
        # Heights are the receiver's (MSL or ellipsoidal): draw on the ground instead.
        sub(line, "altitudeMode", "clampToGround")
        sub(line, "coordinates", _kml_coords(lat, lon, h))
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode")


def _gpx_trk(lat, lon, h, times_utc: np.ndarray | None, name: str) -> str:
    pts = []
    lat, lon, h = (np.asarray(v, np.float64).tolist() for v in (lat, lon, h))
    times = None if times_utc is None else [str(x) for x in times_utc]
    for i, (a, b, c) in enumerate(zip(lat, lon, h, strict=True)):
        if not (math.isfinite(a) and math.isfinite(b)):
            continue
        ele = f"<ele>{c:.3f}</ele>" if math.isfinite(c) else ""
        tim = f"<time>{times[i]}</time>" if times is not None and times[i] else ""
        pts.append(f'<trkpt lat="{a:.9f}" lon="{b:.9f}">{ele}{tim}</trkpt>')
    return (f"<trk><name>{xml_escape(name)}</name><trkseg>\n"
            + "\n".join(pts) + "\n</trkseg></trk>")


def vo_gpx(lat, lon, h, times_utc: np.ndarray | None, name: str = "VO (aligned)",
           extra: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]]
           | None = None) -> str:
    """GPX 1.1 track of the aligned VO (and `extra` tracks: name, lat, lon, h, times);
    <time> (ISO strings) per point when known.

    Formatted directly (10x faster than ElementTree at 10^5 points); the only free
    text, the track name, is XML-escaped.
    """
    trks = [_gpx_trk(lat, lon, h, times_utc, name)]
    trks += [_gpx_trk(a, b, c, t, n) for n, a, b, c, t in extra or []]
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<gpx xmlns="{GPX_NS}" version="1.1" creator="geovo">'
            + "".join(trks) + "</gpx>\n")


@dataclass(frozen=True)
class FusedLayer:
    """The fused trajectory for the georeferenced files."""

    columns: dict[str, np.ndarray]  # FUSED_COLUMNS, one value per frames_georef.csv row
    track_wgs84: tuple[np.ndarray, np.ndarray, np.ndarray]  # lat, lon, h of every fused frame
    track_utc: np.ndarray | None  # ISO UTC per fused frame, or None
    name: str = "fused (VO + GPS)"


def write_georef_files(out_dir: str | Path, fr: FrameGeoref, gps: GpsTrack,
                       vo_wgs84: tuple[np.ndarray, np.ndarray, np.ndarray],
                       vo_times_utc: np.ndarray | None,
                       project: Projector | None = None, fused=None) -> list[Path]:
    """Write frames_georef.csv, tracks.geojson, tracks.kml and vo.gpx; returns their paths.

    `fused` (a `FusedLayer`): the fused columns of the CSV and the fused track of the others.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lat, lon, h = vo_wgs84
    extra = [] if fused is None else [(fused.name, "fused_track", *fused.track_wgs84)]
    gpx_extra = [] if fused is None else [(fused.name, *fused.track_wgs84, fused.track_utc)]
    files = {
        "frames_georef.csv": frames_csv(fr, gps.t0_utc, project,
                                        None if fused is None else fused.columns),
        "tracks.geojson": tracks_geojson(gps, lat, lon, h, extra=extra),
        "tracks.kml": tracks_kml(gps, lat, lon, h, extra=extra),
        "vo.gpx": vo_gpx(lat, lon, h, vo_times_utc, extra=gpx_extra),
    }
    for name, text in files.items():
        atomic_write_text(out / name, text)
    return [out / n for n in files]
